#!/usr/bin/env bash
# Issue 15's parity check: the in-process experiments' results with fixed seeds, written to
# OUT (default out/layout_parity/<git revision>), fields that name time or place removed.
# Run on two revisions and `diff -r` the folders.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
rev="$(git rev-parse --short HEAD)"
out="${1:-out/layout_parity/$rev}"
mkdir -p "$out"
strip='del d["provenance"]; d.pop("wall_s", None)'
./bihap policy track --tests 2 --steps 120 --seed 2000000 --json > "$out/policy_tracking.json"
./bihap experiment device-torque --in-process --quick --seed 0 --json --quiet --allow-dirty --out "$out/raw" \
  | python3 -c "import json,sys; d=json.load(sys.stdin); $strip; json.dump(d, sys.stdout, indent=1, sort_keys=True)" \
  > "$out/device_torque.json"
./bihap experiment game --in-process --quick --seed 0 --json --quiet --allow-dirty --out "$out/raw" \
  | python3 -c "import json,sys; d=json.load(sys.stdin); $strip; json.dump(d, sys.stdout, indent=1, sort_keys=True)" \
  > "$out/game.json"
rm -rf "$out/raw"
echo "layout parity results in $out"
