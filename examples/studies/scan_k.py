#!/usr/bin/env python3
"""Exports and summarizes the line-tension scans (a sweep per composition with `nsch` and
`ch` cells along the line-tension scale k), from a raftsweep server.

    python3 examples/studies/scan_k.py [--server URL] [--tag level3] 1-1-15=1 1-2-25=2
    python3 examples/studies/scan_k.py --offline [--tag level3]   # from the exported files
    python3 examples/studies/scan_k.py --tag level4 --merge level4-seed1,level4-seeds-2-3 1-1-15

`--merge` joins exports of the same cells with different seeds (sweeps of databases that
no longer share runs): every seed's series is read back (a sweep's timeseries, or the
stats of a one-seed export, which are that seed's values), and the cross-seed statistics
and the paired contrasts are computed here, the way the service computes them (mean,
sample deviation, Student t interval of the paired differences), into scan-k-TAG.

For each composition: its stats.csv and results.csv, and per k the paired contrasts
(same seeds, same initial conditions) nsch(k) − ch and nsch(k) − nsch(k = 1) of the
domain count and the rim length, into examples/studies/data/scan-k-TAG/. Then prints,
per composition and k, the mean domain count with its 95 % interval across seeds at
chosen times, the contrasts, and the cost per run (wall time and steps, from results.csv);
for two compositions, the flow's effect on their difference (Welch on the paired
differences, their deviations recovered from the intervals' half-widths).
Standard library only.
"""

import argparse
import csv
import io
import json
import math
import os
import sys
import urllib.parse
import urllib.request
from pathlib import Path

DATA = Path(__file__).parent / "data"
TIMES = [0.1, 1.0, 10.0, 100.0, 1000.0]
CONTRAST_TIMES = [0.01, 0.1, 1.0, 10.0, 100.0, 1000.0]
# Pe of the nsch cells by k, as the service reports it (`raftsweep cells`), filled in main().
PE = {}
METRICS = ["domain_count", "isoline_length_R"]
# Run states with a whole result: computed, or served from a stored run.
FINISHED = ("succeeded", "reused")
# Two-sided 95 % Student t quantiles by degrees of freedom.
T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262}


def get(base, path):
    with urllib.request.urlopen(f"{base}/api/v1{path}") as r:
        return r.read()


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def export(server, comp, sid, out):
    raw = get(server, f"/sweeps/{sid}/cells")
    (out / f"cells-{comp}.json").write_bytes(raw)
    cells = json.loads(raw)["cells"]
    for f in ["stats.csv", "results.csv", "timeseries.csv"]:
        (out / f"{Path(f).stem}-{comp}.csv").write_bytes(get(server, f"/sweeps/{sid}/{f}"))
    by = {(c["model"], float(c["line_tension_scale"])): c["cell_id"] for c in cells}
    ch = by.get(("ch", 1.0))
    base = by.get(("nsch", 1.0))
    for (model, k), cell in sorted(by.items()):
        if model != "nsch":
            continue
        for metric in METRICS:
            for name, b in [("ch", ch), ("k1", base)]:
                if b is None or (name == "k1" and k == 1.0):
                    continue
                q = urllib.parse.urlencode({"metric": metric, "a": cell, "b": b})
                (out / f"contrast-{comp}-k{k:g}-minus-{name}-{metric}.csv").write_bytes(
                    get(server, f"/sweeps/{sid}/contrasts.csv?{q}"))


