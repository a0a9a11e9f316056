"""Language contexts: the sentence encoder and its cache, InstructionTransform."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import GymEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_sds.language import InstructionTransform, SentenceEncoder, goal_data_from_instructions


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

    @pytest.mark.parametrize(
        "bad, error, match",
        [("one string", TypeError, "not one string"), ([""], ValueError, "non-empty"), ([3], ValueError, "non-empty")],
    )
    def test_bad_input(self, encoder, bad, error, match):
        with pytest.raises(error, match=match):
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
