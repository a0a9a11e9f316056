# @package _global_
# SDS against the paper's baselines on two PointMaze tasks, 3 seeds; sds_blind is our variant (SDS, networks blind to the context) (docs/results.md)
# python examples/sds_maze.py -m sweep=quick   (docs/sweeps.md; its page: python benchmarks/results.py quick)
hydra:
  sweeper:
    params:
      seed: range(3)
      task: four_rooms,random_cells
      labels: sds,oracle,context_agnostic,sds_blind,rp,uds_rp,pds,goal_prediction
steps: 5000
eval_every: 2500
eval_episodes: 100
data_size: quick
output_dir: outputs/sweeps/quick
record: docs/records/quick/${hydra:job.override_dirname}.json
