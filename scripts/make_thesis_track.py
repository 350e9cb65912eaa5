#!/usr/bin/env python3
"""Generates configs/tracks/thesis.csv: a circuit drawn after the thesis's RaceCars track.

The thesis shows its track (Figures 3.3, 4.3, 4.5) but publishes no coordinates: "a double
chicane, two U-turns and a long straight section", about 7.9 m a lap (its constant-speed laps:
15.861 s at 0.5 m/s, 8.038 s at 1.0 m/s). This layout keeps those features and that length and
makes the chicanes count: counter-clockwise,

  - start/finish on the long bottom straight, driving towards +x;
  - a left U-turn (180 deg, 0.34 m centre-line radius) at the right end;
  - the back straight, driving towards -x, with a double chicane: two chicanes back to back,
    the first swinging the line outwards (right, left, right), the second inwards, with bends
    of 0.30 m radius. The centre line moves about 0.26 m to each side, in a lane of 0.30 m:
    a car's centre (half its 0.05 m width and the planner's 1 cm margin from each border) has
    0.23 m of room across, so the racing line must steer through every bend, not straight past;
  - a second left U-turn back onto the start straight.

Width 0.30 m (0.15 m each side). The inner border radius is 0.34 - 0.15 = 0.19 m in the U-turns
and 0.30 - 0.15 = 0.15 m in the chicane bends; the thesis car (wheelbase 0.061 m, |delta| <= 0.35
rad) turns no tighter than 0.061 / tan(0.35) = 0.167 m at its rear axle, which the chicane's
centre line (0.30 m) and its racing line (wider) allow.

Built as make_default_track.py builds default.csv (whose integrator it uses): curvature piecewise
linear in arc length (clothoids, arcs, straights), so the curvature is continuous; the loop closes
by construction. Output: TUM racetrack-database CSV, points every ~2.5 cm, 6 decimals. Python 3.11,
standard library only; rerun it to reproduce the file byte for byte.

    python3 scripts/make_thesis_track.py [OUTPUT]   (default: configs/tracks/thesis.csv)
"""

import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from make_default_track import closed_points, integrate, write_csv  # noqa: E402

HALF_WIDTH = 0.15  # m, each side
SPACING = 0.025  # m, target point spacing along the centre line

R_UTURN = 0.34  # m, centre-line radius of the U-turns
CLOTHOID_UTURN = 0.16  # m
R_CHICANE = 0.30  # m, centre-line radius of the chicane bends
CLOTHOID_CHICANE = 0.10  # m
CHICANE_ANGLE = 0.75  # rad, the outer bends of a chicane; the middle one turns twice this
CHICANE_GAP = 0.04  # m, straight between two bends
CHICANE_MIDDLE = 0.08  # m, straight between the two chicanes
BACK_STRAIGHT_ENDS = 0.12  # m, straight before and after the double chicane
START_OFFSET = 0.50  # m, from the end of the second U-turn to s = 0


def arc_turn(sign, radius, clothoid, angle):
    """Clothoid in, arc, clothoid out: turns `angle` (sign +1 = left)."""
    k = sign / radius
    arc = (angle - abs(k) * clothoid) / abs(k)
    assert arc >= 0.0
    return [(clothoid, 0.0, k), (arc, k, k), (clothoid, k, 0.0)]


def straight(length):
    return [(length, 0.0, 0.0)]


def chicane(sign):
    a = CHICANE_ANGLE
    gap = straight(CHICANE_GAP)
    return (
        arc_turn(sign, R_CHICANE, CLOTHOID_CHICANE, a)
        + gap
        + arc_turn(-sign, R_CHICANE, CLOTHOID_CHICANE, 2 * a)
        + gap
        + arc_turn(sign, R_CHICANE, CLOTHOID_CHICANE, a)
    )


def layout():
    back = (
        straight(BACK_STRAIGHT_ENDS)
        + chicane(-1)
        + straight(CHICANE_MIDDLE)
        + chicane(+1)
        + straight(BACK_STRAIGHT_ENDS)
    )
    fine = list(integrate(back, 1e-4))
    _, x_back, y_back, th_back, _ = fine[-1]
    assert abs(th_back) < 1e-12 and abs(y_back) < 1e-9, (th_back, y_back)
    swing = max(abs(f[2]) for f in fine)
    uturn = arc_turn(+1, R_UTURN, CLOTHOID_UTURN, math.pi)
    assert x_back > START_OFFSET
    pieces = straight(x_back - START_OFFSET) + uturn + back + uturn + straight(START_OFFSET)
    return pieces, swing


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.join(
        os.path.dirname(os.path.abspath(__file__)), "..", "configs", "tracks", "thesis.csv"
    )
    pieces, swing = layout()
    length = sum(p[0] for p in pieces)
    points, fine, step = closed_points(pieces, SPACING)
    n_points = len(points)
    closure = math.hypot(fine[-1][1], fine[-1][2])
    kappa_max = max(abs(f[4]) for f in fine)
    xs = [p[0] for p in points]
    ys = [p[1] for p in points]
    write_csv(out, points, HALF_WIDTH)
    print(f"wrote {os.path.normpath(out)}")
    print(f"centre-line length {length:.4f} m, {n_points} points every {step * 100:.3f} cm")
    print(f"chicane swing of the centre line {swing:.3f} m each way")
    print(f"smallest centre-line radius {1.0 / kappa_max:.3f} m, "
          f"inner border {1.0 / kappa_max - HALF_WIDTH:.3f} m")
    print(f"bounding box x {min(xs):.3f}..{max(xs):.3f} m, y {min(ys):.3f}..{max(ys):.3f} m")
    print(f"closure error {closure:.2e} m")


if __name__ == "__main__":
    main()
