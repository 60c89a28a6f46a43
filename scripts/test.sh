#!/usr/bin/env bash
# Builds everything and runs the whole test suite (the README's test command; .ci/run calls it).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/bootstrap.sh"
cd "$root"
# Tools installed into the venv (fmutool, fmpy, the cmake wheel fmpy uses to compile source FMUs).
export PATH="$root/.venv/bin:$PATH"
exec .venv/bin/python -m pytest -q -p no:cacheprovider "$@"
