#!/usr/bin/env python3
"""Fits the eye-angle conventions of Live Link Face recordings (CSV files the app wrote).

    python3 tests/scripts/llf_angles.py take1.csv take2.csv ...

For each file, and each eye-angle column, the slope of the angle against the horizontal
(EyeLookIn/Out) and vertical (EyeLookUp/Down) look shapes of either eye, with the residual,
and the largest twist left when an eye's angles are read as R_x(pitch) R_y(-yaw) R_z(roll)
and split again as R_y(a) R_x(b) R_z(twist) (0: the eye rotation is torsion-free in that
reading). ferncap's export follows what this prints (core/src/export/livelink.rs).
Standard library only.
"""

import csv
import math
import sys


def fit(xs, ys):
    """Least squares y = k x + c: (k, c, rms residual)."""
    n = len(xs)
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    k = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx > 0 else 0.0
    c = my - k * mx
    r = math.sqrt(sum((y - k * x - c) ** 2 for x, y in zip(xs, ys)) / n)
    return k, c, r


def rot(axis, a):
    c, s = math.cos(a), math.sin(a)
    return {
        "x": [[1, 0, 0], [0, c, -s], [0, s, c]],
        "y": [[c, 0, s], [0, 1, 0], [-s, 0, c]],
        "z": [[c, -s, 0], [s, c, 0], [0, 0, 1]],
    }[axis]


def mul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def twist(yaw, pitch, roll):
    """The z twist of R_x(pitch) R_y(-yaw) R_z(roll) split as R_y(a) R_x(b) R_z(twist)."""
    m = mul(mul(rot("x", pitch), rot("y", -yaw)), rot("z", roll))
    return math.atan2(m[1][0], m[1][1])


def main(paths):
    for path in paths:
        with open(path, newline="", encoding="utf-8-sig") as f:
            rows = [r for r in csv.DictReader(f) if None not in r.values() and "" not in r.values()]
        if not rows:
            print(f"{path}: no rows")
            continue
        col = lambda n: [float(r[n]) for r in rows]
        diff = lambda a, b: [x - y for x, y in zip(col(a), col(b))]
        # toward the side the "Left" shapes name, per eye; up minus down
        horiz = {
            "Left shapes": diff("EyeLookOutLeft", "EyeLookInLeft"),
            "Right shapes": diff("EyeLookInRight", "EyeLookOutRight"),
        }
        vert = {
            "Left shapes": diff("EyeLookUpLeft", "EyeLookDownLeft"),
            "Right shapes": diff("EyeLookUpRight", "EyeLookDownRight"),
        }
        print(f"{path}: {len(rows)} rows")
        for side in ("LeftEye", "RightEye"):
            for angle, shapes in (("Yaw", horiz), ("Pitch", vert)):
                ys = col(side + angle)
                fits = ", ".join(
                    "{}: {:+.3f} rad/unit (resid {:.4f})".format(name, *fit(xs, ys)[::2])
                    for name, xs in shapes.items()
                )
                print(f"  {side}{angle:<5} against {fits}")
            t = max(
                abs(twist(y, p, r))
                for y, p, r in zip(col(side + "Yaw"), col(side + "Pitch"), col(side + "Roll"))
            )
            print(f"  {side} largest twist of R_x(pitch) R_y(-yaw) R_z(roll): {t:.2e} rad")
        head = [max(abs(v) for v in col(n)) for n in ("HeadYaw", "HeadPitch", "HeadRoll")]
        print(f"  largest |HeadYaw|, |HeadPitch|, |HeadRoll|: {head}")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
