# examples/sds_iql/sds_iql.py: SDS + IQL on a contextual goal-oriented maze task.
# Any entry can be set on the command line, e.g. env.task=random_cells optim.steps=30000.
env:
  task: four_rooms  # a task of torchrl_sds.tasks: original, four_rooms, random_cells
  maze: Medium  # the PointMaze layout: UMaze, Medium, Large
  data_size: quick  # play transitions: tiny (2k), quick (100k), full (1M); recorded on first use
  data_root: data/minari  # where the local Minari datasets are kept
  seed: 0
sds:
  fictitious_ratio: 0.5  # share of each critic batch that is goal examples taking a+
  reward_scheme: minus_one_zero  # -1 a step and 0 at a goal (IQL's authors' shift of 0/1)
optim:
  steps: 15000
  batch_size: 256
  lr: 3.0e-4
  actor_grad_clip: 0.1  # bound on the actor's gradient norm: advantage weights reach 100
loss:
  gamma: 0.99
  expectile: 0.9
  temperature: 10.0
  tau: 0.005
network:
  hidden: 256
  depth: 2
eval:
  every: 2500
  episodes: 100
logger:
  backend: csv  # a TorchRL logger (csv, tensorboard, wandb); empty for none
  output_dir: outputs/sds_iql
  log_every: 100
threads: 1  # torch's intra-op threads; 1 keeps the step fast on a busy machine
