"""The baselines' pieces: labels, reward models and goal prediction say what the paper says, on any batch shape."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Categorical, HERReplayBuffer, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import GymEnv, TransformedEnv

from sds_paper.baselines import (
    GeometricHERReplayBuffer,
    GoalGenerator,
    GoalReachedReward,
    PredictedGoalSet,
    RewardLabelTransform,
    RewardModel,
    fit_goal_generator,
    fit_reward_model,
    hindsight_transitions,
)
from torchrl_sds import REWARD_SCHEMES, ContextEncoder, ContextGoalDataset

NUM_ROWS = 64


def dynamics(num_rows=NUM_ROWS, dim=2, device="cpu"):
    observation = torch.randn(num_rows, dim, device=device)
    return TensorDict(
        observation=observation,
        action=torch.rand(num_rows, 2, device=device),
        next=TensorDict(
            observation=observation + 0.1,
            reward=torch.full((num_rows, 1), 7.0, device=device),
            done=torch.ones(num_rows, 1, dtype=torch.bool, device=device),
            batch_size=[num_rows],
        ),
        batch_size=[num_rows],
        device=device,
    )


def right_half(observation, context):
    """Context 1's goal set is x > 0, context 0's is x <= 0."""
    return (observation[:, 0] > 0) == context.bool()


class TestRewardLabelTransform:
    @pytest.mark.parametrize("reward_scheme", sorted(REWARD_SCHEMES))
    @pytest.mark.parametrize("batch_shape", [(16,), (4, 4)], ids=["flat", "2d"])
    def test_labels_follow_the_goal_test(self, reward_scheme, batch_shape, device):
        data = dynamics(device=device)
        goal_data = ContextGoalDataset(torch.tensor([0, 1, 1]), torch.randn(3, 2))
        labels = RewardLabelTransform(goal_data, right_half, reward_scheme=reward_scheme)
        storage_before = data.clone()
        rb = TensorDictReplayBuffer(storage=LazyTensorStorage(NUM_ROWS, device=device), transform=labels)
        rb.extend(data)
        batch = rb.sample(batch_shape[0] * (batch_shape[1] if len(batch_shape) > 1 else 1)).reshape(batch_shape)
        batch = labels(batch)  # a second pass on a 2D batch: labels are recomputed per call
        assert batch.batch_size == batch_shape
        flat = batch.reshape(-1)
        reached = right_half(flat["next", "observation"], flat["context"])
        goal_reward, step_reward = REWARD_SCHEMES[reward_scheme]
        expected = torch.where(reached, goal_reward, step_reward)
        torch.testing.assert_close(flat["next", "reward"].squeeze(-1), expected)
        assert torch.equal(flat["next", "terminated"].squeeze(-1), reached)
        assert torch.equal(flat["next", "done"].squeeze(-1), reached)
        assert not flat["next", "truncated"].any()
        assert torch.equal(flat["context"], flat["next", "context"])
        assert set(flat["context"].tolist()) <= {0, 1}
        assert reached.any() and not reached.all()  # both labels occur: the check is not vacuous
        # the transitions themselves are untouched, and so is the storage
        rows = flat["index"]
        torch.testing.assert_close(flat["observation"], data["observation"][rows.cpu()].to(device))
        torch.testing.assert_close(rb.storage[:].exclude("index"), storage_before.to(device))

    def test_training_contexts_are_uniform_over_goal_rows(self):
        goal_data = ContextGoalDataset(torch.tensor([0, 1, 1, 1]), torch.randn(4, 2))
        labelled = RewardLabelTransform(goal_data, right_half)(dynamics(20_000))
        assert abs(labelled["context"].float().mean().item() - 0.75) < 0.02

    def test_context_sampler(self):
        goal_data = ContextGoalDataset(torch.zeros(2, 2), torch.randn(2, 2))
        labels = RewardLabelTransform(
            goal_data, lambda o, c: c[:, 0] > 5, context_sampler=lambda n: torch.full((n, 2), 9.0)
        )
        labelled = labels(dynamics())
        assert (labelled["context"] == 9.0).all() and labelled["next", "terminated"].all()

    @pytest.mark.parametrize(
        "is_goal, match",
        [
            (lambda o, c: o[:, 0], "bool tensor"),
            (lambda o, c: o[:, 0] > 0, None),
            (lambda o, c: o > 0, "shape"),
        ],
        ids=["float", "fine", "2d"],
    )
    def test_is_goal_output_is_checked(self, is_goal, match):
        labels = RewardLabelTransform(ContextGoalDataset(torch.tensor([0]), torch.randn(1, 2)), is_goal)
        if match is None:
            labels(dynamics())
        else:
            with pytest.raises(ValueError, match=match):
                labels(dynamics())

    def test_bad_input(self):
        goal_data = ContextGoalDataset(torch.tensor([0]), torch.randn(1, 2))
        with pytest.raises(TypeError, match="ContextGoalDataset"):
            RewardLabelTransform(torch.zeros(3), right_half)
        with pytest.raises(ValueError, match="reward_scheme"):
            RewardLabelTransform(goal_data, right_half, reward_scheme="one")
        with pytest.raises(TypeError, match="callable"):
            RewardLabelTransform(goal_data, "oracle")
        with pytest.raises(KeyError, match="'next', 'pixels'"):
            RewardLabelTransform(goal_data, right_half).set_keys(observation="pixels")(dynamics())

    def test_refuses_envs(self):
        labels = RewardLabelTransform(ContextGoalDataset(torch.tensor([0]), torch.randn(1, 3)), right_half)
        with pytest.raises(RuntimeError, match="RewardLabelTransform is a replay-buffer transform"):
            TransformedEnv(GymEnv("Pendulum-v1"), labels)


def region_goal_data(num=400):
    """Context 0's goals: x in [2, 3]; context 1's: x in [-3, -2]."""
    contexts = torch.arange(2).repeat(num // 2)
    x = torch.rand(num) + 2.0
    goals = torch.stack([torch.where(contexts == 0, x, -x), torch.rand(num)], -1)
    return ContextGoalDataset(contexts, goals)


@pytest.fixture(scope="module")
def encoder():
    return ContextEncoder(Categorical(2, dtype=torch.int64))


class TestRewardModels:
    @pytest.mark.parametrize("percentile", [5.0, 15.0, 50.0])
    def test_threshold_admits_the_rest_of_the_positives(self, encoder, percentile):
        goal_data = region_goal_data()
        model = fit_reward_model(
            RewardModel(2, encoder, hidden=16), goal_data, negatives=torch.randn(400, 2), steps=50, batch_size=32
        )
        admitted = PredictedGoalSet(model, goal_data, percentile=percentile)(
            goal_data.goals["observation"], goal_data.contexts
        )
        assert abs(admitted.float().mean().item() - (1 - percentile / 100)) <= 1.5 / len(goal_data)

    def test_negatives_make_the_difference(self, encoder):
        """RP (positives only) calls most states goals; UDS+RP's negatives confine the goal set."""
        goal_data = region_goal_data()
        states = torch.rand(2000, 2) * 6 - 3  # the whole [-3, 3] x [-3, 3] square
        contexts = torch.randint(2, (2000,))
        truth = (
            torch.where(contexts == 0, states[:, 0] >= 2, states[:, 0] <= -2)
            & (states[:, 1] >= 0)
            & (states[:, 1] <= 1)
        )
        shares = {}
        for name, negatives in (("rp", None), ("uds_rp", torch.rand(4000, 2) * 6 - 3)):
            model = fit_reward_model(
                RewardModel(2, encoder, hidden=32), goal_data, negatives=negatives, steps=400, batch_size=64
            )
            predicted = PredictedGoalSet(model, goal_data, percentile=5.0)(states, contexts)
            shares[name] = (predicted.float().mean().item(), (predicted == truth).float().mean().item())
        assert shares["rp"][0] > 10 * truth.float().mean()  # the true share is about 1/36
        assert shares["uds_rp"][1] > 0.9 > shares["rp"][1]

    def test_ensemble_members_differ_and_pessimism_lowers_scores(self, encoder):
        goal_data = region_goal_data()
        model = fit_reward_model(
            RewardModel(2, encoder, ensemble_size=4, hidden=16),
            goal_data,
            negatives=torch.randn(400, 2),
            steps=50,
            batch_size=32,
        )
        states, contexts = torch.randn(100, 2) * 3, torch.randint(2, (100,))
        probabilities = model.logits(states, contexts).sigmoid()
        assert probabilities.shape == (4, 100) and probabilities.std(0).mean() > 1e-3
        assert (model.score(states, contexts, pessimism=15.0) < model.score(states, contexts)).all()
        # chunked scoring equals one pass
        torch.testing.assert_close(model.score(states, contexts, chunk=7), model.score(states, contexts))

    def test_percentile_is_checked(self, encoder):
        with pytest.raises(ValueError, match="percentile"):
            PredictedGoalSet(RewardModel(2, encoder, hidden=4), region_goal_data(), percentile=150.0)


