#!/usr/bin/env python3
"""The tables of docs/flow-effect.md, from the CSV files the service exported.

    python3 examples/studies/report.py [examples/studies/data]

Reads, from the data directory (written by examples/studies/export.py):
  contrast-nsch-ch-<composition>.csv       nsch − ch within a composition (paired by seed)
  contrast-compositions-<model>.csv        1:1:15 − 1:2:25 under one model (Welch)
  contrast-scan-<name>-<metric>.csv        nsch − ch of a level-3 scan sweep (paired)
  contrast-nsch-ch-level5-<composition>.csv  nsch − ch of a level-5 sweep (paired)
  contrast-nsch-ch[-level5]-<composition>-isoline_length_R.csv  the same, rim length
  contrast-levels-<composition>-<model>.csv  level 5 − level 4 of one model (Welch)
  stats-<composition>-sweep<id>.csv        each sweep's cross-seed statistics (stats.csv)
  stats-level5-<composition>.csv           the same of a level-5 sweep
  timeseries-level5-<composition>-sweep<id>.csv  every level-5 run's samples, pooled
                                           across the sweeps that hold that composition's
                                           level-5 seeds (below)
  timeseries-<composition>-sweep<id>.csv   every run's samples, for the flow's effect on
                                           the composition contrast (below)
and prints Markdown tables: each contrast at selected times with its 95 % interval, and
the mean (min–max) of the maximum speed at the published figure times. Standard library
only; every number printed is read from the files or computed from them here.

The one statistic the service does not serve, because it spans four cells: whether the
flow changes the difference between the compositions,
    [(nsch − ch) of 1:1:15] − [(nsch − ch) of 1:2:25],
the per-seed paired differences of each composition compared with Welch's t interval
(the compositions' seeds are independent draws). And the level-5 seeds of one
composition pooled across the sweeps that ran them (a sweep's contrasts cover its own
seeds only): nsch − ch paired by seed, level 5 − level 4 by Welch, and the speeds.
Both intervals are checked against the service's on the cells it contrasted.
"""

import csv
import json
import math
import statistics
import sys
from pathlib import Path

TIMES = [1, 10, 50, 100, 200, 500, 1000, 2000, 4000]
SCAN_TIMES = [0.01, 0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50]
LEVEL5_TIMES = [0.1, 1, 10, 50, 100, 200]
FIGURE_TIMES = {"1-2-25": [15, 19, 22, 36, 135], "1-1-15": [55, 62, 65, 77, 128]}
PUBLISHED_SPEEDS = {  # µm/s at FIGURE_TIMES, from the published figures
    "1-2-25": "0.0237 … 0.0013",
    "1-1-15": "0.0243 … 0.0015",
}


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def g(x, digits=3):
    """A number to `digits` significant digits, or '–' for an empty cell."""
    if x in ("", None):
        return "–"
    v = float(x)
    if abs(v) < 1e-12:  # a mean difference of equal values, up to rounding
        return "0"
    if v == int(v) and abs(v) < 1e6:
        return str(int(v))
    return f"{v:.{digits}g}"


def excluding_zero(intervals):
    """How many of the (t, (low, high)) intervals exclude 0, and from when to when."""
    excluding = [t for t, (lo, hi) in intervals if lo > 0 or hi < 0]
    span = f" (from t = {g(excluding[0])} s to {g(excluding[-1])} s)" if excluding else ""
    return f"{len(excluding)} of {len(intervals)} output times with an interval exclude 0{span}."


def contrast_table(path, title, times=TIMES):
    data = rows(path)
    if not data:
        return f"{title}: no output time where both cells have finished seeds yet\n"
    by_t = {float(r["t_s"]): r for r in data}
    method = data[0]["method"]
    out = [f"**{title}** ({method}; `{path.name}`)", "",
           "| t (s) | n | mean b | a − b | 95 % CI | excludes 0 |", "|---|---|---|---|---|---|"]
    for t in times:
        r = by_t.get(float(t))
        if r is None:
            continue
        n = r["n_a"] if method == "paired" else f"{r['n_a']} / {r['n_b']}"
        lo, hi = r["ci_low"], r["ci_high"]
        if lo == "" or hi == "":
            ci, excl = "–", "–"
        else:
            ci = f"[{g(lo)}, {g(hi)}]"
            excl = "yes" if float(lo) > 0 or float(hi) < 0 else "no"
        out.append(f"| {g(t)} | {n} | {g(r['mean_b'])} | {g(r['difference'])} | {ci} | {excl} |")
    with_ci = [(float(r["t_s"]), (float(r["ci_low"]), float(r["ci_high"])))
               for r in data if r["ci_low"] != ""]
    out += ["", excluding_zero(with_ci)]
    return "\n".join(out) + "\n"


