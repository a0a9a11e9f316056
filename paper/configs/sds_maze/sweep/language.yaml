# @package _global_
# SDS with instructions for contexts (docs/language.md), 3 seeds, at the quick sweep's budget and evaluation;
# its page adds the quick sweep's SDS runs
# python paper/sds_maze.py -m sweep=language   (docs/sweeps.md; its page: python paper/results.py language)
defaults:
  - quick
hydra:
  sweeper:
    params:
      seed: range(3)
      task: four_rooms_language,random_cells_language
      labels: sds
output_dir: outputs/sweeps/language
record: paper/records/language/${hydra:job.override_dirname}.json
