"""Training-step speed: the example's update against a hand-written one and the matmul floor.

Every step is one gradient update of ``paper/sds_maze.py`` at its defaults (batch ``B``, the
separate actor batch: a sample of ``2B`` rows from ``SDSReplayBuffer``, the critic's ``B`` and
the actor's ``B``; 2 x 256 ReLU networks; the Gaussian actor; the canonical action reading;
fused Adam; the actor's gradient norm clipped at 0.1; the soft target update) on AntMaze-sized
synthetic data (29-float observations, 8-float actions, 4 integer contexts). Each step
includes sampling. The ways of making it:

- ``example``: the example's own pieces (``make_learner``: ``make_networks``, ``make_loss``, fused
  Adam; ``SDSLoss``; ``make_update``), eager.
- ``plain loss on B labelled rows``: the same networks, loss (unwrapped) and update on batches of
  ``B`` rows that hold their labels already: ``example`` against it is what SDS adds to a step.
- ``example, loss compiled``: the same with ``torch.compile`` on the loss, as ``compile=true``
  does; ``example, update compiled``: ``torch.compile`` on the whole update (loss, backward,
  clip, Adam, target update).
- ``hand-written`` (IQL only): the same update written directly in PyTorch on the batch's tensors
  (:class:`HandwrittenIQL`; its terms equal the example's on the same weights and batch,
  ``tests/test_benchmarks.py``), eager and with its loss compiled.
- ``matmul floor``: the update's own matrix products alone, every ``mm``/``addmm``/``bmm`` of the
  example's forward and backward with its operands' shapes and strides, replayed back to back on
  random tensors: no implementation of the same networks beats it by much.

Steps/s are of process CPU time (robust to what else runs on the machine, not to what shares its
caches). The ways are timed interleaved: ``--repeats`` rounds, each way running ``--seconds``
per round; the table gives the median rate and, against three references, the median over
rounds of the ratio of step times (below 1: faster). Compiling happens in three warm-up steps
before the first round, whose wall-clock seconds are the last column.

    python benchmarks/training_step.py [--batch-size 256] [--losses iql cql] [--seconds 2] [--repeats 5]
    python benchmarks/training_step.py --losses iql --repeats 1 --profile "example, loss compiled"
"""

from __future__ import annotations

import argparse
import copy
import math
import statistics
import sys
import time
from pathlib import Path

import torch
import torch._inductor.config as inductor_config
from antmaze_sized import ACTION_SPEC, OBS_DIM, random_goal_data, random_transitions
from tensordict.nn import TensorDictModule
from torch import nn
from torch.utils._python_dispatch import TorchDispatchMode
from torchrl.data import Categorical, LazyTensorStorage, TensorDictReplayBuffer

from sds_paper.backbones import LOSS_TERMS
from torchrl_sds import ContextEncoder, SDSLoss, SDSReplayBuffer, SDSTransform
from torchrl_sds.validation import positive_int

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "paper"))
from sds_maze import Config, make_learner, make_update  # noqa: E402  (the example's own pieces)

NUM_CONTEXTS = 4
MATMULS = {torch.ops.aten.mm.default, torch.ops.aten.addmm.default, torch.ops.aten.bmm.default}


def make_buffer(batch_size: int, size: int, generator: torch.Generator) -> SDSReplayBuffer:
    """The example's buffer: SDS with the separate actor batch, ``2 * batch_size`` rows a sample."""
    contexts = torch.randint(NUM_CONTEXTS, (20_000,), generator=generator)
    sds = SDSTransform(random_goal_data(contexts, generator), action_spec=ACTION_SPEC, separate_actor_batch=True)
    buffer = SDSReplayBuffer(sds, storage=LazyTensorStorage(size), batch_size=2 * batch_size)
    buffer.extend(random_transitions(size, generator))
    return buffer


def make_example(name: str, sds: SDSTransform, hidden: int, depth: int):
    """The example's learner for the loss ``name``: ``(loss_module, optimizer, target_updater,
    actor_parameters)``, the loss unwrapped."""
    conditioning = TensorDictModule(
        ContextEncoder(Categorical(NUM_CONTEXTS, dtype=torch.int64)), in_keys=["context"], out_keys=["context_features"]
    )
    cfg = Config(loss=name, hidden=hidden, depth=depth)
    _, loss_module, target_updater, optimizer, actor_parameters = make_learner(
        cfg, conditioning, OBS_DIM, sds.augmented_action_spec, sds.action_space
    )
    return loss_module, optimizer, target_updater, actor_parameters


