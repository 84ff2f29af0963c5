#!/usr/bin/env bash
# Reproduction study of the paper (X0 sweep, Figs 15-17 side by side, coarse solvers and dead
# volume, valve dynamics and delay, robust tuning, APSO vs PSO vs CMA-ES). ROS-free. Writes
# results.json, paper_figures/ and paper.md into --out DIR (default out/paper-<timestamp>).
# Options: --quick (small grids, 5 s episodes: the test suite's run), --paper-budget
# (optimiser comparison at 25 x 500 with 10 seeds), --help. Documentation: docs/paper.md.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$repo/scripts/setup.sh"
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE || true
# The study is a program beside the packages (study/ at the top), not one of them.
export PYTHONPATH="$repo${PYTHONPATH:+:$PYTHONPATH}"
exec "$repo/.venv/bin/python" -m study.run "$@"
