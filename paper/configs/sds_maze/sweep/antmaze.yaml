# @package _global_
# SDS against three baselines on AntMaze_Medium, play data recorded by the shipped ant controller, 3 seeds
# steps: SDS's ant leaves its start only after tens of thousands of updates (docs/mazes.md)
# python paper/sds_maze.py -m sweep=antmaze   (docs/sweeps.md; its page: python paper/results.py antmaze)
hydra:
  sweeper:
    params:
      seed: range(3)
      task: original,four_rooms
      labels: sds,oracle,pds,goal_prediction
robot: ant
steps: 100_000
eval_every: 25_000
eval_episodes: 100
data_size: quick
compile: true
output_dir: outputs/sweeps/antmaze
record: paper/records/antmaze/${hydra:job.override_dirname}.json