def seed_series(src, comp):
    """{(cell_id, model, k): {seed: {t: {metric: value}}}} of one export."""
    out = {}
    ts = src / f"timeseries-{comp}.csv"
    if ts.exists():
        # Only finished runs: a paused or running one has a partial series.
        done = {r["run_id"] for r in rows(src / f"results-{comp}.csv") if r["state"] in FINISHED}
        for r in rows(ts):
            if r["run_id"] not in done:
                continue
            key = (r["cell_id"], r["model"], float(r["line_tension_scale"]))
            out.setdefault(key, {}).setdefault(int(r["seed"]), {})[float(r["t_s"])] = {
                m: float(r[m]) for m in METRICS}
        return out
    seeds = {}
    for r in rows(src / f"results-{comp}.csv"):
        seeds.setdefault(r["cell_id"], set()).add(int(r["seed"]))
    for r in rows(src / f"stats-{comp}.csv"):
        if int(r["n_seeds"]) != 1 or len(seeds[r["cell_id"]]) != 1:
            sys.exit(f"error: {src} has neither a timeseries nor one seed per cell")
        key = (r["cell_id"], r["model"], float(r["line_tension_scale"]))
        (seed,) = seeds[r["cell_id"]]
        out.setdefault(key, {}).setdefault(seed, {})[float(r["t_s"])] = {
            m: float(r[m + "_mean"]) for m in METRICS}
    return out


def mean_sd(xs):
    m = sum(xs) / len(xs)
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1)) if len(xs) > 1 else None
    return m, sd


def merge(tags, comp, out):
    """Joins the seeds of the exports `tags` of one composition into out's stats,
    results and contrast files (a seed in two exports is refused)."""
    series, results, cells = {}, [], None
    for tag in tags:
        src = DATA / f"scan-k-{tag}"
        for key, by_seed in seed_series(src, comp).items():
            have = series.setdefault(key, {})
            if set(have) & set(by_seed):
                sys.exit(f"error: seed {sorted(set(have) & set(by_seed))} of {key} is in two exports")
            have.update(by_seed)
        results += [r for r in rows(src / f"results-{comp}.csv") if r["state"] in FINISHED]
        if cells is None and (src / f"cells-{comp}.json").exists():
            cells = (src / f"cells-{comp}.json").read_text()
    if cells:
        (out / f"cells-{comp}.json").write_text(cells)
    fields = list(dict.fromkeys(f for r in results for f in r))
    with open(out / f"results-{comp}.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fields)
        w.writeheader()
        w.writerows(sorted(results, key=lambda r: (r["model"], float(r["line_tension_scale"]), int(r["seed"]))))
    with open(out / f"stats-{comp}.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["cell_id", "model", "line_tension_scale", "t_s", "n_seeds"]
                   + [f"{m}_{s}" for m in METRICS for s in ["mean", "min", "max", "std"]])
        for (cell, model, k), by_seed in sorted(series.items(), key=lambda kv: kv[0][1:]):
            for t in sorted(set.intersection(*(set(v) for v in by_seed.values()))):
                row = [cell, model, f"{k:g}", f"{t:g}", len(by_seed)]
                for m in METRICS:
                    xs = [v[t][m] for v in by_seed.values()]
                    mean, sd = mean_sd(xs)
                    row += [mean, min(xs), max(xs), "" if sd is None else sd]
                w.writerow(row)
    ch = next((key for key in series if key[1] == "ch" and key[2] == 1.0), None)
    base = next((key for key in series if key[1] == "nsch" and key[2] == 1.0), None)
    for a in sorted(key for key in series if key[1] == "nsch"):
        for name, b in [("ch", ch), ("k1", base)]:
            if b is None or (name == "k1" and a[2] == 1.0):
                continue
            for metric in METRICS:
                paired_file(out / f"contrast-{comp}-k{a[2]:g}-minus-{name}-{metric}.csv",
                            metric, a[0], series[a], b[0], series[b])


def paired_file(path, metric, cell_a, sa, cell_b, sb):
    """a − b paired by seed per time, with the Student t 95 % interval of the differences
    (an interval of zero width when every seed's difference is the same)."""
    seeds = sorted(set(sa) & set(sb))
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["metric", "a_sweep_id", "a_cell_id", "b_sweep_id", "b_cell_id", "method", "t_s",
                    "n_a", "n_b", "mean_a", "mean_b", "difference", "ci_low", "ci_high", "df"])
        times = set.intersection(*(set(sa[s]) & set(sb[s]) for s in seeds))
        for t in sorted(times):
            d = [sa[s][t][metric] - sb[s][t][metric] for s in seeds]
            mean, sd = mean_sd(d)
            ma = sum(sa[s][t][metric] for s in seeds) / len(seeds)
            mb = sum(sb[s][t][metric] for s in seeds) / len(seeds)
            if sd is None:
                lo = hi = df = ""
            elif sd == 0:
                lo, hi, df = mean, mean, ""
            else:
                half = T95[len(d) - 1] * sd / math.sqrt(len(d))
                lo, hi, df = mean - half, mean + half, len(d) - 1
            w.writerow([metric, "", cell_a, "", cell_b, "paired", f"{t:g}", len(seeds), len(seeds),
                        ma, mb, mean, lo, hi, df])


