# @package _global_
# SDS + IQL on four_rooms with one setting changed from the defaults per ablation, 3 seeds; the defaults'
# runs are the quick sweep's (labels=sds task=four_rooms seed=0,1,2), which its page adds
# python paper/sds_maze.py -m sweep=ablations   (docs/sweeps.md; its page: python paper/results.py ablations)
hydra:
  sweeper:
    params:
      seed: range(3)
      ablation: fictitious_ratio_0.1,fictitious_ratio_0.3,fictitious_ratio_0.7,fictitious_ratio_0.9,reward_scheme_zero_one,actor_rows_relabelled,actor_rows_all,actor_tanh_normal,actor_rows_all_tanh_normal,loss_cql,loss_cql_tanh_normal
task: four_rooms
steps: 60000  # the quick sweep's budget (the pilots' plateau)
eval_every: 6000
eval_episodes: 100
data_size: quick
compile: true
output_dir: outputs/sweeps/ablations
record: paper/records/ablations/${hydra:job.override_dirname}.json
