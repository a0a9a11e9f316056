"""Training-step time: SDS + IQLLoss vs plain IQLLoss vs a hand-written PyTorch IQL.

All three train the same networks (actor, two Q-networks and V, ``--depth`` x ``--hidden``
units, reading a 29-float observation and a 2-float context, AntMaze-sized) with one Adam
over all parameters and a soft target update, at the same batch size:

- ``plain``: TorchRL's ``IQLLoss`` on a replay buffer whose storage already holds contexts,
  rewards, done flags and 9-dimensional actions, so its batches look exactly like SDS's.
- ``sds``: the same loss on a buffer of unlabeled transitions (observation, 8-dim action, next
  observation) sampled through ``SDSTransform``, the loss wrapped in ``SDSLoss`` (the actor
  on the batch's relabelled rows), as ``examples/sds_maze.py actor_rows=relabelled`` does.
  ``sds / plain`` is the whole cost SDS adds to a step.
- ``sds_separate``: ``sds`` with the authors' separate actor batch (``SDSTransform(...,
  separate_actor_batch=True)``: the critic's batch and as many relabelled rows for the actor),
  the example's default. Each term runs on its own batch of the sample's two.
- ``handwritten``: IQL in plain PyTorch, in one function (in the manner of CORL), on batches of
  the plain buffer. ``plain / handwritten`` is TorchRL's framework overhead.

Each step includes sampling. Methods are timed interleaved, ``--repeats`` times
``--steps`` steps each; ratios are medians of per-repeat ratios.

    python benchmarks/training_step.py [--batch-sizes 256 1024] [--compile]
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time

import torch
from antmaze_sized import ACTION_DIM, ACTION_SPEC, NUM_GOALS, OBS_DIM, random_goal_data
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import IQLLoss, SoftUpdate

from torchrl_sds import SDSLoss, SDSTransform
from torchrl_sds.validation import positive_int

CONTEXT_DIM = 2
GAMMA, TAU, EXPECTILE, TEMPERATURE, LR = 0.99, 0.005, 0.7, 10.0, 3e-4
STATE_KEYS = ["observation", "context"]


def mlp(in_features, out_features, hidden, depth) -> nn.Module:
    return MLP(in_features=in_features, out_features=out_features, num_cells=[hidden] * depth)


def make_torchrl_step(buffer, hidden, depth, sds, deactivate_vmap, compile_loss):
    """One TorchRL IQL update (sample, loss, backward, Adam, soft update), as a closure.

    With ``sds`` the loss is wrapped in SDSLoss (the actor on relabelled rows only)."""
    action_spec = Bounded(-1.0, 1.0, shape=(ACTION_DIM + 1,))
    state_dim, action_dim = OBS_DIM + CONTEXT_DIM, ACTION_DIM + 1
    actor = ProbabilisticActor(
        TensorDictSequential(
            TensorDictModule(mlp(state_dim, 2 * action_dim, hidden, depth), in_keys=STATE_KEYS, out_keys=["params"]),
            TensorDictModule(NormalParamExtractor(), in_keys=["params"], out_keys=["loc", "scale"]),
        ),
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
    )
    qvalue = ValueOperator(mlp(state_dim + action_dim, 1, hidden, depth), in_keys=[*STATE_KEYS, "action"])
    value = ValueOperator(mlp(state_dim, 1, hidden, depth), in_keys=STATE_KEYS)
    loss_module = IQLLoss(
        actor, qvalue, value, expectile=EXPECTILE, temperature=TEMPERATURE, deactivate_vmap=deactivate_vmap
    )
    loss_module.make_value_estimator(gamma=GAMMA)
    target_updater = SoftUpdate(loss_module, tau=TAU)
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=LR)
    losses_of = SDSLoss(loss_module) if sds else loss_module
    losses_of = torch.compile(losses_of) if compile_loss else losses_of

    def step():
        losses = losses_of(buffer.sample())
        optimizer.zero_grad()
        (losses["loss_actor"] + losses["loss_qvalue"] + losses["loss_value"]).backward()
        optimizer.step()
        target_updater.step()

    return step


def make_handwritten_step(buffer, hidden, depth):
    """The same update written directly in PyTorch on the plain buffer's tensors."""
    state_dim, action_dim = OBS_DIM + CONTEXT_DIM, ACTION_DIM + 1
    actor = mlp(state_dim, 2 * action_dim, hidden, depth)
    q1, q2 = mlp(state_dim + action_dim, 1, hidden, depth), mlp(state_dim + action_dim, 1, hidden, depth)
    value = mlp(state_dim, 1, hidden, depth)
    q1_target, q2_target = copy.deepcopy(q1).requires_grad_(False), copy.deepcopy(q2).requires_grad_(False)
    parameters = [*actor.parameters(), *q1.parameters(), *q2.parameters(), *value.parameters()]
    optimizer = torch.optim.Adam(parameters, lr=LR)
    eps = 1e-6

    def log_prob(state, action):
        loc, scale = actor(state).chunk(2, -1)
        scale = nn.functional.softplus(scale) + 1e-4
        action = action.clamp(-1 + eps, 1 - eps)
        pre_tanh = torch.atanh(action)
        normal = torch.distributions.Normal(loc, scale)
        return (normal.log_prob(pre_tanh) - torch.log1p(-action.pow(2) + eps)).sum(-1)

    def step():
        batch = buffer.sample()
        state = torch.cat([batch["observation"], batch["context"]], -1)
        next_state = torch.cat([batch["next", "observation"], batch["next", "context"]], -1)
        action = batch["action"]
        reward, terminated = batch["next", "reward"], batch["next", "terminated"].float()
        state_action = torch.cat([state, action], -1)
        with torch.no_grad():
            target_q = torch.min(q1_target(state_action), q2_target(state_action))
            next_value = value(next_state)
            q_target = reward + GAMMA * (1 - terminated) * next_value
        v = value(state)
        diff = target_q - v
        value_loss = (torch.abs(EXPECTILE - (diff < 0).float()) * diff.pow(2)).mean()
        q_loss = ((q1(state_action) - q_target).pow(2) + (q2(state_action) - q_target).pow(2)).mean()
        weights = torch.exp(TEMPERATURE * (target_q - v.detach())).clamp(max=100.0).squeeze(-1)
        actor_loss = -(weights * log_prob(state, action)).mean()
        optimizer.zero_grad()
        (value_loss + q_loss + actor_loss).backward()
        optimizer.step()
        with torch.no_grad():
            for net, target in ((q1, q1_target), (q2, q2_target)):
                for p, p_target in zip(net.parameters(), target.parameters()):
                    p_target.lerp_(p, TAU)

    return step


