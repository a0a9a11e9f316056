"""A dataset larger than RAM: AntMaze-sized transitions in memory-mapped storage, sampled through SDS.

Writes ``--size`` transitions (29-float observation and next observation, 8-float action and
an int32 episode id: 268 bytes each, so 100M of them are 26.8 GB) into a memory-mapped TensorDict under
``--scratch-dir`` in chunks (the files ``LazyMemmapStorage`` keeps; built directly so that a
rerun with ``--keep`` reuses them), then times sampling without SDS, through ``SDSTransform`` and through
``SDSReplayBuffer``, both with uniform draws of single rows and with a ``SliceSampler`` that
reads ``--slice-len`` contiguous rows of one trajectory (``--episode-len`` rows each), at
several batch sizes, and reports the process's own (anonymous) resident memory, which stays
far below the data size. Reading rows that the page cache does not hold goes to disk, so the
first samples are the slowest; the table gives the median over ``--repeats``.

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
from torchrl.data import SliceSampler, TensorDictReplayBuffer, TensorStorage
from tqdm import tqdm

from torchrl_sds import SDSReplayBuffer, SDSTransform
from torchrl_sds.files import load_memmap_safely, write_text_atomically
from torchrl_sds.validation import positive_int

BYTES_PER_TRANSITION = 4 * (2 * OBS_DIM + ACTION_DIM + 1)  # the floats and an int32 episode id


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


def transitions_with_episodes(size: int, generator=None) -> TensorDict:
    transitions = random_transitions(size, generator)
    transitions["episode"] = torch.zeros(size, dtype=torch.int32)
    return transitions


def memory_mapped_transitions(path: Path, size: int, chunk: int, episode_len: int):
    """``size`` transitions in memory-mapped files under ``path``, written one chunk at a time
    (memory stays O(chunk)), in episodes of ``episode_len`` rows; a complete earlier write of
    the same size and episode length is reused."""
    marker = path.with_name(path.name + ".complete")  # beside the folder: a saved folder holds its entries only
    if marker.exists() and marker.read_text() == f"{size} {episode_len}":
        return load_memmap_safely(path, memory_map=True)
    shutil.rmtree(path, ignore_errors=True)
    marker.unlink(missing_ok=True)
    # one row expanded: shapes and dtypes for memmap_like, without allocating the data
    data = transitions_with_episodes(1).expand(size).memmap_like(path)
    template = transitions_with_episodes(chunk, torch.Generator().manual_seed(0))
    start = time.perf_counter()
    for begin in tqdm(range(0, size, chunk), desc="writing", unit="chunk"):
        rows = template[: min(chunk, size - begin)].clone()
        row_id = torch.arange(begin, begin + rows.shape[0])
        rows["observation"][:, 0] = row_id  # every row distinct
        rows["episode"] = (row_id // episode_len).int()
        data[begin : begin + rows.shape[0]] = rows
    print(f"written in {time.perf_counter() - start:.0f} s")
    write_text_atomically(marker, f"{size} {episode_len}")
    return data


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=positive_int, default=100_000_000)
    parser.add_argument("--scratch-dir", default="outputs/memmap")
    parser.add_argument("--chunk", type=positive_int, default=1_000_000)
    parser.add_argument("--batch-sizes", type=positive_int, nargs="+", default=[256, 1024, 4096])
    parser.add_argument("--iterations", type=positive_int, default=200)
    parser.add_argument("--repeats", type=positive_int, default=5)
    parser.add_argument("--episode-len", type=positive_int, default=1000)
    parser.add_argument("--slice-len", type=positive_int, default=32)
    parser.add_argument("--keep", action="store_true", help="keep the files: a rerun of the same size reuses them")
    parser.add_argument("--write-only", action="store_true", help="write (or find) the files, then stop")
    args = parser.parse_args()
    torch.manual_seed(0)
    scratch = Path(args.scratch_dir)
    print(
        f"{args.size:,} transitions = {args.size * BYTES_PER_TRANSITION / 1e9:.1f} GB on disk; RAM {ram_gb():.1f} GiB"
    )
    data = memory_mapped_transitions(scratch, args.size, args.chunk, args.episode_len)
    print(f"anonymous RSS {status_mb('RssAnon'):.0f} MB")
    if args.write_only:
        return
    # the storage LazyMemmapStorage would create, given the files already on disk
    storage = TensorStorage(data)

    def sds():
        return SDSTransform(random_goal_data(), action_spec=ACTION_SPEC)

    def slices():
        return SliceSampler(slice_len=args.slice_len, traj_key="episode", cache_values=True)

    buffers = {  # (sampler, way) -> buffer
        ("uniform", "plain"): TensorDictReplayBuffer(storage=storage),
        ("uniform", "SDSTransform"): TensorDictReplayBuffer(storage=storage, transform=sds()),
        ("uniform", "SDSReplayBuffer"): SDSReplayBuffer(sds(), storage=storage),
        (f"slices of {args.slice_len}", "plain"): TensorDictReplayBuffer(storage=storage, sampler=slices()),
        (f"slices of {args.slice_len}", "SDSReplayBuffer"): SDSReplayBuffer(sds(), storage=storage, sampler=slices()),
    }
    print("| batch | sampler | way | time per batch (ms) | vs plain, same sampler | transitions/s |")
    print("|---|---|---|---|---|---|")
    for batch_size in args.batch_sizes:
        runs = {name: [] for name in buffers}
        for _ in range(args.repeats):
            for name, buffer in buffers.items():
                begin = time.perf_counter()
                for _ in range(args.iterations):
                    buffer.sample(batch_size)
                runs[name].append((time.perf_counter() - begin) / args.iterations)
        for (sampler, way), times in runs.items():
            plain = runs[sampler, "plain"]
            ratio = statistics.median(t / p for t, p in zip(times, plain))
            median = statistics.median(times)
            print(
                f"| {batch_size} | {sampler} | {way} | {median * 1e3:,.1f} | {ratio:.2f}x | "
                f"{batch_size / median:,.0f} |",
                flush=True,
            )
    print(
        f"{args.size * BYTES_PER_TRANSITION / 1e6:,.0f} MB of data; peak RSS {status_mb('VmHWM'):,.0f} MB "
        f"(page cache of the memmap included), anonymous RSS {status_mb('RssAnon'):,.0f} MB"
    )
    if not args.keep:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
