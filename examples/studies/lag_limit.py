#!/usr/bin/env python3
"""The lagging step limit scaled with k, measured against today's ½ τ_B
(docs/performance.md, "Whole runs of the published problem").

    python3 examples/studies/lag_limit.py --server URL default=ID k1-25=ID k10-2.5=ID
    python3 examples/studies/lag_limit.py --offline

The sweeps are examples/studies/lag-limit-*.json (level 4, 1:1:15, seed 1, nsch, to
4000 s): `default` holds k = 1 and 10 at the default limit, `k1-25` k = 1 with
`flow_lag_step_limit` 25 and `k10-2.5` k = 10 with 2.5, the values ½·max(1, 50/k) of
the linear estimate. Their results and timeseries go to
examples/studies/data/lag-limit/. Printed per k: steps, rejected steps, flow solves (the
last sample's stokes_solves: the coupled steps' solves and the initial one),
the cost at the standalone runs' per-step rates (the sweeps' wall times are upper
bounds: the cores were shared), the area drift, outputs at which Σ'E_CH + KE rose, and
against the default run the outputs with another domain count and the largest
rim-length difference. Standard library only; every number is read from the exported
files or computed here.
"""

import argparse
import os
import sys
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from report import rows  # noqa: E402
from scan_k import PER_FLOW_SOLVE_S, PER_STEP_S  # noqa: E402

OUT = Path(__file__).parent / "data" / "lag-limit"
LIMITS = {"default": 0.5, "k1-25": 25.0, "k10-2.5": 2.5}


def export(server, tag, sid):
    OUT.mkdir(parents=True, exist_ok=True)
    for f in ["results.csv", "timeseries.csv"]:
        with urllib.request.urlopen(f"{server}/api/v1/sweeps/{sid}/{f}") as r:
            (OUT / f"{Path(f).stem}-{tag}.csv").write_bytes(r.read())


def runs():
    """{(k, limit): (result row, [timeseries rows])} of the finished runs."""
    out = {}
    for tag, limit in LIMITS.items():
        path = OUT / f"results-{tag}.csv"
        if not path.exists():
            continue
        series = {}
        for r in rows(OUT / f"timeseries-{tag}.csv"):
            series.setdefault(r["run_id"], []).append(r)
        for r in rows(path):
            if r["state"] == "succeeded":
                out[(float(r["line_tension_scale"]), limit)] = (r, series[r["run_id"]])
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--server", default=os.environ.get("RAFTSWEEP_SERVER", "http://127.0.0.1:8080"))
    ap.add_argument("--offline", action="store_true", help="only compare the exported files")
    ap.add_argument("sweeps", nargs="*", help="TAG=SWEEP_ID with TAG one of " + ", ".join(LIMITS))
    args = ap.parse_args()
    if not args.offline:
        for arg in args.sweeps:
            tag, sid = arg.split("=", 1)
            if tag not in LIMITS:
                sys.exit(f"error: unknown tag {tag!r} (one of {', '.join(LIMITS)})")
            export(args.server, tag, sid)
    done = runs()
    if not done:
        sys.exit(f"error: no finished run exported in {OUT}")
    print("| k | limit (τ_B) | steps | rejected | flow solves | cost at the standalone rates | "
          "area drift | energy rises | outputs with another count than the default | "
          "largest rim-length difference |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for (k, limit), (r, ts) in sorted(done.items()):
        steps, solves = int(r["final_step"]), int(r["final_stokes_solves"])
        cost = PER_STEP_S * steps + PER_FLOW_SOLVE_S * solves
        a0 = float(ts[0]["area_fraction"])
        drift = max(abs(float(s["area_fraction"]) - a0) for s in ts)
        energy = [float(s["energy_total"]) for s in ts]
        rises = sum(1 for x, y in zip(energy, energy[1:]) if y > x)
        versus, rim = "–", "–"
        base = done.get((k, LIMITS["default"]))
        if base is not None and limit != LIMITS["default"]:
            b = {float(s["t_s"]): s for s in base[1]}
            diffs, worst = [], (0.0, 0.0)
            for s in ts:
                t = float(s["t_s"])
                if t not in b:
                    continue
                d = int(s["domain_count"]) - int(b[t]["domain_count"])
                if d:
                    diffs.append(f"{t:g} s: {d:+d}")
                lb = float(b[t]["isoline_length_R"])
                if lb > 0:
                    worst = max(worst, (abs(float(s["isoline_length_R"]) - lb) / lb, t))
            versus = ", ".join(diffs) or "none"
            rim = f"{100 * worst[0]:.2f} % at {worst[1]:g} s"
        print(f"| {k:g} | {limit:g} | {steps:,} | {r['final_rejected_steps']} | {solves:,} | "
              f"{cost:.0f} s | {drift:.1e} | {rises} | {versus} | {rim} |")


if __name__ == "__main__":
    main()
