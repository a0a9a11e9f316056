"""SDSTransform inside TorchRL's RayReplayBuffer, sampled by several trainer processes.

The buffer lives in a Ray actor, with ``SDSTransform`` built there from ``transform_factory``
(transforms are not shipped, their factory is). ``--trainers`` Ray actors each draw
``--samples`` SDS batches through the buffer's picklable client; the script prints batches
per second over all trainers, against one local ``TensorDictReplayBuffer`` with the same
transform in this process. Every batch is checked for SDS's split. Needs ``pip install ray``.

    python benchmarks/ray_sampling.py [--trainers 1 2 4] [--batch-size 1024]

On a multi-node cluster, start Ray there (``ray start --head`` on one node, ``ray start
--address=HEAD:6379`` on the others), run this script on any node with
``--address auto``, and place the buffer on a node of your choice with Ray resources.
"""

from __future__ import annotations

import argparse
import time
from functools import partial

import ray
import torch
from antmaze_sized import ACTION_SPEC, random_goal_data, random_transitions
from torchrl.data import LazyTensorStorage, RayReplayBuffer, TensorDictReplayBuffer

from torchrl_sds import SDSTransform
from torchrl_sds.validation import positive_int


def make_sds(seed: int = 0) -> SDSTransform:
    """The transform, built where the buffer lives (a factory is what Ray ships)."""
    return SDSTransform(random_goal_data(generator=torch.Generator().manual_seed(seed)), action_spec=ACTION_SPEC)


def check(batch, batch_size: int) -> None:
    fictitious = batch["is_fictitious"]
    assert batch.shape == (batch_size,) and int(fictitious.sum()) == round(0.5 * batch_size)
    assert (batch["next", "reward"][fictitious] == 1).all() and (batch["next", "reward"][~fictitious] == 0).all()


@ray.remote(num_cpus=1)
class Trainer:
    """Stands for a learner process: it only samples (and checks) SDS batches."""

    def __init__(self, client):
        self.client = client

    def sample(self, num: int, batch_size: int) -> float:
        start = time.perf_counter()
        for _ in range(num):
            check(self.client.sample(batch_size), batch_size)
        return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=positive_int, default=100_000)
    parser.add_argument("--batch-size", type=positive_int, default=1024)
    parser.add_argument("--samples", type=positive_int, default=200, help="batches per trainer")
    parser.add_argument("--trainers", type=positive_int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--address", default=None, help="an existing Ray cluster ('auto'); default: a local one")
    args = parser.parse_args()
    torch.manual_seed(0)
    data = random_transitions(args.size)

    local = TensorDictReplayBuffer(storage=LazyTensorStorage(args.size), transform=make_sds())
    local.extend(data)
    start = time.perf_counter()
    for _ in range(args.samples):
        check(local.sample(args.batch_size), args.batch_size)
    local_rate = args.samples / (time.perf_counter() - start)

    init = {"address": args.address} if args.address else {"num_cpus": max(args.trainers) + 1}
    buffer = RayReplayBuffer(
        replay_buffer_cls=TensorDictReplayBuffer,
        storage=partial(LazyTensorStorage, args.size),
        transform_factory=make_sds,
        ray_init_config={**init, "ignore_reinit_error": True},
        remote_config={"num_cpus": 1},
    )
    buffer.extend(data)
    check(buffer.sample(args.batch_size), args.batch_size)
    print(f"{args.size:,} AntMaze-sized transitions, batch {args.batch_size}, {args.samples} batches per trainer")
    print("| sampler | batches/s | transitions/s | vs local |\n|---|---|---|---|")
    print(f"| local buffer, this process | {local_rate:.0f} | {local_rate * args.batch_size:,.0f} | 1.00x |")
    trainers = [Trainer.remote(buffer.client()) for _ in range(max(args.trainers))]
    ray.get([t.sample.remote(5, args.batch_size) for t in trainers])  # warm-up
    for num_trainers in args.trainers:
        start = time.perf_counter()
        ray.get([t.sample.remote(args.samples, args.batch_size) for t in trainers[:num_trainers]])
        rate = num_trainers * args.samples / (time.perf_counter() - start)
        print(
            f"| RayReplayBuffer, {num_trainers} trainer(s) | {rate:.0f} | {rate * args.batch_size:,.0f} "
            f"| {rate / local_rate:.2f}x |",
            flush=True,
        )
    buffer.shutdown()


if __name__ == "__main__":
    main()
