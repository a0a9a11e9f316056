#!/usr/bin/env bash
# Runs the whole test suite (unit tests and docstring examples) in ./.venv.
source "$(dirname "$0")/env.sh" test
python -m pytest -q "$@"
