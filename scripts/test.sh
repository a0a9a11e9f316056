#!/usr/bin/env bash
# Runs the whole test suite in ./.venv: ruff (lint and format), then the unit tests, the
# docstring examples, the tutorial notebook and the docs build.
source "$(dirname "$0")/env.sh" test paper
ruff check .
ruff format --check .
# One worker per core (at most 4), each file on one worker, so a module's fixtures are built once.
python -m pytest -q -n auto --maxprocesses 4 --dist loadfile "$@"
