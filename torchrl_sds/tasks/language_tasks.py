"""Language versions of the maze tasks: the context is an encoded instruction.

A :class:`LanguageTask` wraps a maze task whose contexts name finitely many *places* (the
rooms of ``four_rooms``, the cells of ``random_cells``). Each place has instructions in a
training split and in held-out test splits; the learner sees only sentence embeddings
(:class:`~torchrl_sds.language.SentenceEncoder`), while the benchmark maps every embedding
back to its place to judge success. Every sentence is encoded once, when the task is built.

The instructions are templated: a sentence frame ("head for the {}") around a wording of the
place ("north-east room"). Training uses some frames and wordings; the test splits are

- ``seen``: the training sentences themselves;
- ``unseen_paraphrases``: held-out frames around the training wordings;
- ``unseen_wordings``: the training frames around held-out wordings of each place.
"""

from __future__ import annotations

import itertools

import torch
from torchrl.data import Unbounded

from torchrl_sds.goals import ContextGoalDataset
from torchrl_sds.tasks.maze import MazeGeometry
from torchrl_sds.tasks.maze_tasks import FourRoomsTask, MazeTask, RandomCellsTask

__all__ = ["LanguageTask", "CellCentresTask", "make_language_task", "TEST_SPLITS"]

TEST_SPLITS = ("seen", "unseen_paraphrases", "unseen_wordings")

#: Sentence frames: (training, held out).
FRAMES = (
    ["go to the {}", "head for the {}", "navigate to the {}", "move into the {}", "your goal is the {}"],
    ["make your way to the {}", "please get to the {}", "find your way into the {}"],
)
#: Room wordings of four_rooms (0 top-left, 1 top-right, 2 bottom-left, 3 bottom-right):
#: (training, held out).
ROOM_WORDINGS = {
    0: (
        ["north-west room", "top left room", "upper left part of the maze"],
        ["room in the upper left corner", "north-western quarter"],
    ),
    1: (
        ["north-east room", "top right room", "upper right part of the maze"],
        ["room in the upper right corner", "north-eastern quarter"],
    ),
    2: (
        ["south-west room", "bottom left room", "lower left part of the maze"],
        ["room in the lower left corner", "south-western quarter"],
    ),
    3: (
        ["south-east room", "bottom right room", "lower right part of the maze"],
        ["room in the lower right corner", "south-eastern quarter"],
    ),
}
_NUMBERS = ["zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven"]
_ORDINALS = [
    "first",
    "second",
    "third",
    "fourth",
    "fifth",
    "sixth",
    "seventh",
    "eighth",
    "ninth",
    "tenth",
    "eleventh",
    "twelfth",
]


def cell_wordings(row: int, col: int) -> tuple[list[str], list[str]]:
    """(training, held-out) wordings of the maze cell ``(row, col)``, coordinates in words."""
    return (
        [
            f"cell in row {_NUMBERS[row]} and column {_NUMBERS[col]}",
            f"square at row {_NUMBERS[row]}, column {_NUMBERS[col]}",
        ],
        [
            f"{_ORDINALS[col]} cell from the left in the {_ORDINALS[row]} row",
            f"spot {_NUMBERS[row]} rows down and {_NUMBERS[col]} columns across",
        ],
    )


def split_sentences(frames: tuple[list[str], list[str]], wordings: tuple[list[str], list[str]]) -> dict:
    """``{split: sentences}`` for one place: every frame around every wording of the split."""
    (train_frames, new_frames), (train_words, new_words) = frames, wordings

    def sentences(frame_list, word_list):
        return [frame.format(word) for frame, word in itertools.product(frame_list, word_list)]

    return {
        "seen": sentences(train_frames, train_words),
        "unseen_paraphrases": sentences(new_frames, train_words),
        "unseen_wordings": sentences(train_frames, new_words),
    }


