"""A dataset larger than RAM: AntMaze-sized transitions in memory-mapped storage, sampled through SDS.

Writes ``--size`` transitions (29-float observation and next observation, 8-float action:
264 bytes each, so 100M of them are 26.4 GB) into a memory-mapped TensorDict under
``--scratch-dir`` in chunks (the files ``LazyMemmapStorage`` keeps; built directly so that a
rerun with ``--keep`` reuses them), then times uniform sampling with and without ``SDSTransform`` at
several batch sizes, and reports the process's own (anonymous) resident memory, which stays far below the data size.
Reading rows that the page cache does not hold goes to disk, so the first samples are the
slowest; the table gives the median over ``--repeats``.

    python benchmarks/memmap.py --size 100000000 --scratch-dir /path/with/30GB/free
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import time
from pathlib import Path

import torch
from antmaze_sized import ACTION_DIM, ACTION_SPEC, OBS_DIM, random_goal_data, random_transitions
from tensordict import TensorDict
from torchrl.data import TensorDictReplayBuffer, TensorStorage
from tqdm import tqdm

from torchrl_sds import SDSTransform

BYTES_PER_TRANSITION = 4 * (2 * OBS_DIM + ACTION_DIM)


def status_mb(field: str) -> float:
    """A memory field of /proc/self/status in MB: VmHWM (peak resident) or RssAnon (resident,
    not file-backed: what the process itself holds, as opposed to cached pages of the memmap)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    return float("nan")


def ram_gb() -> float:
    for line in Path("/proc/meminfo").read_text().splitlines():
        if line.startswith("MemTotal:"):
            return int(line.split()[1]) / 1024**2
    return float("nan")


def memory_mapped_transitions(path: Path, size: int, chunk: int):
    """``size`` transitions in memory-mapped files under ``path``, written one chunk at a time
    (memory stays O(chunk)); a complete earlier write of the same size is reused."""
    marker = path / "complete"
    if marker.exists() and int(marker.read_text()) == size:
        return TensorDict.load_memmap(path)
    shutil.rmtree(path, ignore_errors=True)
    # one row expanded: shapes and dtypes for memmap_like, without allocating the data
    data = random_transitions(1).expand(size).memmap_like(path)
    template = random_transitions(chunk, torch.Generator().manual_seed(0))
    start = time.perf_counter()
    for begin in tqdm(range(0, size, chunk), desc="writing", unit="chunk"):
        rows = template[: min(chunk, size - begin)].clone()
        rows["observation"][:, 0] = torch.arange(begin, begin + rows.shape[0])  # every row distinct
        data[begin: begin + rows.shape[0]] = rows
    print(f"written in {time.perf_counter() - start:.0f} s")
    marker.write_text(str(size))
    return data


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=100_000_000)
    parser.add_argument("--scratch-dir", default="outputs/memmap")
    parser.add_argument("--chunk", type=int, default=1_000_000)
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[256, 1024, 4096])
    parser.add_argument("--iterations", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--keep", action="store_true", help="keep the files: a rerun of the same size reuses them")
    parser.add_argument("--write-only", action="store_true", help="write (or find) the files, then stop")
    args = parser.parse_args()
    torch.manual_seed(0)
    scratch = Path(args.scratch_dir)
    print(f"{args.size:,} transitions = {args.size * BYTES_PER_TRANSITION / 1e9:.1f} GB on disk; "
          f"RAM {ram_gb():.1f} GiB")
    data = memory_mapped_transitions(scratch, args.size, args.chunk)
    print(f"anonymous RSS {status_mb('RssAnon'):.0f} MB")
    if args.write_only:
        return
    # the storage LazyMemmapStorage would create, given the files already on disk
    storage = TensorStorage(data)

    goal_data = random_goal_data()
    buffers = {
        "plain": TensorDictReplayBuffer(storage=storage),
        "sds": TensorDictReplayBuffer(
            storage=storage, transform=SDSTransform(goal_data, action_spec=ACTION_SPEC)
        ),
    }
    print("| batch | plain (us) | SDSTransform (us) | SDS / plain | SDS transitions/s |")
    print("|---|---|---|---|---|")
    for batch_size in args.batch_sizes:
        runs = {name: [] for name in buffers}
        for _ in range(args.repeats):
            for name, buffer in buffers.items():
                begin = time.perf_counter()
                for _ in range(args.iterations):
                    buffer.sample(batch_size)
                runs[name].append((time.perf_counter() - begin) / args.iterations)
        plain, sds = (statistics.median(runs[n]) for n in buffers)
        ratio = statistics.median(s / p for s, p in zip(runs["sds"], runs["plain"]))
        print(f"| {batch_size} | {plain * 1e6:.0f} | {sds * 1e6:.0f} | {ratio:.2f}x | {batch_size / sds:,.0f} |",
              flush=True)
    print(f"{args.size * BYTES_PER_TRANSITION / 1e6:,.0f} MB of data; peak RSS {status_mb('VmHWM'):,.0f} MB "
          f"(page cache of the memmap included), anonymous RSS {status_mb('RssAnon'):,.0f} MB")
    if not args.keep:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