class TestGoalPrediction:
    def test_generator_shapes_and_likelihood(self, encoder):
        goal_data = region_goal_data()
        goals = goal_data.goals["observation"]
        generator = GoalGenerator(encoder, goal_dim=2, num_components=3, hidden=16)
        before = generator.distribution(goal_data.contexts).log_prob(goals).mean()
        fit_goal_generator(generator, goal_data.contexts, goals, steps=200, batch_size=64)
        after = generator.distribution(goal_data.contexts).log_prob(goals).mean()
        assert after > before + 1.0
        predicted = generator(torch.tensor([[0, 1, 0], [1, 1, 0]]))
        assert predicted.shape == (2, 3, 2)
        assert (predicted[..., 0].sign() == torch.tensor([[1.0, -1.0, 1.0], [-1.0, -1.0, 1.0]])).all()

    def test_hindsight_goals_come_from_the_same_episode_future(self):
        """HERReplayBuffer over hindsight_transitions: goal = a later achieved goal of the episode."""
        play = numbered_episodes(5, 20)  # the achieved goal (the first entry) is the row number
        reward_fn = GoalReachedReward(0.5, reward_scheme="minus_one_zero")
        rb = HERReplayBuffer(
            reward_fn, her_ratio=1.0, strategy="future", storage=LazyTensorStorage(100), batch_size=256
        )
        rb.extend(hindsight_transitions(play, lambda observation: observation[..., :1]))
        batch = rb.sample()
        row, goal = batch["achieved_goal"].squeeze(-1), batch["desired_goal"].squeeze(-1)
        assert (goal >= row).all() and (goal.div(20).floor() == row.div(20).floor()).all()
        reached = batch["next", "achieved_goal"].squeeze(-1) == goal
        torch.testing.assert_close(batch["next", "reward"].squeeze(-1), torch.where(reached, 0.0, -1.0))
        assert reached.any() and not reached.all()
        assert not batch["next", "terminated"].any()
        assert torch.equal(batch["next", "done"].squeeze(-1), (row % 20) == 19)

    def test_hindsight_transitions_needs_a_flat_batch(self):
        with pytest.raises(ValueError, match="flat batch"):
            hindsight_transitions(dynamics().reshape(8, 8), lambda o: o)


