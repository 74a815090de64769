#!/usr/bin/env python3
"""Exports what docs/flow-effect.md is drawn from, from a raftsweep server.

    python3 examples/studies/export.py [--server URL] 1-1-15=1,3 1-2-25=2,4 \
        [--scan paper=5 --scan low-d=6 --scan physical=7] \
        [--level5 1-1-15=8 --level5 1-2-25=9,10]

For each composition, the sweeps that hold its cells (the study spec's nsch and ch cells,
and the ch cell run first as its own sweep): stats.csv, results.csv and timeseries.csv
of each, and the
paired contrast nsch − ch between the nsch cell and the ch cell with the most finished
runs (domain count, and rim length in `*-isoline_length_R.csv`); across the
compositions, the Welch contrasts 1:1:15 − 1:2:25 under each model.
Each `--scan NAME=ID` (a level-3 sweep with an nsch and a ch cell) adds its stats.csv and
its paired contrast nsch − ch. Each `--level5 COMPOSITION=ID` (a level-5 sweep with an
nsch and a ch cell) adds its stats.csv, its paired contrasts nsch − ch (both metrics)
and, per model, the contrast level 5 − level 4 against that composition's level-4 cell (Welch: the meshes
differ, so the same seed is a different initial condition), from the first sweep named;
and the timeseries.csv of every sweep named, which report.py pools (more seeds run
later as a sweep of their own).
Files go to examples/studies/data/ (cells.json keeps the entries of earlier exports it
does not rewrite), then report.py prints the tables. Standard library only.
"""

import argparse
import json
import os
import sys
import urllib.parse
import urllib.request
from pathlib import Path

DATA = Path(__file__).parent / "data"
# The metrics of the paired nsch − ch contrasts, and the suffixes of their files.
METRICS = [("domain_count", ""), ("isoline_length_R", "-isoline_length_R")]


def get(base, path):
    with urllib.request.urlopen(f"{base}/api/v1{path}") as r:
        return r.read()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--server", default=os.environ.get("RAFTSWEEP_SERVER", "http://127.0.0.1:8080"))
    ap.add_argument("sweeps", nargs=2, help="COMPOSITION=SWEEP_ID[,SWEEP_ID], e.g. 1-1-15=1,3")
    ap.add_argument("--scan", action="append", default=[], help="NAME=SWEEP_ID")
    ap.add_argument("--level5", action="append", default=[], help="COMPOSITION=SWEEP_ID[,SWEEP_ID]")
    args = ap.parse_args()
    DATA.mkdir(exist_ok=True)
    cells_json = DATA / "cells.json"
    chosen = json.loads(cells_json.read_text()) if cells_json.exists() else {}
    for arg in args.sweeps:
        tag, ids = arg.split("=", 1)
        best = {}
        for sid in ids.split(","):
            for c in json.loads(get(args.server, f"/sweeps/{sid}/cells"))["cells"]:
                key = (c["runs_succeeded"], c["runs"])
                if c["model"] not in best or key > best[c["model"]][0]:
                    best[c["model"]] = (key, sid, c["cell_id"])
            for f in ["stats.csv", "results.csv", "timeseries.csv"]:
                (DATA / f"{Path(f).stem}-{tag}-sweep{sid}.csv").write_bytes(
                    get(args.server, f"/sweeps/{sid}/{f}"))
        if set(best) != {"nsch", "ch"}:
            sys.exit(f"error: {tag}: the sweeps {ids} should hold an nsch and a ch cell")
        chosen[tag] = {m: (sid, cell) for m, (_, sid, cell) in best.items()}
        (na, a), (nb, b) = chosen[tag]["nsch"], chosen[tag]["ch"]
        for metric, suffix in METRICS:
            q = urllib.parse.urlencode({"metric": metric, "a": a, "b": b, "b_sweep": nb})
            (DATA / f"contrast-nsch-ch-{tag}{suffix}.csv").write_bytes(
                get(args.server, f"/sweeps/{na}/contrasts.csv?{q}"))
    for model in ["nsch", "ch"]:
        (sa, a), (sb, b) = chosen["1-1-15"][model], chosen["1-2-25"][model]
        q = urllib.parse.urlencode({"metric": "domain_count", "a": a, "b": b, "b_sweep": sb})
        (DATA / f"contrast-compositions-{model}.csv").write_bytes(get(args.server, f"/sweeps/{sa}/contrasts.csv?{q}"))
    for arg in args.scan:
        name, sid = arg.split("=", 1)
        cells = {c["model"]: c["cell_id"] for c in json.loads(get(args.server, f"/sweeps/{sid}/cells"))["cells"]}
        (DATA / f"stats-scan-{name}.csv").write_bytes(get(args.server, f"/sweeps/{sid}/stats.csv"))
        for metric, _ in METRICS:
            q = urllib.parse.urlencode({"metric": metric, "a": cells["nsch"], "b": cells["ch"]})
            (DATA / f"contrast-scan-{name}-{metric}.csv").write_bytes(get(args.server, f"/sweeps/{sid}/contrasts.csv?{q}"))
        chosen[f"scan {name}"] = {m: (sid, c) for m, c in cells.items()}
    for arg in args.level5:
        tag, ids = arg.split("=", 1)
        sweep_ids = ids.split(",")
        sid = sweep_ids[0]
        # Every level-5 run's samples, for report.py to pool seeds across sweeps.
        for s in sweep_ids:
            (DATA / f"timeseries-level5-{tag}-sweep{s}.csv").write_bytes(
                get(args.server, f"/sweeps/{s}/timeseries.csv"))
        cells = {c["model"]: c["cell_id"] for c in json.loads(get(args.server, f"/sweeps/{sid}/cells"))["cells"]}
        (DATA / f"stats-level5-{tag}.csv").write_bytes(get(args.server, f"/sweeps/{sid}/stats.csv"))
        for metric, suffix in METRICS:
            q = urllib.parse.urlencode({"metric": metric, "a": cells["nsch"], "b": cells["ch"]})
            (DATA / f"contrast-nsch-ch-level5-{tag}{suffix}.csv").write_bytes(
                get(args.server, f"/sweeps/{sid}/contrasts.csv?{q}"))
        for model, cell in cells.items():
            sb, b = chosen[tag][model]
            q = urllib.parse.urlencode({"metric": "domain_count", "a": cell, "b": b, "b_sweep": sb})
            (DATA / f"contrast-levels-{tag}-{model}.csv").write_bytes(get(args.server, f"/sweeps/{sid}/contrasts.csv?{q}"))
        chosen[f"level 5 {tag}"] = {m: (sid, c) for m, c in cells.items()}
    cells_json.write_text(json.dumps(chosen, indent=1) + "\n")
    print(f"wrote {len(list(DATA.glob('*')))} files to {DATA}")


if __name__ == "__main__":
    main()
