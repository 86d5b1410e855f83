#!/usr/bin/env bash
# Creates a throw-away Python virtualenv with OpenCV (headless) and numpy from PyPI, for
# scripts/opencv_baseline.py and `stereo-eval --opencv-python`. Keep it outside the repo.
#
# Usage: ./scripts/setup-opencv-venv.sh [VENV_DIR]     (default /tmp/freespace-opencv-venv)
# Prints the venv's python path as the last line of stdout, e.g.
#   stereo-eval --opencv-python "$(./scripts/setup-opencv-venv.sh | tail -n 1)"
# Pin versions with OPENCV_SPEC / NUMPY_SPEC, e.g. OPENCV_SPEC='opencv-python-headless==4.12.0.88'.
set -euo pipefail

venv="${1:-/tmp/freespace-opencv-venv}"
opencv_spec="${OPENCV_SPEC:-opencv-python-headless}"
numpy_spec="${NUMPY_SPEC:-numpy}"
python="${PYTHON:-python3}"

if ! command -v "$python" >/dev/null 2>&1; then
  echo "setup-opencv-venv: $python not found (set PYTHON=...)" >&2
  exit 1
fi

if [ ! -x "$venv/bin/python" ]; then
  echo "setup-opencv-venv: creating $venv" >&2
  "$python" -m venv "$venv"
fi
echo "setup-opencv-venv: installing $opencv_spec $numpy_spec" >&2
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check "$numpy_spec" "$opencv_spec" >&2
"$venv/bin/python" -c 'import cv2, numpy; print(f"setup-opencv-venv: OpenCV {cv2.__version__}, numpy {numpy.__version__}")' >&2
echo "$venv/bin/python"
