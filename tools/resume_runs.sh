#!/usr/bin/env bash
# Resume long training runs in the background, one core each, restoring them from the repo's
# snapshots (artifacts/runs/NAME) when runs/NAME is missing (a fresh machine; the replay
# buffer then refills from the resumed policy).
#
#   tools/resume_runs.sh bevnav-flat-square-s0 bevnav-flat-n3-square-s0
#
# Logs go to runs/NAME.log; stop a run with `kill -INT PID` (it checkpoints and exits).
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -gt 0 ] || { echo "usage: tools/resume_runs.sh NAME [NAME ...]  (runs/NAME or artifacts/runs/NAME)" >&2; exit 2; }
[ -x .venv/bin/bevnav ] || { echo "resume_runs: .venv/bin/bevnav missing: run 'make test' or 'make demo' first" >&2; exit 2; }
for name in "$@"; do
  if [ ! -f "runs/$name/checkpoint.pt" ]; then
    [ -f "artifacts/runs/$name/checkpoint.pt" ] || { echo "resume_runs: no checkpoint for $name in runs/ or artifacts/runs/" >&2; exit 2; }
    mkdir -p runs && cp -r "artifacts/runs/$name" runs/
    echo "resume_runs: restored runs/$name from artifacts/runs/$name"
  fi
  if pgrep -f "bevnav train --resume runs/$name( |$)" > /dev/null; then
    echo "resume_runs: $name is already running"; continue
  fi
  NUMBA_NUM_THREADS=1 nohup .venv/bin/bevnav train --resume "runs/$name" --no-progress >> "runs/$name.log" 2>&1 &
  echo "resume_runs: $name resumed (pid $!, log runs/$name.log)"
done
