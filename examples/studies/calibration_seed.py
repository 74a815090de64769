#!/usr/bin/env python3
"""The seed paper's problem, calibrated through the service: which line-tension scale k
and diffusivity D make this model's maximum speeds the published ones?

    python3 examples/studies/calibration_seed.py [--server URL] [--points 16] [--seeds 4]
    python3 examples/studies/calibration_seed.py --offline   # from the exported files

1. One calibration per composition (1:2:25 and 1:1:15): level 3, `nsch`, the preset's
   Table 1 midpoint viscosities and line tension, to 150 s; free k in [1, 424] and
   D in [1e-6, 1e-4] cm^2/s (both log); the target is the paper's five maximum speeds of
   that composition (each from one published run), nothing else (J is the speed term
   alone: the seeds' mean (ln v/v_obs)^2 over the five times); --seeds seeds per point
   (seeds 1 to --seeds), --points points, 4 at once.
2. Exports both calibrations to examples/studies/data/calibration-seed/ and prints each
   one's best point, its confidence region, and the points the two regions share (the
   parameters consistent with both compositions' speeds).
3. At the chosen point (the point evaluated for both compositions inside both regions,
   with the lowest summed rank of its J in the two calibrations; or --k/--d), one sweep per composition with
   `nsch` and `ch` x 10 seeds (seeds 1-10; the point's own runs are served from stored
   results), and the service's summary contrasts over the microscopy window [40, 135] s
   with a margin of 0.5 domains: the flow's effect in each composition (paired) and the
   ordering of the compositions under each model; the counts before 40 s; the speeds at
   the published times against the published ones.
4. With --joint: the same question as one search, examples/calibrations/
   seed-speeds-both-compositions-level3.json (every point one sweep per composition, all
   ten speeds in one objective), exported to calibration-both.json, with its best point's
   median speeds per composition and where the per-composition optima of step 1 fall in
   its region.
5. With --ordering: the same search with the paper's ordering added to the target,
   examples/calibrations/seed-speeds-and-ordering-level3.json (1:1:15 below 1:2:25 in
   the window-averaged count over [40, 135] s, scored by the discordance of the two
   compositions' seeds), exported to calibration-ordering.json, reported the same way
   with each point's speed and ordering terms. With --check-best, step 3's check at
   that calibration's best point (check-ordering-best.json).
6. With --crps: step 5's 16 points given as the `start` of a calibration whose speeds are
   scored by the fair CRPS of ln v (`speed_score: crps_log`),
   examples/calibrations/seed-speeds-and-ordering-level3-crps-log.json; on the database
   of step 5 every run is served from the stored ones, so it costs nothing to compute.
   Exported to calibration-ordering-crps-log.json and compared point by point with
   step 5.

A server with workers must be running (e.g. `raftsweep-server --db seed.db
--local-workers 2`). The script resumes: it finds its calibrations by name. Standard
library only.
"""

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

from calibration_synthetic import call, find, wait
from window_tests import MARGIN, WINDOW, held_average, line, service_row, summary_contrast, two_sample

OUT = Path(__file__).parent / "data" / "calibration-seed"
# The paper's maximum speeds (µm/s) at its figure times, one run per composition.
SPEEDS = {
    "1:2:25": [(15, 0.0237), (19, 0.0118), (22, 0.0070), (36, 0.0034), (135, 0.0013)],
    "1:1:15": [(55, 0.02434), (62, 0.0075), (65, 0.0114), (77, 0.0030), (128, 0.0015)],
}
TIMES = [5, 10, 15, 19, 22, 30, 36, 40, 50, 55, 60, 62, 65, 70, 77, 80, 90, 100, 110, 120,
         128, 135, 150]
FREE = [
    {"param": "line_tension_scale", "min": 1, "max": 424, "scale": "log"},
    {"param": "diffusivity_cm2_s", "min": 1e-6, "max": 1e-4, "scale": "log"},
]


