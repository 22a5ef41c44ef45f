#!/usr/bin/env bash
# Set up mc-harness on a fresh Debian machine, then optionally run something.
#   ./setup.sh          install PoCL, create .venv, install the package
#   ./setup.sh run      ... then run the default validation suites, writing results/report.html
#   ./setup.sh test     ... then run the tests
set -euo pipefail
cd "$(dirname "$0")"

have_pocl() { ls /etc/OpenCL/vendors/*pocl*.icd >/dev/null 2>&1; }
as_root() { if [ "$(id -u)" = 0 ]; then "$@"; elif command -v sudo >/dev/null; then sudo "$@"; else return 1; fi; }

if ! have_pocl && command -v apt-get >/dev/null; then
  # Debian's PoCL measured up to 45 % faster than the PyPI build
  echo "setup: installing PoCL from Debian (pocl-opencl-icd)" >&2
  as_root env DEBIAN_FRONTEND=noninteractive apt-get update -qq || true
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq pocl-opencl-icd ocl-icd-libopencl1 >/dev/null \
    || echo "setup: apt-get could not install PoCL; falling back to PyPI's pocl-binary-distribution" >&2
fi

if [ "${1:-}" = test ] && ! command -v chromium >/dev/null && command -v apt-get >/dev/null; then
  # the report test opens a report in Debian's Chromium (Playwright drives it; its own
  # browser download is never used)
  echo "setup: installing Chromium from Debian for the report test" >&2
  as_root env DEBIAN_FRONTEND=noninteractive apt-get update -qq || true
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null \
    || echo "setup: apt-get could not install chromium; the browser test will be skipped" >&2
fi

if [ "${1:-}" = test ] && command -v apt-get >/dev/null && ! ls /usr/lib/*/libLLVM-19.so* >/dev/null 2>&1; then
  # Mitsuba 3's llvm_ad_rgb variant (the tests' second reference renderer) needs LLVM 19
  echo "setup: installing libllvm19 from Debian for Mitsuba's LLVM variant" >&2
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libllvm19 >/dev/null \
    || echo "setup: apt-get could not install libllvm19; Mitsuba's LLVM test will be skipped" >&2
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  if ! "$PY" -m venv .venv 2>/dev/null; then
    as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-venv >/dev/null
    "$PY" -m venv .venv
  fi
fi
.venv/bin/python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
.venv/bin/python -m pip install -q -e '.[test]'
if ! have_pocl; then
  .venv/bin/python -m pip install -q pocl-binary-distribution
fi

case "${1:-}" in
  run)  shift; exec .venv/bin/python -m harness run integrals walks transport --json results/report.json --html results/report.html "$@" ;;
  test) shift; exec .venv/bin/python -m pytest -q "$@" ;;
  "")   echo "setup: done; try: .venv/bin/python -m harness run integrals walks transport --html results/report.html" >&2 ;;
  *)    echo "setup: unknown command '$1' (use run or test)" >&2; exit 2 ;;
esac
