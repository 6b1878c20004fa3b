#!/usr/bin/env bash
# Set up partflow from a fresh clone: system libraries (apt, when missing), a virtual environment at .venv, and
# partflow with every built-in plugin installed into it (editable). Safe to rerun: it only installs what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

# System libraries for headless MuJoCo rendering (EGL/OSMesa) and open3d (libusb, libgomp).
APT_PACKAGES=(libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libosmesa6 libusb-1.0-0 libgomp1 libglib2.0-0)
missing=()
for pkg in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" -eq 0 ]; then
    echo "setup: installing system libraries: ${missing[*]}"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
  else
    echo "setup: missing system libraries (install them with apt): ${missing[*]}" >&2
  fi
fi

PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null || PYTHON=python3
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $($PYTHON --version)"
  "$PYTHON" -m venv .venv
fi
PIP=(.venv/bin/python -m pip --disable-pip-version-check)
"${PIP[@]}" install -q --upgrade "pip>=24" "setuptools>=68" wheel

# Every distribution in plugins/ and embodiments/ is a partflow plugin found through its entry points.
packages=(-e ".[test]")
for dir in plugins/*/ embodiments/*/; do
  [ -f "$dir/pyproject.toml" ] && packages+=(-e "$dir")
done
echo "setup: installing partflow and its plugins into .venv"
"${PIP[@]}" install -q -c constraints.txt "${packages[@]}"
.venv/bin/partflow backends >/dev/null
echo "setup: done ($(.venv/bin/partflow backends --json | .venv/bin/python -c 'import json,sys; d=json.load(sys.stdin); print(sum(len(v) for v in d["roles"].values()), "backends")'))"
