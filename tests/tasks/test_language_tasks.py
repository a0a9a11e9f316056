"""The language mazes: instructions as contexts, held-out splits, success judged by the place named."""

from __future__ import annotations

import pytest
import torch

from torchrl_sds.language import SentenceEncoder
from torchrl_sds.tasks import make_task
from torchrl_sds.tasks.language_tasks import TEST_SPLITS, LanguageTask, make_language_task


@pytest.fixture(scope="module")
def encoder():
    return SentenceEncoder()


@pytest.fixture(scope="module")
def tasks(encoder):
    return {name: make_language_task(name, "Medium", encoder=encoder) for name in ("four_rooms", "random_cells")}


class TestLanguageTasks:
    @pytest.mark.parametrize("name", ["four_rooms", "random_cells"])
    def test_held_out_sentences_are_never_trained_on(self, tasks, name):
        task = tasks[name]
        split_of = {}
        for split in TEST_SPLITS:
            for place_rows in task._rows[split]:
                for row in place_rows.tolist():
                    assert task.sentences[row] not in split_of, "a sentence in two splits"
                    split_of[task.sentences[row]] = split
        g = torch.Generator().manual_seed(0)
        trained = task.instructions_of(task.sample_train_contexts(500, g))
        assert {split_of[s] for s in trained} == {"seen"}
        states = torch.cat([task.maze.sample_free_xy(20_000, g), torch.zeros(20_000, 2)], -1)
        goal_data = task.goal_examples(states, generator=torch.Generator().manual_seed(1))
        assert {split_of[s] for s in task.instructions_of(goal_data.contexts)} == {"seen"}
        # the base task's examples, each instruction naming the example's own place
        base_goal_data = task.base.goal_examples(states, generator=torch.Generator().manual_seed(1))
        torch.testing.assert_close(goal_data.goals["observation"], base_goal_data.goals["observation"])
        torch.testing.assert_close(task.base_context(goal_data.contexts), base_goal_data.contexts)

    @pytest.mark.parametrize("name", ["four_rooms", "random_cells"])
    def test_test_sets_draw_their_split_over_the_base_test_places(self, tasks, name):
        task = tasks[name]
        assert set(task.test_sets) == {f"{base}_{split}" for base in task.base.test_sets for split in TEST_SPLITS}
        for base_name, base_sampler in task.base.test_sets.items():
            base_places = task.key_of(base_sampler(2000, torch.Generator().manual_seed(1))).unique()
            for split in TEST_SPLITS:
                contexts = task.test_sets[f"{base_name}_{split}"](300, torch.Generator().manual_seed(2))
                assert torch.isin(task.place_of(contexts), base_places).all()
                rows = task._rows_of(contexts)
                split_rows = torch.cat(task._rows[split])
                assert torch.isin(rows, split_rows).all()

    def test_four_rooms_success_and_labels_follow_the_room_named(self, tasks):
        task = tasks["four_rooms"]
        contexts = task.instruct(torch.tensor([0, 1, 2, 3]), "unseen_wordings", torch.Generator().manual_seed(0))
        centres = task.base.oracle_target(torch.arange(4))  # a point inside each room
        assert (task.context_label(contexts) == torch.arange(4)).all()
        assert task.success(centres, contexts).all()
        assert not task.success(centres.roll(1, 0), contexts).any()
        assert (task.time_limit(contexts) == task.base.time_limit(torch.arange(4))).all()

    def test_random_cells_contexts_are_cell_centres(self, tasks):
        task = tasks["random_cells"]
        g = torch.Generator().manual_seed(0)
        shifted = task.base_context(task.test_sets["shifted_seen"](200, g))
        assert task.base.in_shifted_area(shifted).all()
        train = task.base_context(task.sample_train_contexts(500, g))
        # the far sub-area of the training places, as in the paper: every cell is a training place
        assert task.base.in_shifted_area(train).any()
        assert len(task.maze.xy_to_cell(train).unique(dim=0)) == len(task.maze.free_cells)
        torch.testing.assert_close(train, task.maze.cell_to_xy(task.maze.xy_to_cell(train)))

    def test_unknown_contexts_are_refused(self, tasks):
        task = tasks["four_rooms"]
        with pytest.raises(ValueError, match="not the embedding"):
            task.place_of(torch.nn.functional.normalize(torch.randn(2, 384), dim=-1))
        with pytest.raises(ValueError, match="none of this task's places"):
            task.instruct(torch.tensor([7]))
        with pytest.raises(ValueError, match="every split"):
            LanguageTask(task.base, torch.arange(4), [{"seen": ["go"]}] * 4, task.encoder)
        with pytest.raises(ValueError, match="Unknown language task"):
            make_language_task("original", encoder=task.encoder)

    def test_make_task_builds_the_language_tasks(self):
        task = make_task("four_rooms_language", "UMaze")
        assert isinstance(task, LanguageTask) and task.name == "four_rooms_language"
        assert task.context_spec.shape == (384,)
