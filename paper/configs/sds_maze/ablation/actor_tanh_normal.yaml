# @package _global_
# the actor a TanhNormal with a state-dependent scale (TorchRL's sota-implementations) instead of the
# authors' Gaussian (docs/findings.md)
actor: tanh_normal
