#!/usr/bin/env bash
# The main job: a small SDS + IQL training on CPU, ending with a success rate and a plot.
source "$(dirname "$0")/env.sh" examples
python examples/sds_iql_point_nav.py "$@"
