# @package _global_
# SDS + IQL at Config's defaults