def base_spec(composition):
    return {
        "composition": composition,
        "level": 3,
        "model": "nsch",
        "solver": {
            "t_final_s": 150,
            "output_times_s": TIMES,
            "min_domain_area_um2": 0.2,
            "threads": 1,
        },
    }


def name_of(composition):
    return f"seed paper speeds, {composition}"


def calibrate(server, composition, points, seeds):
    name = name_of(composition)
    c = find(call(server, "GET", "/calibrations")["calibrations"], name)
    if c is None:
        spec = {
            "name": name,
            "base": base_spec(composition),
            "free": FREE,
            "seeds_per_point": seeds,
            "budget": {"points": points},
            "batch": 4,
            "target": {"speeds": [{"t_s": t, "max_speed_um_s": v} for t, v in SPEEDS[composition]]},
        }
        c = call(server, "POST", "/calibrations", spec)
        print(f"calibration {c['id']} ({composition}) created", file=sys.stderr)
    return c["id"]


def finished(server, cid):
    v = call(server, "GET", f"/calibrations/{cid}")
    p = v["progress"]
    print(f"  calibration {cid}: {p['evaluated']} evaluated, {p['pending']} pending of "
          f"{v['calibration']['budget'].get('points')}", file=sys.stderr)
    return v if v["state"] == "completed" else None


def inside(x, region):
    return all(lo <= v <= hi for v, lo, hi in zip(x, region["lower"], region["upper"]))


def report(views):
    for comp, v in views.items():
        pts = {p["index"]: p for p in v["points"]}
        best = pts[v["best"]]
        r = v["region"]
        print(f"{comp}: {len(pts)} points x {v['calibration']['seeds_per_point']} seeds; best point "
              f"{best['index']}: k = {best['x'][0]:.4g}, D = {best['x'][1]:.3g} cm^2/s, "
              f"J = {best['objective']:.3f} +- {best['std_error']:.2g}")
        print(f"  region ({len(r['members'])} points): k in [{r['lower'][0]:.4g}, {r['upper'][0]:.4g}], "
              f"D in [{r['lower'][1]:.3g}, {r['upper'][1]:.3g}]")
    a, b = views["1:2:25"], views["1:1:15"]
    both = [p for p in a["points"] + b["points"]
            if p.get("objective") is not None and inside(p["x"], a["region"]) and inside(p["x"], b["region"])]
    lo = [max(x, y) for x, y in zip(a["region"]["lower"], b["region"]["lower"])]
    hi = [min(x, y) for x, y in zip(a["region"]["upper"], b["region"]["upper"])]
    overlap = all(l <= h for l, h in zip(lo, hi))
    print(f"the regions' boxes overlap: {overlap}" + (
        f" (k in [{lo[0]:.4g}, {hi[0]:.4g}], D in [{lo[1]:.3g}, {hi[1]:.3g}]); "
        f"{len(both)} evaluated points lie in both" if overlap else ""))
    print()
    for comp, v in views.items():
        print(f"**{comp}**\n")
        print("| point | k | D (cm²/s) | J | SE | in region |")
        print("|---|---|---|---|---|---|")
        for p in v["points"]:
            if p.get("objective") is None:
                print(f"| {p['index']} | {p['x'][0]:.4g} | {p['x'][1]:.3g} | {p['state']} | | |")
            else:
                print(f"| {p['index']} | {p['x'][0]:.4g} | {p['x'][1]:.3g} | {p['objective']:.3f} | "
                      f"{p['std_error']:.3f} | {'yes' if p['in_region'] else ''} |")
        print()