def interval(mean, std, n):
    if n < 2 or std in ("", None):
        return f"{mean:.1f}"
    half = T95.get(n - 1, 1.96) * float(std) / math.sqrt(n)
    return f"{mean:.1f} [{mean - half:.1f}, {mean + half:.1f}]"


def contrast_cell(path, t):
    if not path.exists():
        return "–"
    p = [r for r in rows(path) if abs(float(r["t_s"]) - t) < 1e-9]
    if not p:
        return "–"
    r = p[0]
    d = float(r["difference"])
    if r["ci_low"] == "":
        return f"{d:+.2f}"
    return f"{d:+.2f} [{float(r['ci_low']):+.2f}, {float(r['ci_high']):+.2f}]"


def report(out, comp):
    stats = rows(out / f"stats-{comp}.csv")
    results = rows(out / f"results-{comp}.csv")
    ks = sorted({float(r["line_tension_scale"]) for r in stats if r["model"] == "nsch"})
    print(f"\n### {comp.replace('-', ':')}\n")
    print("Mean domain count across seeds [95 % interval], and the cost of a run:\n")
    head = " | ".join(f"t = {t:g} s" for t in TIMES)
    print(f"| model | k | Pe | {head} | wall s per run | steps per run |")
    print("|---|---|---|" + "---|" * (len(TIMES) + 2))
    wall_of = {r["run_id"]: r["wall_s"] for r in results if r["state"] == "succeeded"}
    for model in ["nsch", "ch"]:
        for k in ks if model == "nsch" else [1.0]:
            sel = [r for r in stats if r["model"] == model and float(r["line_tension_scale"]) == k]
            cols = []
            for t in TIMES:
                p = [r for r in sel if abs(float(r["t_s"]) - t) < 1e-9]
                cols.append(interval(float(p[0]["domain_count_mean"]), p[0]["domain_count_std"],
                                     int(p[0]["n_seeds"])) if p else "–")
            runs = [r for r in results if r["model"] == model and r["state"] in FINISHED
                    and (model == "ch" or float(r["line_tension_scale"]) == k)]
            # A run served from a stored one (state `reused`) cost nothing here: it counts
            # with its source's wall time when the export names and holds the source
            # (`reused_from`), and is left out of the wall times otherwise.
            wall = [float(r["wall_s"]) if r["state"] == "succeeded" else float(wall_of[r["reused_from"]])
                    for r in runs if r["state"] == "succeeded" or r.get("reused_from") in wall_of]
            steps = [float(r["final_step"]) for r in runs if r["final_step"]]
            w = f"{min(wall):.0f}–{max(wall):.0f}" if wall else "–"
            st = f"{min(steps):.0f}–{max(steps):.0f}" if steps else "–"
            pe = PE.get(k, "") if model == "nsch" else "–"
            print(f"| {model} | {k:g} | {pe} | " + " | ".join(cols) + f" | {w} | {st} |")
    for metric, what in [("domain_count", "domain count"), ("isoline_length_R", "rim length (R)")]:
        print(f"\nnsch(k) − ch, {what}, paired by seed [95 % interval] (mean of ch in the header):\n")
        ch = [r for r in stats if r["model"] == "ch" and float(r["line_tension_scale"]) == 1.0]
        heads = []
        for t in CONTRAST_TIMES:
            p = [r for r in ch if abs(float(r["t_s"]) - t) < 1e-9]
            heads.append(f"t = {t:g} s ({float(p[0][metric + '_mean']):.1f})" if p else f"t = {t:g} s")
        print("| k | " + " | ".join(heads) + " |")
        print("|---|" + "---|" * len(CONTRAST_TIMES))
        for k in ks:
            f = out / f"contrast-{comp}-k{k:g}-minus-ch-{metric}.csv"
            print(f"| {k:g} | " + " | ".join(contrast_cell(f, t) for t in CONTRAST_TIMES) + " |")


