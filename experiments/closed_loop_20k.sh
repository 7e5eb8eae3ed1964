#!/usr/bin/env bash
# Issue 17's final figures: the estimator study on the finished 20,000-sample dataset, then paper,
# robust, portion and the oracle (and a learning-free baseline) on 100 held-out piles per target. Made outside the repository; not run
# by the tests.
#
#   experiments/closed_loop_20k.sh DATA RUNS    # DATA as for generate_20k.sh; RUNS/study-20k, RUNS/closed-loop-20k
#
# - It starts only once `noodlesim validate DATA/noodlesim-20k-0.3` passes (every shard there): the
#   estimator study freezes the shards it starts with, so a partial dataset would be studied for good.
# - Benchmark piles of seed 2: seed 0 held the closed-loop pilots and seed 1 the shed study's tuning,
#   so no choice has seen these piles.
# - The cores stay busy: the oracle (and BASELINES) need no estimator, so they run on one core while the
#   estimator study, its bound and robust's tuning trials run on the other (one thread; the tuning trials
#   on WORKERS processes where the oracle's job has ended by then); once both are
#   done, one pass on WORKERS processes (default 2) runs paper, robust and portion and completes whatever
#   else is left, and writes RUNS/closed-loop-20k/report.md with all of them. (Until session 39 paper,
#   robust and portion ran on one worker before that pass, and the oracle's core idled for the ~40
#   worker-hours they take.)
# - robust's calibration on its own picks: once the study is done, robust (the study's ensemble,
#   uncalibrated) runs TUNING_TRIALS (default 20) trials per target on tuning piles of seed 1, and
#   `learn.calibrate --trials` fits E[lifted | predicted] where it picks. If that fit's cross-fit by pile
#   on those trials helps, robust and portion use the calibrated ensemble on the seed-2 piles; if not
#   (or it cannot be fitted), they use the study's choice (`closed_loop_estimator`). The choice is made
#   on seed-1 piles only.
# - Every step resumes where it stopped: rerun the same command (from a git worktree pinned to one
#   commit, as for the dataset, so that code changed later never mixes into the study).
# - The machine's disk may keep only the repository (experiments/data_checkpoint.py), so before anything
#   else DATA is restored from the branch DATA_CHECKPOINT (default data/20k-d73b645, the dataset's) and
#   RUNS from CHECKPOINT (default runs/20k-COMMIT, COMMIT the first 7 hex digits of this worktree's), where they exist; then RUNS
#   is saved into CHECKPOINT every CHECKPOINT_EVERY_S seconds (default 900) and when the script ends
#   (experiments/checkpoint_every.sh, log RUNS/.checkpoints.log). A training run goes in once it has
#   finished, the trials as they come. Rerun the same command on a new machine, with RUNS where it is
#   now: runs and benchmarks also name what they read relative to themselves (data_from_run,
#   run_from_run), so a RUNS folder moved or restored elsewhere resumes. CHECKPOINT=none turns the
#   restores and the saves off.
# - A new checkout holds main alone: the restores also find a checkpoint anchored into main
#   (data_checkpoint.py anchor). RUNS is anchored into ANCHOR_ONTO (default main; none turns it off)
#   every ANCHOR_EVERY_S seconds (default 1800: a machine replaced between anchors loses at most about
#   45 minutes of both cores) and at the end. One stop may submit at most 512 MiB, so an anchor that
#   would add more than ANCHOR_MAX_NEW_MIB (default 250) to main is refused (logged; the next save
#   tries again, with what came since added). Only what main lacks counts: the study's view of the
#   dataset (RUNS/study-20k/data, its shards hard-linked) is in main already through the dataset's
#   anchor, and a benchmark's copy of a shared pile is the cache file's very bytes (one blob). The
#   rest is about 185 MiB for the study's finished runs (an autoencoder's weights are 37 MiB, three of
#   them: the study's and the two data levers'; an end-to-end estimator's 6.4 MiB, its checkpoint
#   leaving out the unread decoders; a frozen-code one's under 2 MiB, its cache of codes left out),
#   and about 0.2 MiB a benchmark pile. Before a session stops, save and anchor by hand:
#   `python experiments/data_checkpoint.py save RUNS --branch CHECKPOINT`, then
#   `python experiments/data_checkpoint.py anchor --branch CHECKPOINT --max-new-mib 250`.
# - Once the study has chosen, experiments/label_range_bound.py bounds its ensemble's 30-60 g cell
#   (RUNS/study-20k/label-range-bound, BOUND_REPS repetitions a noise scale, default 5; skipped once
#   written; a failure there is logged and the closed loop goes on).
# - BASELINES (default power-law: the learning-free example policy, examples/power_law_policy.py) are
#   policies that need no estimator; they run on the oracle's core after it, on the same piles, and go
#   into the report beside the others (about 5 worker-hours for power-law, priced as a paper trial; with
#   the oracle's 8 and the piles' 3 that core's share still ends before the study's 17 on the other;
#   BASELINES= leaves them out).
# - WAIT_FOR_GENERATION=1 (experiments/resume_final.sh sets it) first waits, looking every WAIT_POLL_S
#   seconds (default 300), while a generation into DATA (resume_20k.sh's generate_20k.sh) or its checkpoint
#   saver still runs, so that the final run starts as soon as the last shard and its checkpoint are written.
# - STUDY_ARGS and LOOP_ARGS add options to every estimator-study and closed-loop call (smoke runs:
#   STUDY_ARGS="--max-steps 2" LOOP_ARGS="--trials 1 --targets 10 --strips 12 --oracle-budget 2", with
#   CHECKPOINT=none or ANCHOR_ONTO=none so that no smoke run is anchored into main).
set -euo pipefail
DATA=${1:?usage: experiments/closed_loop_20k.sh DATA_DIR RUNS_DIR}
RUNS=${2:?usage: experiments/closed_loop_20k.sh DATA_DIR RUNS_DIR}
PYTHON=${PYTHON:-.venv/bin/python}
NOODLESIM=${NOODLESIM:-.venv/bin/noodlesim}
WORKERS=${WORKERS:-2}
MAIN="$DATA/noodlesim-20k-0.3"
STUDY="$RUNS/study-20k"
LOOP="$RUNS/closed-loop-20k"
TUNING="$RUNS/closed-loop-20k-tuning"
TUNING_TRIALS=${TUNING_TRIALS:-20}
SEED=2
BASELINES=${BASELINES-power-law}

