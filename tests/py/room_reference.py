"""An independent room for earshot's: pyroomacoustics' image-source method at full order.

Reads one JSON object from the file named by its argument:
  {"size_m": [x, y, z], "rt60_s": T, "height_m": h, "ear_spacing_m": s, "aim_deg": a,
   "alpha_by_surface": [x0, xL, y0, yW, floor, ceiling] (optional: instead of T),
   "alpha_by_octave": [[...], ...], "octave_centres_hz": [...] (optional: each surface's
   absorption at each centre, instead of T),
   "band_hz": [lo, hi], "c_m_s": c, "max_order": n,
   "poses": [{"robot": [x, y, heading_deg], "leader": [x, y]}, ...]}
and writes one JSON object: {"balance_db": [...], "direct_balance_db": [...]}, per pose.

The balance is the one a band meter's median converges to for steady band noise: each ear's
band energy of its impulse response, ∫_band |H(f)|² df, left over right in dB. Walls absorb
uniformly, α from Eyring's formula (the same inversion as earshot's; what is compared is
the field, not the inversion), or each surface as `alpha_by_surface` says. The ears are cardioids (0.5 + 0.5·cos θ in 3-D) aimed at
±aim_deg from the heading, as earshot's.
"""

import json
import math
import sys

import numpy as np
import pyroomacoustics as pra
from pyroomacoustics.directivities import CardioidFamily, DirectionVector


def main():
    with open(sys.argv[1]) as f:
        q = json.load(f)
    fs = 48_000
    x, y, z = q["size_m"]
    vol, surf = x * y * z, 2 * (x * y + x * z + y * z)
    alpha = 1 - math.exp(-0.161 * vol / (surf * q["rt60_s"]))
    # Each surface its own (x = 0, x = L, y = 0, y = W, floor, ceiling), when given.
    by_surface = q.get("alpha_by_surface")
    names = ["west", "east", "south", "north", "floor", "ceiling"]
    # Per octave: each surface's coefficients at "octave_centres_hz", pyroomacoustics'
    # own octave filter bank between them, each band's images and decay its own.
    by_octave = q.get("alpha_by_octave")
    if by_octave:
        centres = q["octave_centres_hz"]
        materials = {
            n: pra.Material(energy_absorption={"coeffs": a, "center_freqs": centres})
            for n, a in zip(names, by_octave)
        }
    elif by_surface:
        materials = {n: pra.Material(energy_absorption=a) for n, a in zip(names, by_surface)}
    else:
        materials = pra.Material(energy_absorption=alpha)
    pra.constants.set("c", float(q["c_m_s"]))
    h, half, aim = q["height_m"], q["ear_spacing_m"] / 2, q["aim_deg"]
    lo, hi = q["band_hz"]
    out = {"balance_db": [], "direct_balance_db": [], "alpha": alpha}
    for pose in q["poses"]:
        rx, ry, heading = pose["robot"]
        lx, ly = pose["leader"]
        yaw = math.radians(heading)
        # REP-103: the left ear at +y in the robot's frame.
        ears = [
            (rx - half * math.sin(yaw), ry + half * math.cos(yaw), heading + aim),
            (rx + half * math.sin(yaw), ry - half * math.cos(yaw), heading - aim),
        ]
        bal = []
        for order in (q["max_order"], 0):
            room = pra.ShoeBox(
                [x, y, z],
                fs=fs,
                materials=materials,
                max_order=order,
                air_absorption=False,
            )
            room.add_source([lx, ly, h])
            for ex, ey, az in ears:
                d = CardioidFamily(
                    orientation=DirectionVector(azimuth=az, colatitude=90, degrees=True),
                    p=0.5,
                )
                room.add_microphone([ex, ey, h], directivity=d)
            room.compute_rir()
            rirs = [np.asarray(room.rir[m][0], dtype=float) for m in range(2)]
            # One transform length for both ears: the sums run over the same bins.
            n = 1 << int(math.ceil(math.log2(max(map(len, rirs)) + 1)))
            f = np.fft.rfftfreq(n, 1 / fs)
            band = (f >= lo) & (f <= hi)
            e = [float(np.sum(np.abs(np.fft.rfft(r, n)[band]) ** 2)) for r in rirs]
            bal.append(10 * math.log10(e[0] / e[1]))
        out["balance_db"].append(bal[0])
        out["direct_balance_db"].append(bal[1])
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
