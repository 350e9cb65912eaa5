#!/usr/bin/env python3
"""Generates configs/tracks/default.csv: the project's 1:43 test circuit.

A counter-clockwise paperclip in the spirit of the thesis's RaceCars track
(long straight, double chicane, two U-turns; its coordinates are not given):

  - start/finish on the long bottom straight, driving towards +x;
  - a left U-turn (180 deg) at the right end;
  - the back straight, driving towards -x, with a double chicane: two
    chicanes back to back, the first swinging the line outwards (right, then
    left, then right) and the second inwards (left, right, left): bends of
    32, 63 and 32 degrees that swing the line about 0.22 m to each side, more
    than the 0.38 m corridor lets a car straighten out;
  - a second left U-turn back onto the start straight.

The centre line is built from its curvature as a function of arc length,
piecewise linear: straights (kappa = 0), clothoids (kappa changing linearly)
and arcs. Every curve starts and ends with a clothoid, so the curvature is
continuous and a spline through the points does not ring. Heading is the
exact integral of the curvature; positions are integrated with Simpson's rule
in small steps. The two U-turns are identical and the chicane has no net
heading change or lateral offset, so the loop closes by construction (the
residual is printed and is at round-off level).

Radii: U-turns 0.42 m at the centre line (inner border 0.42 - 0.19 = 0.23 m),
chicane bends 0.45 m (inner border 0.26 m). A 1:43 car with wheelbase 0.06 m
at |delta| <= 0.4 rad turns no tighter than 0.06 / tan(0.4) = 0.142 m; with
half its width (0.025 m) that asks for an inner border radius of 0.167 m: the
tightest here is 0.23 m. Width 0.38 m (0.19 m each side), constant.

Output: TUM racetrack-database CSV (# x_m,y_m,w_tr_right_m,w_tr_left_m),
points every ~2.5 cm of arc length, closed implicitly (the last point is not
a copy of the first), 6 decimals. Python 3.11, standard library only.

    python3 scripts/make_default_track.py [OUTPUT]   (default: configs/tracks/default.csv)
"""

import math
import os
import sys

HALF_WIDTH = 0.19  # m, each side
SPACING = 0.025  # m, target point spacing along the centre line
STEPS_PER_POINT = 200  # Simpson steps between two output points

R_UTURN = 0.42  # m, centre-line radius of the U-turns
CLOTHOID_UTURN = 0.20  # m, length of each U-turn clothoid
R_CHICANE = 0.45  # m, smallest centre-line radius in the chicane
CLOTHOID_CHICANE = 0.12  # m, clothoid at each end of a chicane bend
CHICANE_ANGLE = 0.55  # rad, the outer bends of a chicane; the middle one turns twice this
BACK_STRAIGHT_ENDS = 0.10  # m, straight before and after the double chicane
CHICANE_GAP = 0.05  # m, straight between two bends
CHICANE_MIDDLE = 0.10  # m, straight between the two chicanes
START_OFFSET = 0.60  # m, from the end of the second U-turn to s = 0


def uturn(sign):
    """A 180-degree turn: clothoid in, arc, clothoid out (sign +1 = left)."""
    k = sign / R_UTURN
    heading_clothoids = abs(k) * CLOTHOID_UTURN  # two clothoids, k*a/2 each
    arc = (math.pi - heading_clothoids) / abs(k)
    return [(CLOTHOID_UTURN, 0.0, k), (arc, k, k), (CLOTHOID_UTURN, k, 0.0)]


def bend(sign, angle):
    """A chicane bend turning `angle`: clothoid to 1/R_CHICANE, arc, clothoid."""
    k = sign / R_CHICANE
    arc = (angle - abs(k) * CLOTHOID_CHICANE) / abs(k)
    assert arc >= 0.0
    return [(CLOTHOID_CHICANE, 0.0, k), (arc, k, k), (CLOTHOID_CHICANE, k, 0.0)]


def straight(length):
    return [(length, 0.0, 0.0)]


def chicane(sign):
    """Out and back: bends of a, -2a, a (sign -1: to the right first)."""
    a = CHICANE_ANGLE
    gap = straight(CHICANE_GAP)
    return bend(sign, a) + gap + bend(-sign, 2 * a) + gap + bend(sign, a)


def double_chicane():
    """Outwards (right first, driving -x), then inwards (left first)."""
    return chicane(-1) + straight(CHICANE_MIDDLE) + chicane(+1)


