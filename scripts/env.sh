# Sourced by the scripts in this folder: makes ./.venv with the project and the given extra
# installed, and with "paper" the paper's benchmark (paper/) beside it, reinstalling only when
# the packaging files changed.
# Usage: source scripts/env.sh <extra> [paper]
set -euo pipefail
extra="$1"
paper="${2:-}"
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
venv="$root/.venv"
stamp="$venv/.installed-$extra$paper"
want="$(cat setup.cfg pyproject.toml constraints.txt paper/pyproject.toml | sha256sum | cut -d' ' -f1)"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    # the tested set (constraints.txt); torch first, so that pip takes the local CPU wheel
    "$venv/bin/python" -m pip install --quiet --upgrade pip
    "$venv/bin/python" -m pip install --quiet -c constraints.txt torch
    "$venv/bin/python" -m pip install --quiet -c constraints.txt -e ".[$extra]" ${paper:+-e "./paper[slurm]"}
    echo "$want" > "$stamp"
fi
export PATH="$venv/bin:$PATH"
export MPLBACKEND=Agg
