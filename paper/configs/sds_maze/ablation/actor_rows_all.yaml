# @package _global_
# the actor on all rows, a+ included
actor_rows: all
