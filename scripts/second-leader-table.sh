#!/bin/bash
# A second leader in the lab: code 5 played at the leader's level (−20 dB at 1 m), walked
# round the lab's middle ((2, 1.5) → (8, 1.5) → (8, 5.5) → (2, 5.5) and back, at 0.6 m/s),
# while the robot listens for its own leader's code 3 — at the other-sounds table's five
# lab poses, the leader at 1.5 and 3 m, every bearing ±15…90° that stands inside the room.
# A row per distance and hearing: min / mean over the bearing-poses of the share of 100 ms
# ticks pointing to the leader's side, beside the band levels of the same sound.
#   scripts/second-leader-table.sh [SECONDS]
# EARSHOT=path runs that binary instead of building (scripts/earshot-bin).
set -euo pipefail
cd "$(dirname "$0")/.."
EARSHOT=$(scripts/earshot-bin)
secs=${1:-4}
cfg=$(mktemp)
trap 'rm -f "$cfg"' EXIT
cat > "$cfg" <<'TOML'
[[world.sources]]
signal = "code:5"
level_db = -20.0
path_m = [[2.0, 1.5], [8.0, 1.5], [8.0, 5.5], [2.0, 5.5]]
speed_m_s = 0.6
TOML
python3 - "$EARSHOT" "$secs" "$cfg" <<'PY'
import json, math, subprocess, sys
earshot, secs, cfg = sys.argv[1:4]
poses = ["5.0,3.5,0", "3.7,3.4,10", "6.4,3.5,180", "5.0,1.3,90", "3.5,5.5,-90"]
print("| distance m | code 3, matched filter: share min / mean | band levels: share min / mean | bearing-poses |")
print("|---|---|---|---|")
for d in (1.5, 3.0):
    code, band = [], []
    for pose in poses:
        rx, ry, h = map(float, pose.split(","))
        for b in range(-90, 91, 15):
            a = math.radians(h + b)
            x, y = rx + d * math.cos(a), ry + d * math.sin(a)
            if abs(b) < 15 or not (0.25 <= x <= 9.75 and 0.25 <= y <= 6.75):
                continue
            out = subprocess.run(
                [earshot, "room", "--config", cfg, "--room", "lab", f"--robot={pose}",
                 "--distance", str(d), "--bearings", f"{b}:{b}:1", "--signal", "code",
                 "--code", "3", "--seconds", secs, "--json"],
                capture_output=True, text=True, check=True, env={"RUST_LOG": "error"})
            row = json.loads(out.stdout.splitlines()[-1])
            code.append(row["right_sign_share"])
            band.append(row["balance_sign_share"])
    print(f"| {d} | {min(code):.2f} / {sum(code) / len(code):.3f} | "
          f"{min(band):.2f} / {sum(band) / len(band):.3f} | {len(code)} |", flush=True)
PY