# the first 7 hex digits of this worktree's commit: `rev-parse --short` grows with the objects git holds,
# and a longer name on a later machine would miss the checkpoint and start again from zero
CHECKPOINT=${CHECKPOINT:-runs/20k-$(git rev-parse HEAD | cut -c1-7)}
DATA_CHECKPOINT=${DATA_CHECKPOINT:-data/20k-d73b645}
CHECKPOINT_EVERY_S=${CHECKPOINT_EVERY_S:-900}

if [ -n "${WAIT_FOR_GENERATION:-}" ]; then  # resume_final.sh: start once the dataset and its last checkpoint are written
  command -v pgrep > /dev/null || { echo "WAIT_FOR_GENERATION: pgrep (procps) is missing" >&2; exit 2; }
  data_abs=$(realpath -m "$DATA")  # as resume_20k.sh names it to the generation and its saver
  generating() {
    pgrep -f "generate_20k.sh $data_abs( |$)" > /dev/null || pgrep -f "checkpoint_every.sh [0-9]+ $data_abs " > /dev/null
  }
  if generating; then
    echo "$(date -u +%FT%TZ) waiting for the generation into $data_abs and its checkpoint saver to end" \
      "(looked at every ${WAIT_POLL_S:-300} s)"
    while generating; do sleep "${WAIT_POLL_S:-300}"; done
    echo "$(date -u +%FT%TZ) the generation has ended"
  fi
fi

read -r -a study_args <<< "${STUDY_ARGS:-}"
read -r -a loop_args <<< "${LOOP_ARGS:-}"

restore() {  # DIR BRANCH: what DIR lacks of BRANCH or its anchor in main, if any; a differing complete file stops here
  "$PYTHON" experiments/data_checkpoint.py restore "$1" --branch "$2" --missing-ok
}
if [ "$CHECKPOINT" != none ]; then
  restore "$DATA" "$DATA_CHECKPOINT"
  restore "$RUNS" "$CHECKPOINT"