def check_sweep(server, composition, k, d):
    name = f"seed paper check, {composition}, k={k:.4g}, D={d:.3g}"
    s = find(call(server, "GET", "/sweeps?limit=200")["items"], name)
    if s is None:
        spec = base_spec(composition)
        spec.update(name=name, model=["nsch", "ch"], line_tension_scale=[k],
                    seeds={"count": 10, "start": 1}, priority=10)
        spec["solver"]["diffusivity_cm2_s"] = d
        s = call(server, "POST", "/sweeps", spec)
        print(f"check sweep {s['id']} ({composition}) submitted", file=sys.stderr)
    sid = s["id"]
    wait(f"the {composition} check",
         lambda: sid if call(server, "GET", f"/sweeps/{sid}")["state"] == "completed" else None)
    return sid


def cells_by_model(server, sid):
    return {c["model"]: c["cell_id"] for c in call(server, "GET", f"/sweeps/{sid}/cells")["cells"]}


def series(server, sid, *metrics):
    """{metric: {model: {seed: [(t_s, value)]}}} of a sweep's runs, each run's samples
    fetched once for all the metrics."""
    out = {m: {} for m in metrics}
    for r in call(server, "GET", f"/sweeps/{sid}/runs?limit=100")["items"]:
        ts = call(server, "GET", f"/runs/{r['id']}/timeseries")["samples"]
        for m in metrics:
            out[m].setdefault(r["model"], {})[r["seed"]] = [(x["t_s"], x[m]) for x in ts]
    return out


def check(server, k, d):
    sids = {c: check_sweep(server, c, k, d) for c in SPEEDS}
    cells = {c: cells_by_model(server, sid) for c, sid in sids.items()}
    out = {"k": k, "d": d, "sweeps": sids, "window_s": WINDOW, "margin": MARGIN, "summaries": {}}
    for c, sid in sids.items():
        out["summaries"][f"{c}: nsch - ch"] = summary_contrast(server, sid, cells[c]["nsch"], cells[c]["ch"])
    for m in ["nsch", "ch"]:
        out["summaries"][f"{m}: 1:1:15 - 1:2:25"] = summary_contrast(
            server, sids["1:1:15"], cells["1:1:15"][m], cells["1:2:25"][m], b_sweep=sids["1:2:25"])
    out["early_counts"], out["speeds"] = {}, {}
    for c, sid in sids.items():
        both = series(server, sid, "domain_count", "max_speed_um_s")
        counts, speeds = both["domain_count"]["nsch"], both["max_speed_um_s"]["nsch"]
        out["early_counts"][c] = {str(t): sorted(v for s in counts.values() for (tt, v) in s if tt == t)
                                  for t in [5, 10, 15, 19, 22, 30, 36]}
        out["speeds"][c] = [{"t_s": t, "published": v,
                             "seeds": sorted(x for s in speeds.values() for (tt, x) in s if tt == t)}
                            for t, v in SPEEDS[c]]
    return out


def check_report(c):
    print(f"\nAt k = {c['k']:.4g}, D = {c['d']:.3g} cm^2/s (level 3, 10 seeds per cell), each seed's "
          f"domain count averaged over [{c['window_s'][0]}, {c['window_s'][1]}] s, margin +-{c['margin']}:\n")
    print("| question | n | difference | 95 % CI | permutation p (patterns) | p TOST | equivalent |")
    print("|---|---|---|---|---|---|---|")
    for q, s in c["summaries"].items():
        print(line(q, service_row(s)))
    print()
    for comp, e in c["early_counts"].items():
        print(f"{comp} domain counts before 40 s (nsch, per seed): " +
              "; ".join(f"{t} s: {min(v):g}-{max(v):g}" for t, v in e.items() if v))
    for comp, sp in c["speeds"].items():
        print(f"{comp} max speed (um/s): " + "; ".join(
            f"{x['t_s']} s: {statistics.median(x['seeds']):.2g} (published {x['published']:g})"
            for x in sp if x["seeds"]))


SPECS = Path(__file__).parent.parent / "calibrations"
# Step 4 and step 5: the spec and the exported file.
JOINT = {"joint": ("seed-speeds-both-compositions-level3.json", "calibration-both.json"),
         "ordering": ("seed-speeds-and-ordering-level3.json", "calibration-ordering.json"),
         "crps": ("seed-speeds-and-ordering-level3-crps-log.json", "calibration-ordering-crps-log.json")}


