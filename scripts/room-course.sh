#!/bin/bash
# The README's course-in-a-room table: seeds 1–5 of `earshot course --controller all` in a
# room, one markdown row per controller (ranges over the seeds).
#   scripts/room-course.sh ROOM SCENARIO [COURSE FLAGS…]
#   e.g. scripts/room-course.sh lab ear-fault      scripts/room-course.sh lab plain --signal tone
# EARSHOT=path runs that binary instead of building (scripts/earshot-bin).
set -euo pipefail
cd "$(dirname "$0")/.."
EARSHOT=$(scripts/earshot-bin)
room=${1:?room}
scenario=${2:?scenario}
shift 2
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for seed in 1 2 3 4 5; do
  RUST_LOG=error "$EARSHOT" course --controller all --room "$room" \
    --scenario "$scenario" --seed "$seed" --json "$@" >> "$tmp/rows.jsonl"
done
python3 - "$tmp/rows.jsonl" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
order = ["oracle", "classic", "reactive", "memory", "explore"]
def span(v, fmt):
    lo, hi = fmt.format(min(v)), fmt.format(max(v))
    return lo if lo == hi else f"{lo}–{hi}"
for who in order:
    rs = [r for r in rows if r["controller"] == who]
    if not rs:
        continue
    r0 = rs[0]
    cues = ", ".join(r0.get("cues", [])) or "—"
    after = ""
    if r0.get("formation_after_event") is not None:
        after = ", ".join(f"{r['formation_after_event']:.2f}" for r in rs)
    lost = sum(1 for r in rs if r["lost"])
    print(
        f"| {r0['room']} | {r0['scenario']} | {r0['signal']} | {cues} | {who} "
        f"| {span([r['formation_fraction'] for r in rs], '{:.3f}')} "
        f"| {span([r['mean_distance_m'] for r in rs], '{:.2f}')} "
        f"| {span([r['turn_reversals_per_min'] for r in rs], '{:.1f}')} "
        f"| {span([r['mean_abs_bearing_deg'] for r in rs], '{:.1f}')} "
        f"| {lost}/{len(rs)} | {span([r['wall_ticks'] for r in rs], '{:.0f}')} | {after} |"
    )
PY
