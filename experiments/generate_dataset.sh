#!/usr/bin/env bash
# The 5,000-sample dataset (default scene: 150 box-section strips of 6 segments, full fidelity), made
# outside the repository. Not run by the tests. Cost on this 2-core machine: ~0.1 samples/s per core
# (README, "200 random grasps") plus ~30-50 s per pile build: about 14 hours with 2 workers, so it
# runs over several sessions (the 0.2 run: /work/data/noodlesim-5k-v2, started 2026-12-16). It is safe to stop at
# any moment (Ctrl-C, kill -9, reboot): the same command with --resume continues to exactly the
# dataset an uninterrupted run makes.
set -euo pipefail
OUT=${1:-$HOME/data/noodlesim-5k}
NOODLESIM=${NOODLESIM:-.venv/bin/noodlesim}
RESUME=()
[ -f "$OUT/meta/info.json" ] && RESUME=(--resume)
"$NOODLESIM" generate --samples 5000 --out "$OUT" --samples-per-pile 25 --samples-per-shard 25 --seed 0 \
  --workers "$(nproc)" "${RESUME[@]}"
"$NOODLESIM" validate "$OUT"
"$NOODLESIM" summarize "$OUT"
# On a Ray cluster (DIR on a file system that every node mounts, noodlesim installed on every node):
#   noodlesim generate --samples 20000 --out /shared/noodlesim-20k --backend ray --ray-address auto --workers 64
