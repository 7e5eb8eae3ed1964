#!/usr/bin/env bash
# Checkpoints a folder into a branch of this repository while a process runs, and once more when it has
# ended (experiments/data_checkpoint.py save): the 20,000-sample generation (resume_20k.sh) and the
# final closed-loop run (closed_loop_20k.sh) start it in the background.
#
#   bash experiments/checkpoint_every.sh PID DIR BRANCH [EVERY_S]   # EVERY_S: default 900
#
# - A save that fails (a corrupt shard, a changed complete file: data_checkpoint.py names it) is logged
#   and the next one is tried at the next interval; the watched process is never stopped.
# - PYTHON (default this checkout's .venv/bin/python) and REPO (default this checkout) pick the
#   interpreter and the repository; POLL_S (default 10) is how often the process is looked at.
# - ANCHOR_ONTO=main (default: none, off) also anchors the branch into main after a save, at most every
#   ANCHOR_EVERY_S seconds (default 3600) and once at the end: a new checkout of the project holds main
#   alone, and only an anchored checkpoint comes with it (data_checkpoint.py anchor). An anchor that
#   fails (main moved by a commit at that instant) is logged and tried again at the next save.
#   ANCHOR_MAX_NEW_MIB (default: no limit) refuses an anchor that would add more than that to main.
set -uo pipefail
PID=${1:?usage: experiments/checkpoint_every.sh PID DIR BRANCH [EVERY_S]}
DIR=${2:?usage: experiments/checkpoint_every.sh PID DIR BRANCH [EVERY_S]}
BRANCH=${3:?usage: experiments/checkpoint_every.sh PID DIR BRANCH [EVERY_S]}
EVERY_S=${4:-900}
HERE=$(cd "$(dirname "$0")/.." && pwd)
PYTHON=${PYTHON:-$HERE/.venv/bin/python}
REPO=${REPO:-$HERE}
POLL_S=${POLL_S:-10}
ANCHOR_ONTO=${ANCHOR_ONTO:-none}
ANCHOR_EVERY_S=${ANCHOR_EVERY_S:-3600}
limit=()
[ -z "${ANCHOR_MAX_NEW_MIB:-}" ] || limit=(--max-new-mib "$ANCHOR_MAX_NEW_MIB")
CK="$HERE/experiments/data_checkpoint.py"

anchored=-1
save() {  # [final]: anchor whatever the interval
  [ -d "$DIR" ] || return 0
  echo "$(date -u +%FT%TZ) save $DIR -> $BRANCH"
  "$PYTHON" "$CK" save "$DIR" --repo "$REPO" --branch "$BRANCH" || true
  if [ "$ANCHOR_ONTO" != none ] && { [ -n "${1:-}" ] || ((anchored < 0 || SECONDS - anchored >= ANCHOR_EVERY_S)); }; then
    echo "$(date -u +%FT%TZ) anchor $BRANCH -> $ANCHOR_ONTO"
    "$PYTHON" "$CK" anchor --repo "$REPO" --branch "$BRANCH" --onto "$ANCHOR_ONTO" "${limit[@]}" && anchored=$SECONDS || true
  fi
}

last=$SECONDS
while kill -0 "$PID" 2> /dev/null; do
  sleep "$POLL_S"
  if ((SECONDS - last >= EVERY_S)); then
    save
    last=$SECONDS
  fi
done
save final  # the process has ended: what it wrote last