fi
"$NOODLESIM" validate "$MAIN"
mkdir -p "$RUNS"
if [ "$CHECKPOINT" != none ]; then
  PYTHON="$PYTHON" ANCHOR_ONTO="${ANCHOR_ONTO:-main}" ANCHOR_MAX_NEW_MIB="${ANCHOR_MAX_NEW_MIB:-250}" \
    ANCHOR_EVERY_S="${ANCHOR_EVERY_S:-1800}" nohup bash experiments/checkpoint_every.sh $$ "$RUNS" \
    "$CHECKPOINT" "$CHECKPOINT_EVERY_S" \
    >> "$RUNS/.checkpoints.log" 2>&1 &
  echo "checkpointing $RUNS into branch $CHECKPOINT every $CHECKPOINT_EVERY_S s (log $RUNS/.checkpoints.log)"
fi
"$PYTHON" experiments/closed_loop_study.py --out "$LOOP" --policies "oracle${BASELINES:+,$BASELINES}" --scene 0.3 --seed "$SEED" \
  --workers 1 --no-progress "${loop_args[@]}" > "$RUNS/closed-loop-20k-oracle.log" 2>&1 &
oracle=$!
trap 'kill "$oracle" 2>/dev/null || true' INT TERM EXIT
"$PYTHON" experiments/estimator_study.py --data "$MAIN" --out "$STUDY" --threads 1 "${study_args[@]}"
ENSEMBLE=$("$PYTHON" -c 'import json, sys; print(sys.argv[1] + "/ensemble-" + json.load(open(sys.argv[1] + "/study.json"))["chosen"])' "$STUDY")
BOUND="$STUDY/label-range-bound"  # how much spread 30-60 g tolerates (docs/results/2026-12-22-label-range-bound.md)
if [ ! -f "$BOUND/label-range-bound.json" ]; then
  "$PYTHON" experiments/label_range_bound.py --run "$ENSEMBLE" --out "$BOUND" --reps "${BOUND_REPS:-5}" \
    > "$STUDY/label-range-bound.log" 2>&1 ||
    echo "the label-range bound failed (see $STUDY/label-range-bound.log); the closed loop goes on" >&2
fi
tune_workers=1  # the oracle's job holds the other core; once it has ended, both (the trials are the same)
kill -0 "$oracle" 2> /dev/null || tune_workers=$WORKERS
"$PYTHON" experiments/closed_loop_study.py --ensemble "$ENSEMBLE" --out "$TUNING" --policies robust --seed 1 \
  --workers "$tune_workers" "${loop_args[@]}" --trials "$TUNING_TRIALS"
CALIBRATED="$STUDY/robust-calibrated-on-trials"
ens_args=()
if "$PYTHON" -m learn.calibrate --trials "$TUNING/bench-robust" --out "$CALIBRATED" &&
  "$PYTHON" -c 'import json, sys; sys.exit(0 if json.load(open(sys.argv[1]))["helps_on_crossfit"] else 1)' \
    "$CALIBRATED/calibration.json"; then
  ens_args=(--ensemble "$CALIBRATED")
  echo "robust and portion use $CALIBRATED (its cross-fit on the tuning trials helps)"
else
  echo "robust and portion use the study's choice (the calibration on the tuning trials does not help or was not fitted)"
fi
if kill -0 "$oracle" 2> /dev/null; then
  echo "$(date -u +%FT%TZ) waiting for the oracle's run (log $RUNS/closed-loop-20k-oracle.log) before paper, robust and portion take both cores"
fi
wait "$oracle" || { echo "the oracle's run failed: see $RUNS/closed-loop-20k-oracle.log" >&2; exit 1; }
trap - INT TERM EXIT
"$PYTHON" experiments/closed_loop_study.py --study "$STUDY" "${ens_args[@]}" --out "$LOOP" --seed "$SEED" \
  --policies "paper,robust,portion,oracle${BASELINES:+,$BASELINES}" --workers "$WORKERS" "${loop_args[@]}"
