#!/usr/bin/env python3
"""A synthetic recovery study through the service, with the real solver: observations made
by the product itself at known parameters, then a calibration that must find them.

    python3 examples/studies/calibration_synthetic.py [--server URL] [--k 10] [--d 1e-5] [--points 40]
    python3 examples/studies/calibration_synthetic.py --offline   # from the exported files

1. A truth sweep: level 3, `nsch`, 1:1:15, k and D as given, seeds 101-105 (seeds the
   calibration does not use), to 150 s.
2. Its domain counts become observations (each truth seed a vesicle: one observation per
   seed and output time from 5 s), and the median over the truth seeds of the maximum
   speed at 15, 19, 22, 36 and 135 s the target speeds (the seed paper's times).
3. A calibration over k in [1, 424] and D in [1e-6, 1e-4] cm^2/s (both log), 5 seeds per
   point (seeds 1-5), at most --points points (default 40), 4 at once.
4. Exports the calibration (points, objective, region) to
   examples/studies/data/calibration-synthetic/ and prints whether the best point is
   within a factor 1.5 of the truth in both parameters and whether the region holds it.
5. Runs the truth itself with the calibration's seeds (a sweep of its own, not a point)
   and computes its objective here with the service's formula, checked against the
   service's J of the best point: whether a miss is the search's or the objective's.

A server with workers must be running (e.g. `raftsweep-server --db study.db
--local-workers 0` and two `raftsweep-worker --server URL --solver-threads 1`). The script
resumes: it finds its truth sweep and calibration by name. Standard library only.
"""

import argparse
import json
import math
import statistics
import sys
import time
import urllib.request
from pathlib import Path

OUT = Path(__file__).parent / "data" / "calibration-synthetic"
TIMES = [5, 10, 15, 19, 22, 30, 36, 40, 50, 60, 80, 100, 135, 150]
SPEED_TIMES = [15, 19, 22, 36, 135]


