# @package _global_
# The budget pilot on original: the quick sweep's 60k steps left its original curves swinging between evaluations
# (docs/results.md's plateau table), so SDS and the oracle labels there at twice the steps, evaluated as often,
# show whether a longer budget flattens them (docs/results_pilot_original.md).
# python paper/sds_maze.py -m sweep=pilot_original   (its page: python paper/results.py pilot_original)
defaults:
  - quick
hydra:
  sweeper:
    params:
      seed: range(2)
      task: original
      labels: sds,oracle
steps: 120000
output_dir: outputs/sweeps/pilot_original
record: paper/records/pilot_original/${hydra:job.override_dirname}.json
