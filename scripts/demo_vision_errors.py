#!/usr/bin/env python3
"""The VPU's errors in the last `scripts/demo` run: its per-frame estimates
(out/demo_vpu.csv, `vpu run --log`) against the simulator's truth at the same
simulation time (out/demo_log.csv, `racecars-sim --log`).

    scripts/demo_vision_errors.py [--vpu FILE] [--truth FILE] [--json]

Frames are matched by capture time to the truth line within 1 ms; only frames
the VPU reported as tracking are scored, after the first 10 (the filter's
velocities start from zero). Prints RMS, mean and max of the position (m),
heading (deg), body-frame v_x and v_y (m/s) and yaw rate (rad/s) errors.
"""
import argparse
import csv
import json
import math
import sys


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vpu", default="out/demo_vpu.csv")
    ap.add_argument("--truth", default="out/demo_log.csv")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    try:
        truth = {}
        with open(a.truth) as f:
            for r in csv.DictReader(f):
                truth[round(float(r["t_s"]) * 1000)] = r
        errors = {k: [] for k in ("position_m", "heading_deg", "vx_mps", "vy_mps", "yaw_rate_radps")}
        with open(a.vpu) as f:
            for r in csv.DictReader(f):
                tr = truth.get(round(float(r["capture_s"]) * 1000))
                if tr is None or r["status"] != "tracking" or int(r["seq"]) <= 10:
                    continue
                errors["position_m"].append(
                    math.hypot(float(r["x"]) - float(tr["x_m"]), float(r["y"]) - float(tr["y_m"])))
                d = float(r["yaw"]) - float(tr["yaw_rad"])
                errors["heading_deg"].append(math.degrees(math.atan2(math.sin(d), math.cos(d))))
                errors["vx_mps"].append(float(r["vx"]) - float(tr["vx_mps"]))
                errors["vy_mps"].append(float(r["vy"]) - float(tr["vy_mps"]))
                errors["yaw_rate_radps"].append(float(r["yaw_rate"]) - float(tr["yaw_rate_radps"]))
    except (OSError, KeyError, ValueError) as e:
        sys.exit(f"demo_vision_errors: {e} (run scripts/demo first)")
    n = len(errors["position_m"])
    if n == 0:
        sys.exit("demo_vision_errors: no tracking frame matched a truth line")
    report = {"frames": n}
    for k, v in errors.items():
        report[k] = {
            "rms": math.sqrt(sum(x * x for x in v) / n),
            "mean": sum(v) / n,
            "max": max(abs(x) for x in v),
        }
    if a.json:
        print(json.dumps(report, indent=2))
        return
    print(f"VPU against the simulator's truth, {n} frames")
    print(f"  {'error':<16} {'rms':>10} {'mean':>10} {'max':>10}")
    for k in errors:
        r = report[k]
        print(f"  {k:<16} {r['rms']:>10.4f} {r['mean']:>10.4f} {r['max']:>10.4f}")


if __name__ == "__main__":
    main()