def call(base, method, path, body=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(f"{base}/api/v1{path}", data=data, method=method)
    req.add_header("Content-Type", "application/json")
    with urllib.request.urlopen(req) as r:
        return json.loads(r.read() or b"null")


def base_spec():
    return {
        "composition": "1:1:15",
        "eta_lo_pa_s_m": [3e-8],
        "eta_ld_pa_s_m": [3e-9],
        "line_tension_pn": [1.4],
        "level": 3,
        "model": "nsch",
        "solver": {
            "t_final_s": 150,
            "output_times_s": TIMES,
            "min_domain_area_um2": 0.2,
            "threads": 1,
        },
    }


def find(items, name):
    return next((x for x in items if x["name"] == name), None)


def wait(what, probe, every=20):
    while True:
        v = probe()
        if v is not None:
            return v
        print(f"  waiting for {what} ...", file=sys.stderr)
        time.sleep(every)


def held(series, t):
    """A seed's value at t: its last output at or before t (None outside its outputs)."""
    if not series or t > series[-1][0]:
        return None
    v = None
    for ts, x in series:
        if ts <= t:
            v = x
    return v


def fair_crps(xs, y):
    m = len(xs)
    skill = sum(abs(x - y) for x in xs) / m
    if m < 2:
        return skill
    spread = sum(abs(a - b) for i, a in enumerate(xs) for b in xs[i + 1:])
    return skill - spread / (m * (m - 1))


def objective_of(counts, speeds, observations, target_speeds, weight=1.0, without=None):
    """J of the service (docs/calibration.md) from per-seed series {seed: [(t, v)]}."""
    crps = []
    for o in observations:
        xs = [held(v, o["t_s"]) for s, v in counts.items() if s != without]
        xs = [x for x in xs if x is not None]
        if xs:
            crps.append(fair_crps(xs, o["value"]))
    slr = []
    for sp in target_speeds:
        vs = [held(v, sp["t_s"]) for s, v in speeds.items() if s != without]
        vs = [max(x, 1e-12) for x in vs if x is not None]
        if vs:
            slr.append(sum(math.log(x / sp["max_speed_um_s"]) ** 2 for x in vs) / len(vs))
    j = (sum(crps) / len(crps) if crps else 0.0) + weight * (sum(slr) / len(slr) if slr else 0.0)
    return j


def sweep_objective(base, sid, observations, target_speeds):
    counts, speeds = {}, {}
    for r in call(base, "GET", f"/sweeps/{sid}/runs?limit=100")["items"]:
        ts = call(base, "GET", f"/runs/{r['id']}/timeseries")["samples"]
        counts[r["seed"]] = [(x["t_s"], x["domain_count"]) for x in ts]
        speeds[r["seed"]] = [(x["t_s"], x["max_speed_um_s"]) for x in ts]
    j = objective_of(counts, speeds, observations, target_speeds)
    loo = [objective_of(counts, speeds, observations, target_speeds, without=s) for s in counts]
    m = len(loo)
    mean = sum(loo) / m
    se = math.sqrt((m - 1) / m * sum((x - mean) ** 2 for x in loo))
    return j, se


def truth_at_calibration_seeds(base, k, d):
    d_text = f"{d:g}".replace("e-0", "e-")
    name = f"calibration study truth at the calibration seeds (k={k:g}, D={d_text}, seeds 1-5)"
    s = find(call(base, "GET", "/sweeps?limit=200")["items"], name)
    if s is None:
        spec = base_spec()
        spec["name"] = name
        spec["line_tension_scale"] = [k]
        spec["solver"]["diffusivity_cm2_s"] = d
        spec["seeds"] = {"count": 5, "start": 1}
        spec["priority"] = 10
        s = call(base, "POST", "/sweeps", spec)
    sid = s["id"]
    wait("the truth at the calibration seeds",
         lambda: sid if call(base, "GET", f"/sweeps/{sid}")["state"] == "completed" else None)
    return sid


def truth_sweep(base, k, d):
    name = f"calibration study truth k={k:g} D={d:g}"
    sweeps = call(base, "GET", "/sweeps?limit=200")["items"]
    s = find(sweeps, name)
    if s is None:
        spec = base_spec()
        spec["name"] = name
        spec["line_tension_scale"] = [k]
        spec["solver"]["diffusivity_cm2_s"] = d
        spec["seeds"] = {"count": 5, "start": 101}
        s = call(base, "POST", "/sweeps", spec)
        print(f"truth sweep {s['id']} submitted", file=sys.stderr)
    sid = s["id"]
    wait("the truth sweep", lambda: sid if call(base, "GET", f"/sweeps/{sid}")["state"] == "completed" else None)
    return sid


def targets(base, sid):
    runs = call(base, "GET", f"/sweeps/{sid}/runs?limit=100")["items"]
    observations, speeds = [], {t: [] for t in SPEED_TIMES}
    for r in runs:
        ts = call(base, "GET", f"/runs/{r['id']}/timeseries")
        for s in ts["samples"]:
            t = s["t_s"]
            if t >= 5:
                observations.append({"t_s": t, "metric": "domain_count", "value": s["domain_count"], "label": f"seed {r['seed']}"})
            for want in SPEED_TIMES:
                if abs(t - want) < 1e-9:
                    speeds[want].append(s["max_speed_um_s"])
    speeds = [{"t_s": t, "max_speed_um_s": statistics.median(v)} for t, v in speeds.items() if v]
    return observations, speeds


def calibration(base, sid, speeds, k, d, points):
    name = f"calibration study k={k:g} D={d:g}"
    c = find(call(base, "GET", "/calibrations")["calibrations"], name)
    if c is None:
        spec = {
            "name": name,
            "base": base_spec(),
            "free": [
                {"param": "line_tension_scale", "min": 1, "max": 424, "scale": "log"},
                {"param": "diffusivity_cm2_s", "min": 1e-6, "max": 1e-4, "scale": "log"},
            ],
            "seeds_per_point": 5,
            "budget": {"points": points},
            "batch": 4,
            "target": {"sweep_id": sid, "metric": "domain_count", "speeds": speeds},
        }
        c = call(base, "POST", "/calibrations", spec)
        print(f"calibration {c['id']} created", file=sys.stderr)
    cid = c["id"]

    def done():
        v = call(base, "GET", f"/calibrations/{cid}")
        p = v["progress"]
        print(f"  {p['evaluated']} evaluated, {p['pending']} pending of {v['calibration']['budget'].get('points')}", file=sys.stderr)
        return v if v["state"] == "completed" else None

    return wait("the calibration", done, every=60)


def report(view, k, d, check=None):
    truth = [k, d]
    pts = {p["index"]: p for p in view["points"]}
    best = pts[view["best"]]
    region = view["region"]
    factors = [max(b / t, t / b) for b, t in zip(best["x"], truth)]
    inside = all(lo <= t <= hi for lo, hi, t in zip(region["lower"], region["upper"], truth))
    first_close = next(
        (p["index"] for p in view["points"] if p.get("objective") is not None
         and all(max(x / t, t / x) <= 1.5 for x, t in zip(p["x"], truth))),
        None,
    )
    print(f"truth k = {k:g}, D = {d:g} cm^2/s; {len(pts)} points x {view['calibration']['seeds_per_point']} seeds")
    print(f"best point {best['index']}: k = {best['x'][0]:.4g}, D = {best['x'][1]:.4g}; "
          f"J = {best['objective']:.4g} +- {best['std_error']:.2g}; factors {factors[0]:.3g}, {factors[1]:.3g}")
    print(f"region ({len(region['members'])} points): k in [{region['lower'][0]:.4g}, {region['upper'][0]:.4g}], "
          f"D in [{region['lower'][1]:.4g}, {region['upper'][1]:.4g}]; holds the truth: {inside}")
    print(f"within a factor 1.5 in both: {all(f <= 1.5 for f in factors)}; first point within 1.5: {first_close}")
    if check:
        print(f"the truth at the calibration's seeds: J = {check['truth_j']:.4g} +- {check['truth_se']:.2g} "
              f"(the best point recomputed here: {check['best_j']:.4g}, by the service: {best['objective']:.4g})")
    print()
    print("| point | k | D (cm²/s) | J | SE | CRPS | speed term | in region |")
    print("|---|---|---|---|---|---|---|---|")
    for p in view["points"]:
        if p.get("objective") is None:
            print(f"| {p['index']} | {p['x'][0]:.4g} | {p['x'][1]:.3g} | {p['state']} | | | | |")
            continue
        print(f"| {p['index']} | {p['x'][0]:.4g} | {p['x'][1]:.3g} | {p['objective']:.3f} | {p['std_error']:.3f} | "
              f"{p.get('crps', 0):.3f} | {p.get('speed_term', 0):.3f} | {'yes' if p['in_region'] else ''} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--server", default="http://127.0.0.1:8080")
    ap.add_argument("--k", type=float, default=10.0)
    ap.add_argument("--d", type=float, default=1e-5)
    ap.add_argument("--points", type=int, default=40, help="the budget in points")
    ap.add_argument("--offline", action="store_true")
    a = ap.parse_args()
    tag = f"k{a.k:g}-d{a.d:g}"
    path = OUT / f"calibration-{tag}.json"
    if a.offline:
        view = json.loads(path.read_text())
        report(view, a.k, a.d, view.get("truth_check"))
        return
    sid = truth_sweep(a.server, a.k, a.d)
    observations, speeds = targets(a.server, sid)
    if not call(a.server, "GET", f"/sweeps/{sid}/observations")["observations"]:
        req = urllib.request.Request(f"{a.server}/api/v1/sweeps/{sid}/observations",
                                     data=json.dumps(observations).encode(), method="POST")
        req.add_header("Content-Type", "application/json")
        urllib.request.urlopen(req).read()
    view = calibration(a.server, sid, speeds, a.k, a.d, a.points)
    tid = truth_at_calibration_seeds(a.server, a.k, a.d)
    cal_obs = view["calibration"]["observations"]
    truth_j, truth_se = sweep_objective(a.server, tid, cal_obs, speeds)
    best = next(p for p in view["points"] if p["index"] == view["best"])
    best_j, _ = sweep_objective(a.server, best["sweep_id"], cal_obs, speeds)
    view["truth_check"] = {"truth_j": truth_j, "truth_se": truth_se, "best_j": best_j, "sweep_id": tid}
    OUT.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(view, indent=1) + "\n")
    (OUT / f"targets-{tag}.json").write_text(json.dumps({"observations": observations, "speeds": speeds}, indent=1) + "\n")
    report(view, a.k, a.d, view["truth_check"])


if __name__ == "__main__":
    main()
