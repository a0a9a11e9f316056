#!/usr/bin/env bash
# Runs the whole test suite in ./.venv: ruff (lint and format), then the unit tests, the
# docstring examples, the tutorial notebook and the docs build.
source "$(dirname "$0")/env.sh" test paper
# The docs' layout test reads the built site in headless Chromium (Debian's package, with the fonts
# the widths were measured in): installed here when the suite runs as root (CI) without it;
# elsewhere the test is skipped without it.
if ! command -v chromium >/dev/null && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    packages="chromium fonts-liberation fonts-dejavu-core"
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $packages; } \
        >/dev/null || echo "chromium could not be installed: the docs' layout test will be skipped" >&2
fi
ruff check .
ruff format --check .
# One worker per core (at most 4), each file on one worker, so a module's fixtures are built once.
python -m pytest -q -n auto --maxprocesses 4 --dist loadfile "$@"
