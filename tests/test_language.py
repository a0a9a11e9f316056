"""Language contexts: the sentence encoder and its cache, InstructionTransform, the language mazes."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import GymEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_sds.language import InstructionTransform, SentenceEncoder, goal_data_from_instructions
from torchrl_sds.tasks import make_task
from torchrl_sds.tasks.language_tasks import TEST_SPLITS, LanguageTask, make_language_task


class CountingModel:
    """The real model behind a counter of the sentences it was asked to encode."""

    def __init__(self, model):
        self.model, self.encoded = model, []

    def encode(self, sentences, **kwargs):
        self.encoded += list(sentences)
        return self.model.encode(sentences, **kwargs)


class NoModel:
    def encode(self, sentences, **kwargs):
        raise AssertionError(f"encoded {sentences}: the cache should have held them")


@pytest.fixture(scope="module")
def encoder():
    return SentenceEncoder()


@pytest.fixture(scope="module")
def tasks(encoder):
    return {name: make_language_task(name, "Medium", encoder=encoder) for name in ("four_rooms", "random_cells")}


class TestSentenceEncoder:
    def test_unit_vectors_and_paraphrases_closer_than_unrelated_sentences(self, encoder):
        north_east, paraphrase, unrelated = encoder(
            ["go to the north-east room", "head for the north-east room", "bake a chocolate cake"]
        )
        assert north_east.shape == (384,) and north_east.dtype == torch.float32
        torch.testing.assert_close(north_east.norm(), torch.tensor(1.0))
        assert north_east @ paraphrase > 0.5 > north_east @ unrelated

    def test_each_sentence_encoded_once(self, encoder):
        counting = CountingModel(encoder.model)
        cached = SentenceEncoder(counting)
        first = cached(["a", "b", "a"])
        second = cached(["b", "c"])
        assert sorted(counting.encoded) == ["a", "b", "c"]
        torch.testing.assert_close(first[1], second[0])
        torch.testing.assert_close(first[0], first[2])

    def test_cache_file_spares_the_model(self, encoder, tmp_path):
        path = tmp_path / "cache.pt"
        written = SentenceEncoder(encoder.model, cache_path=path)(["open the door", "close it"])
        reloaded = SentenceEncoder(NoModel(), cache_path=path)
        assert len(reloaded) == 2 and reloaded.dim == 384
        torch.testing.assert_close(reloaded(["close it", "open the door"]), written.flip(0))

    @pytest.mark.parametrize("bad, error", [("one string", TypeError), ([""], ValueError), ([3], ValueError)])
    def test_bad_input(self, encoder, bad, error):
        with pytest.raises(error):
            encoder(bad)

    def test_goal_data_from_instructions(self, encoder):
        goals = torch.randn(3, 4)
        goal_data = goal_data_from_instructions(["red", "blue", "red"], goals, encoder)
        torch.testing.assert_close(goal_data.contexts, encoder(["red", "blue", "red"]))
        torch.testing.assert_close(goal_data.goals["observation"], goals)


class TestInstructionTransform:
    def test_fixed_instruction(self, encoder):
        env = TransformedEnv(GymEnv("Pendulum-v1"), InstructionTransform(encoder, "swing up"))
        check_env_specs(env)
        rollout = env.rollout(4)
        assert (rollout["context"] == encoder(["swing up"])[0]).all()
        assert (rollout["next", "context"] == rollout["context"]).all()

    def test_instruction_given_at_reset_wins(self, encoder):
        env = TransformedEnv(GymEnv("Pendulum-v1"), InstructionTransform(encoder, "swing up"))
        td = env.reset(TensorDict(instruction="hold still"))
        torch.testing.assert_close(td["context"], encoder(["hold still"])[0])

    def test_sampler_gives_each_env_its_instruction(self, encoder):
        sentences = iter(["left", "right", "up", "down"])
        env = TransformedEnv(
            SerialEnv(2, lambda: GymEnv("Pendulum-v1")),
            InstructionTransform(encoder, sampler=lambda n: [next(sentences) for _ in range(n)]),
        )
        torch.testing.assert_close(env.reset()["context"], encoder(["left", "right"]))
        torch.testing.assert_close(env.reset()["context"], encoder(["up", "down"]))

    def test_new_instruction_per_episode_on_partial_resets(self, encoder):
        count = iter(range(10**6))
        env = TransformedEnv(
            SerialEnv(2, lambda: GymEnv("CartPole-v1")),
            InstructionTransform(encoder, sampler=lambda n: [f"task {next(count)}" for _ in range(n)]),
        )
        check_env_specs(env)
        env.set_seed(0)
        rollout = env.rollout(40, break_when_any_done=False)  # random CartPole ends often
        done = rollout["next", "done"].squeeze(-1)
        assert done.any(), "the test needs episodes that end"
        for env_index in range(2):
            sentences = list(rollout[env_index]["instruction"])
            changed = [a != b for a, b in zip(sentences[1:], sentences[:-1])]
            assert changed == done[env_index, :-1].tolist()  # new exactly after each end
            torch.testing.assert_close(rollout[env_index]["context"], encoder(sentences))

    def test_bad_input(self, encoder):
        with pytest.raises(KeyError, match="pass the instruction"):
            TransformedEnv(GymEnv("Pendulum-v1"), InstructionTransform(encoder)).reset()
        with pytest.raises(ValueError, match="not both"):
            InstructionTransform(encoder, "go", sampler=lambda n: ["go"] * n)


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
        centres = torch.tensor([[-1.0, 1.0], [1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
        assert (task.context_label(contexts) == torch.arange(4)).all()
        assert task.success(centres, contexts).all()
        assert not task.success(centres.roll(1, 0), contexts).any()
        assert (task.time_limit(contexts) == task.base.time_limit(torch.arange(4))).all()

    def test_random_cells_contexts_are_cell_centres(self, tasks):
        task = tasks["random_cells"]
        g = torch.Generator().manual_seed(0)
        shifted = task.base_context(task.test_sets["shifted_seen"](200, g))
        assert task.base.in_shifted_area(shifted).all()
        train = task.base_context(task.sample_train_contexts(200, g))
        assert not task.base.in_shifted_area(train).any()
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
