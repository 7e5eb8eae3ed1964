#!/usr/bin/env bash
# Prepares, on this machine (which reaches the package registry), the wheels that the GPU machine
# lacks for experiments/device_check.sh: Python 3.12 manylinux wheels of MuJoCo, MuJoCo Warp, Warp and
# the few pure-Python packages noodlesim imports beyond that machine's image (see the device tool's
# KINDS.md). The device tool carries at most 64 MiB a call and warp-lang's wheel alone is 150 MB, so
# the wheels are packed into one tar and split into parts of at most 60 MiB:
#
#   bash experiments/device_wheels.sh          # -> .device/part-1 ... .device/part-N (git-ignored)
#
# Then, on a warm device machine, one call per part carrying .device/part-K:
#   mkdir -p .device/staged && cp .device/part-K/* .device/staged/
# and the check itself (carrying the last part too):
#   bash experiments/device_check.sh --wheels .device/staged
set -euo pipefail
cd "$(dirname "$0")/.."
# .device/ is git-ignored (.gitignore): it travels only where a call carries it
rm -rf .device && mkdir -p .device/wheels
PLATFORMS=(--platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64
  --platform manylinux2014_x86_64 --platform manylinux_2_34_x86_64 --platform any)
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp "${PLATFORMS[@]}" \
  -d .device/wheels mujoco==4.0.1 mujoco-core==4.0.1 mujoco-studio==4.0.1 mujoco-warp==4.1.0 warp-lang==1.20.1 \
  glfw==2.11.1 pyopengl==4.0.0 gymnasium==1.4.0 farama-notifications==0.0.6 trimesh==5.2.4 2>&1 | grep -v "^WARNING: Location" || true
tar -C .device -cf .device/wheels.tar wheels
(cd .device/wheels && sha256sum ./*.whl) > .device/wheels.sha256
split -b 60M -d -a 1 .device/wheels.tar .device/wheels.tar.part-
n=0
for f in .device/wheels.tar.part-*; do
  n=$((n + 1)); mkdir -p ".device/part-$n"; mv "$f" ".device/part-$n/"
done
cp .device/wheels.sha256 ".device/part-$n/"
rm -rf .device/wheels .device/wheels.tar .device/wheels.sha256
du -sh .device/part-* && echo "$n parts: carry each in its own call (see the comment at the top of this script)"
