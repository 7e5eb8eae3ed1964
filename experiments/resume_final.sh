#!/usr/bin/env bash
# Starts or resumes issue 17's final run (experiments/closed_loop_20k.sh) in the background, from a git
# worktree pinned to one commit of this repository, with this checkout's virtual environment, at a low
# priority, the log appended: what resume_20k.sh is to the dataset.
#
#   COMMIT=abc1234 bash experiments/resume_final.sh WT DATA RUNS LOG   # WT: the pinned worktree (made if missing)
#   DRY_RUN=1 COMMIT=... bash experiments/resume_final.sh ...         # print what it would run, run nothing
#
# - COMMIT has no default: it is the final run's commit, chosen when the run first starts and given again
#   at every resume (the run's checkpoint branch is runs/20k- and the commit's first 7 hex digits). A worktree at another commit is
#   refused, so code changed later never mixes into the study.
# - The worktree's code runs (PYTHONPATH=WT), with this checkout's .venv (PYTHON, NOODLESIM): a worktree
#   has no environment of its own, and the editable install would otherwise import this checkout's code.
# - It may start while the dataset still generates: closed_loop_20k.sh then waits (WAIT_FOR_GENERATION=1)
#   until the generation into DATA and its checkpoint saver have ended, and goes on only if `noodlesim
#   validate` passes. WAIT_FOR_GENERATION= (empty) starts at once. Started just after resume_20k.sh, it
#   first waits for resume_20k.sh to have restored DATA and started the generation.
# - A final run already running into RUNS is left alone (two would race for the same trials), and so is
#   one whose closed_loop_20k.sh was killed while its steps (the study, a benchmark) still run.
# - NICE (default 19, as the generation): tests and benchmarks of a session still get the cores.
# - Every other setting of closed_loop_20k.sh (WORKERS, TUNING_TRIALS, BASELINES, CHECKPOINT, ANCHOR_ONTO,
#   STUDY_ARGS, LOOP_ARGS, ...) passes through the environment.
set -euo pipefail
usage="usage: COMMIT=REV experiments/resume_final.sh WORKTREE DATA_DIR RUNS_DIR LOG_FILE"
WT=${1:?$usage}
DATA=${2:?$usage}
RUNS=${3:?$usage}
LOG=${4:?$usage}
COMMIT=${COMMIT:?give the commit of the final run, the same at every resume; $usage}
NICE=${NICE:-19}
WAIT_FOR_GENERATION=${WAIT_FOR_GENERATION-1}
HERE=$(cd "$(dirname "$0")/.." && pwd)
NOODLESIM=${NOODLESIM:-$HERE/.venv/bin/noodlesim}
PYTHON=${PYTHON:-$HERE/.venv/bin/python}
# shellcheck source=experiments/pinned_worktree.sh
. "$HERE/experiments/pinned_worktree.sh"

require_noodlesim "$NOODLESIM"
pin_worktree "$HERE" "$WT" "$COMMIT"
WT=$(realpath -m "$WT")
DATA=$(realpath -m "$DATA")
RUNS=$(realpath -m "$RUNS")
LOG=$(realpath -m "$LOG")
if ! command -v pgrep > /dev/null; then
  echo "pgrep (procps) is missing: cannot tell whether a final run into $RUNS already runs" >&2
  exit 2
elif pgrep -f "closed_loop_20k.sh $DATA $RUNS( |$)" > /dev/null; then
  echo "a final run into $RUNS is already running (pgrep -af closed_loop_20k.sh): left alone"
  exit 0
elif pgrep -f "(experiments/[a-z0-9_]+\.py|learn\.calibrate) .*--out $RUNS/" > /dev/null; then
  # closed_loop_20k.sh killed alone (SIGKILL) leaves its steps running: a second run would race them
  echo "a step of a final run into $RUNS is still running without its closed_loop_20k.sh (pgrep -af -- '--out $RUNS/'):" \
    "left alone; stop it (or let it end) and resume again" >&2
  exit 1
fi
if [ -n "$WAIT_FOR_GENERATION" ]; then
  # resume_20k.sh restores DATA's checkpoint (a minute or more) before it starts generate_20k.sh: started
  # just after it, this run would see no generation, go on and find the dataset incomplete
  while pgrep -f "resume_20k.sh [^ ]+ $DATA/?( |$)" > /dev/null; do
    [ -n "${said_resume:-}" ] || echo "resume_20k.sh is restoring and restarting the generation into $DATA: waiting for it"
    said_resume=1
    sleep "${RESUME_POLL_S:-2}"
  done
fi
if pgrep -f "generate_20k.sh $DATA( |$)" > /dev/null; then
  if [ -n "$WAIT_FOR_GENERATION" ]; then
    state="the dataset is still generating into $DATA: the run waits for it to end"
  else
    state="the dataset is still generating into $DATA, and WAIT_FOR_GENERATION is off"
  fi
else
  state="no generation into $DATA is running"
fi
echo "final run from $WT ($(git -C "$HERE" rev-parse --short "$COMMIT^{commit}")) into $RUNS at nice $NICE; $state; log $LOG"
cmd=(env PYTHONPATH="$WT" PYTHON="$PYTHON" NOODLESIM="$NOODLESIM" WAIT_FOR_GENERATION="$WAIT_FOR_GENERATION"
  nohup nice -n "$NICE" bash experiments/closed_loop_20k.sh "$DATA" "$RUNS")
if [ -n "${DRY_RUN:-}" ]; then
  echo "would run: cd $WT && ${cmd[*]} >> $LOG 2>&1 &"
  exit 0
fi
cd "$WT"
"${cmd[@]}" >> "$LOG" 2>&1 &
echo "started (pid $!); progress: tail $LOG, $RUNS/closed-loop-20k-oracle.log, $RUNS/.checkpoints.log"
