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


def table(title, entries, times):
    """A contrast as Markdown: `entries` maps t to (n, mean of b, a − b, 95 % interval or
    None); the rows at `times`, then how many intervals of all t exclude 0."""
    out = [title, "", "| t (s) | n | mean b | a − b | 95 % CI | excludes 0 |", "|---|---|---|---|---|---|"]
    for t in times:
        if float(t) not in entries:
            continue
        n, mean_b, diff, ci = entries[float(t)]
        ci_s = "–" if ci is None else f"[{g(ci[0])}, {g(ci[1])}]"
        excl = "–" if ci is None else ("yes" if ci[0] > 0 or ci[1] < 0 else "no")
        out.append(f"| {g(t)} | {n} | {g(mean_b)} | {g(diff)} | {ci_s} | {excl} |")
    with_ci = [(t, e[3]) for t, e in sorted(entries.items()) if e[3] is not None]
    out += ["", excluding_zero(with_ci)]
    return out


def contrast_table(path, title, times=TIMES):
    data = rows(path)
    if not data:
        return f"{title}: no output time where both cells have finished seeds yet\n"
    method = data[0]["method"]
    entries = {}
    for r in data:
        n = r["n_a"] if method == "paired" else f"{r['n_a']} / {r['n_b']}"
        ci = None if r["ci_low"] == "" or r["ci_high"] == "" else (float(r["ci_low"]), float(r["ci_high"]))
        entries[float(r["t_s"])] = (n, r["mean_b"], r["difference"], ci)
    return "\n".join(table(f"**{title}** ({method}; `{path.name}`)", entries, times)) + "\n"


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
    return worst_against(data / "contrast-compositions-nsch.csv",
                         {t: welch(a[t], b[t]) for t in a if t in b})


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


def speed_table(tag, which, at):
    """The maximum speed at the published figure times of `tag`; `at(t)` gives (seeds,
    mean, min, max) there, or None."""
    out = [f"**Maximum speed at the published figure times, {tag.replace('-', ':')}, nsch, "
           f"{which}** (published: {PUBLISHED_SPEEDS[tag]} µm/s)", "",
           "| t (s) | seeds | mean (µm/s) | min – max (µm/s) |", "|---|---|---|---|"]
    for t in FIGURE_TIMES[tag]:
        r = at(float(t))
        if r is None:
            out.append(f"| {t} | – | not computed | |")
            continue
        n, mean, lo, hi = r
        out.append(f"| {t} | {n} | {g(mean)} | {g(lo)} – {g(hi)} |")
    return "\n".join(out) + "\n"


def stats_speeds(paths):
    """`at` for speed_table from the service's stats.csv files."""
    by_t = {float(r["t_s"]): r for p in paths for r in rows(p) if r["model"] == "nsch"}

    def at(t):
        r = by_t.get(t)
        return None if r is None else (r["n_seeds"], r["max_speed_um_s_mean"],
                                       r["max_speed_um_s_min"], r["max_speed_um_s_max"])
    return at


def paired(ds):
    """mean(ds) with its 95 % paired-t interval (None below two seeds)."""
    m = statistics.fmean(ds)
    if len(ds) < 2:
        return m, None
    half = t_quantile(0.975, len(ds) - 1) * statistics.stdev(ds) / math.sqrt(len(ds))
    return m, (m - half, m + half)


def samples(paths):
    """Every sample of the timeseries.csv files `paths`, by (model, seed, t)."""
    return {(r["model"], int(r["seed"]), float(r["t_s"])): r for p in paths for r in rows(p)}


def column(values, model, metric, keep=lambda r: True):
    """One model's `metric` per output time, across the seeds whose rows `keep` accepts."""
    out = {}
    for (m, _, t), r in values.items():
        if m == model and keep(r):
            out.setdefault(t, []).append(float(r[metric]))
    return out