def joint(server, which, now=False):
    """Step 4 or 5: creates or finds the calibration, waits for it (with `now`, takes it
    as it stands: its pending points stay pending in the export), and adds the best
    point's speeds and every evaluated point's window averages."""
    spec = json.loads((SPECS / JOINT[which][0]).read_text())
    c = find(call(server, "GET", "/calibrations")["calibrations"], spec["name"])
    if c is None:
        c = call(server, "POST", "/calibrations", spec)
        print(f"calibration {c['id']} ({spec['name']}) created", file=sys.stderr)
    if now:
        v = call(server, "GET", f"/calibrations/{c['id']}")
    else:
        v = wait(f"the {which} calibration", lambda: finished(server, c["id"]), every=60)
    comps = v["calibration"]["compositions"]
    v["best_speeds"], v["window_averages"] = {}, {}
    # Each evaluated point's window-averaged domain count per composition and seed (the
    # summary an ordering compares), for the report's contrasts; the best point's speeds
    # from the same fetch.
    for p in v["points"]:
        if p.get("objective") is None:
            continue
        averages = v["window_averages"][str(p["index"])] = {}
        for comp, sid in zip(comps, p["sweep_ids"]):
            both = series(server, sid, "domain_count", "max_speed_um_s")
            averages[comp] = [held_average(s, *WINDOW)
                              for _, s in sorted(both["domain_count"]["nsch"].items())]
            if p["index"] == v["best"]:
                speeds = both["max_speed_um_s"]["nsch"]
                v["best_speeds"][comp] = [
                    {"t_s": t, "published": x,
                     "seeds": sorted(y for s in speeds.values() for (tt, y) in s if tt == t)}
                    for t, x in SPEEDS[comp]]
    return v


def ordering_report(v):
    """The compositions' window-averaged counts at every point, and the exact two-sample
    test at the best point and at the point whose ordering term is lowest."""
    w = v.get("window_averages")
    if not w:
        return
    lo, hi = "1:1:15", "1:2:25"
    diffs = {int(i): statistics.fmean(a[lo]) - statistics.fmean(a[hi]) for i, a in w.items()}
    below = sum(d < 0 for d in diffs.values())
    print(f"\n{lo} - {hi}, window-averaged domain count over [{WINDOW[0]:g}, {WINDOW[1]:g}] s "
          f"(nsch, mean of seeds): below 0 (the published order) at {below} of {len(diffs)} "
          f"points; range {min(diffs.values()):+.2f} to {max(diffs.values()):+.2f}")
    pts = {p["index"]: p for p in v["points"]}
    scored = [p for p in pts.values() if p.get("ordering_term") is not None]
    picks = [("best point", v["best"])]
    if scored:
        picks.append(("lowest ordering term", min(scored, key=lambda p: p["ordering_term"])["index"]))
    print("\n| question | n | difference | 95 % CI | permutation p (patterns) | p TOST | equivalent at ±0.5 |")
    print("|---|---|---|---|---|---|---|")
    for what, i in picks:
        a = w.get(str(i))
        if a:
            print(line(f"{what} {i}: {lo} - {hi}", two_sample(a[lo], a[hi])))


