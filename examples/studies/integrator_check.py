#!/usr/bin/env python3
"""The level-4 flow-effect study cells (10 seeds, k = 1, to 4000 s) run again with the
current integrator, against the committed runs of the previous one (docs/flow-effect.md,
"The integrator since these studies").

    python3 examples/studies/integrator_check.py --server URL 1-1-15=ID 1-2-25=ID \
        level5-1-1-15=ID level5-1-2-25=ID
    python3 examples/studies/integrator_check.py --offline

The level-4 sweeps are examples/studies/flow-1-1-15-level4.json and
flow-1-2-25-level4.json submitted as they are; the level-5 ones are
integrator-check-level5-1-1-15.json and -1-2-25.json (seed 1, nsch, the level-5 study's
outputs to 200 s), and -1-2-25-tol1e-6.json (exported as level5-1-2-25-tol1e-6=ID) its
first 0.05 s at a tenth of the step tolerance. Their stats, results and timeseries go to
examples/studies/data/integrator-check/. Printed per sweep and model (only from
finished runs, so a sweep still running is compared on the seeds it has):
- the new cross-seed mean domain count at every output time against the previous
  integrator's 95 % interval (mean ± t·s/√n over its 10 seeds), and how many are inside;
- per seed, new − old: at how many outputs the count differs, and by at most how much;
  the largest relative difference of the rim length;
- the pre-declared summary (each seed's count held over [40, 135] s,
  window_tests.py): new − old paired by seed (both integrators start each seed from the
  same field), with the exact sign-flip test and TOST at ±0.5 domains.
Standard library only; every number is read from the exported files or computed here.
"""

import argparse
import math
import os
import statistics
import sys
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from report import rows, t_quantile  # noqa: E402
from window_tests import WINDOW, held_average, line, paired  # noqa: E402

DATA = Path(__file__).parent / "data"
OUT = DATA / "integrator-check"
# The previous integrator's study sweeps (level 4: every cell has 10 seeds; level 5:
# seeds 1-3, of which seed 1 is run again).
OLD = {"1-1-15": "sweep2", "1-2-25": "sweep1",
       "level5-1-1-15": "sweep4", "level5-1-2-25": "sweep5"}
FINISHED = ("succeeded", "reused")


def export(server, comp, sid):
    OUT.mkdir(parents=True, exist_ok=True)
    for f in ["stats.csv", "results.csv", "timeseries.csv"]:
        with urllib.request.urlopen(f"{server}/api/v1/sweeps/{sid}/{f}") as r:
            (OUT / f"{Path(f).stem}-{comp}.csv").write_bytes(r.read())


def series(ts_path, results_path=None):
    """{(model, seed): {t: (domain_count, isoline_length_R)}} of the finished runs."""
    done = None
    if results_path is not None:
        done = {r["run_id"] for r in rows(results_path) if r["state"] in FINISHED}
    out = {}
    for r in rows(ts_path):
        if done is not None and r["run_id"] not in done:
            continue
        out.setdefault((r["model"], int(r["seed"])), {})[float(r["t_s"])] = (
            float(r["domain_count"]), float(r["isoline_length_R"]))
    return out


def steps_at(ts_path, model, seed, t):
    """The accepted steps of one run up to output time t (None without that output)."""
    if not ts_path.exists():
        return None
    for r in rows(ts_path):
        if r["model"] == model and int(r["seed"]) == seed and float(r["t_s"]) == t:
            return int(r["step"])
    return None


def finer(comp, model, new, old):
    """The seed-1 run at a tenth of the step tolerance (integrator-check-level5-*-tol1e-6.json,
    exported as timeseries-<comp>-tol1e-6.csv) beside the default and the previous
    integrator, at its output times: which of the two is converged where they differ."""
    path = OUT / f"timeseries-{comp}-tol1e-6.csv"
    if not path.exists():
        return
    fine = series(path).get((model, 1), {})
    a, b = new[(model, 1)], old[(model, 1)]
    print("At a tenth of the step tolerance (tol 1e-6), seed 1:\n")
    print("| t (s) | count, tol 1e-6 | count, default | count, previous | rim, default − tol 1e-6 |")
    print("|---|---|---|---|---|")
    for t in sorted(fine):
        if t in a and t in b and t > 0:
            rel = (a[t][1] - fine[t][1]) / fine[t][1]
            print(f"| {t:g} | {fine[t][0]:.0f} | {a[t][0]:.0f} | {b[t][0]:.0f} | {100 * rel:+.2f} % |")
    print()


