#!/usr/bin/env bash
# Generates the quick PointMaze play dataset (Minari, under data/minari), the goal examples of
# the three maze CGO tasks (data/goals) and a picture of each task. Options: --help.
source "$(dirname "$0")/env.sh" examples
python -m torchrl_sds.data.maze_data "$@"