def make_buffers(size, batch_size, goal_data):
    """Plain: a labeled storage shaped like SDS's output. SDS: unlabeled transitions, labelled with
    a shared batch, and with a separate actor batch (samples of twice the batch size)."""
    observation, next_observation = torch.randn(size, OBS_DIM), torch.randn(size, OBS_DIM)
    real_action = torch.rand(size, ACTION_DIM) * 2 - 1
    context = torch.randn(size, CONTEXT_DIM)
    flags = torch.zeros(size, dtype=torch.bool)
    labeled = TensorDict(
        observation=observation,
        context=context,
        action=torch.cat([real_action, torch.zeros(size, 1)], -1),
        next=TensorDict(
            observation=next_observation,
            context=context,
            reward=torch.rand(size, 1),
            done=flags.unsqueeze(-1),
            terminated=flags.unsqueeze(-1),
            batch_size=[size],
        ),
        batch_size=[size],
    )
    unlabeled = TensorDict(
        observation=observation,
        action=real_action,
        next=TensorDict(observation=next_observation, batch_size=[size]),
        batch_size=[size],
    )
    plain = TensorDictReplayBuffer(storage=LazyTensorStorage(size), batch_size=batch_size)
    plain.extend(labeled)
    sds, sds_separate = (
        TensorDictReplayBuffer(
            storage=LazyTensorStorage(size),
            batch_size=batch_size * (1 + separate),
            transform=SDSTransform(goal_data, action_spec=ACTION_SPEC, separate_actor_batch=separate),
        )
        for separate in (False, True)
    )
    sds.extend(unlabeled)
    sds_separate.extend(unlabeled)
    return plain, sds, sds_separate


def time_steps(step, steps) -> float:
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return (time.perf_counter() - start) / steps


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=positive_int, default=100_000, help="transitions in each buffer")
    parser.add_argument("--batch-sizes", type=positive_int, nargs="+", default=[256, 1024])
    parser.add_argument("--hidden", type=positive_int, default=256)
    parser.add_argument("--depth", type=positive_int, default=2)
    parser.add_argument("--steps", type=positive_int, default=50, help="steps per repeat and method")
    parser.add_argument("--repeats", type=positive_int, default=5)
    parser.add_argument("--compile", action="store_true", help="also time torch.compile(IQLLoss)")
    args = parser.parse_args()
    torch.manual_seed(0)
    goal_data = random_goal_data(torch.randn(NUM_GOALS, CONTEXT_DIM))
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, {args.size:,} transitions, "
        f"networks {args.depth}x{args.hidden}"
    )
    names = ["plain", "sds", "sds_separate", "plain_no_vmap", "handwritten"] + (
        ["plain_compiled"] if args.compile else []
    )
    print(
        "| batch | " + " | ".join(f"{n} (ms)" for n in names) + " | sds / plain | sds_separate / plain "
        "| plain / handwritten | plain_no_vmap / plain |" + (" plain_compiled / plain |" if args.compile else "")
    )
    print("|---|" + "---|" * (len(names) + 4 + args.compile))
    for batch_size in args.batch_sizes:
        plain_buffer, sds_buffer, separate_buffer = make_buffers(args.size, batch_size, goal_data)
        steps = {
            "plain": make_torchrl_step(plain_buffer, args.hidden, args.depth, False, False, False),
            "sds": make_torchrl_step(sds_buffer, args.hidden, args.depth, True, False, False),
            "sds_separate": make_torchrl_step(separate_buffer, args.hidden, args.depth, True, False, False),
            "plain_no_vmap": make_torchrl_step(plain_buffer, args.hidden, args.depth, False, True, False),
            "handwritten": make_handwritten_step(plain_buffer, args.hidden, args.depth),
        }
        if args.compile:
            steps["plain_compiled"] = make_torchrl_step(plain_buffer, args.hidden, args.depth, False, False, True)
        for step in steps.values():  # warm-up (and compilation)
            time_steps(step, 5)
        runs = {name: [] for name in steps}
        for _ in range(args.repeats):
            for name, step in steps.items():
                runs[name].append(time_steps(step, args.steps))

        def ratio(a, b, runs=runs):
            return statistics.median(x / y for x, y in zip(runs[a], runs[b]))

        ratios = [
            ratio("sds", "plain"),
            ratio("sds_separate", "plain"),
            ratio("plain", "handwritten"),
            ratio("plain_no_vmap", "plain"),
        ]
        if args.compile:
            ratios.append(ratio("plain_compiled", "plain"))
        times = " | ".join(f"{statistics.median(runs[n]) * 1e3:.1f}" for n in names)
        print(f"| {batch_size} | {times} | " + " | ".join(f"{r:.2f}x" for r in ratios) + " |", flush=True)


if __name__ == "__main__":
    main()