def compare(comp):
    old = series(DATA / f"timeseries-{comp}-{OLD[comp]}.csv")
    new = series(OUT / f"timeseries-{comp}.csv", OUT / f"results-{comp}.csv")
    level5 = comp.startswith("level5-")
    label = comp.removeprefix("level5-").replace("-", ":")
    print(f"\n### {label}" + (", level 5, seed 1" if level5 else ", level 4") + "\n")
    for model in ["nsch"] if level5 else ["nsch", "ch"]:
        seeds = sorted(s for (m, s) in new if m == model and (m, s) in old)
        if not seeds:
            print(f"{model}: no finished run yet\n")
            continue
        old_seeds = sorted(s for (m, s) in old if m == model)
        times = sorted(set.intersection(*(set(new[(model, s)]) for s in seeds)))
        # Level 5 has one seed: its criterion is the run itself, ±1 domain and 1 % in
        # rim length at every output time (below the per-seed table).
        if not level5 and len(seeds) < len(old_seeds):
            # A subset's mean against the whole sample's interval says nothing.
            print(f"**{model}**, {len(seeds)} of {len(old_seeds)} seeds run again (the interval "
                  f"check waits for all {len(old_seeds)}).\n")
        elif not level5:
            outside = []
            for t in times:
                xs = [old[(model, s)][t][0] for s in old_seeds]
                m = statistics.fmean(xs)
                half = t_quantile(0.975, len(xs) - 1) * statistics.stdev(xs) / math.sqrt(len(xs))
                nm = statistics.fmean(new[(model, s)][t][0] for s in seeds)
                if not m - half - 1e-12 <= nm <= m + half + 1e-12:
                    outside.append(f"{t:g} s: {nm:.2f} outside [{m - half:.2f}, {m + half:.2f}]")
            print(f"**{model}**, all {len(seeds)} seeds run again: new mean count inside the "
                  f"previous 95 % interval at {len(times) - len(outside)} of {len(times)} output "
                  f"times" + (f" ({'; '.join(outside)})" if outside else "") + ".\n")
        print("| seed | outputs with another count | count differences (t: new − old) | largest rim-length difference |")
        print("|---|---|---|---|")
        for s in seeds:
            a, b = new[(model, s)], old[(model, s)]
            diffs = [(t, a[t][0] - b[t][0]) for t in times if a[t][0] != b[t][0]]
            rim, at = max((abs(a[t][1] - b[t][1]) / b[t][1], t) for t in times if b[t][1] > 0)
            listed = ", ".join(f"{t:g} s: {d:+.0f}" for t, d in diffs) or "none"
            print(f"| {s} | {len(diffs)} of {len(times)} | {listed} | {100 * rim:.2f} % at {at:g} s |")
            if level5:
                worst = max((abs(d) for _, d in diffs), default=0)
                rims = sum(1 for t in times if b[t][1] > 0 and abs(a[t][1] - b[t][1]) > 0.01 * b[t][1])
                print(f"\nWithin ±1 domain at every output: {'yes' if worst <= 1 else 'no'} "
                      f"(largest difference {worst:.0f}); rim length within 1 %: "
                      f"{'yes' if rims == 0 else 'no'} ({rims} of {len(times)} outputs outside).")
        if level5:
            print()
            level4 = steps_at(OUT / f"timeseries-{label.replace(':', '-')}.csv", model, 1, 200.0)
            level5_steps = steps_at(OUT / f"timeseries-{comp}.csv", model, 1, 200.0)
            if level4 and level5_steps:
                print(f"Steps to 200 s: {level5_steps:,} (the recomputed level-4 cell's seed 1: "
                      f"{level4:,}, ratio {level5_steps / level4:.2f}).\n")
            finer(comp, model, new, old)
            continue
        # Where a seed keeps its count, how far the rim length moved, before the window and
        # from it on (the mergers that moved are in the table above).
        same = [(abs(new[(model, s)][t][1] - old[(model, s)][t][1]) / old[(model, s)][t][1], t)
                for s in seeds for t in times
                if old[(model, s)][t][1] > 0 and new[(model, s)][t][0] == old[(model, s)][t][0]]
        early = max((r for r, t in same if t < WINDOW[0]), default=0.0)
        late = max((r for r, t in same if t >= WINDOW[0]), default=0.0)
        print(f"\nWhere a seed's count is the same, its rim length differs by at most "
              f"{100 * early:.1f} % before {WINDOW[0]:g} s and {100 * late:.1f} % from then on.")
        ds = []
        for s in seeds:
            va = held_average([(t, v[0]) for t, v in new[(model, s)].items()], *WINDOW)
            vb = held_average([(t, v[0]) for t, v in old[(model, s)].items()], *WINDOW)
            ds.append(va - vb)
        print("\n| question | n | new − old | 95 % interval | permutation p (patterns) | TOST p | equivalent at ±0.5 |")
        print("|---|---|---|---|---|---|---|")
        print(line(f"{model}, count held over [{WINDOW[0]:g}, {WINDOW[1]:g}] s", paired(ds)))
        print()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--server", default=os.environ.get("RAFTSWEEP_SERVER", "http://127.0.0.1:8080"))
    ap.add_argument("--offline", action="store_true", help="only compare the exported files")
    ap.add_argument("sweeps", nargs="*", help="NAME=SWEEP_ID, e.g. 1-1-15=1 (with --offline: NAME)")
    args = ap.parse_args()
    comps = []
    for arg in args.sweeps:
        comp, _, sid = arg.partition("=")
        if not args.offline:
            export(args.server, comp, sid)
        base = comp.removesuffix("-tol1e-6")
        if base not in comps:
            comps.append(base)
    if not comps:
        comps = sorted(c for c in OLD if (OUT / f"timeseries-{c}.csv").exists())
    if not comps:
        sys.exit(f"error: nothing exported in {OUT}")
    for comp in comps:
        compare(comp)


if __name__ == "__main__":
    main()
