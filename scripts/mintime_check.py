#!/usr/bin/env python3
"""An independent solver for racecars' minimum-time problem: CasADi builds the NLP
from the problem file that `vcu plan --method min-time --problem-out FILE.json` writes, from the
formulation stated in crates/mintime/src/lib.rs and spatial.rs (written again here from those
equations, not from the Rust code), and IPOPT solves it with exact Hessians. Two starts: from
racecars' own optimum (`--nodes FILE.csv`, `vcu plan --nodes-out`: does IPOPT agree that it is
a local optimum of the same problem, and where does it go from there?) and from a naive guess
(the centre line at 1 m/s: an independent search).

Usage: mintime_check.py PROBLEM.json NODES.csv [--json]  (scripts/mintime_check runs it.)
"""
import json
import math
import sys
import time

import casadi as ca


def model(p):
    """Returns f(x, u, kappa) -> (dx/ds [7], dt/ds) as a CasADi Function."""
    m, iz, lf, lr = p["mass_kg"], p["yaw_inertia_kgm2"], p["lf_m"], p["lr_m"]
    cm1, cm2, cr0, cr2 = p["cm1"], p["cm2"], p["cr0"], p["cr2"]
    bf, cf, df = p["front_bcd"]
    br, cr, dr = p["rear_bcd"]
    fxmax = p["longitudinal_peak_n"]
    lo, hi = p["blend_lo_mps"], p["blend_hi_mps"]
    eps, tau = p["rolling_eps_mps"], p["kinematic_tau_s"]
    wheelbase = lf + lr
    x = ca.SX.sym("x", 7)
    u = ca.SX.sym("u", 2)
    kap = ca.SX.sym("kappa")
    n, mu, vx, vy, w, delta, duty = [x[i] for i in range(7)]
    motor = duty * cm1 - duty * vx * cm2
    if fxmax is None:
        drive, grip = motor, 1.0
    else:
        z = motor / fxmax
        root = ca.sqrt(1 + z ** 4)
        drive = fxmax * z / ca.sqrt(root)
        grip = ca.sqrt(1 - z ** 2 / root)
    fx = drive - ca.tanh(vx / eps) * cr0 - vx * ca.fabs(vx) * cr2
    # Slip model (thesis eq 2.38-2.45 as corrected), valid for v_x > 0 (v_x >= v_min here).
    af = delta - ca.atan((w * lf + vy) / vx)
    ar = ca.atan((w * lr - vy) / vx)
    ffy = df * ca.sin(cf * ca.atan(bf * af))
    fry = dr * ca.sin(cr * ca.atan(br * ar)) * grip
    vxd_s = (fx - ffy * ca.sin(delta)) / m + vy * w
    vyd_s = (fry + ffy * ca.cos(delta)) / m - vx * w
    wd_s = (ffy * lf * ca.cos(delta) - fry * lr) / iz
    # No-slip branch and the quintic blend between lo and hi.
    k = ca.tan(delta) / wheelbase
    ax = fx / m
    wstar = vx * k
    wd_k = k * ax + (wstar - w) / tau
    vyd_k = k * ax * lr + (wstar * lr - vy) / tau
    t = (vx - lo) / (hi - lo)
    b = ca.if_else(t <= 0, 0, ca.if_else(t >= 1, 1, t ** 3 * (t * (6 * t - 15) + 10)))
    vxd = ax + (vxd_s - ax) * b
    vyd = vyd_k + (vyd_s - vyd_k) * b
    wd = wd_k + (wd_s - wd_k) * b
    sdot = (vx * ca.cos(mu) - vy * ca.sin(mu)) / (1 - n * kap)
    dx = ca.vertcat(
        (vx * ca.sin(mu) + vy * ca.cos(mu)) / sdot,
        w / sdot - kap,
        vxd / sdot,
        vyd / sdot,
        wd / sdot,
        u[0] / sdot,
        u[1] / sdot,
    )
    return ca.Function("f", [x, u, kap], [dx, 1 / sdot]), (lf, lr)


def step_function(f, h):
    """One RK4 step in s with curvature k0, km, k1: the state after it and its time."""
    x = ca.SX.sym("x", 7)
    u = ca.SX.sym("u", 2)
    k0, km, k1 = ca.SX.sym("k0"), ca.SX.sym("km"), ca.SX.sym("k1")
    d1, t1 = f(x, u, k0)
    d2, t2 = f(x + 0.5 * h * d1, u, km)
    d3, t3 = f(x + 0.5 * h * d2, u, km)
    d4, t4 = f(x + h * d3, u, k1)
    return ca.Function(
        "step",
        [x, u, k0, km, k1],
        [x + h / 6 * (d1 + 2 * d2 + 2 * d3 + d4), h / 6 * (t1 + 2 * t2 + 2 * t3 + t4)],
    )