def example_update(name, sds, hidden, depth, compile_what: str | None = None, plain: bool = False):
    """The example's update; ``compile_what`` is None, ``"loss"`` or ``"update"``. ``plain``: the
    loss unwrapped (no ``SDSLoss``), for batches of ``B`` rows that hold their labels."""
    loss_module, optimizer, target_updater, actor_parameters = make_example(name, sds, hidden, depth)
    losses_of = loss_module if plain else SDSLoss(loss_module)
    if compile_what == "loss":
        losses_of = torch.compile(losses_of)
    update = make_update(
        losses_of, LOSS_TERMS[name], optimizer, target_updater, actor_parameters, Config().actor_grad_clip
    )
    return torch.compile(update) if compile_what == "update" else update


def labelled_buffer(buffer: SDSReplayBuffer, batch_size: int, size: int) -> TensorDictReplayBuffer:
    """A buffer of ``size`` rows that hold SDS's labels already (critic halves of SDS samples), sampled
    ``batch_size`` at a time: what a plain update on ``B`` rows reads."""
    rows = torch.cat([buffer.sample()[:batch_size] for _ in range(-(-size // batch_size))])[:size]
    plain = TensorDictReplayBuffer(storage=LazyTensorStorage(size), batch_size=batch_size)
    plain.extend(rows.exclude("index", "is_actor_batch", "is_fictitious"))
    return plain


class HandwrittenIQL:
    """The example's IQL update in plain PyTorch, on the tensors of an SDS sample (critic rows first).

    The actor is a Normal of the MLP's mean and one learned log-std (clamped at -5); the Q networks
    read the canonical action; the Q regression is smooth L1 to ``r + gamma (1 - terminated) V(s')``
    summed over the two Q networks; V is an expectile regression to the targets' smaller Q; the
    actor's log-likelihood is weighted by ``exp(beta (Q_target - V))`` clamped at 100.
    """

    def __init__(self, action_space, state_dim: int, hidden: int, depth: int, cfg: Config, compile_loss: bool):
        action_dim = action_space.spec.shape[-1]

        def mlp(in_features, out_features):
            layers, width = [], in_features
            for _ in range(depth):
                layers += [nn.Linear(width, hidden), nn.ReLU()]
                width = hidden
            return nn.Sequential(*layers, nn.Linear(width, out_features))

        self.action_space, self.cfg = action_space, cfg
        self.actor, self.log_std = mlp(state_dim, action_dim), nn.Parameter(torch.zeros(action_dim))
        self.qvalues = [mlp(state_dim + action_dim, 1) for _ in range(2)]
        self.value = mlp(state_dim, 1)
        self.target_qvalues = [copy.deepcopy(q).requires_grad_(False) for q in self.qvalues]
        self.actor_parameters = [*self.actor.parameters(), self.log_std]
        critic_parameters = [p for net in (*self.qvalues, self.value) for p in net.parameters()]
        self.optimizer = torch.optim.Adam(
            [{"params": self.actor_parameters}, {"params": critic_parameters}], lr=cfg.lr, fused=True
        )
        self.losses_of = torch.compile(self.losses) if compile_loss else self.losses

    def copy_weights(self, loss_module) -> None:
        """Takes the weights of an ``IQLLoss`` on ``make_networks``' networks (the tests compare terms)."""

        def mlp_weights(params, index=None):  # the MLP's entries, keyed as in the MLP itself
            flat = params.flatten_keys(".") if index is None else params[index].flatten_keys(".")
            return {key.split(".module.")[-1]: value for key, value in flat.items() if "scale" not in key}

        actor = loss_module.actor_network_params.flatten_keys(".")
        self.actor.load_state_dict(mlp_weights(loss_module.actor_network_params))
        with torch.no_grad():
            self.log_std.copy_(next(value for key, value in actor.items() if key.endswith("state_independent_scale")))
        for index in range(2):
            self.qvalues[index].load_state_dict(mlp_weights(loss_module.qvalue_network_params, index))
            self.target_qvalues[index].load_state_dict(mlp_weights(loss_module.target_qvalue_network_params, index))
        self.value.load_state_dict(mlp_weights(loss_module.value_network_params))

    def state(self, batch, nested=()):
        observation = batch.get((*nested, "observation"))
        context = nn.functional.one_hot(batch.get((*nested, "context")), NUM_CONTEXTS).to(observation.dtype)
        return torch.cat([observation, context], -1)

    def losses(self, critic_batch, actor_batch) -> dict:
        cfg = self.cfg
        state, next_state = self.state(critic_batch), self.state(critic_batch, ("next",))
        state_action = torch.cat([state, self.action_space.canonical(critic_batch["action"])], -1)
        reward = critic_batch["next", "reward"].squeeze(-1)
        not_terminated = 1.0 - critic_batch["next", "terminated"].squeeze(-1).to(reward.dtype)
        with torch.no_grad():
            target_q = torch.min(*(q(state_action) for q in self.target_qvalues)).squeeze(-1)
            q_target = reward + cfg.gamma * not_terminated * self.value(next_state).squeeze(-1)
        value = self.value(state).squeeze(-1)
        difference = target_q - value
        loss_value = (torch.where(difference > 0, cfg.expectile, 1 - cfg.expectile) * difference.pow(2)).mean()
        loss_qvalue = sum(
            nn.functional.smooth_l1_loss(q(state_action).squeeze(-1), q_target, reduction="none") for q in self.qvalues
        ).mean()

        actor_state, action = self.state(actor_batch), actor_batch["action"]
        with torch.no_grad():
            actor_state_action = torch.cat([actor_state, self.action_space.canonical(action)], -1)
            q = torch.min(*(q(actor_state_action) for q in self.target_qvalues)).squeeze(-1)
            weight = torch.exp(cfg.temperature * (q - self.value(actor_state).squeeze(-1))).clamp_max(100.0)
        scale = self.log_std.exp().clamp_min(math.exp(-5.0))
        log_prob = torch.distributions.Normal(self.actor(actor_state), scale).log_prob(action).sum(-1)
        loss_actor = -(weight * log_prob).mean()
        return {"loss_actor": loss_actor, "loss_qvalue": loss_qvalue, "loss_value": loss_value}

    def update(self, batch) -> dict:
        half = batch.batch_size[0] // 2
        losses = self.losses_of(batch[:half], batch[half:])
        self.optimizer.zero_grad(set_to_none=True)
        sum(losses.values()).backward()
        torch.nn.utils.clip_grad_norm_(self.actor_parameters, self.cfg.actor_grad_clip)
        self.optimizer.step()
        with torch.no_grad():
            for q, target in zip(self.qvalues, self.target_qvalues):
                torch._foreach_lerp_(list(target.parameters()), list(q.parameters()), self.cfg.tau)
        return losses


class MatmulRecorder(TorchDispatchMode):
    """Records every matrix product that runs: its op and its operands' shapes, strides and scalars."""

    def __init__(self):
        super().__init__()
        self.calls = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if func in MATMULS:
            self.calls.append(
                (func, [(a.shape, a.stride()) if isinstance(a, torch.Tensor) else a for a in args], kwargs or {})
            )
        return func(*args, **(kwargs or {}))


def matmul_floor(update, batch):
    """A step of only the matrix products one call of ``update(batch)`` computes, replayed on random
    tensors of the same shapes and strides (stride 0 included: an expanded operand stays expanded)."""
    with MatmulRecorder() as recorder:
        update(batch)

    def operand(shape, stride):
        span = 1 + sum((n - 1) * s for n, s in zip(shape, stride))
        return torch.randn(span).as_strided(shape, stride)

    calls = [
        (func, [operand(*a) if isinstance(a, tuple) and isinstance(a[0], torch.Size) else a for a in args], kwargs)
        for func, args, kwargs in recorder.calls
    ]

    def step(_batch=None):
        for func, args, kwargs in calls:
            func(*args, **kwargs)

    return step, len(calls)


def profile(name: str, way: str, ways: dict) -> None:
    """Prints where 20 steps of ``way`` spend their CPU time, operator by operator (compiled kernels too)."""
    if way not in ways:
        raise SystemExit(f"--profile: no way {way!r} for {name}; the ways are {list(ways)}")
    update, sample = ways[way]
    with torch.profiler.profile() as profiler:
        for _ in range(20):
            update(sample())
    print(f"{name}, {way}, 20 steps:\n" + profiler.key_averages().table(sort_by="self_cpu_time_total", row_limit=15))


def steps_per_second(update, sample, seconds: float) -> float:
    """Steps a second of process CPU time of ``update(sample())``, over at least ``seconds``."""
    steps, start = 0, time.process_time()
    while (elapsed := time.process_time() - start) < seconds or steps < 3:
        update(sample())
        steps += 1
    return steps / elapsed


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batch-size", type=positive_int, default=Config().batch_size)
    parser.add_argument("--hidden", type=positive_int, default=Config().hidden)
    parser.add_argument("--depth", type=positive_int, default=Config().depth)
    parser.add_argument("--size", type=positive_int, default=100_000, help="transitions in the buffer")
    parser.add_argument("--losses", nargs="+", choices=list(LOSS_TERMS), default=list(LOSS_TERMS))
    parser.add_argument("--seconds", type=float, default=2.0, help="CPU seconds per way and round")
    parser.add_argument("--repeats", type=positive_int, default=5, help="rounds")
    parser.add_argument("--no-compile", action="store_true", help="leave out the compiled ways")
    parser.add_argument("--profile", metavar="WAY", help="also print torch.profiler's table of 20 steps of this way")
    args = parser.parse_args(argv)
    if args.profile:  # compiled kernels show in the profile by name
        inductor_config.cpp.enable_kernel_profile = True
    torch.manual_seed(0)
    buffer = make_buffer(args.batch_size, args.size, torch.Generator().manual_seed(0))
    sds = buffer.sds
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} thread(s); batch {args.batch_size}, networks "
        f"{args.depth} x {args.hidden}, {args.size:,} transitions; steps/s of process CPU time"
    )
    references = ("example", "hand-written, loss compiled", "matmul floor")
    print("| loss | step | steps/s | " + " | ".join(f"time / {way}" for way in references) + " | warm-up (s) |")
    print("|---|---|---|---|---|---|---|")
    plain_buffer = labelled_buffer(buffer, args.batch_size, min(args.size, 20_000))
    for name in args.losses:
        ways = {"example": (example_update(name, sds, args.hidden, args.depth), buffer.sample)}
        ways["plain loss on B labelled rows"] = (
            example_update(name, sds, args.hidden, args.depth, plain=True),
            plain_buffer.sample,
        )
        if not args.no_compile:
            for what in ("loss", "update"):
                ways[f"example, {what} compiled"] = (
                    example_update(name, sds, args.hidden, args.depth, what),
                    buffer.sample,
                )
        if name == "iql":
            state_dim = OBS_DIM + NUM_CONTEXTS
            for compiled in (False, True)[: 1 if args.no_compile else 2]:
                hand = HandwrittenIQL(sds.action_space, state_dim, args.hidden, args.depth, Config(), compiled)
                ways["hand-written" + (", loss compiled" if compiled else "")] = (hand.update, buffer.sample)
        floor, products = matmul_floor(example_update(name, sds, args.hidden, args.depth), buffer.sample())
        ways["matmul floor"] = (floor, buffer.sample)
        warm_up = {}
        for way, (update, sample) in ways.items():  # compilation happens here
            start = time.perf_counter()
            for _ in range(3):
                update(sample())
            warm_up[way] = time.perf_counter() - start
        if args.profile:
            profile(name, args.profile, ways)
        rates = {way: [] for way in ways}
        for _ in range(args.repeats):
            for way, (update, sample) in ways.items():
                rates[way].append(steps_per_second(update, sample, args.seconds))

        def time_ratio(way, reference, rates=rates):  # the median over rounds of the step-time ratio
            if reference not in rates:
                return "-"
            return f"{statistics.median(r / x for x, r in zip(rates[way], rates[reference])):.2f}x"

        for way in ways:
            label = f"matmul floor ({products} products)" if way == "matmul floor" else way
            ratios = " | ".join(time_ratio(way, reference) for reference in references)
            print(
                f"| {name} | {label} | {statistics.median(rates[way]):.1f} | {ratios} | {warm_up[way]:.1f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