def numbered_episodes(num_episodes, length):
    """Play data whose state is (row number, episode): every state of the data is distinct."""
    rows = num_episodes * length
    episode = torch.arange(rows) // length
    row = torch.arange(rows, dtype=torch.float32)
    return TensorDict(
        observation=torch.stack([row, episode.float()], -1),
        episode=episode,
        action=torch.zeros(rows, 2),
        next=TensorDict(observation=torch.stack([row + 1, episode.float()], -1), batch_size=[rows]),
        batch_size=[rows],
    )


class TestGeometricHERReplayBuffer:
    def sample(self, play, batch_size, reward_scheme="minus_one_zero", **mixture):
        torch.manual_seed(0)
        buffer = GeometricHERReplayBuffer(
            GoalReachedReward(0.0, reward_scheme=reward_scheme),
            storage=LazyTensorStorage(play.numel()),
            batch_size=batch_size,
            **mixture,
        )
        buffer.extend(hindsight_transitions(play, lambda observation: observation))
        return buffer, buffer.sample()

    @pytest.mark.parametrize("reward_scheme", sorted(REWARD_SCHEMES))
    def test_the_next_state_as_goal_is_reached_and_ends_the_episode(self, reward_scheme):
        _, batch = self.sample(numbered_episodes(3, 10), 64, reward_scheme, p_next=1.0, p_future=0.0)
        assert torch.equal(batch["desired_goal"], batch["next", "observation"])
        assert (batch["next", "reward"] == REWARD_SCHEMES[reward_scheme][0]).all()
        assert batch["next", "terminated"].all() and batch["next", "done"].all()

    @pytest.mark.parametrize("discount", [0.5, 0.9])
    def test_future_goals_are_a_geometric_number_of_steps_on_in_the_episode(self, discount):
        length = 1000
        _, batch = self.sample(numbered_episodes(2, length), 20_000, p_next=0.0, p_future=1.0, discount=discount)
        row, episode = batch["observation"].unbind(-1)
        goal_row, goal_episode = batch["desired_goal"].unbind(-1)
        assert torch.equal(goal_episode, episode)
        ahead = goal_row - (row + 1)  # the goal is s_{t+1+ahead}
        last = (episode + 1) * length - 1  # the episode's last row, whose next state is its last state
        assert (ahead >= 0).all() and (row + ahead <= last).all()
        uncut = ahead[row + 60 < last]  # rows far enough from the end that the draw is not cut
        assert abs((uncut == 0).float().mean() - (1 - discount)) < 0.02
        assert abs(uncut.mean() / (discount / (1 - discount)) - 1) < 0.05
        reached = ahead == 0
        assert torch.equal(batch["next", "reward"].squeeze(-1), torch.where(reached, 0.0, -1.0))
        assert torch.equal(batch["next", "terminated"].squeeze(-1), reached)
        assert torch.equal(batch["next", "done"].squeeze(-1), reached | (row == last))  # or the data's cut

    def test_random_goals_come_from_the_whole_storage(self):
        _, batch = self.sample(numbered_episodes(4, 50), 8000, p_next=0.0, p_future=0.0)
        counts = torch.bincount(batch["desired_goal"][:, 1].long(), minlength=4)
        assert ((counts / 8000 - 0.25).abs() < 0.03).all()  # any episode, as often

    def test_the_mixture_draws_each_kind_as_often_as_asked(self):
        _, batch = self.sample(numbered_episodes(10, 200), 20_000, p_next=0.2, p_future=0.5, discount=0.9)
        row, episode = batch["observation"].unbind(-1)
        goal_row, goal_episode = batch["desired_goal"].unbind(-1)
        same_episode_future = (goal_episode == episode) & (goal_row > row)
        # next-state goals (0.2) and the geometric draws of ahead 0 (0.5 * 0.1), and random hits (small)
        assert abs((goal_row == row + 1).float().mean() - 0.25) < 0.02
        assert abs(same_episode_future.float().mean() - (0.7 + 0.3 * 0.1 / 2)) < 0.02

    def test_sampling_leaves_the_stored_episode_ends(self):
        play = numbered_episodes(3, 10)
        buffer, _ = self.sample(play, 64, p_next=1.0, p_future=0.0)
        stored = buffer.storage[:]
        assert torch.equal(stored["next", "done"].squeeze(-1), (torch.arange(30) % 10) == 9)
        assert not stored["next", "terminated"].any()

    @pytest.mark.parametrize(
        "mixture, match",
        [
            ({"discount": 1.0}, "discount must be in"),
            ({"p_next": -0.1}, "probabilities"),
            ({"p_next": 0.6, "p_future": 0.6}, "probabilities"),
        ],
    )
    def test_bad_settings_are_refused(self, mixture, match):
        with pytest.raises(ValueError, match=match):
            GeometricHERReplayBuffer(GoalReachedReward(0.0), storage=LazyTensorStorage(8), **mixture)
