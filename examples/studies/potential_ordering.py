#!/usr/bin/env python3
"""Does the biased bulk potential alone order the compositions as published?

    python3 examples/studies/potential_ordering.py [--server URL] [--level 3]
    python3 examples/studies/potential_ordering.py --offline   # from the exported file

A 2021 version of the published code used f0'(c) = c(c-1)(c-a) with a = 0.125 instead
of the symmetric a = 0.5 (docs/flow-effect.md, "What the published code does"). Under
the symmetric well, Cahn-Hilliard alone cannot tell a = 0.29 from 0.71 apart; the biased
well can. This runs `ch` (no flow: the potential alone) for both compositions and both
potentials, 10 seeds each (seeds 1-10), level 3 by default, to 150 s, and asks the
service for the summary contrasts over the microscopy window [40, 135] s with a margin
of 0.5 domains (docs/flow-effect.md, "One number per question"):
- the ordering under each potential: 1:1:15 - 1:2:25 (independent samples);
- the potential's effect in each composition: a = 0.125 (and its mirror 0.875) - a = 0.5
  (paired: same seeds, same initial fields);
and computes here, from the runs' time series, the potential's effect on the ordering
(the per-seed effects of one composition against the other's, exact two-sample
permutation test, as window_tests.py does).

`--level5` reads the level-5 check instead: `ch`, a = 0.125 only, seeds 1-4 per
composition, to 135 s (two sweeps submitted with seeds 1-2 and grown by seeds 3-4 with
`raftsweep extend ID --add 3,4`, hence their names), and asks for the same ordering
summary.

A server with workers must be running; the script resumes by sweep name. Exports to
examples/studies/data/potential-ordering/. Standard library only.
"""

import argparse
import json
import sys
from pathlib import Path

from calibration_synthetic import call, find, wait
from window_tests import MARGIN, WINDOW, held_average, line, service_row, summary_contrast, two_sample

OUT = Path(__file__).parent / "data" / "potential-ordering"
TIMES = [1, 5, 10, 15, 20, 30, 40, 50, 60, 70, 80, 90, 100, 110, 120, 135, 150]
# 0.875 is the mirror image of 0.125 (f0'(1 - c) = -f0'(c) with a -> 1 - a): the same
# bias with the phases' labels swapped, as if c = 1 were l_d.
ROOTS = [0.5, 0.125, 0.875]
COMPOSITIONS = ["1:1:15", "1:2:25"]


def sweep(server, comp, root, level):
    name = f"potential ordering, {comp}, a={root:g}, level {level}"
    s = find(call(server, "GET", "/sweeps?limit=200")["items"], name)
    if s is None:
        solver = {"t_final_s": 150, "output_times_s": TIMES, "min_domain_area_um2": 0.2,
                  "threads": 1}
        if root != 0.5:
            solver["potential_root"] = root
        s = call(server, "POST", "/sweeps", {
            "name": name, "composition": comp, "model": "ch", "level": level,
            "seeds": {"count": 10, "start": 1}, "priority": 20, "solver": solver})
        print(f"sweep {s['id']} ({name}) submitted", file=sys.stderr)
    return s["id"]


def cell(server, sid):
    return call(server, "GET", f"/sweeps/{sid}/cells")["cells"][0]["cell_id"]


def summary(server, sid, b_sid):
    return summary_contrast(server, sid, cell(server, sid), cell(server, b_sid), b_sweep=b_sid)


def averages(server, sid):
    out = {}
    for r in call(server, "GET", f"/sweeps/{sid}/runs?limit=100")["items"]:
        ts = call(server, "GET", f"/runs/{r['id']}/timeseries")["samples"]
        out[r["seed"]] = held_average([(x["t_s"], x["domain_count"]) for x in ts], *WINDOW)
    return out


def report(r):
    print(f"`ch`, level {r['level']}, 10 seeds per cell; each seed's domain count averaged over "
          f"[{WINDOW[0]:g}, {WINDOW[1]:g}] s; margin ±{MARGIN} domains.\n")
    print("| question | n | difference | 95 % CI | permutation p (patterns) | p TOST | equivalent |")
    print("|---|---|---|---|---|---|---|")
    for q, s in r["summaries"].items():
        print(line(q, service_row(s)))
    for q, row in r["interaction"].items():
        print(line(q, row))
    print()
    for key, v in r["means"].items():
        print(f"{key}: mean {v[0]:.2f} (min {v[1]:.2f}, max {v[2]:.2f})")


