#!/usr/bin/env bash
# The size on disk of each install of noodlesim: a fresh virtual environment per extra, in a temporary
# directory (removed at the end), from this checkout. Needs the package registry (or its local cache).
#
#   bash experiments/venv_sizes.sh                 # core learn ray warp test
#   bash experiments/venv_sizes.sh core learn      # only these
#
# Prints one line per install: its pip spec, the venv size (du -sh) and whether noodlesim's CLI runs in
# it without the learn extra (the core must not import torch).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
KINDS=("$@"); [ ${#KINDS[@]} -gt 0 ] || KINDS=(core learn ray warp test)
TMP=$(mktemp -d); trap 'rm -rf "$TMP"' EXIT
printf '%-8s %-22s %8s  %s\n' install spec size check
for kind in "${KINDS[@]}"; do
  spec="."; [ "$kind" = core ] || spec=".[$kind]"
  "$PYTHON" -m venv "$TMP/$kind"
  "$TMP/$kind/bin/python" -m pip install -q --upgrade pip >/dev/null
  "$TMP/$kind/bin/python" -m pip install -q "$spec" >"$TMP/$kind.log" 2>&1 || { echo "$kind: pip failed"; tail -5 "$TMP/$kind.log"; exit 1; }
  # smoke check from outside the checkout, so that the installed package (not the source tree) is used
  check=$(cd "$TMP" && "$TMP/$kind/bin/python" -c "import sys, noodlesim, noodlesim.cli, noodlesim.pile, noodlesim.episode; print('torch imported' if 'torch' in sys.modules else 'ok')" 2>&1 | tail -1)
  printf '%-8s %-22s %8s  %s\n' "$kind" "pip install '$spec'" "$(du -sh "$TMP/$kind" | cut -f1)" "$check"
  rm -rf "${TMP:?}/$kind"
done
