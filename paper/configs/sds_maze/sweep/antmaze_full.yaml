# @package _global_
# SDS against the paper's baselines on AntMaze_Medium, 10 seeds, 1M transitions: a GPU cluster's job
# python paper/sds_maze.py -m sweep=antmaze_full   (docs/sweeps.md; its page: python paper/results.py antmaze_full)
hydra:
  sweeper:
    params:
      seed: range(10)
      task: original,four_rooms,random_cells
      labels: sds,oracle,context_agnostic,sds_blind,rp,uds_rp,pds,goal_prediction,goal_prediction_state
robot: ant
steps: 100_000
eval_every: 10_000
eval_episodes: 100
data_size: full
batch_size: 1024
lr: 1e-4
output_dir: outputs/sweeps/antmaze_full
record: paper/records/antmaze_full/${hydra:job.override_dirname}.json