def joint_report(v, views):
    pts = {p["index"]: p for p in v["points"]}
    best = pts[v["best"]]
    r = v["region"]
    cal = v["calibration"]
    # The speed term alone gives the typical factor (J also holds the ordering term): a
    # mean squared log ratio s is a factor e^√s, a CRPS of ln v (linear in it) e^s.
    speed = best["speed_term"] if best.get("speed_term") is not None else best["objective"]
    factor = (math.exp(speed) if cal.get("speed_score") == "crps_log"
              else math.exp(math.sqrt(speed)))
    print(f"\n{cal['name']}: one search, {len(pts)} points x {cal['seeds_per_point']} seeds "
          f"x {len(cal['compositions'])} compositions; best point {best['index']}: "
          f"k = {best['x'][0]:.4g}, D = {best['x'][1]:.3g} cm^2/s, "
          f"J = {best['objective']:.3f} +- {best['std_error']:.2g} (typical speed factor "
          f"{factor:.2g})")
    print(f"  region ({len(r['members'])} points): k in [{r['lower'][0]:.4g}, {r['upper'][0]:.4g}], "
          f"D in [{r['lower'][1]:.3g}, {r['upper'][1]:.3g}]")
    for comp, pv in views.items():
        b = next(p for p in pv["points"] if p["index"] == pv["best"])
        print(f"  the {comp} calibration's best, k = {b['x'][0]:.4g}, D = {b['x'][1]:.3g}: "
              f"{'inside' if inside(b['x'], r) else 'outside'} the joint region's box")
    for comp, sp in v.get("best_speeds", {}).items():
        print(f"  {comp} max speed at the best point (median of seeds, um/s): " + "; ".join(
            f"{x['t_s']} s: {statistics.median(x['seeds']):.2g} (published {x['published']:g})"
            for x in sp if x["seeds"]))
    order = any(p.get("ordering_term") is not None for p in v["points"])
    extra = " speed term | ordering term |" if order else ""
    print(f"\n| point | k | D (cm²/s) | J | SE |{extra} in region |")
    print("|---|---|---|---|---|" + ("---|---|" if order else "") + "---|")
    for p in v["points"]:
        terms = (f" {p['speed_term']:.3f} | {p['ordering_term']:.3f} |"
                 if order and p.get("ordering_term") is not None else " | |" if order else "")
        if p.get("objective") is None:
            print(f"| {p['index']} | {p['x'][0]:.4g} | {p['x'][1]:.3g} | {p['state']} | |{terms} |")
        else:
            print(f"| {p['index']} | {p['x'][0]:.4g} | {p['x'][1]:.3g} | {p['objective']:.3f} | "
                  f"{p['std_error']:.3f} |{terms} {'yes' if p['in_region'] else ''} |")
    ordering_report(v)


