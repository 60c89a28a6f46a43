#!/usr/bin/env bash
# Builds everything and runs the whole test suite (the README's test command; .ci/run calls it).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/bootstrap.sh"
cd "$root"
exec .venv/bin/python -m pytest -q -p no:cacheprovider "$@"
