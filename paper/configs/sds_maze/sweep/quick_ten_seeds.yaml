# @package _global_
# Seeds 5-9 for SDS, the oracle labels and the strongest baseline of the quick table (goal_prediction_state, the
# highest aggregate IQM), which the issue asks for where the budget allows: their records join the quick sweep's,
# whose page reads them (10 seeds for these three methods, 5 for the others)
# python paper/sds_maze.py -m sweep=quick_ten_seeds   (docs/sweeps.md; its page: python paper/results.py)
defaults:
  - quick
hydra:
  sweeper:
    params:
      seed: range(5,10)
      task: four_rooms,random_cells,original
      labels: sds,oracle,goal_prediction_state
output_dir: outputs/sweeps/quick_ten_seeds
record: paper/records/quick/${hydra:job.override_dirname}.json
