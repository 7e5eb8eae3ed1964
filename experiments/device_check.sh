#!/usr/bin/env bash
# The GPU check of the Warp path, in one command (issue 18): MuJoCo Warp against C MuJoCo on the committed
# fixture of scene-0.3 piles and C labels (tests/fixtures/warp-c-labels), and batched throughput at 64,
# 256 and 1,024 worlds, with GPU memory. Runs in under 8 minutes on an H100-class GPU.
#
#   bash experiments/device_check.sh --dry-run            # here, on Warp's CPU device: the same path, a few worlds
#   bash experiments/device_check.sh --wheels .device/staged    # on the GPU machine (wheels: experiments/device_wheels.sh)
#
# Extra arguments go to experiments/device_check.py (--out DIR writes device_check.json there).
# Python: .venv/bin/python when there is one (this checkout's install), else python3 with the wheels of
# --wheels DIR installed into a scratch target first, or .[warp] installed already.
set -euo pipefail
cd "$(dirname "$0")/.."
WHEELS=""
ARGS=()
while [ $# -gt 0 ]; do
  case "$1" in
    --wheels) WHEELS="$2"; shift 2 ;;
    *) ARGS+=("$1"); shift ;;
  esac
done
PY=python3; [ -x .venv/bin/python ] && PY=.venv/bin/python
if [ -n "$WHEELS" ]; then
  # parts of one tar, carried in several calls (a call carries at most 64 MiB)
  cat "$WHEELS"/wheels.tar.part-* | tar -C "$WHEELS" -xf -
  (cd "$WHEELS/wheels" && sha256sum -c --quiet ../wheels.sha256)
  "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target .device/site "$WHEELS"/wheels/*.whl
  export PYTHONPATH="$PWD/.device/site${PYTHONPATH:+:$PYTHONPATH}"
fi
if ! "$PY" -c "import mujoco_warp, warp" 2>/dev/null; then
  echo "MuJoCo Warp does not import with $PY: install the extra (pip install -e '.[warp]') or pass --wheels DIR" >&2
  exit 2
fi
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
exec "$PY" experiments/device_check.py ${ARGS[@]+"${ARGS[@]}"}