def _betacf(a, b, x):
    """The continued fraction of the incomplete beta function (modified Lentz)."""
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 300):
        for num in (m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
                    -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-14:
            break
    return h


def t_cdf(t, df):
    """Student's t distribution function, via the regularized incomplete beta."""
    x = df / (df + t * t)
    a, b = df / 2.0, 0.5
    ln_front = (math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
                + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        ib = math.exp(ln_front) * _betacf(a, b, x) / a
    else:
        ib = 1.0 - math.exp(ln_front) * _betacf(b, a, 1.0 - x) / b
    return 1.0 - 0.5 * ib if t > 0 else 0.5 * ib


def t_quantile(p, df):
    """The p-quantile (p > 0.5) of Student's t with df degrees of freedom (bisection)."""
    lo, hi = 0.0, 1e3
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if t_cdf(mid, df) < p else (lo, mid)
    return 0.5 * (lo + hi)


def welch(xs, ys):
    """mean(xs) − mean(ys) with its 95 % Welch interval (None without two of each)."""
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    if len(xs) < 2 or len(ys) < 2:
        return mx - my, None
    vx, vy = statistics.variance(xs) / len(xs), statistics.variance(ys) / len(ys)
    if vx + vy == 0:
        return mx - my, (mx - my, mx - my)
    df = (vx + vy) ** 2 / (vx * vx / (len(xs) - 1) + vy * vy / (len(ys) - 1))
    half = t_quantile(0.975, df) * math.sqrt(vx + vy)
    return mx - my, (mx - my - half, mx - my + half)


def domain_counts(data, tag):
    """The domain count of every run of composition `tag`, by (cell, seed, t)."""
    values = {}
    for p in sorted(data.glob(f"timeseries-{tag}-sweep*.csv")):
        for r in rows(p):
            values[(r["cell_id"], int(r["seed"]), float(r["t_s"]))] = float(r["domain_count"])
    return values


def by_time(values, cell):
    """One cell's values per output time, across seeds."""
    out = {}
    for (c, _, t), v in values.items():
        if c == cell:
            out.setdefault(t, []).append(v)
    return out


def welch_against_the_service(data, cells):
    """The largest deviation of `welch` from the service's Welch contrast 1:1:15 −
    1:2:25 under nsch (the same cells, from the same samples), and how many intervals
    were compared: the check that this script's t interval is the service's."""
    a = by_time(domain_counts(data, "1-1-15"), cells["1-1-15"]["nsch"][1])
    b = by_time(domain_counts(data, "1-2-25"), cells["1-2-25"]["nsch"][1])
    worst, n = 0.0, 0
    for r in rows(data / "contrast-compositions-nsch.csv"):
        t = float(r["t_s"])
        if r["ci_low"] == "" or t not in a or t not in b:
            continue
        diff, ci = welch(a[t], b[t])
        if ci is None:
            continue
        worst = max(worst, abs(diff - float(r["difference"])),
                    abs(ci[0] - float(r["ci_low"])), abs(ci[1] - float(r["ci_high"])))
        n += 1
    return worst, n


def paired_differences(data, tag, cells):
    """Per output time, the per-seed nsch − ch domain counts of composition `tag`."""
    values = domain_counts(data, tag)
    nsch, ch = cells[tag]["nsch"][1], cells[tag]["ch"][1]
    out = {}
    for (cell, seed, t), v in values.items():
        if cell == nsch and (ch, seed, t) in values:
            out.setdefault(t, []).append(v - values[(ch, seed, t)])
    return out


def interaction_table(data, times=TIMES):
    cells = json.loads((data / "cells.json").read_text())
    a, b = paired_differences(data, "1-1-15", cells), paired_differences(data, "1-2-25", cells)
    out = ["**The flow's effect on the composition contrast, domain count**: "
           "[(nsch − ch) of 1:1:15] − [(nsch − ch) of 1:2:25], per-seed paired differences, Welch "
           "(computed by `report.py` from `timeseries-*.csv`)", "",
           "| t (s) | n | mean (nsch − ch), 1:1:15 | mean (nsch − ch), 1:2:25 | difference | 95 % CI | excludes 0 |",
           "|---|---|---|---|---|---|---|"]
    shown = 0
    for t in times:
        if float(t) not in a or float(t) not in b:
            continue
        xs, ys = a[float(t)], b[float(t)]
        diff, ci = welch(xs, ys)
        ci_s = "–" if ci is None else f"[{g(ci[0])}, {g(ci[1])}]"
        excl = "–" if ci is None else ("yes" if ci[0] > 0 or ci[1] < 0 else "no")
        out.append(f"| {g(t)} | {len(xs)} / {len(ys)} | {g(statistics.fmean(xs))} | "
                   f"{g(statistics.fmean(ys))} | {g(diff)} | {ci_s} | {excl} |")
        shown += 1
    if not shown:
        return "The flow's effect on the composition contrast: no output time with both compositions' pairs yet\n"
    cis = [(t, welch(a[t], b[t])[1]) for t in sorted(set(a) & set(b))]
    out += ["", excluding_zero([(t, ci) for t, ci in cis if ci is not None])]
    if (data / "contrast-compositions-nsch.csv").exists():
        worst, n = welch_against_the_service(data, cells)
        out.append(f"(This interval is the service's: recomputed here for the 1:1:15 − 1:2:25 "
                   f"contrast under nsch, it matches the service's to {worst:.1e} at {n} output times.)")
    return "\n".join(out) + "\n"


def speed_table(paths, tag, level):
    data = [r for p in paths for r in rows(p) if r["model"] == "nsch"]
    by_t = {float(r["t_s"]): r for r in data}
    out = [f"**Maximum speed at the published figure times, {tag.replace('-', ':')}, nsch, "
           f"level {level}** "
           f"(published: {PUBLISHED_SPEEDS[tag]} µm/s)", "",
           "| t (s) | seeds | mean (µm/s) | min – max (µm/s) |", "|---|---|---|---|"]
    for t in FIGURE_TIMES[tag]:
        r = by_t.get(float(t))
        if r is None:
            out.append(f"| {t} | – | not computed | |")
            continue
        out.append(f"| {t} | {r['n_seeds']} | {g(r['max_speed_um_s_mean'])} | "
                   f"{g(r['max_speed_um_s_min'])} – {g(r['max_speed_um_s_max'])} |")
    return "\n".join(out) + "\n"


def paired(ds):
    """mean(ds) with its 95 % paired-t interval (None below two seeds)."""
    m = statistics.fmean(ds)
    if len(ds) < 2:
        return m, None
    half = t_quantile(0.975, len(ds) - 1) * statistics.stdev(ds) / math.sqrt(len(ds))
    return m, (m - half, m + half)


def level5_samples(data, tag):
    """The level-5 samples of composition `tag`, by (model, seed, t), pooled over the
    sweeps exported for it; and those sweeps."""
    values, sweeps = {}, []
    for p in sorted(data.glob(f"timeseries-level5-{tag}-sweep*.csv")):
        for r in rows(p):
            values[(r["model"], int(r["seed"]), float(r["t_s"]))] = r
        sweeps.append(p.name)
    return values, sweeps


def pooled_paired(values, metric, seeds=None):
    """Per output time, the per-seed nsch − ch differences of `metric`."""
    out = {}
    for (model, seed, t), r in values.items():
        if model == "nsch" and ("ch", seed, t) in values and (seeds is None or seed in seeds):
            out.setdefault(t, []).append(float(r[metric]) - float(values[("ch", seed, t)][metric]))
    return out


def worst_against(path, intervals):
    """The largest deviation of `intervals` ({t: (diff, ci)}) from the service's contrast
    file at `path`, and how many intervals were compared."""
    worst, n = 0.0, 0
    for r in rows(path):
        t = float(r["t_s"])
        if r["ci_low"] == "" or t not in intervals or intervals[t][1] is None:
            continue
        diff, (lo, hi) = intervals[t]
        worst = max(worst, abs(diff - float(r["difference"])),
                    abs(lo - float(r["ci_low"])), abs(hi - float(r["ci_high"])))
        n += 1
    return worst, n


def pooled_table(title, rows_by_t, times):
    out = [title, "", "| t (s) | n | a − b | 95 % CI | excludes 0 |", "|---|---|---|---|---|"]
    cis = []
    for t in sorted(rows_by_t):
        n, diff, ci = rows_by_t[t]
        if ci is not None:
            cis.append((t, ci))
        if t in [float(x) for x in times]:
            ci_s = "–" if ci is None else f"[{g(ci[0])}, {g(ci[1])}]"
            excl = "–" if ci is None else ("yes" if ci[0] > 0 or ci[1] < 0 else "no")
            out.append(f"| {g(t)} | {n} | {g(diff)} | {ci_s} | {excl} |")
    out += ["", excluding_zero(cis)]
    return out


def level5_pooled(data, tag):
    """nsch − ch (paired) and level 5 − level 4 (Welch) over all level-5 seeds of `tag`,
    when more than one sweep holds them."""
    values, sweeps = level5_samples(data, tag)
    if len(sweeps) < 2:
        return []
    name = tag.replace("-", ":")
    seeds = sorted({seed for (m, seed, t) in values if m == "nsch" and ("ch", seed, t) in values})
    parts = []
    times = sorted(set(LEVEL5_TIMES) | set(FIGURE_TIMES[tag]))
    for metric, label, check in [("domain_count", "domain count", f"contrast-nsch-ch-level5-{tag}.csv"),
                                 ("isoline_length_R", "rim length (R)",
                                  f"contrast-nsch-ch-level5-{tag}-isoline_length_R.csv")]:
        d = pooled_paired(values, metric)
        rows_by_t = {t: (len(ds), *paired(ds)) for t, ds in d.items()}
        out = pooled_table(f"**Level 5, seeds {seeds[0]}–{seeds[-1]} pooled: nsch − ch, {name}, "
                           f"{label}** (paired; computed by `report.py` from "
                           f"{', '.join(f'`{s}`' for s in sweeps)})", rows_by_t, times)
        first = data / check
        if first.exists():
            n_first = int(rows(first)[0]["n_a"])
            sub = pooled_paired(values, metric, set(seeds[:n_first]))
            worst, n = worst_against(first, {t: paired(ds) for t, ds in sub.items()})
            out.append(f"(Restricted to seeds {seeds[0]}–{seeds[n_first - 1]}, this paired "
                       f"interval matches the service's to {worst:.1e} at {n} output times.)")
        parts.append("\n".join(out) + "\n")
    level4 = {}
    for p in sorted(data.glob(f"timeseries-{tag}-sweep*.csv")):
        for r in rows(p):
            level4[(r["model"], int(r["seed"]), float(r["t_s"]))] = float(r["domain_count"])
    for model in ["nsch", "ch"]:
        a, b = {}, {}
        for (m, _, t), r in values.items():
            if m == model:
                a.setdefault(t, []).append(float(r["domain_count"]))
        for (m, _, t), v in level4.items():
            if m == model:
                b.setdefault(t, []).append(v)
        rows_by_t = {t: (f"{len(a[t])} / {len(b[t])}", *welch(a[t], b[t])) for t in a if t in b}
        out = pooled_table(
            f"**Level 5 (seeds {seeds[0]}–{seeds[-1]}) − level 4, {name}, {model}, domain count** "
            f"(Welch; computed by `report.py`)", rows_by_t, times)
        first = data / f"contrast-levels-{tag}-{model}.csv"
        if first.exists():
            n_first = int(rows(first)[0]["n_a"])
            sub = {}
            for (m, seed, t), r in values.items():
                if m == model and seed in seeds[:n_first]:
                    sub.setdefault(t, []).append(float(r["domain_count"]))
            worst, n = worst_against(first, {t: welch(sub[t], b[t]) for t in sub if t in b})
            out.append(f"(Restricted to seeds {seeds[0]}–{seeds[n_first - 1]}, this Welch "
                       f"interval matches the service's to {worst:.1e} at {n} output times.)")
        parts.append("\n".join(out) + "\n")
    return parts


def pooled_speed_table(data, tag):
    values, sweeps = level5_samples(data, tag)
    if len(sweeps) < 2:
        return None
    out = [f"**Maximum speed at the published figure times, {tag.replace('-', ':')}, nsch, "
           f"level 5, all seeds** (published: {PUBLISHED_SPEEDS[tag]} µm/s)", "",
           "| t (s) | seeds | mean (µm/s) | min – max (µm/s) |", "|---|---|---|---|"]
    for t in FIGURE_TIMES[tag]:
        vs = [float(r["max_speed_um_s"]) for (m, _, tt), r in values.items()
              if m == "nsch" and tt == float(t)]
        if not vs:
            out.append(f"| {t} | – | not computed | |")
            continue
        out.append(f"| {t} | {len(vs)} | {g(statistics.fmean(vs))} | {g(min(vs))} – {g(max(vs))} |")
    return "\n".join(out) + "\n"


def main():
    data = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "data")
    parts = []
    for tag in ["1-1-15", "1-2-25"]:
        p = data / f"contrast-nsch-ch-{tag}.csv"
        if p.exists():
            parts.append(contrast_table(p, f"nsch − ch, {tag.replace('-', ':')}, domain count"))
        p = data / f"contrast-nsch-ch-{tag}-isoline_length_R.csv"
        if p.exists():
            parts.append(contrast_table(p, f"nsch − ch, {tag.replace('-', ':')}, rim length (R)"))
    for model in ["nsch", "ch"]:
        p = data / f"contrast-compositions-{model}.csv"
        if p.exists():
            parts.append(contrast_table(p, f"1:1:15 − 1:2:25 under {model}, domain count"))
    if list(data.glob("timeseries-*.csv")) and (data / "cells.json").exists():
        parts.append(interaction_table(data))
    for name in ["paper", "low-d", "physical"]:
        for metric in ["domain_count", "isoline_length_R"]:
            p = data / f"contrast-scan-{name}-{metric}.csv"
            if p.exists():
                parts.append(contrast_table(p, f"level-3 scan, {name}: nsch − ch, {metric}", SCAN_TIMES))
    for tag in ["1-1-15", "1-2-25"]:
        p = data / f"contrast-nsch-ch-level5-{tag}.csv"
        if p.exists():
            parts.append(contrast_table(
                p, f"level 5: nsch − ch, {tag.replace('-', ':')}, domain count", LEVEL5_TIMES))
        p = data / f"contrast-nsch-ch-level5-{tag}-isoline_length_R.csv"
        if p.exists():
            parts.append(contrast_table(
                p, f"level 5: nsch − ch, {tag.replace('-', ':')}, rim length (R)", LEVEL5_TIMES))
        for model in ["nsch", "ch"]:
            p = data / f"contrast-levels-{tag}-{model}.csv"
            if p.exists():
                parts.append(contrast_table(
                    p, f"level 5 − level 4, {tag.replace('-', ':')}, {model}, domain count", LEVEL5_TIMES))
        parts += level5_pooled(data, tag)
    for tag in ["1-1-15", "1-2-25"]:
        paths = sorted(data.glob(f"stats-{tag}-sweep*.csv"))
        if paths:
            parts.append(speed_table(paths, tag, 4))
        p = data / f"stats-level5-{tag}.csv"
        if p.exists():
            parts.append(speed_table([p], tag, 5))
        pooled = pooled_speed_table(data, tag)
        if pooled:
            parts.append(pooled)
    if not parts:
        sys.exit(f"error: no exported CSV files in {data}")
    print("\n".join(parts))


if __name__ == "__main__":
    main()
