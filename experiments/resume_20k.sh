#!/usr/bin/env bash
# Resumes the 20,000-sample dataset in the background, exactly as it was started: from the git worktree
# pinned to its commit, with this checkout's virtual environment, at a low priority, the log appended.
#
#   bash experiments/resume_20k.sh WT DATA LOG     # WT: the pinned worktree (made if missing)
#   DRY_RUN=1 bash experiments/resume_20k.sh ...   # print what it would run, run nothing
#
# - The worktree must be at COMMIT (default d73b645, the carried-label run of
#   docs/results/2026-12-16-dataset-20k.md); one at another commit is refused, so code changed later
#   never mixes into the dataset.
# - The worktree's code runs (PYTHONPATH=WT), with this checkout's .venv for the packages: a worktree
#   has no environment of its own, and the editable install would otherwise import this checkout's
#   noodlesim.
# - A generation already running into DATA is left alone (two would redo each other's shards).
# - WORKERS (default 2) and NICE (default 19): the rows depend on the seed and their index only.
# - NPY_DISABLE_CPU_FEATURES (noodlesim.NUMPY_DISABLED_CPU_FEATURES) keeps numpy off its AVX-512
#   kernels and OPENBLAS_CORETYPE=Haswell (noodlesim.OPENBLAS_CORE) its BLAS on the AVX2 ones, whatever
#   the environment set: the pinned commit predates noodlesim pinning them, and with either off, an
#   AVX-512 machine makes other piles and rows from the same seed (session 25).
# - The machine's disk may keep only the repository, so the complete shards are checkpointed into the
#   branch CHECKPOINT (default data/20k-COMMIT) of this repository every CHECKPOINT_EVERY_S seconds
#   (default 900) and when the generation ends (experiments/data_checkpoint.py). Before starting,
#   whatever DATA lacks of that branch is restored, so a new machine resumes where the last checkpoint
#   stood instead of at zero. CHECKPOINT=none turns both off.
# - A new checkout of the project holds main alone: the branch is anchored into main (ANCHOR_ONTO,
#   default main; none turns it off) every ANCHOR_EVERY_S seconds (default 3600) and when the generation
#   ends, by merge commits that change no file, and a restore finds the newest anchored checkpoint where
#   the branch is missing (data_checkpoint.py anchor). Anchor by hand before a session stops.
set -euo pipefail
WT=${1:?usage: experiments/resume_20k.sh WORKTREE DATA_DIR LOG_FILE}
DATA=${2:?usage: experiments/resume_20k.sh WORKTREE DATA_DIR LOG_FILE}
LOG=${3:?usage: experiments/resume_20k.sh WORKTREE DATA_DIR LOG_FILE}
COMMIT=${COMMIT:-d73b645}
WORKERS=${WORKERS:-2}
NICE=${NICE:-19}
export NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR" OPENBLAS_CORETYPE=Haswell  # whatever was set
CHECKPOINT=${CHECKPOINT:-data/20k-$COMMIT}
CHECKPOINT_EVERY_S=${CHECKPOINT_EVERY_S:-900}
ANCHOR_ONTO=${ANCHOR_ONTO:-main}
ANCHOR_EVERY_S=${ANCHOR_EVERY_S:-3600}
HERE=$(cd "$(dirname "$0")/.." && pwd)
NOODLESIM=${NOODLESIM:-$HERE/.venv/bin/noodlesim}
PYTHON=${PYTHON:-$HERE/.venv/bin/python}
CK="$HERE/experiments/data_checkpoint.py"
# shellcheck source=experiments/pinned_worktree.sh
. "$HERE/experiments/pinned_worktree.sh"

require_noodlesim "$NOODLESIM"
pin_worktree "$HERE" "$WT" "$COMMIT"
WT=$(realpath -m "$WT")
DATA=$(realpath -m "$DATA")  # as the running generation's command line names it (pgrep below)
if ! command -v pgrep > /dev/null; then
  echo "pgrep (procps) is missing: cannot tell whether a generation into $DATA already runs" >&2
elif pgrep -f "generate_20k.sh $DATA( |$)" > /dev/null; then
  echo "a generation into $DATA is already running (pgrep -af generate_20k.sh): left alone"
  exit 0
fi
if [ "$CHECKPOINT" != none ]; then  # the branch, or its newest anchor in main; none yet: nothing restored
  run "$PYTHON" "$CK" restore "$DATA" --repo "$HERE" --branch "$CHECKPOINT" --missing-ok
fi
shards=$( (find "$DATA/noodlesim-20k-0.3/data" -name 'shard-*.parquet' 2> /dev/null || true) | wc -l)
echo "resuming $DATA from $WT ($COMMIT): $shards complete shards of 800, $WORKERS workers at nice $NICE, log $LOG"
if [ -n "${DRY_RUN:-}" ]; then
  echo "would run: cd $WT && NPY_DISABLE_CPU_FEATURES='$NPY_DISABLE_CPU_FEATURES' OPENBLAS_CORETYPE=$OPENBLAS_CORETYPE PYTHONPATH=$WT NOODLESIM=$NOODLESIM WORKERS=$WORKERS nohup nice -n $NICE bash experiments/generate_20k.sh $DATA >> $LOG 2>&1 &"
  [ "$CHECKPOINT" = none ] || echo "would checkpoint $DATA into branch $CHECKPOINT every $CHECKPOINT_EVERY_S s," \
    "anchored into $ANCHOR_ONTO every $ANCHOR_EVERY_S s"
  exit 0
fi
cd "$WT"
PYTHONPATH="$WT" NOODLESIM="$NOODLESIM" WORKERS="$WORKERS" nohup nice -n "$NICE" \
  bash experiments/generate_20k.sh "$DATA" >> "$LOG" 2>&1 &
gen=$!
echo "started (pid $gen); progress: tail -c 200 $LOG"
if [ "$CHECKPOINT" != none ]; then
  PYTHON="$PYTHON" REPO="$HERE" ANCHOR_ONTO="$ANCHOR_ONTO" ANCHOR_EVERY_S="$ANCHOR_EVERY_S" \
    nohup bash "$HERE/experiments/checkpoint_every.sh" "$gen" "$DATA" "$CHECKPOINT" \
    "$CHECKPOINT_EVERY_S" >> "$LOG.checkpoints" 2>&1 &
  echo "checkpointing into branch $CHECKPOINT every $CHECKPOINT_EVERY_S s (pid $!); log $LOG.checkpoints"
fi
