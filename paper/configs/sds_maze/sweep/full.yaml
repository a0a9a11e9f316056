# @package _global_
# SDS against the paper's baselines on three PointMaze tasks, 10 seeds, 1M transitions: a cluster's job
# python paper/sds_maze.py -m sweep=full   (docs/sweeps.md; its page: python paper/results.py full)
hydra:
  sweeper:
    params:
      seed: range(10)
      task: original,four_rooms,random_cells
      labels: sds,oracle,context_agnostic,sds_blind,rp,uds_rp,pds,goal_prediction,goal_prediction_state
steps: 100_000
eval_every: 10_000
eval_episodes: 100
data_size: full
batch_size: 1024
lr: 1e-4
output_dir: outputs/sweeps/full
record: paper/records/full/${hydra:job.override_dirname}.json
