# @package _global_
# the actor on the critic batch's relabelled rows
actor_rows: relabelled
