#!/usr/bin/env bash
# Runs the campaigns of the realistic design point (issue 9; DESIGN.md section 7) and writes what
# docs/realistic-campaign.md shows: the design campaign (seed 4711, what the controller was tuned
# on), the report campaign (seed 20261217, never tuned on) and the velocity-aided campaign (seed
# 20261218, never tuned on) with their summaries and figures under docs/campaign-realistic/.  About
# two and a half minutes on two cores.  A command, not a test.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/bootstrap.sh" >/dev/null
cd "$root"
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
dest=docs/campaign-realistic
mkdir -p "$dest"
for spec in design realistic dvl; do
  .venv/bin/rov-cosim campaign "$spec" --out "$out/$spec" "$@"
  mkdir -p "$dest/$spec"
  cp "$out/$spec"/summary.md "$out/$spec"/summary.json "$out/$spec"/*.png "$dest/$spec/"
done
.venv/bin/python scripts/realistic_doc.py "$dest" docs/realistic-campaign.md
echo "wrote $dest/ and docs/realistic-campaign.md"
