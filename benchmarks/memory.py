"""Peak memory of sampling through SDSTransform, against the dataset's own size.

Fills a LazyTensorStorage with AntMaze-sized transitions (29-float observations, 8-float
actions), then samples ``--batches`` batches through SDSTransform and reads the process's peak
resident memory (``VmHWM``) before and after. For comparison it then builds what the paper's
script keeps: a second, relabelled copy of the dynamics data with a context per transition.
Linux only (reads ``/proc/self/status``).

    python benchmarks/memory.py [--transitions 1000000] [--batch-size 1024]
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import torch
from antmaze_sized import ACTION_SPEC, random_goal_data, random_transitions
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_sds import SDSTransform
from torchrl_sds.validation import positive_int

CONTEXT_DIM = 2


def peak_rss_mb() -> float:
    status = Path("/proc/self/status").read_text()
    return int(re.search(r"VmHWM:\s+(\d+) kB", status).group(1)) / 1024


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--transitions", type=positive_int, default=1_000_000)
    parser.add_argument("--goal-examples", type=positive_int, default=20_000)
    parser.add_argument("--batch-size", type=positive_int, default=1024)
    parser.add_argument("--batches", type=positive_int, default=2000)
    args = parser.parse_args()
    torch.manual_seed(0)
    n = args.transitions
    storage = LazyTensorStorage(n)
    buffer = TensorDictReplayBuffer(storage=storage, batch_size=args.batch_size)
    for start in range(0, n, 100_000):  # filled in chunks, so no second full-size copy exists
        m = min(100_000, n - start)
        buffer.extend(random_transitions(m))
    dataset_mb = sum(v.numel() * v.element_size() for v in storage[:].values(True, True)) / 2**20
    goal_data = random_goal_data(torch.rand(args.goal_examples, CONTEXT_DIM))
    goal_mb = (goal_data.contexts.numel() + goal_data.goals["observation"].numel()) * 4 / 2**20
    before = peak_rss_mb()

    buffer.append_transform(SDSTransform(goal_data, action_spec=ACTION_SPEC))
    for _ in range(args.batches):
        buffer.sample()
    with_sds = peak_rss_mb()

    # the paper's script: the dynamics data copied once more, relabelled, with a context per row
    copy = storage[:].clone()
    copy.set("context", torch.rand(n, CONTEXT_DIM))
    with_copy = peak_rss_mb()
    del copy

    print(
        f"dynamics data: {n:,} transitions, {dataset_mb:,.0f} MB; goal examples: {goal_mb:,.1f} MB; "
        f"batch {args.batch_size}"
    )
    print(f"peak RSS with the data loaded:                        {before:8,.0f} MB")
    print(
        f"after {args.batches} SDSTransform samples:                 {with_sds:8,.0f} MB (+{with_sds - before:,.0f} MB)"
    )
    print(
        f"after materializing one relabelled copy (paper's way): {with_copy:8,.0f} MB (+{with_copy - with_sds:,.0f} MB)"
    )


if __name__ == "__main__":
    main()
