# @package _global_
# Config's own defaults: a run of minutes on a laptop's CPU (docs/results.md)
