#!/usr/bin/env python3
"""Writes the tracks of tests/data/tracks/limit/ (TUM layout: x_m, y_m, w_tr_right_m,
w_tr_left_m; points 2.5 cm apart along the centre line), the set on which the
minimum-time planner and the min_time preset are checked and which no setting was tuned on.
Run from the repository root: python3 scripts/gen_limit_tracks.py. The files are committed;
this is how they were made. Kinds: a ring, hairpins both ways, sweepers both ways, chicanes,
a track whose width changes along it; widths 0.25 to 0.45 m.
"""
import math

# The turtle of the first set of generated tracks (same folder).
from gen_tracks import STEP, turtle
OUT = "tests/data/tracks/limit/"


def paperclip(a, b, r1, r2):
    """Two left hairpins of radius r1, a right one of r2 between them, straights a and b, and
    the left turn of radius 2 r1 + r2 that closes it (anticlockwise)."""
    return turtle([
        ("S", a), ("L", r1, 180), ("S", b), ("R", r2, 180), ("S", b),
        ("L", r1, 180), ("S", a), ("L", 2 * r1 + r2, 180),
    ])


def polar(r_of_t, samples=20000):
    """A closed curve (r(t) cos t, r(t) sin t), resampled STEP apart (anticlockwise)."""
    fine = []
    for i in range(samples):
        t = 2 * math.pi * i / samples
        r = r_of_t(t)
        fine.append((r * math.cos(t), r * math.sin(t)))
    length = sum(math.dist(fine[i], fine[(i + 1) % len(fine)]) for i in range(len(fine)))
    n = round(length / STEP)
    pts, acc, target = [], 0.0, 0.0
    for i in range(len(fine)):
        a, b = fine[i], fine[(i + 1) % len(fine)]
        d = math.dist(a, b)
        while target <= acc + d and len(pts) < n:
            f = (target - acc) / d
            pts.append((a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])))
            target += length / n
        acc += d
    return pts


def write(name, pts, width, clockwise=False, out=None):
    """`width`: a number, or a function of the fraction of the lap (0..1) for a width that
    changes along the track (split equally left and right)."""
    if clockwise:
        pts = list(reversed(pts))
    with open((out or OUT) + name, "w") as f:
        f.write("# x_m,y_m,w_tr_right_m,w_tr_left_m\n")
        for i, (x, y) in enumerate(pts):
            w = width(i / len(pts)) if callable(width) else width
            f.write(f"{x:.6f},{y:.6f},{w / 2:.6f},{w / 2:.6f}\n")


def main():
    write("ring.csv", polar(lambda t: 1.3), 0.30)
    write("hairpins_ccw.csv", paperclip(2.0, 0.8, 0.3, 0.35), 0.30)
    # The mirror image of a paperclip: clockwise hairpins.
    write("hairpins_cw.csv", [(x, -y) for x, y in paperclip(1.6, 1.2, 0.35, 0.3)], 0.40)
    write("sweepers_ccw.csv", polar(lambda t: 1.5 * (1 + 0.2 * math.cos(4 * t))), 0.40)
    write("sweepers_cw_narrow.csv",
          polar(lambda t: 1.4 * (1 + 0.15 * math.cos(2 * t) + 0.1 * math.sin(5 * t))), 0.25,
          clockwise=True)
    # r = R (1 + a cos 6t) with a k^2 > 1: the curvature changes sign six times a lap.
    write("chicanes.csv", polar(lambda t: 1.6 * (1 + 0.05 * math.cos(6 * t))), 0.35)
    write("varying_width.csv", polar(lambda t: 1.4 * (1 + 0.25 * math.cos(t))),
          lambda f: 0.35 + 0.10 * math.sin(2 * math.pi * 3 * f))
    write("fast_cw.csv", polar(lambda t: 1.7 * (1 + 0.1 * math.cos(3 * t))), 0.45,
          clockwise=True)


def holdout():
    """tests/data/tracks/holdout/: a second set of the same kinds, made after the controller's
    settings were fixed and run once, as they came out."""
    out = "tests/data/tracks/holdout/"
    write("ring_tight.csv", polar(lambda t: 1.0), 0.35, out=out)
    write("hairpins_ccw.csv", paperclip(1.5, 1.0, 0.35, 0.3), 0.35, out=out)
    write("hairpins_cw.csv", [(x, -y) for x, y in paperclip(2.2, 0.6, 0.3, 0.4)], 0.30, out=out)
    write("sweepers_ccw.csv", polar(lambda t: 1.5 * (1 + 0.12 * math.cos(3 * t))), 0.30, out=out)
    write("sweepers_cw_wide.csv", polar(lambda t: 1.3 * (1 + 0.2 * math.cos(2 * t))), 0.45,
          clockwise=True, out=out)
    write("chicanes.csv", polar(lambda t: 1.5 * (1 + 0.04 * math.cos(8 * t))), 0.30, out=out)
    write("varying_width.csv",
          polar(lambda t: 1.5 * (1 + 0.1 * math.cos(2 * t) + 0.05 * math.sin(3 * t))),
          lambda f: 0.35 + 0.10 * math.cos(2 * math.pi * 2 * f), out=out)
    write("mixed_cw.csv",
          polar(lambda t: 1.4 * (1 + 0.18 * math.cos(3 * t) + 0.04 * math.cos(7 * t))), 0.30,
          clockwise=True, out=out)


if __name__ == "__main__":
    main()
    holdout()
