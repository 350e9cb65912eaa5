#!/usr/bin/env python3
"""Writes the generated test tracks of tests/data/tracks/ (TUM layout: x_m, y_m,
w_tr_right_m, w_tr_left_m; points 2.5 cm apart along the centre line). Run from the repository
root: python3 scripts/gen_tracks.py. The files are committed; this is how they were made.

- hairpins.csv (13.9 m, 0.38 m wide, anticlockwise): a folded paperclip, two left hairpins of
  0.4 m radius and a right hairpin of 0.3 m between them, straights of 1 to 2.5 m, and a wide
  1.1 m turn back to the start.
- sweepers_cw.csv (9.4 m, 0.35 m wide, clockwise): a rounded triangle r = 1.45 (1 + 0.25 cos 3t),
  driven clockwise: long sweepers that tighten to about 0.6 m radius and open again.
"""
import math

STEP = 0.025


def turtle(segments):
    """Centre-line points of straights ("S", length) and arcs ("L"/"R", radius, degrees)."""
    x, y, h = 0.0, 0.0, 0.0
    pts = []
    for seg in segments:
        if seg[0] == "S":
            n = max(1, round(seg[1] / STEP))
            for _ in range(n):
                pts.append((x, y))
                x += seg[1] / n * math.cos(h)
                y += seg[1] / n * math.sin(h)
        else:
            r, deg = seg[1], seg[2]
            sign = 1.0 if seg[0] == "L" else -1.0
            ang = math.radians(deg)
            n = max(1, round(r * ang / STEP))
            cx, cy = x - sign * r * math.sin(h), y + sign * r * math.cos(h)
            for i in range(n):
                pts.append((x, y))
                h += sign * ang / n
                x, y = cx + sign * r * math.sin(h), cy - sign * r * math.cos(h)
    closing = math.hypot(x - pts[0][0], y - pts[0][1])
    assert closing < 1e-9, f"the segments do not close: {closing} m"
    return pts


def write(path, pts, w_right, w_left):
    with open(path, "w") as f:
        f.write("# x_m,y_m,w_tr_right_m,w_tr_left_m\n")
        for x, y in pts:
            f.write(f"{x:.6f},{y:.6f},{w_right:.6f},{w_left:.6f}\n")


def main():
    hairpins = turtle([
        ("S", 2.5), ("L", 0.4, 180), ("S", 1.0), ("R", 0.3, 180), ("S", 1.0),
        ("L", 0.4, 180), ("S", 2.5), ("L", 1.1, 180),
    ])
    write("tests/data/tracks/hairpins.csv", hairpins, 0.19, 0.19)
    # The rounded triangle, resampled to even spacing, then reversed (clockwise).
    fine = []
    for i in range(20000):
        t = 2 * math.pi * i / 20000
        r = 1.45 * (1 + 0.25 * math.cos(3 * t))
        fine.append((r * math.cos(t), r * math.sin(t)))
    length = sum(math.dist(fine[i], fine[(i + 1) % len(fine)]) for i in range(len(fine)))
    n = round(length / STEP)
    pts, acc, j = [], 0.0, 0
    target = 0.0
    for i in range(len(fine)):
        a, b = fine[i], fine[(i + 1) % len(fine)]
        d = math.dist(a, b)
        while target <= acc + d and len(pts) < n:
            f = (target - acc) / d
            pts.append((a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])))
            target += length / n
        acc += d
    pts.reverse()
    write("tests/data/tracks/sweepers_cw.csv", pts, 0.175, 0.175)


if __name__ == "__main__":
    main()
