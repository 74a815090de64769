#!/usr/bin/env python3
"""One pre-declared summary per question, with tests fit for integer counts, from the
exported time series of the flow-effect studies (docs/flow-effect.md, "One number per
question").

    python3 examples/studies/window_tests.py [examples/studies/data]

Declared before the numbers were computed:
- the summary: each seed's domain count averaged over the microscopy window
  [40, 135] s (from when the paper says domains become resolvable to its last figure
  time), the count held from each output to the next, as the service's summary
  contrast computes it;
- the equivalence margin: half a domain (a time-averaged difference below 0.5 cannot be
  seen by counting domains on a vesicle);
- the questions: the flow's effect in each composition (nsch - ch, paired by seed: the
  two models share each seed's initial field), the ordering of the compositions under
  each model (1:1:15 - 1:2:25, independent samples), the flow's effect on that
  ordering (the per-seed nsch - ch of one composition against the other's), and the
  mesh (level 5 - level 4 of one cell, independent samples).

Tests: the exact sign-flip permutation test of a mean paired difference (all 2^n sign
patterns), the exact two-sample permutation test of a difference of means (all
C(n_a + n_b, n_a) splits), a t interval (paired, or Welch's), and TOST at the margin
(two one-sided t tests; p_TOST = max of the two). When every seed gives the same
difference no interval is printed: it says so. Standard library only.
"""

import itertools
import math
import statistics
import sys
from pathlib import Path

from report import rows, t_cdf, t_quantile

WINDOW = (40.0, 135.0)
MARGIN = 0.5


def held_average(series, lo, hi):
    """(1/(hi-lo)) times the integral over [lo, hi] of the value held from each output to
    the next; None when no output is at or before lo."""
    series = sorted(series)
    if not series or series[0][0] > lo:
        return None
    total = 0.0
    for i, (t, v) in enumerate(series):
        start = max(t, lo)
        end = min(series[i + 1][0] if i + 1 < len(series) else math.inf, hi)
        if end > start:
            total += v * (end - start)
    return total / (hi - lo)


def summaries(paths, metric="domain_count"):
    """{(model, seed): summary} of every run in the files."""
    series = {}
    for p in paths:
        for r in rows(p):
            series.setdefault((r["model"], int(r["seed"])), []).append((float(r["t_s"]), float(r[metric])))
    out = {}
    for k, s in series.items():
        v = held_average(s, *WINDOW)
        if v is not None:
            out[k] = v
    return out


def tost(diff, se, df):
    """p of TOST at +-MARGIN: max of the two one-sided t tests (se > 0)."""
    p_low = 1.0 - t_cdf((diff + MARGIN) / se, df)
    p_high = t_cdf((diff - MARGIN) / se, df)
    return max(p_low, p_high)


def paired(ds):
    n = len(ds)
    d = statistics.fmean(ds)
    observed = abs(sum(ds))
    hits = sum(1 for signs in itertools.product((1, -1), repeat=n)
               if abs(sum(s * x for s, x in zip(signs, ds))) >= observed * (1 - 1e-12))
    p = hits / 2 ** n
    sd = statistics.stdev(ds) if n > 1 else 0.0
    if sd == 0:
        return dict(n=str(n), diff=d, ci=None, p=p, perms=2 ** n, tost=None, all_equal=True)
    se = sd / math.sqrt(n)
    half = t_quantile(0.975, n - 1) * se
    return dict(n=str(n), diff=d, ci=(d - half, d + half), p=p, perms=2 ** n,
                tost=tost(d, se, n - 1), all_equal=False)


def two_sample(xs, ys):
    d = statistics.fmean(xs) - statistics.fmean(ys)
    pool, na = xs + ys, len(xs)
    total = sum(pool)
    hits = count = 0
    for idx in itertools.combinations(range(len(pool)), na):
        sa = sum(pool[i] for i in idx)
        dd = sa / na - (total - sa) / len(ys)
        hits += abs(dd) >= abs(d) * (1 - 1e-12)
        count += 1
    vx, vy = statistics.variance(xs) / len(xs), statistics.variance(ys) / len(ys)
    if vx + vy == 0:
        return dict(n=f"{len(xs)} / {len(ys)}", diff=d, ci=None, p=hits / count, perms=count,
                    tost=None, all_equal=True)
    df = (vx + vy) ** 2 / (vx * vx / (len(xs) - 1) + vy * vy / (len(ys) - 1))
    se = math.sqrt(vx + vy)
    half = t_quantile(0.975, df) * se
    return dict(n=f"{len(xs)} / {len(ys)}", diff=d, ci=(d - half, d + half), p=hits / count,
                perms=count, tost=tost(d, se, df), all_equal=False)


