# @package _global_
# The paper's IQL settings (arXiv 2408.07753) on the 1M-transition data: a GPU machine's job
steps: 2_000_000
batch_size: 1024
lr: 1e-4
depth: 3
data_size: full
eval_every: 100_000
checkpoint_every: 10_000
