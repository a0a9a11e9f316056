# @package _global_
# the stock update (the actor on all rows, a+ included) with the TanhNormal actor: does the actor's
# distribution decide whether the stock update stays off a+? (docs/drop_in.md)
actor_rows: all
actor: tanh_normal
