#!/usr/bin/env bash
# `make policies`: the archived final policies (the 27 reproduce runs' and the procedural runs'
# the lab notebook cites, 70 MiB) into DEST/artifacts/runs/ (ignored by git there).
#
# They live on the `policies` branch; the same files are in main's history up to LAST_TRACKED,
# the last commit of main that tracked them. Tried in order: the local branch, origin's, that
# commit (any full clone of main has it), then a depth-1 fetch of the branch from origin.
set -euo pipefail
DEST="${1:-.}"
LAST_TRACKED=44c7d8daf030b310e24fa2d649b2d9c183ab2eac
cd "$(dirname "$0")/.."

paths_of() { git ls-tree -r --name-only "$1" artifacts | grep '/policy\.pt$'; }

ref=""
for r in policies origin/policies "$LAST_TRACKED"; do
  if git rev-parse -q --verify "$r^{commit}" >/dev/null; then ref="$r"; break; fi
done
if [ -z "$ref" ]; then
  git fetch -q --depth 1 origin policies && ref=FETCH_HEAD
fi
mkdir -p "$DEST"
paths_of "$ref" | xargs git archive "$ref" | tar -x -C "$DEST"
echo "policies: $(paths_of "$ref" | wc -l) files from $ref into $DEST/artifacts"