def paired(out, comp, k, t):
    """Mean and standard deviation of the paired nsch(k) − ch domain counts at t, the
    deviation recovered from the interval's half-width (t quantile of n − 1 = 2 df)."""
    for r in rows(out / f"contrast-{comp}-k{k:g}-minus-ch-domain_count.csv"):
        if abs(float(r["t_s"]) - t) < 1e-9:
            d = float(r["difference"])
            n = int(r["n_a"])
            if n < 2:
                # One seed: a difference without a deviation (no interval).
                return d, None, n
            half = d - float(r["ci_low"]) if r["ci_low"] else 0.0
            return d, half * math.sqrt(n) / T95[n - 1], n
    return None


def between(out, comps, ks):
    """[(nsch − ch) of the first composition] − [(nsch − ch) of the second], Welch."""
    a, b = comps
    print(f"\nThe flow's effect on the difference {a} − {b}, domain count, Welch [95 % interval]:\n")
    print("| k | " + " | ".join(f"t = {t:g} s" for t in CONTRAST_TIMES) + " |")
    print("|---|" + "---|" * len(CONTRAST_TIMES))
    for k in ks:
        cols = []
        for t in CONTRAST_TIMES:
            pa, pb = paired(out, a, k, t), paired(out, b, k, t)
            if not pa or not pb:
                cols.append("–")
                continue
            (d1, s1, n1), (d2, s2, n2) = pa, pb
            if s1 is None or s2 is None:
                cols.append(f"{d1 - d2:+.2f} (one seed)")
                continue
            v1, v2 = s1 * s1 / n1, s2 * s2 / n2
            if v1 + v2 == 0:
                cols.append(f"{d1 - d2:+.2f}")
                continue
            df = (v1 + v2) ** 2 / (v1 * v1 / (n1 - 1) + v2 * v2 / (n2 - 1))
            half = T95.get(max(1, int(df)), 1.96) * math.sqrt(v1 + v2)
            cols.append(f"{d1 - d2:+.2f} [{d1 - d2 - half:+.2f}, {d1 - d2 + half:+.2f}]")
        print(f"| {k:g} | " + " | ".join(cols) + " |")


# Seconds per accepted step and per flow-solving step on one thread at level 4, solved
# from the two standalone level-4 runs to 4000 s of docs/performance.md ("Whole runs"):
# (wall s, accepted steps, steps that solved the flow).
STANDALONE_RUNS = [(460.0, 6272, 2883), (844.0, 7708, 5789)]  # k = 1, k = 50
(_w1, _s1, _f1), (_w2, _s2, _f2) = STANDALONE_RUNS
PER_FLOW_SOLVE_S = (_w2 * _s1 - _w1 * _s2) / (_f2 * _s1 - _f1 * _s2)
PER_STEP_S = (_w1 - PER_FLOW_SOLVE_S * _f1) / _s1


