"""Sampling throughput: SDSTransform and SDSReplayBuffer vs the same buffer without SDS.

AntMaze-sized transitions (29-float observations, 8-float actions), LazyTensorStorage, uniform
sampling. Both buffers share one storage and are timed side by side, interleaved, in one run;
the ratio is the median over repeats of (time with SDS) / (time without).

    python benchmarks/sampling.py [--sizes 100000 1000000] [--batch-sizes 256 1024 4096]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from antmaze_sized import ACTION_SPEC, random_goal_data, random_transitions
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose

from torchrl_sds import SDSReplayBuffer, SDSTransform
from torchrl_sds.validation import positive_int


def make_storage(size: int, device) -> LazyTensorStorage:
    storage = LazyTensorStorage(size, device=device)
    TensorDictReplayBuffer(storage=storage).extend(random_transitions(size))
    return storage


def time_samples(buffer, batch_size, iterations, device) -> float:
    if device.type == "cuda":
        torch.cuda.synchronize()
    start = time.perf_counter()
    for _ in range(iterations):
        buffer.sample(batch_size)
    if device.type == "cuda":
        torch.cuda.synchronize()
    return (time.perf_counter() - start) / iterations


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=positive_int, nargs="+", default=[100_000, 1_000_000])
    parser.add_argument("--batch-sizes", type=positive_int, nargs="+", default=[256, 1024, 4096])
    parser.add_argument("--iterations", type=positive_int, default=200)
    parser.add_argument("--repeats", type=positive_int, default=5)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = parser.parse_args()
    device = torch.device(args.device)
    torch.manual_seed(0)
    goal_data = random_goal_data().to(device)
    action_spec = ACTION_SPEC.to(device)

    print(f"device: {device}, torch {torch.__version__}, threads {torch.get_num_threads()}")
    # two tables, the times as they are measured and then their ratios, each narrow enough for the docs' column
    print("| transitions | batch | plain (us) | identity (us) | SDSTransform (us) | SDSReplayBuffer (us) |")
    print("|---|---|---|---|---|---|")
    ratio_rows = []
    for size in args.sizes:
        storage = make_storage(size, device)
        buffers = {
            "plain": TensorDictReplayBuffer(storage=storage),
            "identity": TensorDictReplayBuffer(storage=storage, transform=Compose()),
            "sds": TensorDictReplayBuffer(storage=storage, transform=SDSTransform(goal_data, action_spec=action_spec)),
            "sds_buffer": SDSReplayBuffer(SDSTransform(goal_data, action_spec=action_spec), storage=storage),
        }
        for batch_size in args.batch_sizes:
            for buffer in buffers.values():  # warm-up
                time_samples(buffer, batch_size, 10, device)
            runs = {name: [] for name in buffers}
            for _ in range(args.repeats):
                for name, buffer in buffers.items():
                    runs[name].append(time_samples(buffer, batch_size, args.iterations, device))
            median = {name: statistics.median(values) for name, values in runs.items()}
            ratio = {
                name: statistics.median(r / p for r, p in zip(runs[name], runs["plain"]))
                for name in ("identity", "sds", "sds_buffer")
            }
            times = " | ".join(f"{median[name] * 1e6:.0f}" for name in buffers)
            print(f"| {size:,} | {batch_size} | {times} |", flush=True)
            ratio_rows.append(f"| {size:,} | {batch_size} | " + " | ".join(f"{r:.2f}x" for r in ratio.values()) + " |")
    print("\n| transitions | batch | identity / plain | SDSTransform / plain | SDSReplayBuffer / plain |")
    print("|---|---|---|---|---|")
    print("\n".join(ratio_rows))


if __name__ == "__main__":
    main()