def integrate(pieces, ds_max):
    """Walks the pieces; yields (s, x, y, heading, kappa) every ds <= ds_max.

    Within a piece the curvature is linear, so the heading is an exact
    quadratic; x and y come from Simpson's rule on cos/sin of the heading."""
    s = x = y = th = 0.0
    yield s, x, y, th, pieces[0][1]
    for length, k0, k1 in pieces:
        n = max(1, math.ceil(length / ds_max))
        h = length / n
        dk = (k1 - k0) / length

        def heading(u, th0=th, k0=k0, dk=dk):
            return th0 + k0 * u + 0.5 * dk * u * u

        for i in range(n):
            u0 = i * h
            a, m, b = heading(u0), heading(u0 + 0.5 * h), heading(u0 + h)
            x += h / 6.0 * (math.cos(a) + 4.0 * math.cos(m) + math.cos(b))
            y += h / 6.0 * (math.sin(a) + 4.0 * math.sin(m) + math.sin(b))
            s += h
            yield s, x, y, b, k0 + dk * (u0 + h)
        th = heading(length)


def layout():
    # The back straight's x extent decides the bottom straight's length.
    back = straight(BACK_STRAIGHT_ENDS) + double_chicane() + straight(BACK_STRAIGHT_ENDS)
    *_, (_, x_back, y_back, th_back, _) = integrate(back, 1e-4)
    assert abs(th_back) < 1e-12 and abs(y_back) < 1e-9, (th_back, y_back)
    bottom = x_back  # the same x extent, driven the other way
    assert bottom > START_OFFSET
    return (
        straight(bottom - START_OFFSET)
        + uturn(+1)
        + back
        + uturn(+1)
        + straight(START_OFFSET)
    )


def closed_points(pieces, spacing):
    """Points every ~`spacing` of arc length along a closed loop of pieces.

    Returns (points, fine, step): the points (the last is not a copy of the first), the dense
    integration (step/200) they were picked from, and the spacing used. Each point is the
    dense sample at or before its station, corrected along the heading for the (tiny)
    leftover distance. Asserts that the loop closes in position and heading."""
    length = sum(p[0] for p in pieces)
    n_points = round(length / spacing)
    step = length / n_points
    stations = [i * step for i in range(n_points + 1)]
    fine = list(integrate(pieces, step / STEPS_PER_POINT))
    points = []
    j = 0
    for st in stations[:-1]:
        while j + 1 < len(fine) and fine[j + 1][0] <= st:
            j += 1
        s, x, y, th, _ = fine[j]
        d = st - s
        points.append((x + d * math.cos(th), y + d * math.sin(th)))
    _, x_end, y_end, th_end, _ = fine[-1]
    closure = math.hypot(x_end, y_end)
    assert closure < 1e-9, f"the loop does not close: {closure} m"
    assert abs(th_end - 2.0 * math.pi) < 1e-9, th_end
    return points, fine, step


def write_csv(out, points, half_width):
    """The TUM layout, 6 decimals, constant widths."""
    with open(out, "w", newline="\n") as f:
        f.write("# x_m,y_m,w_tr_right_m,w_tr_left_m\n")
        for x, y in points:
            # round(..) + 0.0 turns -0.0 into 0.0: no "-0.000000" in the file.
            x, y = round(x, 6) + 0.0, round(y, 6) + 0.0
            f.write(f"{x:.6f},{y:.6f},{half_width:.6f},{half_width:.6f}\n")


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.join(
        os.path.dirname(os.path.abspath(__file__)), "..", "configs", "tracks", "default.csv"
    )
    pieces = layout()
    length = sum(p[0] for p in pieces)
    points, fine, step = closed_points(pieces, SPACING)
    n_points = len(points)
    closure = math.hypot(fine[-1][1], fine[-1][2])

    # Report the figures.
    kappa_max = max(abs(f[4]) for f in fine)
    area = 0.5 * sum(
        points[i][0] * points[(i + 1) % n_points][1] - points[(i + 1) % n_points][0] * points[i][1]
        for i in range(n_points)
    )
    xs = [p[0] for p in points]
    ys = [p[1] for p in points]
    write_csv(out, points, HALF_WIDTH)
    print(f"wrote {os.path.normpath(out)}")
    print(f"centre-line length {length:.4f} m, {n_points} points every {step * 100:.3f} cm")
    print(f"start/finish straight {pieces[0][0] + pieces[-1][0]:.3f} m")
    print(f"smallest centre-line radius {1.0 / kappa_max:.3f} m, "
          f"inner border {1.0 / kappa_max - HALF_WIDTH:.3f} m")
    print(f"signed area {area:.4f} m^2 ({'counter-clockwise' if area > 0 else 'clockwise'})")
    print(f"bounding box x {min(xs):.3f}..{max(xs):.3f} m, y {min(ys):.3f}..{max(ys):.3f} m")
    print(f"closure error {closure:.2e} m")


if __name__ == "__main__":
    main()