def cost_growth(outs_comps):
    """Per composition and k, the growth over k = 1 of each seed's accepted steps and flow
    solves, and of a one-thread wall time modelled from them (PER_STEP_S, PER_FLOW_SOLVE_S:
    the scans' own wall times are upper bounds, the cores shared), at the equivalent k
    (the k that gives the measured 1:1:15 problem the cell's Pe): what the cost model's
    k factor (raftsweep_contract::cost) is fitted to."""
    pe_per_k = None
    table = []
    for out, comp in outs_comps:
        cells = json.loads((out / f"cells-{comp}.json").read_text())["cells"]
        pe = {float(c["line_tension_scale"]): c["dimensionless"]["peclet"] for c in cells if c["model"] == "nsch"}
        if comp == "1-1-15":
            pe_per_k = pe[1.0]
        runs = {}
        for r in rows(out / f"results-{comp}.csv"):
            if r["model"] == "nsch" and r["state"] in FINISHED and r["final_step"]:
                runs[(float(r["line_tension_scale"]), int(r["seed"]))] = (
                    float(r["final_step"]), float(r["final_stokes_solves"]))
        for k in sorted(pe):
            rs = []
            for (kk, seed), (steps, flow) in runs.items():
                if kk == k and (1.0, seed) in runs:
                    s1, f1 = runs[(1.0, seed)]
                    model = (PER_STEP_S * steps + PER_FLOW_SOLVE_S * flow) / (PER_STEP_S * s1 + PER_FLOW_SOLVE_S * f1)
                    rs.append((steps / s1, flow / f1, model))
            if rs:
                table.append((comp, k, pe[k], rs))
    if pe_per_k is None:
        return
    print("\nCost growth over k = 1, seed by seed (mean, min–max over seeds):\n")
    print("| composition | k | equivalent k | seeds | steps | flow solves | modelled wall time |")
    print("|---|---|---|---|---|---|---|")
    for comp, k, pe, rs in table:
        cols = []
        for i in range(3):
            xs = [r[i] for r in rs]
            cols.append(f"{sum(xs) / len(xs):.2f} ({min(xs):.2f}–{max(xs):.2f})")
        print(f"| {comp.replace('-', ':')} | {k:g} | {pe / pe_per_k:.3g} | {len(rs)} | " + " | ".join(cols) + " |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--server", default=os.environ.get("RAFTSWEEP_SERVER", "http://127.0.0.1:8080"))
    ap.add_argument("--tag", default="level3")
    ap.add_argument("--offline", action="store_true", help="only report from the exported files")
    ap.add_argument("--merge", metavar="TAG,TAG", help="join the seeds of these exports (scan-k-TAG) of the compositions given without a sweep id")
    ap.add_argument("sweeps", nargs="*", help="COMPOSITION=SWEEP_ID, e.g. 1-1-15=1 (with --merge: COMPOSITION)")
    args = ap.parse_args()
    out = DATA / f"scan-k-{args.tag}"
    out.mkdir(parents=True, exist_ok=True)
    comps = []
    for arg in args.sweeps:
        if args.merge:
            merge(args.merge.split(","), arg, out)
            comps.append(arg)
            continue
        comp, sid = arg.split("=", 1)
        if not args.offline:
            export(args.server, comp, sid, out)
        comps.append(comp)
    if not comps or args.merge:
        comps = sorted({p.stem[len("stats-"):] for p in out.glob("stats-*.csv")})
    if not comps:
        sys.exit(f"error: nothing exported in {out}")
    for comp in comps:
        cells_file = out / f"cells-{comp}.json"
        if cells_file.exists():
            for c in json.loads(cells_file.read_text())["cells"]:
                if c["model"] == "nsch":
                    PE[float(c["line_tension_scale"])] = f"{c['dimensionless']['peclet']:.2g}"
        report(out, comp)
    cost_growth([(out, comp) for comp in comps])
    if len(comps) == 2:
        ks = sorted({float(r["line_tension_scale"]) for r in rows(out / f"stats-{comps[0]}.csv")
                     if r["model"] == "nsch"})
        between(out, comps, ks)


if __name__ == "__main__":
    main()