def line(question, r):
    ci = ("all seeds differ by exactly this" if r["all_equal"]
          else f"[{r['ci'][0]:.2f}, {r['ci'][1]:.2f}]")
    if r["all_equal"]:
        tost_p = "– (no spread)"
        eq = "yes" if abs(r["diff"]) < MARGIN else "no"
    elif r["tost"] is None:
        tost_p, eq = "–", "–"
    else:
        tost_p = f"{r['tost']:.3g}"
        eq = "yes" if r["tost"] < 0.05 else "no"
    return (f"| {question} | {r['n']} | {r['diff']:+.2f} | {ci} | {r['p']:.3g} ({r['perms']}) | "
            f"{tost_p} | {eq} |")


def service_row(s):
    """A row for `line` from the service's summary contrast (`summary` of
    GET /sweeps/{id}/contrasts with a window)."""
    paired = s["method"].startswith("paired")
    return dict(n=str(s["n"]) if paired else f"{s['n_a']} / {s['n_b']}",
                diff=s["difference"], ci=None if s["all_equal"] else (s["ci_low"], s["ci_high"]),
                p=s["p_permutation"], perms=s["permutations"], tost=s["p_tost"],
                all_equal=s["all_equal"])


def summary_contrast(server, sid, a, b, b_sweep=None):
    """The service's summary contrast of cell a of sweep `sid` against cell b (of
    `b_sweep` if given) over WINDOW with MARGIN."""
    from calibration_synthetic import call
    q = f"/sweeps/{sid}/contrasts?a={a}&b={b}&from_s={WINDOW[0]:g}&to_s={WINDOW[1]:g}&margin={MARGIN}"
    if b_sweep is not None:
        q += f"&b_sweep={b_sweep}"
    return call(server, "GET", q)["summary"]


def main():
    data = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "data")
    level4 = {
        "1:1:15": summaries([data / "timeseries-1-1-15-sweep2.csv"]),
        "1:2:25": summaries([data / "timeseries-1-2-25-sweep1.csv"]),
    }
    level5 = {
        "1:1:15": summaries(sorted(data.glob("timeseries-level5-1-1-15-sweep*.csv"))),
        "1:2:25": summaries(sorted(data.glob("timeseries-level5-1-2-25-sweep*.csv"))),
    }
    print(f"Time-averaged domain count over [{WINDOW[0]:g}, {WINDOW[1]:g}] s; margin ±{MARGIN} domains.\n")
    print("| question | n | difference | 95 % CI | permutation p (patterns) | p TOST | equivalent |")
    print("|---|---|---|---|---|---|---|")
    flow = {}
    for level, runs in [("level 4", level4), ("level 5", level5)]:
        for comp, s in runs.items():
            seeds = sorted(seed for (m, seed) in s if m == "nsch" and ("ch", seed) in s)
            ds = [s[("nsch", k)] - s[("ch", k)] for k in seeds]
            flow[(level, comp)] = ds
            print(line(f"{level}, {comp}: nsch − ch (paired)", paired(ds)))
    for model in ["nsch", "ch"]:
        a = [v for (m, _), v in level4["1:1:15"].items() if m == model]
        b = [v for (m, _), v in level4["1:2:25"].items() if m == model]
        print(line(f"level 4, {model}: 1:1:15 − 1:2:25", two_sample(a, b)))
    for comp in ["1:1:15", "1:2:25"]:
        for model in ["nsch", "ch"]:
            a = [v for (m, _), v in level5[comp].items() if m == model]
            b = [v for (m, _), v in level4[comp].items() if m == model]
            print(line(f"{comp}, {model}: level 5 − level 4", two_sample(a, b)))
    print(line("level 4: flow's effect on the ordering", two_sample(flow[("level 4", "1:1:15")],
                                                                     flow[("level 4", "1:2:25")])))
    print()
    for level, runs in [("level 4", level4), ("level 5", level5)]:
        for comp, s in runs.items():
            for model in ["nsch", "ch"]:
                v = [x for (m, _), x in s.items() if m == model]
                print(f"{level} {comp} {model}: mean {statistics.fmean(v):.2f} "
                      f"(min {min(v):.2f}, max {max(v):.2f}, {len(v)} seeds)")


if __name__ == "__main__":
    main()
