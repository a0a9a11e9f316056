# @package _global_
# SDS against the paper's baselines (GP in two readings) on the paper's three PointMaze settings, 5 seeds, trained to the
# plateau the pilots found (sweep=pilot at 30k, sweep=pilot_long at 60k: its first jobs; on original no budget tried flattens,
# sweep=pilot_original at 120k); sds_blind is our variant (SDS, networks blind to the context) (docs/results.md)
# python paper/sds_maze.py -m sweep=quick   (docs/sweeps.md; its page: python paper/results.py quick)
hydra:
  sweeper:
    params:
      seed: range(5)
      task: four_rooms,random_cells,original
      labels: sds,oracle,context_agnostic,sds_blind,rp,uds_rp,pds,goal_prediction,goal_prediction_state
steps: 60000
eval_every: 6000
eval_episodes: 100
data_size: quick
compile: true
output_dir: outputs/sweeps/quick
record: paper/records/quick/${hydra:job.override_dirname}.json
