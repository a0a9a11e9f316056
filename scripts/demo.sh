#!/usr/bin/env bash
# The main job: SDS + IQL on a locally generated PointMaze CGO task (four_rooms), on the CPU,
# ending with success rates and a plot. Options: --help.
source "$(dirname "$0")/env.sh" examples paper
python paper/sds_maze.py "$@"
