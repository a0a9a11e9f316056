# @package _global_
# CQL instead of IQL
loss: cql
