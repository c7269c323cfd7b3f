#!/usr/bin/env bash
# Create or reuse .venv and install everything phenoskel needs on a fresh machine.
# Usage: bash tools/bootstrap.sh [--test]   (`make demo` calls it plain, `make test` with --test:
# the tests also need Chromium, to render the HTML report headless)
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
STAMP="$VENV/.phenoskel-installed"

# Open3D's wheel links against these system libraries.
SYSTEM_PKGS="libusb-1.0-0 libgl1 libegl1 libgomp1"
missing=""
for p in $SYSTEM_PKGS; do
  dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"
done
# tests/test_report.py opens the report in headless Chromium (Debian's package `chromium`).
if [ "${1:-}" = "--test" ] && ! command -v chromium >/dev/null 2>&1 && ! command -v chromium-browser >/dev/null 2>&1; then
  missing="$missing chromium"
fi
if [ -n "$missing" ] && command -v dpkg >/dev/null 2>&1; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "phenoskel setup: installing system packages:$missing"
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing) >/dev/null
  else
    echo "phenoskel setup: missing system packages:$missing (Open3D needs the libraries; the report test, chromium)" >&2
    echo "  install them with: sudo apt-get install$missing" >&2
  fi
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "phenoskel setup: creating $VENV"
  "$PYTHON" -m venv "$VENV"
fi
if [ ! -f "$STAMP" ] || [ pyproject.toml -nt "$STAMP" ]; then
  echo "phenoskel setup: installing Python packages into $VENV (first run takes a few minutes)"
  "$VENV/bin/python" -m pip install -q --upgrade pip
  # The CPU wheel; any other torch version pulls a multi-GB CUDA build.
  "$VENV/bin/python" -m pip install -q "torch==2.13.0"
  "$VENV/bin/python" -m pip install -q -e ".[dev]"
  touch "$STAMP"
fi