class LanguageTask(MazeTask):
    """A maze task whose contexts are encoded instructions naming one of its places.

    Args:
        base (MazeTask): the task judging success; its contexts are ``places[k]``.
        places (torch.Tensor): ``[K, *base context shape]``, the base context of each place.
        sentences (list of dict): ``sentences[k][split]``, the instructions for place ``k``
            in each split of :data:`TEST_SPLITS` (``"seen"`` is also the training split).
        encoder (SentenceEncoder): encodes every sentence once, here; the contexts are its
            embeddings standardized on the training sentences (:attr:`encoder`, which
            an :class:`~torchrl_sds.language.InstructionTransform` should use at deployment).

    Examples:
        >>> from torchrl_sds.language import SentenceEncoder
        >>> task = make_language_task("four_rooms", "Medium", encoder=SentenceEncoder())
        >>> g = torch.Generator().manual_seed(0)
        >>> contexts = task.test_sets["other_rooms_unseen_wordings"](4, g)
        >>> contexts.shape, task.instructions_of(contexts)[0]
        (torch.Size([4, 384]), 'move into the south-eastern quarter')
        >>> task.place_of(contexts)
        tensor([3, 1, 3, 1])
    """

    def __init__(self, base: MazeTask, places: torch.Tensor, sentences: list[dict], encoder):
        super().__init__(base.maze, base.robot, base.start_cell, base.steps_per_cell, base.episode_length)
        missing = [(k, split) for k, place in enumerate(sentences) for split in TEST_SPLITS if not place.get(split)]
        if len(sentences) != len(places) or missing:
            raise ValueError(
                f"Expected instructions for each of {len(places)} places in every split of "
                f"{TEST_SPLITS}; got {len(sentences)} places, missing {missing[:3]}."
            )
        self.base, self.places = base, places
        self.name = f"{base.name}_language"
        # one table of every sentence; per split and place, its rows in the table
        self.sentences, place_of_row = [], []
        self._rows = {split: [] for split in TEST_SPLITS}
        for k, place in enumerate(sentences):
            for split in TEST_SPLITS:
                first = len(self.sentences)
                self.sentences += place[split]
                self._rows[split].append(torch.arange(first, len(self.sentences)))
                place_of_row += [k] * len(place[split])
        self._place_of_row = torch.tensor(place_of_row)
        # contexts are standardized on the training sentences (SentenceEncoder.standardized)
        self.encoder = encoder.standardized([self.sentences[row] for row in torch.cat(self._rows["seen"]).tolist()])
        self.embeddings = self.encoder(self.sentences)

    @property
    def context_spec(self):
        return Unbounded(shape=(self.embeddings.shape[-1],))

    # -- instructions <-> places ------------------------------------------------------
    def instruct(self, base_contexts: torch.Tensor, split: str = "seen", generator=None) -> torch.Tensor:
        """Embeddings of a random ``split`` instruction for the place of each base context."""
        keys = self.key_of(base_contexts)
        rows = torch.empty(len(keys), dtype=torch.long)
        for key in keys.unique().tolist():
            mine = (keys == key).nonzero().flatten()
            choices = self._rows[split][key]
            rows[mine] = choices[torch.randint(len(choices), (len(mine),), generator=generator)]
        return self.embeddings[rows]

    def key_of(self, base_contexts: torch.Tensor) -> torch.Tensor:
        """The place index of each base context (an exact match of one of :attr:`places`)."""
        flat_places = self.places.reshape(len(self.places), -1).to(base_contexts.dtype)
        match = (base_contexts.reshape(len(base_contexts), -1)[:, None] == flat_places[None]).all(-1)
        if not match.any(-1).all():
            raise ValueError("A base context is none of this task's places.")
        return match.float().argmax(-1)

    def _rows_of(self, contexts: torch.Tensor) -> torch.Tensor:
        distance = torch.cdist(
            contexts.reshape(-1, contexts.shape[-1]).cpu(), self.embeddings, compute_mode="donot_use_mm_for_euclid_dist"
        )  # the mm shortcut is too coarse at a ball's boundary
        nearest, rows = distance.min(-1)
        if (nearest > 1e-3).any():  # a sentence's embedding matches its row up to rounding
            raise ValueError("A context is not the embedding of one of this task's instructions.")
        return rows.reshape(contexts.shape[:-1])

    def place_of(self, contexts: torch.Tensor) -> torch.Tensor:
        """The place each instruction embedding names."""
        return self._place_of_row[self._rows_of(contexts)]

    def instructions_of(self, contexts: torch.Tensor) -> list[str]:
        return [self.sentences[row] for row in self._rows_of(contexts).flatten().tolist()]

    def base_context(self, contexts: torch.Tensor) -> torch.Tensor:
        return self.places[self.place_of(contexts)].to(contexts.device)

    def context_label(self, contexts: torch.Tensor) -> torch.Tensor:
        """The place index, the label the evaluation reports success per context by."""
        return self.place_of(contexts)

    # -- the MazeTask interface, through the base task ----------------------------------
    def success(self, xy, context):
        return self.base.success(xy, self.base_context(context))

    def oracle_target(self, context):
        return self.base.oracle_target(self.base_context(context))

    def sample_goal_xy(self, context, generator=None):
        return self.base.sample_goal_xy(self.base_context(context), generator)

    def sample_train_contexts(self, n, generator=None):
        return self.instruct(self.base.sample_train_contexts(n, generator), "seen", generator)

    @property
    def test_sets(self):
        def sampler(base_sampler, split):
            return lambda n, generator=None: self.instruct(base_sampler(n, generator), split, generator)

        return {
            f"{name}_{split}": sampler(base_sampler, split)
            for name, base_sampler in self.base.test_sets.items()
            for split in TEST_SPLITS
        }

    def goal_examples(self, states, *, generator=None, **kwargs):
        """The base task's goal examples, each with a training instruction for its place."""
        goal_data = self.base.goal_examples(states, generator=generator, **kwargs)
        return ContextGoalDataset(self.instruct(goal_data.contexts, "seen", generator), goal_data.goals)


