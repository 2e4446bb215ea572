#!/bin/bash
# The other-sounds table: in each room (lab, hall, office, corridor), five robot poses (one
# within 1.5 m of a wall), the leader at 1.5 and 3 m and every bearing ±15…90° that stands
# inside the room, a fan and a voice elsewhere in the room, each as loud at the robot's ears
# as the leader less the signal-to-interference ratio (0 or −6 dB: each alone, its 1–4 kHz
# band level in the room's total field, the two ears' mean, against the leader's at 0°,
# each measured by `earshot room` with the other silent, as its mean power over 30 s), and
# the robot's own drive at the shipped −40 dB heard as at full speed. A row per room,
# distance, SIR and hearing: min / mean over the poses and bearings of the share of 100 ms ticks whose default cue points to the leader's side —
# the leader playing code 3 and the hearing listening for it, beside the baseline
# (`wide-noise` and the band levels).
#   scripts/other-sounds-table.sh [SECONDS] [code|baseline|both]
# EARSHOT=path runs that binary instead of building (scripts/earshot-bin).
set -euo pipefail
cd "$(dirname "$0")/.."
EARSHOT=$(scripts/earshot-bin)
secs=${1:-3}
which=${2:-both}
silent=$(mktemp)
trap 'rm -f "$silent"' EXIT
printf '[world]\nsource_level_db = -120.0\n' > "$silent"
python3 - "$EARSHOT" "$secs" "$which" "$silent" <<'PY'
import json, math, subprocess, sys
earshot, secs, which, silent = sys.argv[1:5]
# Room size (x, y); robot poses (x, y, heading°); the fan's and the voice's places.
rooms = {
    "lab": ((10, 7), ["5.0,3.5,0", "3.7,3.4,10", "6.4,3.5,180", "5.0,1.3,90", "3.5,5.5,-90"],
            (1.0, 1.0), (9.0, 6.0)),
    "hall": ((18, 12), ["9,6,0", "6.2,4.8,25", "11.5,7.1,200", "9,1.2,90", "1.3,6.3,0"],
             (1.5, 1.5), (16.5, 10.5)),
    "office": ((4.5, 3.6), ["2.25,1.8,0", "1.2,1.8,0", "3.3,1.8,180", "2.25,0.9,90",
                            "1.5,2.7,-45"], (0.5, 0.5), (4.0, 3.1)),
    "corridor": ((24, 2.4), ["3,1.2,0", "8,1.2,0", "12,0.7,0", "16,1.7,180", "20,1.2,180"],
                 (0.5, 1.2), (23.5, 1.2)),
}


def band_db(args):
    """The band's mean power at the ears over one `earshot room` run, dB: in energy, so
    that a voice's pauses do not understate it (the median tick of a second can fall in
    one, and set the voice 10 dB louder than its SIR says)."""
    out = subprocess.run([earshot, "room", "--json", *args], capture_output=True, text=True,
                         check=True, env={"RUST_LOG": "error"})
    row = json.loads(out.stdout.splitlines()[-1])
    return row["band_power_db"]

print("| room | distance m | SIR dB | hearing | right-sign share min / mean | bearing-poses |")
print("|---|---|---|---|---|---|")
for name, ((lx, ly), poses, fan, voice) in rooms.items():
    for d in (1.5, 3.0):
        for sir in (0, -6):
            hearings = [("code 3", ["--signal", "code", "--code", "3"]),
                        ("wide-noise, band levels", ["--signal", "wide-noise"])]
            hearings = {"code": hearings[:1], "baseline": hearings[1:]}.get(which, hearings)
            for hearing, signal in hearings:
                shares = []
                for pose in poses:
                    rx, ry, h = map(float, pose.split(","))
                    # The leader's band level at the ears (dead ahead, alone); each
                    # distractor's, alone at −20 dB at 1 m; its level then puts it SIR dB
                    # under the leader's (over it, SIR < 0).
                    def inside(b):
                        a = math.radians(h + b)
                        x, y = rx + d * math.cos(a), ry + d * math.sin(a)
                        return 0.25 <= x <= lx - 0.25 and 0.25 <= y <= ly - 0.25
                    bearings = [b for b in range(-90, 91, 15) if abs(b) >= 15 and inside(b)]
                    if not bearings:
                        continue
                    # Calibrated where the leader can stand: ahead, else the nearest bearing.
                    at = min((b for b in range(-90, 91, 15) if inside(b)), key=abs)
                    where = ["--room", name, f"--robot={pose}", "--distance", str(d),
                             "--seconds", "30", "--bearings", f"{at}:{at}:1", *signal]
                    lead = band_db(where)
                    srcs = []
                    for (sx, sy), sig in ((fan, "fan"), (voice, "voice")):
                        alone = band_db([*where, "--config", silent,
                                         "--source", f"{sx},{sy},-20,{sig}"])
                        lvl = -20 + lead - sir - alone
                        srcs += ["--source", f"{sx},{sy},{lvl:.2f},{sig}"]
                    for b in bearings:
                        out = subprocess.run(
                            [earshot, "room", "--room", name, f"--robot={pose}",
                             "--distance", str(d), "--bearings", f"{b}:{b}:1",
                             "--seconds", secs, "--ego-noise-db", "-40", "--json",
                             *signal, *srcs],
                            capture_output=True, text=True, check=True,
                            env={"RUST_LOG": "error"})
                        row = json.loads(out.stdout.splitlines()[-1])
                        shares.append(row["right_sign_share"])
                if shares:
                    print(f"| {name} | {d} | {sir} | {hearing} | {min(shares):.2f} / "
                          f"{sum(shares) / len(shares):.3f} | {len(shares)} |", flush=True)
PY
