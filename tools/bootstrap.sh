#!/usr/bin/env bash
# Create or reuse .venv and install everything phenoskel needs on a fresh machine.
# Usage: bash tools/bootstrap.sh [--test]   (`make demo` calls it plain, `make test` with --test:
# the tests also need Chromium, to render the HTML report headless)
#
# Environment (all optional):
#   VENV             the virtual environment (default .venv)
#   PYTHON           the Python that creates it (default python3, >= 3.11)
#   TORCH_SPEC       the torch to install before phenoskel (default torch==2.13.0); empty: none,
#                    pip then takes whatever torch satisfies pyproject.toml, or keeps one it finds
#   PHENOSKEL_RETRY_DELAY  seconds between the tries of a failed pip install (default 10)
#   TORCH_INDEX_URL  where that torch comes from (default: pip's own configuration: plain PyPI,
#                    whose Linux torch is a CUDA build of a few GB). PyTorch's CPU wheels:
#                    TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
#                    a CUDA build: https://download.pytorch.org/whl/cuXXX (see pytorch.org/get-started)
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
TORCH_SPEC=${TORCH_SPEC-torch==2.13.0}
TORCH_INDEX_URL=${TORCH_INDEX_URL:-}
STAMP="$VENV/.phenoskel-installed"
# What was installed: a change of pyproject.toml or of the torch asked for installs again.
WANTED="torch: ${TORCH_SPEC:-none} from ${TORCH_INDEX_URL:-the index of the pip configuration}"

# Run a command up to three times: a download cut off mid-way is the usual failure of a fresh set-up.
RETRY_DELAY=${PHENOSKEL_RETRY_DELAY:-10}
with_retries() {
  local attempt
  for attempt in 1 2 3; do
    "$@" && return 0
    [ "$attempt" = 3 ] || { echo "phenoskel setup: '$*' failed, trying again in $RETRY_DELAY s ($attempt/3)" >&2; sleep "$RETRY_DELAY"; }
  done
  return 1
}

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
if [ ! -f "$STAMP" ] || [ pyproject.toml -nt "$STAMP" ] || [ "$(cat "$STAMP")" != "$WANTED" ]; then
  echo "phenoskel setup: installing Python packages into $VENV (first run takes a few minutes)"
  with_retries "$VENV/bin/python" -m pip install -q --upgrade pip
  # Large wheels (torch, Open3D) break off on a flaky connection: resume them rather than fail.
  PIP_FLAGS=""
  case "$("$VENV/bin/python" -m pip install --help 2>/dev/null || true)" in
    *--resume-retries*) PIP_FLAGS="--resume-retries 20" ;;
  esac
  if [ -n "$TORCH_SPEC" ]; then
    # torch first and on its own, so its build (CPU or CUDA) is the one asked for; the torch
    # range of pyproject.toml then adds nothing.
    echo "phenoskel setup: $WANTED (set TORCH_SPEC / TORCH_INDEX_URL to change it, see README)"
    with_retries "$VENV/bin/python" -m pip install -q $PIP_FLAGS "$TORCH_SPEC" ${TORCH_INDEX_URL:+--index-url "$TORCH_INDEX_URL"}
  fi
  with_retries "$VENV/bin/python" -m pip install -q $PIP_FLAGS -e ".[dev]"
  echo "$WANTED" > "$STAMP"
fi
