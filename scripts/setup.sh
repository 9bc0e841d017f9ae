#!/usr/bin/env bash
# Set up everything vgpi needs on a fresh machine: the system library Open3D links (libusb-1.0),
# a virtual environment, the CPU build of torch, and vgpi itself (editable) with its dev tools.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}   # a CPU build on these machines; override elsewhere

if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  echo "setup: installing libusb-1.0-0 (Open3D needs it at import)" >&2
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  if command -v apt-get >/dev/null 2>&1; then
    $SUDO apt-get update -qq >/dev/null && $SUDO apt-get install -y -qq libusb-1.0-0 >/dev/null
  else
    echo "setup: please install libusb-1.0 with your system's package manager" >&2
    exit 1
  fi
fi

[ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
stamp="$VENV/.vgpi-installed"
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || [ scripts/setup.sh -nt "$stamp" ]; then
  # pip warns about every absent local index folder on these machines: keep only real messages
  "$VENV/bin/python" -m pip install -q "$TORCH_SPEC" 2> >(grep -v 'is ignored' >&2)
  "$VENV/bin/python" -m pip install -q -e '.[dev,text,physics,ray]' 2> >(grep -v 'is ignored' >&2)
  touch "$stamp"
fi
# An editable install leaves the sources uncompiled, and where PYTHONDONTWRITEBYTECODE is set (as
# on these machines) every command would compile ~40 modules again (~50 ms); up to date, 40 ms.
"$VENV/bin/python" -m compileall -q vgpi generators eval robot_eval cards >/dev/null
