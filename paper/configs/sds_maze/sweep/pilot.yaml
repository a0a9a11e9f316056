# @package _global_
# The first budget pilot of issue 23: SDS and the oracle labels on the paper's four_rooms at 30k steps,
# 100 episodes every 3k; the oracle labels still rose at the end, so the quick sweep trains 60k
# (sweep=pilot_long).
# python paper/sds_maze.py -m sweep=pilot   (its page: python paper/results.py pilot)
defaults:
  - quick
hydra:
  sweeper:
    params:
      seed: range(5)
      task: four_rooms
      labels: sds,oracle
steps: 30000
eval_every: 3000
output_dir: outputs/sweeps/pilot
record: paper/records/pilot/${hydra:job.override_dirname}.json
