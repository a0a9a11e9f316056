# @package _global_
# a share of 0.7 of each batch is goal examples
fictitious_ratio: 0.7