def nsch_minus_ch(values, metric, keep=lambda r: True):
    """Per output time, the per-seed nsch − ch differences of `metric`, and the ch values."""
    out = {}
    for (model, seed, t), r in values.items():
        other = values.get(("ch", seed, t))
        if model == "nsch" and other is not None and keep(r):
            d, b = out.setdefault(t, ([], []))
            d.append(float(r[metric]) - float(other[metric]))
            b.append(float(other[metric]))
    return out


def checked(out, path, intervals, values, method):
    """Appends how `intervals`, restricted to the seeds of the sweep that `path` (the
    service's contrast) covers, match the service's."""
    if not path.exists():
        return
    sweep = rows(path)[0]["a_sweep_id"]
    seeds = sorted({seed for (_, seed, _), r in values.items() if r["sweep_id"] == sweep})
    worst, n = worst_against(path, intervals(lambda r: r["sweep_id"] == sweep))
    out.append(f"(Restricted to seeds {seeds[0]}–{seeds[-1]} (sweep {sweep}), this {method} "
               f"interval matches the service's to {worst:.1e} at {n} output times.)")


def level5_pooled(data, tag):
    """nsch − ch (paired) and level 5 − level 4 (Welch) over all level-5 seeds of `tag`,
    and their speeds, when more than one sweep holds them."""
    paths = sorted(data.glob(f"timeseries-level5-{tag}-sweep*.csv"))
    if len(paths) < 2:
        return []
    values = samples(paths)
    name = tag.replace("-", ":")
    seeds = sorted({seed for (m, seed, t) in values if m == "nsch" and ("ch", seed, t) in values})
    pooled = f"seeds {seeds[0]}–{seeds[-1]}"
    source = ", ".join(f"`{p.name}`" for p in paths)
    times = sorted(set(LEVEL5_TIMES) | set(FIGURE_TIMES[tag]))
    parts = []
    for metric, label, suffix in [("domain_count", "domain count", ""),
                                  ("isoline_length_R", "rim length (R)", "-isoline_length_R")]:
        def intervals(keep=lambda r: True):
            return {t: paired(d) for t, (d, _) in nsch_minus_ch(values, metric, keep).items()}
        entries = {t: (len(d), statistics.fmean(b), *paired(d))
                   for t, (d, b) in nsch_minus_ch(values, metric).items()}
        out = table(f"**Level 5, {pooled} pooled: nsch − ch, {name}, {label}** (paired; "
                    f"computed by `report.py` from {source})", entries, times)
        checked(out, data / f"contrast-nsch-ch-level5-{tag}{suffix}.csv", intervals, values, "paired")
        parts.append("\n".join(out) + "\n")
    level4 = samples(sorted(data.glob(f"timeseries-{tag}-sweep*.csv")))
    for model in ["nsch", "ch"]:
        b = column(level4, model, "domain_count")

        def intervals(keep=lambda r: True):
            a = column(values, model, "domain_count", keep)
            return {t: welch(a[t], b[t]) for t in a if t in b}
        a = column(values, model, "domain_count")
        entries = {t: (f"{len(a[t])} / {len(b[t])}", statistics.fmean(b[t]), *welch(a[t], b[t]))
                   for t in a if t in b}
        out = table(f"**Level 5 ({pooled}) − level 4, {name}, {model}, domain count** "
                    f"(Welch; computed by `report.py`)", entries, times)
        checked(out, data / f"contrast-levels-{tag}-{model}.csv", intervals, values, "Welch")
        parts.append("\n".join(out) + "\n")
    speeds = column(values, "nsch", "max_speed_um_s")
    parts.append(speed_table(tag, f"level 5, {pooled}", lambda t: None if t not in speeds else (
        len(speeds[t]), statistics.fmean(speeds[t]), min(speeds[t]), max(speeds[t]))))
    return parts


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
            parts.append(speed_table(tag, "level 4", stats_speeds(paths)))
        p = data / f"stats-level5-{tag}.csv"
        if p.exists():
            parts.append(speed_table(tag, f"level 5, sweep {rows(p)[0]['sweep_id']}", stats_speeds([p])))
    if not parts:
        sys.exit(f"error: no exported CSV files in {data}")
    print("\n".join(parts))


if __name__ == "__main__":
    main()