class CellCentresTask(RandomCellsTask):
    """``random_cells`` with each context at the centre of a cell, so that words can name it.

    The same training cells, shifted area and goal radius (half a cell) as
    :class:`~torchrl_sds.tasks.RandomCellsTask`.
    """

    name = "random_cells"

    def sample_train_contexts(self, n, generator=None):
        return self._centres(self.train_cells, n, generator)

    @property
    def test_sets(self):
        return {
            "same": self.sample_train_contexts,
            "shifted": lambda n, generator=None: self._centres(self.shifted_cells, n, generator),
        }

    def _centres(self, cells, n, generator):
        return self.maze.cell_to_xy(cells[torch.randint(len(cells), (n,), generator=generator)])


def make_language_task(name: str, maze: str = "Medium", robot: str = "point", *, encoder) -> LanguageTask:
    """``four_rooms`` or ``random_cells`` with instructions for contexts (see the module)."""
    geometry = MazeGeometry.named(maze, robot)
    if name == "four_rooms":
        base = FourRoomsTask(geometry, robot)
        places = torch.arange(base.num_rooms)
        wordings = [ROOM_WORDINGS[room] for room in range(base.num_rooms)]
    elif name == "random_cells":
        base = CellCentresTask(geometry, robot)
        cells = geometry.free_cells
        places = geometry.cell_to_xy(cells)
        wordings = [cell_wordings(int(row), int(col)) for row, col in cells]
    else:
        raise ValueError(f"Unknown language task {name!r}; expected 'four_rooms' or 'random_cells'.")
    sentences = [split_sentences(FRAMES, place_wordings) for place_wordings in wordings]
    return LanguageTask(base, places, sentences, encoder)
