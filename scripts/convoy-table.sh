#!/bin/bash
# The convoy's table: `earshot course --convoy N` over seeds 1–5 for each controller, one
# markdown row per controller and link (ranges over the seeds). SOUNDS `plain`: the room as
# it is; `sounds`: the other-sounds course's fan at (1, 1) m and voice walking (1, 6) ↔
# (9, 6) m at 1 m/s, both −20 dB at 1 m, the leader playing code 3.
#   scripts/convoy-table.sh ROOM SOUNDS N [CONTROLLERS…]   (default: oracle classic reactive memory)
#   e.g. scripts/convoy-table.sh hall plain 3      scripts/convoy-table.sh lab sounds 3 reactive
# EARSHOT=path runs that binary instead of building (scripts/earshot-bin); SEEDS="1 2" others.
set -euo pipefail
cd "$(dirname "$0")/.."
EARSHOT=$(scripts/earshot-bin)
room=${1:?room}
sounds=${2:?plain or sounds}
n=${3:?followers}
shift 3
controllers=${*:-oracle classic reactive memory}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
config=()
case "$sounds" in
  plain) ;;
  sounds)
    sed 's/^\[ears\]$/[ears]\nlisten_for = 3/' configs/sim.toml > "$tmp/sounds.toml"
    printf '\n[leader]\nsignal = "code"\ncode = 3\n\n' >> "$tmp/sounds.toml"
    cat scripts/other-sounds.toml >> "$tmp/sounds.toml"
    config=(--config "$tmp/sounds.toml") ;;
  *) echo "sounds: plain or sounds, not $sounds" >&2; exit 2 ;;
esac
for seed in ${SEEDS:-1 2 3 4 5}; do
  for c in $controllers; do
    RUST_LOG=error "$EARSHOT" course --convoy "$n" --controller "$c" --room "$room" \
      --seed "$seed" --json "${config[@]}" >> "$tmp/rows.jsonl"
  done
done
python3 - "$tmp/rows.jsonl" "$sounds" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
def span(v, fmt):
    lo, hi = fmt.format(min(v)), fmt.format(max(v))
    return lo if lo == hi else f"{lo}–{hi}"
for who in dict.fromkeys(r["controller"] for r in rows):
    rs = [r for r in rows if r["controller"] == who]
    for k in range(rs[0]["followers"]):
        ls = [r["links"][k] for r in rs]
        print(f"| {rs[0]['room']} | {sys.argv[2]} | {who} | {k + 1} | "
              f"{span([l['formation_fraction'] for l in ls], '{:.3f}')} | "
              f"{span([l['mean_distance_m'] for l in ls], '{:.2f}')} | "
              f"{sum(l['lost'] for l in ls)}/{len(ls)} | "
              f"{span([l['bump_ticks'] for l in ls], '{}')} | "
              f"{span([r['all_in_formation'] for r in rs], '{:.3f}') if k == 0 else ''} |")
PY
