# @package _global_
# The main job (bash scripts/demo.sh): Config's defaults, trained for 15k steps, long enough for the
# paper's actor with its cosine rate to reach the rooms (docs/examples.md); a sweep sets its own budget
steps: 15000
eval_every: 5000