def rescore_report(crps, squared):
    """Step 6 against step 5: the same points and runs, the speeds scored two ways."""
    by_x = {tuple(p["x"]): p for p in squared["points"]}
    print("\nThe same 16 points and runs, the speeds scored by the squared log ratio (step 5) "
          "and by the fair CRPS of ln v (step 6):\n")
    print("| point | k | D (cm²/s) | J ± SE, squared log | speed term | J ± SE, CRPS of ln v "
          "| speed term | ordering term | in region (squared / CRPS) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for p in sorted(crps["points"], key=lambda p: p["index"]):
        q = by_x.get(tuple(p["x"]))
        if q is None or p.get("objective") is None or q.get("objective") is None:
            continue
        print(f"| {p['index']} | {p['x'][0]:.3g} | {p['x'][1]:.2g} | {q['objective']:.2f} ± "
              f"{q['std_error']:.2f} | {q['speed_term']:.2f} | {p['objective']:.2f} ± "
              f"{p['std_error']:.2f} | {p['speed_term']:.2f} | {p['ordering_term']:.2f} | "
              f"{'yes' if q['in_region'] else '–'} / {'yes' if p['in_region'] else '–'} |")
    for name, v in [("squared log", squared), ("CRPS of ln v", crps)]:
        r = v["region"]
        print(f"  {name}: best point {v['best']}, region {len(r['members'])} points, "
              f"k in [{r['lower'][0]:.3g}, {r['upper'][0]:.3g}], D in [{r['lower'][1]:.2g}, {r['upper'][1]:.2g}]")


def chosen(views):
    """The point evaluated for both compositions (the calibrations share their seeded
    start) inside both regions, with the lowest summed rank of its J in each."""
    ranks = []
    for v in views.values():
        ok = sorted((p for p in v["points"] if p.get("objective") is not None), key=lambda p: p["objective"])
        ranks.append({tuple(p["x"]): r for r, p in enumerate(ok)})
    both = [x for x in ranks[0] if x in ranks[1]
            and all(inside(list(x), v["region"]) for v in views.values())]
    return list(min(both, key=lambda x: ranks[0][x] + ranks[1][x])) if both else None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--server", default="http://127.0.0.1:8080")
    ap.add_argument("--points", type=int, default=16, help="the budget in points, per composition")
    ap.add_argument("--seeds", type=int, default=4, help="seeds per point")
    ap.add_argument("--offline", action="store_true")
    ap.add_argument("--k", type=float, help="the check's k (default: chosen from the regions)")
    ap.add_argument("--d", type=float, help="the check's D in cm^2/s")
    ap.add_argument("--joint", action="store_true",
                    help="only step 4: both compositions in one calibration")
    ap.add_argument("--ordering", action="store_true",
                    help="only step 5: both compositions, speeds and the ordering")
    ap.add_argument("--crps", action="store_true",
                    help="only step 6: step 5's points again, the speeds scored by the CRPS of ln v")
    ap.add_argument("--check-best", action="store_true",
                    help="with --joint or --ordering: step 3's check at that calibration's best point, "
                         "exported to check-<step>-best.json")
    ap.add_argument("--now", action="store_true",
                    help="with --joint or --ordering: export the calibration as it stands, without waiting")
    a = ap.parse_args()
    files = {c: OUT / f"calibration-{c.replace(':', '-')}.json" for c in SPEEDS}
    check_file = OUT / "check.json"
    joint_files = {w: OUT / f for w, (_, f) in JOINT.items()}
    if a.offline:
        views = {c: json.loads(f.read_text()) for c, f in files.items()}
        report(views)
        if check_file.exists():
            check_report(json.loads(check_file.read_text()))
        for w, f in joint_files.items():
            if f.exists():
                joint_report(json.loads(f.read_text()), views)
            if (OUT / f"check-{w}-best.json").exists():
                check_report(json.loads((OUT / f"check-{w}-best.json").read_text()))
        if joint_files["crps"].exists() and joint_files["ordering"].exists():
            rescore_report(json.loads(joint_files["crps"].read_text()),
                           json.loads(joint_files["ordering"].read_text()))
        return
    for which in [w for w in JOINT if getattr(a, w)]:
        v = joint(a.server, which, a.now)
        OUT.mkdir(parents=True, exist_ok=True)
        joint_files[which].write_text(json.dumps(v, indent=1) + "\n")
        joint_report(v, {c: json.loads(f.read_text()) for c, f in files.items()})
        if which == "crps" and joint_files["ordering"].exists():
            rescore_report(v, json.loads(joint_files["ordering"].read_text()))
        if a.check_best and v["state"] == "completed":
            best = next(p for p in v["points"] if p["index"] == v["best"])
            c = check(a.server, *best["x"])
            (OUT / f"check-{which}-best.json").write_text(json.dumps(c, indent=1) + "\n")
            check_report(c)
    if a.joint or a.ordering or a.crps:
        return
    ids = {c: calibrate(a.server, c, a.points, a.seeds) for c in SPEEDS}
    views = {c: wait(f"the {c} calibration", lambda cid=cid: finished(a.server, cid), every=60)
             for c, cid in ids.items()}
    OUT.mkdir(parents=True, exist_ok=True)
    for c, v in views.items():
        files[c].write_text(json.dumps(v, indent=1) + "\n")
    report(views)
    x = [a.k, a.d] if a.k and a.d else chosen(views)
    if x is None:
        print("no evaluated point lies in both regions; give --k and --d for the check")
        return
    c = check(a.server, *x)
    check_file.write_text(json.dumps(c, indent=1) + "\n")
    check_report(c)


if __name__ == "__main__":
    main()
