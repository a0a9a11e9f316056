# @package _global_
# SDS + IQL on four_rooms with one setting changed from the defaults per ablation, 2 seeds
# python examples/sds_maze.py -m sweep=ablations   (docs/sweeps.md; its page: python benchmarks/results.py ablations)
hydra:
  sweeper:
    params:
      seed: range(2)
      ablation: default,fictitious_ratio_0.1,fictitious_ratio_0.3,fictitious_ratio_0.7,fictitious_ratio_0.9,reward_scheme_zero_one,actor_rows_relabelled,actor_rows_all,loss_cql
task: four_rooms
steps: 5000
eval_every: 2500
eval_episodes: 100
data_size: quick
output_dir: outputs/sweeps/ablations
record: docs/records/ablations/${hydra:job.override_dirname}.json
