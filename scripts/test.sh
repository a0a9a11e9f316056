#!/usr/bin/env bash
# Runs the whole test suite in ./.venv: ruff (lint and format), then the unit tests, the
# docstring examples, the tutorial notebook and the docs build.
source "$(dirname "$0")/env.sh" test
ruff check .
ruff format --check .
python -m pytest -q "$@"
