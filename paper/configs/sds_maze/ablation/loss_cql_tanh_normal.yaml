# @package _global_
# CQL with the tanh-squashed actor its SAC-style policy term is built for (TorchRL's sota-implementations):
# with the default Gaussian actor, CQL's critic diverged (docs/findings.md)
loss: cql
actor: tanh_normal
