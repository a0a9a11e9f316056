# @package _global_
# The budget pilot of issue 23: SDS and the oracle labels on the paper's four_rooms, trained long
# with 10 evaluations, to see where the mean curves flatten before the full grid gets a budget.
# python examples/sds_maze.py -m sweep=pilot   (its page: python benchmarks/results.py pilot)
hydra:
  sweeper:
    params:
      seed: range(1)
      task: four_rooms
      labels: sds,oracle
steps: 30000
eval_every: 3000
eval_episodes: 60
data_size: quick
compile: true
output_dir: outputs/sweeps/pilot
record: docs/records/pilot/${hydra:job.override_dirname}.json