LEVEL5 = {c: f"potential ordering, {c}, a=0.125, level 5, seeds 1-2" for c in COMPOSITIONS}


def level5(server):
    sids = {c: find(call(server, "GET", "/sweeps?limit=200")["items"], n)["id"] for c, n in LEVEL5.items()}
    for sid in sids.values():
        wait(f"sweep {sid}", lambda sid=sid: sid if call(server, "GET", f"/sweeps/{sid}")["state"] == "completed" else None)
    avg = {c: averages(server, sid) for c, sid in sids.items()}
    return {"level": 5, "sweeps": sids, "averages": avg,
            "summary": summary(server, sids["1:1:15"], sids["1:2:25"])}


def level5_report(r):
    s = r["summary"]
    print(f"level 5, ch, a = 0.125, seeds {sorted(int(k) for k in r['averages']['1:1:15'])}: "
          f"1:1:15 − 1:2:25 over [{WINDOW[0]:g}, {WINDOW[1]:g}] s\n")
    print("| question | n | difference | 95 % CI | permutation p (patterns) | p TOST | equivalent |")
    print("|---|---|---|---|---|---|---|")
    print(line("a = 0.125: 1:1:15 − 1:2:25", service_row(s)))
    for c, v in r["averages"].items():
        print(f"{c}: " + ", ".join(f"seed {k}: {x:.2f}" for k, x in sorted(v.items(), key=lambda kv: int(kv[0]))))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--server", default="http://127.0.0.1:8080")
    ap.add_argument("--level", type=int, default=3)
    ap.add_argument("--offline", action="store_true")
    ap.add_argument("--level5", action="store_true", help="the level-5 check of a = 0.125")
    a = ap.parse_args()
    if a.level5:
        path = OUT / "potential-ordering-level5.json"
        if not a.offline:
            OUT.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(level5(a.server), indent=1) + "\n")
        level5_report(json.loads(path.read_text()))
        return
    path = OUT / f"potential-ordering-level{a.level}.json"
    if a.offline:
        report(json.loads(path.read_text()))
        return
    sids = {(c, root): sweep(a.server, c, root, a.level) for c in COMPOSITIONS for root in ROOTS}
    for key, sid in sids.items():
        wait(f"sweep {sid}", lambda sid=sid: sid if call(a.server, "GET", f"/sweeps/{sid}")["state"] == "completed" else None)
    summaries = {}
    for root in ROOTS:
        summaries[f"a = {root:g}: 1:1:15 − 1:2:25"] = summary(a.server, sids[("1:1:15", root)], sids[("1:2:25", root)])
    for root in ROOTS[1:]:
        for c in COMPOSITIONS:
            summaries[f"{c}: a = {root:g} − a = 0.5 (paired)"] = summary(a.server, sids[(c, root)], sids[(c, 0.5)])
    avg = {k: averages(a.server, sid) for k, sid in sids.items()}
    interaction = {}
    for root in ROOTS[1:]:
        effect = {c: [avg[(c, root)][s] - avg[(c, 0.5)][s] for s in sorted(avg[(c, 0.5)])] for c in COMPOSITIONS}
        interaction[f"a = {root:g}: its effect on the ordering"] = two_sample(effect["1:1:15"], effect["1:2:25"])
    means = {f"{c}, a = {root:g}": (sum(v.values()) / len(v), min(v.values()), max(v.values()))
             for (c, root), v in avg.items()}
    r = {"level": a.level, "sweeps": {f"{c} a={root:g}": sid for (c, root), sid in sids.items()},
         "summaries": summaries, "interaction": interaction,
         "means": means, "averages": {f"{c} a={root:g}": v for (c, root), v in avg.items()}}
    OUT.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(r, indent=1) + "\n")
    report(r)


if __name__ == "__main__":
    main()
