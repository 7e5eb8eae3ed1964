#!/usr/bin/env bash
# Installs everything noodlesim needs on a Debian machine that has only Python 3.11+ and apt:
# the headless OpenGL libraries (EGL + Mesa llvmpipe, and OSMesa as a fallback) and a virtual
# environment in .venv with the pinned Python packages. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")"

need_apt=0
for pkg in libegl1 libopengl0 libgl1-mesa-dri libosmesa6; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need_apt=1
done
if [ "$need_apt" = 1 ]; then
  SUDO=""; [ "$(id -u)" = 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends \
    libegl1 libopengl0 libgl1-mesa-dri libosmesa6 >/dev/null
fi

PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  if ! "$PYTHON" -m venv .venv 2>/dev/null; then
    # Debian's system Python ships venv separately.
    rm -rf .venv
    SUDO=""; [ "$(id -u)" = 0 ] || SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq python3-venv >/dev/null
    "$PYTHON" -m venv .venv
  fi
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[test]"
.venv/bin/python -c "import noodlesim, mujoco, torch, torchvision; print('noodlesim', noodlesim.__version__, '| mujoco', mujoco.__version__, '| torch', torch.__version__)"
# versions against their pins and an off-screen render; names the fix and exits 1 if either fails
.venv/bin/noodlesim info
