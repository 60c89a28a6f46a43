#!/usr/bin/env bash
# Builds everything and runs the main job: the paper's Section V scenario, writing results/paper/.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/bootstrap.sh"
cd "$root"
exec .venv/bin/rov-cosim run --out results/paper "$@"
