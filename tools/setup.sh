#!/usr/bin/env bash
# Set up shoepose on a fresh machine: the system library open3d needs, then .venv with the
# pinned packages and shoepose itself (editable). Safe to run again; make runs it when needed.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"

# open3d 0.20 links against libusb-1.0 (Debian/Ubuntu package libusb-1.0-0).
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "setup: installing libusb-1.0-0 (needed by open3d)"
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0
    else
        echo "setup: open3d needs the system library libusb-1.0-0, which is missing." >&2
        echo "setup: install it, then run make again:  sudo apt-get install -y libusb-1.0-0" >&2
        exit 1
    fi
fi

PYTHON="${PYTHON:-python3}"
if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then
    echo "setup: shoepose needs Python >= 3.11 (Snakemake 9); $PYTHON is $("$PYTHON" --version 2>&1)." >&2
    echo "setup: run make with PYTHON=/path/to/python3.11 (or newer)." >&2
    exit 1
fi
[ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
"$VENV/bin/python" -m pip install --quiet -e '.[dev]'
"$VENV/bin/python" -c 'import open3d, torch, torchvision, snakemake, mlflow, shoepose' \
    || { echo "setup: the installed packages do not import; see environment-notes.md" >&2; exit 1; }
touch "$VENV/.shoepose-installed"
echo "setup: done ($VENV)"
