#!/usr/bin/env bash
# The 5,000-sample 0.2 dataset (scene 0.2: 150 straight, stiff box-section strips of 6 segments, full
# fidelity), made outside the repository. Not run by the tests. Cost on a 2-core machine: ~0.1
# samples/s per core plus ~30-50 s per pile build: about 14 hours with 2 workers, so it ran over
# several sessions (started 2026-12-16). It is safe to stop at any moment (Ctrl-C, kill -9, reboot):
# the same command continues (--resume) to exactly the dataset an uninterrupted run makes.
# The 2026-12-16 run (noodlesim 0.2) predates the label rules: its body-mass label is the `clear`
# rule, so that is passed here. Its folder resumes only with noodlesim 0.2 (a resume compares the
# version); with this code the command makes a new dataset of the same design, not compared with the
# 0.2 run sample by sample.
set -euo pipefail
OUT=${1:?usage: experiments/generate_dataset.sh OUT_DIR}
NOODLESIM=${NOODLESIM:-.venv/bin/noodlesim}
RESUME=()
[ -f "$OUT/meta/info.json" ] && RESUME=(--resume)
"$NOODLESIM" generate --scene 0.2 --samples 5000 --out "$OUT" --samples-per-pile 25 --samples-per-shard 25 --seed 0 \
  --lifted-label clear --workers "$(nproc)" "${RESUME[@]}"
"$NOODLESIM" validate "$OUT"
"$NOODLESIM" summarize "$OUT"
# On a Ray cluster (OUT on a file system that every node mounts, noodlesim installed on every node):
#   noodlesim generate --samples 20000 --out SHARED/noodlesim-20k --backend ray --ray-address auto --workers 64
