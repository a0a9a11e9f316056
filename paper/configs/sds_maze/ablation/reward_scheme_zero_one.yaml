# @package _global_
# rewards 0 per step and 1 at a goal
reward_scheme: zero_one
