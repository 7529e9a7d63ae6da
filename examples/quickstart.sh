#!/usr/bin/env bash
# The main job in one command, on a fresh machine: make a virtual environment (torch first, the CPU wheel),
# install the package, run the quick PPODICE-vs-PPO sweep (CartPole-v1, 3 seeds, 2 workers) and write its
# report to runs/quick/report.md (and report.html). Re-running resumes: finished runs are not redone.
#
#   bash examples/quickstart.sh            # or: make quickstart
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=${VENV:-.venv}
PYTHON=${PYTHON:-$(command -v python3.11 || command -v python3)}
if [ ! -x "$VENV/bin/python" ]; then
  "$PYTHON" -m venv "$VENV"
fi
# shellcheck disable=SC1091
. "$VENV/bin/activate"
# installed, with this checkout's entry points (an install made before a layout change lacks them)
if ! python -c "import sb3_ppodice.experiments.plan, scipy, pyarrow; from importlib.metadata import entry_points;
assert entry_points(group='sb3_ppodice.study_kinds')" 2>/dev/null; then
  python -m pip install -q --upgrade pip
  python -m pip install -q torch==2.13.0          # before anything that depends on torch
  python -m pip install -q -e ".[experiments]"     # the sweep harness, its reports and figures
fi
WORKERS=${WORKERS:-$(nproc 2>/dev/null || echo 2)}
sb3-ppodice sweep run sweeps/quick.yml --workers "$WORKERS"
sb3-ppodice sweep report runs/quick
echo "Report: runs/quick/report.md (and report.html)"
