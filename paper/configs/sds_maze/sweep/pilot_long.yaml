# @package _global_
# The budget pilot, longer: the oracle labels still rose at 30k steps (sweep=pilot), so two of its
# seeds at 60k, the quick sweep's budget since, show where their curve flattens
# (docs/results_pilot_long.md).
# python paper/sds_maze.py -m sweep=pilot_long   (its page: python paper/results.py pilot_long)
defaults:
  - quick
hydra:
  sweeper:
    params:
      seed: range(2)
      task: four_rooms
      labels: oracle
output_dir: outputs/sweeps/pilot_long
record: paper/records/pilot_long/${hydra:job.override_dirname}.json
