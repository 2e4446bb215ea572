#!/bin/bash
# The course among other sounds: scripts/room-course.sh in ROOM with a fan (−20 dB at 1 m, at
# (1, 1) m in the room's frame) and a voice walking (1, 6) ↔ (9, 6) m at 1 m/s (−20 dB), and
# the room course's ego-noise (−40 dB at full speed). HEARING `code`: the leader plays code 3
# and the ears listen for it; `baseline`: the leader plays wide-noise, heard by band levels.
#   scripts/other-sounds-course.sh ROOM SCENARIO code|baseline [COURSE FLAGS…]
#   e.g. scripts/other-sounds-course.sh lab ear-fault code
set -euo pipefail
cd "$(dirname "$0")/.."
room=${1:?room}
scenario=${2:?scenario}
hearing=${3:?code or baseline}
shift 3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
case "$hearing" in
  code)
    sed 's/^\[ears\]$/[ears]\nlisten_for = 3/' configs/sim.toml > "$tmp/sounds.toml"
    printf '\n[leader]\nsignal = "code"\ncode = 3\n' >> "$tmp/sounds.toml"
    signal=code ;;
  baseline)
    cp configs/sim.toml "$tmp/sounds.toml"
    signal=wide-noise ;;
  *) echo "hearing: code or baseline, not $hearing" >&2; exit 2 ;;
esac
{ echo; cat scripts/other-sounds.toml; } >> "$tmp/sounds.toml"
scripts/room-course.sh "$room" "$scenario" --signal "$signal" --config "$tmp/sounds.toml" "$@"
