#!/usr/bin/env python3
"""The tables of docs/flow-effect.md, from the CSV files the service exported.

    python3 examples/studies/report.py [examples/studies/data]

Reads, from the data directory (written by examples/studies/export.py):
  contrast-nsch-ch-<composition>.csv       nsch − ch within a composition (paired by seed)
  contrast-compositions-<model>.csv        1:1:15 − 1:2:25 under one model (Welch)
  contrast-scan-<name>-<metric>.csv        nsch − ch of a level-3 scan sweep (paired)
  contrast-levels-<composition>-<model>.csv  level 5 − level 4 of one model (Welch)
  stats-<composition>-sweep<id>.csv        each sweep's cross-seed statistics (stats.csv)
and prints Markdown tables: each contrast at selected times with its 95 % interval, and
the mean (min–max) of the maximum speed at the published figure times. Standard library
only; every number printed is read from the files.
"""

import csv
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
    with_ci = [r for r in data if r["ci_low"] != ""]
    excluding = [r for r in with_ci
                 if float(r["ci_low"]) > 0 or float(r["ci_high"]) < 0]
    out.append("")
    out.append(f"{len(excluding)} of {len(with_ci)} output times with an interval exclude 0"
               + (f" (from t = {g(excluding[0]['t_s'])} s to {g(excluding[-1]['t_s'])} s)"
                  if excluding else "") + ".")
    return "\n".join(out) + "\n"


def speed_table(paths, tag):
    data = [r for p in paths for r in rows(p) if r["model"] == "nsch"]
    by_t = {float(r["t_s"]): r for r in data}
    out = [f"**Maximum speed at the published figure times, {tag.replace('-', ':')}, nsch** "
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


def main():
    data = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "data")
    parts = []
    for tag in ["1-1-15", "1-2-25"]:
        p = data / f"contrast-nsch-ch-{tag}.csv"
        if p.exists():
            parts.append(contrast_table(p, f"nsch − ch, {tag.replace('-', ':')}, domain count"))
    for model in ["nsch", "ch"]:
        p = data / f"contrast-compositions-{model}.csv"
        if p.exists():
            parts.append(contrast_table(p, f"1:1:15 − 1:2:25 under {model}, domain count"))
    for name in ["paper", "low-d", "physical"]:
        for metric in ["domain_count", "isoline_length_R"]:
            p = data / f"contrast-scan-{name}-{metric}.csv"
            if p.exists():
                parts.append(contrast_table(p, f"level-3 scan, {name}: nsch − ch, {metric}", SCAN_TIMES))
    for tag in ["1-1-15", "1-2-25"]:
        for model in ["nsch", "ch"]:
            p = data / f"contrast-levels-{tag}-{model}.csv"
            if p.exists():
                parts.append(contrast_table(
                    p, f"level 5 − level 4, {tag.replace('-', ':')}, {model}, domain count", LEVEL5_TIMES))
    for tag in ["1-1-15", "1-2-25"]:
        paths = sorted(data.glob(f"stats-{tag}-sweep*.csv"))
        if paths:
            parts.append(speed_table(paths, tag))
    if not parts:
        sys.exit(f"error: no exported CSV files in {data}")
    print("\n".join(parts))


if __name__ == "__main__":
    main()
