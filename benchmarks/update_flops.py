"""Matmul FLOPs of one update: SDS with the separate actor batch against the plain loss on B rows.

The example's own pieces (its learner, ``make_learner``, as ``training_step.make_example`` builds it
for four integer contexts, and ``SDSLoss``) on AntMaze-sized batches: one forward and backward of the summed terms of
``LOSS_TERMS``, counted by a dispatch mode with torch's own FLOP formulas (matmuls, as
``torch.utils.flop_counter`` counts them). ``sds`` samples ``2B`` rows from ``SDSTransform(...,
separate_actor_batch=True)`` (the critic's ``B`` and the actor's ``B``); ``plain`` is the same
loss, unwrapped, on ``B`` rows that already hold their labels. The count is exact and
deterministic: it does not depend on what else runs on the machine. The last column is the
matmul floor: the update's FLOPs at the rate this machine's ``torch.mm`` reaches on the
networks' hidden-layer shape (``B x hidden`` times ``hidden x hidden``, timed here, with torch's
threads), the steps a second no implementation of the same update can beat by much.

    python benchmarks/update_flops.py [--batch-size 256] [--hidden 256] [--depth 2]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from antmaze_sized import ACTION_SPEC, random_goal_data, random_transitions
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import flop_registry
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from training_step import make_example

from sds_paper.backbones import LOSS_TERMS
from torchrl_sds import SDSLoss, SDSTransform
from torchrl_sds.validation import positive_int


class MatmulFlops(TorchDispatchMode):
    """Counts the FLOPs of the operations torch has a FLOP formula for, as they run."""

    def __init__(self):
        super().__init__()
        self.total = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        formula = flop_registry.get(func._overloadpacket)
        if formula is not None:
            self.total += formula(*args, **(kwargs or {}), out_val=out)
        return out


def update_flops(loss_module, batch, terms) -> int:
    """FLOPs of one forward and backward of the sum of ``terms`` on ``batch``."""
    with MatmulFlops() as counter:
        out = loss_module(batch.clone())
        sum(out[key] for key in terms).backward()
    return counter.total


def matmul_rate(rows: int, width: int, seconds: float = 1.0) -> float:
    """FLOP/s of ``torch.mm`` on ``[rows, width] @ [width, width]``, the median of ten timings."""
    a, b = torch.randn(rows, width), torch.randn(width, width)
    for _ in range(10):  # warm-up
        torch.mm(a, b)
    rates = []
    for _ in range(10):
        count, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds / 10:
            torch.mm(a, b)
            count += 1
        rates.append(2 * rows * width * width * count / (time.perf_counter() - start))
    return statistics.median(rates)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batch-size", type=positive_int, default=256)
    parser.add_argument("--hidden", type=positive_int, default=256)
    parser.add_argument("--depth", type=positive_int, default=2)
    args = parser.parse_args(argv)
    torch.manual_seed(0)
    play = random_transitions(4 * args.batch_size)
    sds = SDSTransform(random_goal_data(), action_spec=ACTION_SPEC, separate_actor_batch=True)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(len(play)), transform=sds)
    buffer.extend(play)
    sample = buffer.sample(2 * args.batch_size)
    labelled = sample[: args.batch_size].exclude(sds.tensor_keys.actor_batch)  # the critic's rows, labels and all
    rate = matmul_rate(args.batch_size, args.hidden)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; torch.mm at {rate / 1e9:.1f} GFLOP/s")
    print(
        "| loss | sds, separate actor batch (MFLOP) | plain on B rows (MFLOP) | sds / plain | matmul floor (steps/s) |"
        "\n|---|---|---|---|---|"
    )
    for name, terms in LOSS_TERMS.items():
        loss_module, *_ = make_example(name, sds, args.hidden, args.depth)  # the example's learner
        plain = update_flops(loss_module, labelled, terms)
        wrapped = update_flops(SDSLoss(loss_module), sample, terms)
        print(f"| {name} | {wrapped / 1e6:.1f} | {plain / 1e6:.1f} | {wrapped / plain:.3f} | {rate / wrapped:.0f} |")


if __name__ == "__main__":
    main()
