# @package _global_
# The budget pilot of issue 23: SDS and the oracle labels on the paper's four_rooms, 5 seeds, with the
# quick sweep's settings, into its folders and records: the pilot's runs are the quick sweep's first,
# and its curves show whether the budget reaches the plateau (a longer steps= resumes them).
# python examples/sds_maze.py -m sweep=pilot   (its page: python benchmarks/results.py pilot)
defaults:
  - quick
hydra:
  sweeper:
    params:
      seed: range(5)
      task: four_rooms
      labels: sds,oracle