def read_nodes(path):
    rows, header = [], None
    for line in open(path):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if header is None:
            header = line.split(",")
            continue
        rows.append(dict(zip(header, map(float, line.split(",")))))
    cols = ["n_m", "mu_rad", "vx_mps", "vy_mps", "omega_radps", "delta_rad", "duty",
            "ddelta_radps", "dduty_per_s"]
    return [[r[c] for c in cols] for r in rows]


def solve(p, z0):
    n_int, h = p["intervals"], p["h_m"]
    f, (lf, lr) = model(p)
    step = step_function(f, h)
    ks, km = p["kappa_start"], p["kappa_mid"]
    Z = ca.SX.sym("Z", 9, n_int)
    obj, g, lbg, ubg = 0, [], [], []
    hw, hl = 0.5 * p["body_width_m"], 0.5 * p["body_length_m"]
    afm, arm = p["slip_bounds_rad"]
    r0, r1 = p["upper"][7], p["upper"][8]
    for k in range(n_int):
        kn = (k + 1) % n_int
        xk, uk = Z[0:7, k], Z[7:9, k]
        xn, tk = step(xk, uk, ks[k], km[k], ks[kn])
        obj += tk + p["rate_weight"] * h * ((uk[0] / r0) ** 2 + (uk[1] / r1) ** 2)
        g.append(Z[0:7, kn] - xn)
        lbg += [0] * 7
        ubg += [0] * 7
        nn, mu = xk[0], xk[1]
        wl = p["width_left_m"][k] - p["margin_m"]
        wr = p["width_right_m"][k] - p["margin_m"]
        for a in (hl, -hl):
            lat_l = nn + hw * ca.cos(mu) + a * ca.sin(mu)
            lat_r = nn - hw * ca.cos(mu) + a * ca.sin(mu)
            g += [lat_l, lat_r]
            lbg += [-1e20, -wr]
            ubg += [wl, 1e20]
        vx, vy, w, delta = xk[2], xk[3], xk[4], xk[5]
        af = delta - ca.atan((w * lf + vy) / vx)
        ar = ca.atan((w * lr - vy) / vx)
        g += [af, ar, 1 - nn * ks[k]]
        lbg += [-afm, -arm, p["min_radius_ratio"]]
        ubg += [afm, arm, 1e20]
    lbx = [p["lower"][i] for _ in range(n_int) for i in range(9)]
    ubx = [p["upper"][i] for _ in range(n_int) for i in range(9)]
    nlp = {"x": ca.reshape(Z, -1, 1), "f": obj, "g": ca.vertcat(*g)}
    opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.max_iter": 3000, "ipopt.tol": 1e-9,
            "ipopt.sb": "yes"}
    solver = ca.nlpsol("s", "ipopt", nlp, opts)
    x0 = [v for z in z0 for v in z]
    t0 = time.time()
    r = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    wall = time.time() - t0
    zs = r["x"].full().flatten()
    lap = 0.0
    for k in range(n_int):
        kn = (k + 1) % n_int
        _, tk = step(zs[9 * k:9 * k + 7], zs[9 * k + 7:9 * k + 9], ks[k], km[k], ks[kn])
        lap += float(tk)
    stats = solver.stats()
    viol = float(max(0.0, max(
        max(a - b for a, b in zip(lbg, r["g"].full().flatten())),
        max(b - a for a, b in zip(ubg, r["g"].full().flatten())))))
    return {"status": stats["return_status"], "success": bool(stats["success"]),
            "iterations": int(stats["iter_count"]), "lap_time_s": lap, "wall_s": wall,
            "max_violation": viol}


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    as_json = "--json" in sys.argv
    p = json.load(open(args[0]))
    ours = read_nodes(args[1])
    assert len(ours) == p["intervals"], "the nodes file is not of this problem"
    wheelbase = p["lf_m"] + p["lr_m"]
    naive = []
    for k in range(p["intervals"]):
        kap = p["kappa_start"][k]
        duty = (p["cr0"] + p["cr2"]) / (p["cm1"] - p["cm2"])
        naive.append([0.0, 0.0, 1.0, 0.0, kap, math.atan(wheelbase * kap), duty, 0.0, 0.0])
    out = {"problem": args[0], "intervals": p["intervals"],
           "from_racecars_optimum": solve(p, ours), "from_naive_guess": solve(p, naive)}
    if as_json:
        print(json.dumps(out, indent=1))
        return
    print(f"IPOPT (CasADi {ca.__version__}) on {args[0]}, {p['intervals']} intervals")
    for key in ("from_racecars_optimum", "from_naive_guess"):
        r = out[key]
        print(f"  {key:22s} {r['status']:28s} lap {r['lap_time_s']:.5f} s, {r['iterations']} "
              f"iterations, {r['wall_s']:.1f} s, violation {r['max_violation']:.1e}")


if __name__ == "__main__":
    main()
