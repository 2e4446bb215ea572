#!/bin/bash
# The README's room table: for each room (lab, hall) and distance (1.5, 3 m), five robot
# poses (one within 1.5 m of a wall), bearings ±15…90°, the min / mean over them of each
# cue's share of 100 ms ticks that point to the leader's side.
#   scripts/room-table.sh SIGNAL [SECONDS]      e.g. scripts/room-table.sh beacon 10
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/ensure-deps
cargo build --release -q
bin=target/release/earshot
sig=${1:-beacon}
secs=${2:-10}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for room in lab hall; do
  if [ "$room" = lab ]; then
    poses="5.0,3.5,0 3.7,3.4,10 6.4,3.5,180 5.0,1.3,90 3.5,5.5,-90"
  else
    poses="9,6,0 6.2,4.8,25 11.5,7.1,200 9,1.2,90 1.3,6.3,0"
  fi
  for d in 1.5 3; do
    for p in $poses; do
      "$bin" room --room "$room" --robot="$p" --distance "$d" --bearings -90:90:15 \
        --signal "$sig" --seconds "$secs" --json
    done > "$tmp/rows.jsonl"
    python3 - "$tmp/rows.jsonl" "$room" "$d" "$sig" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
rows = [r for r in rows if 15 <= abs(r["bearing_deg"]) <= 90]
cells = []
for k in ["balance", "subband", "itd", "onset_balance", "onset_itd"]:
    v = [r[k + "_sign_share"] for r in rows]
    cells.append(f"{min(v):.2f} / {sum(v) / len(v):.3f}")
print(f"| {sys.argv[2]} | {sys.argv[3]} | {sys.argv[4]} | " + " | ".join(cells) + " |")
PY
  done
done
