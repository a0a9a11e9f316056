# @package _global_
# Our variant random_cells_held_out (docs/mazes.md): random_cells trained without its far quarter and tested
# there too, SDS and the oracle labels against both readings of goal prediction (docs/baselines.md), 3 seeds,
# at the quick sweep's budget and evaluation
# python paper/sds_maze.py -m sweep=held_out   (docs/sweeps.md; its page: python paper/results.py held_out)
defaults:
  - quick
hydra:
  sweeper:
    params:
      seed: range(3)
      task: random_cells_held_out
      labels: sds,oracle,goal_prediction,goal_prediction_state
output_dir: outputs/sweeps/held_out
record: paper/records/held_out/${hydra:job.override_dirname}.json
