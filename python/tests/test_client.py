"""The client against a real raftsweep-server: a temporary SQLite database with two
tokens, two in-process worker slots, and sweeps small enough to finish in a second.

The server binary is ``RAFTSWEEP_SERVER_BIN`` (default ``target/debug/raftsweep-server``
of the checkout, which ``cargo test --workspace`` builds).
"""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import raftsweep
from raftsweep import CalibrationError, Client, RaftsweepError, SweepError

REPO = Path(__file__).resolve().parents[2]
SERVER_BIN = Path(os.environ.get("RAFTSWEEP_SERVER_BIN", "target/debug/raftsweep-server"))
if not SERVER_BIN.is_absolute():
    SERVER_BIN = REPO / SERVER_BIN

T_FINAL_S, EVERY_S = 0.2, 0.1
OUTPUTS = 3  # t = 0, 0.1, 0.2


def small_sweep(cells=2, seeds=2, t_final_s=T_FINAL_S, every_s=EVERY_S, name="python"):
    """tests/e2e/helpers.rs `small_sweep` at level 1: `cells` values of eta_lo."""
    return {
        "name": name,
        "composition": "1:1:15",
        "temperature_c": 25,
        "eta_lo_pa_s_m": [1e-8 * (i + 1) for i in range(cells)],
        "eta_ld_pa_s_m": [3e-9],
        "line_tension_pn": [1.4],
        "seeds": {"count": seeds, "start": 1},
        "solver": {"model": "ch", "level": 1, "t_final_s": t_final_s, "output_every_s": every_s},
    }


def create_token(db, role, name):
    """`raftsweep-server token create`: the secret is the last line it prints."""
    out = subprocess.run(
        [str(SERVER_BIN), "token", "create", "--db", str(db), "--role", role, "--name", name],
        check=True, capture_output=True, text=True, timeout=60,
    )
    return out.stdout.strip().splitlines()[-1]


class Server:
    def __init__(self, url, log, submit_token, read_token):
        self.url, self.log = url, log
        self.submit_token, self.read_token = submit_token, read_token

    def logs(self):
        return self.log.read_text(errors="replace")


@pytest.fixture(scope="session")
def server(tmp_path_factory):
    if not SERVER_BIN.exists():
        pytest.fail(f"{SERVER_BIN} is missing: build it with `cargo test --workspace` "
                    "or set RAFTSWEEP_SERVER_BIN")
    workdir = tmp_path_factory.mktemp("server")
    db = workdir / "raftsweep.db"
    submit_token = create_token(db, "submit", "python-submit")
    read_token = create_token(db, "read", "python-read")
    out, log = workdir / "server.out", workdir / "server.log"
    with open(out, "wb") as stdout, open(log, "wb") as stderr:
        proc = subprocess.Popen(
            [str(SERVER_BIN), "--db", str(db), "--listen", "127.0.0.1:0",
             "--local-workers", "2",
             # A cancelled run stops at its worker's next heartbeat.
             "--heartbeat-every-s", "0.5", "--lease-ttl-s", "5"],
            stdout=stdout, stderr=stderr, stdin=subprocess.DEVNULL,
        )
    try:
        deadline = time.monotonic() + 60
        url = None
        while url is None:
            first = out.read_text().splitlines()[:1]
            if first and first[0].startswith("listening on "):
                url = first[0][len("listening on "):].strip()
            elif proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"the server did not start (exit {proc.poll()}):\n"
                            f"{log.read_text(errors='replace')}")
            else:
                time.sleep(0.05)
        yield Server(url, log, submit_token, read_token)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture
def client(server, monkeypatch):
    for var in ("RAFTSWEEP_SERVER", "RAFTSWEEP_TOKEN", "RAFTSWEEP_TOKEN_FILE"):
        monkeypatch.delenv(var, raising=False)
    return Client(server.url, token=server.submit_token)


@pytest.fixture(scope="session")
def done(server):
    """A finished sweep of 2 cells x 2 seeds x 3 outputs."""
    c = Client(server.url, token=server.submit_token)
    sweep = c.submit(small_sweep())
    assert sweep["state"] == "active" and sweep["runs"] == 4 and sweep["cells"] == 2
    view = c.wait(sweep["id"], progress=False, poll_s=0.1, timeout_s=60)
    assert view["counts"]["succeeded"] == 4, server.logs()
    return view


def test_submit_and_wait_return_the_sweep(done):
    assert done["state"] == "completed"
    assert done["runs"] == 4 and done["progress"] == 1.0
    assert done["created_by"] == "python-submit"


def test_stats_have_one_row_per_cell_and_output_with_finite_values(client, done):
    df = client.stats(done["id"], metric="domain_count")
    assert len(df) == done["cells"] * OUTPUTS
    for col in ["cell_id", "model", "level", "eta_lo_pa_s_m", "eta_ld_pa_s_m",
                "line_tension_pn", "output_index", "t_s", "n_seeds",
                "domain_count_mean", "domain_count_min", "domain_count_max",
                "domain_count_std"]:
        assert col in df.columns, col
    assert not any(c.startswith("perimeter_R") for c in df.columns)
    values = df[["domain_count_mean", "domain_count_min", "domain_count_max",
                 "domain_count_std"]]
    assert np.isfinite(values.to_numpy(dtype=float)).all()
    assert (df.domain_count_min <= df.domain_count_mean).all()
    assert (df.domain_count_mean <= df.domain_count_max).all()
    assert (df.n_seeds == 2).all()
    assert sorted(df.t_s.unique()) == pytest.approx([0.0, 0.1, 0.2])

    both = client.stats(done["id"], metric=["domain_count", "perimeter_R"])
    assert {"domain_count_mean", "perimeter_R_mean"} <= set(both.columns)
    every = client.stats(done["id"], metric=None)
    assert "energy_ch_max" in every.columns and len(every) == len(df)


def test_timeseries_has_one_row_per_run_and_output(client, done):
    df = client.timeseries(done["id"])
    assert len(df) == done["runs"] * OUTPUTS
    assert {"run_id", "cell_id", "seed", "output_index", "t_s", "domain_count"} <= set(df.columns)
    assert df.groupby("run_id").size().tolist() == [OUTPUTS] * done["runs"]
    # Cell ids stay text (16 hex digits) and match the cells listing.
    cells = client.cells(done["id"])
    assert set(df.cell_id) == set(cells.cell_id)
    assert all(isinstance(c, str) and len(c) == 16 for c in df.cell_id)

    results = client.results(done["id"])
    assert len(results) == done["runs"] and (results.state == "succeeded").all()


def test_runs_follow_every_page(client, done):
    client.page_size = 1
    df = client.runs(done["id"])
    assert len(df) == 4 and df.id.is_unique and df.id.is_monotonic_increasing
    assert (df.state == "succeeded").all()
    assert {"cell_id", "seed", "progress_t_s", "attempts_used"} <= set(df.columns)
    assert client.runs(done["id"], state="failed").empty
    run = client.run(int(df.id.iloc[0]))
    assert run["state"] == "succeeded" and run["sweep_id"] == done["id"]

    sweeps = client.sweeps()
    assert done["id"] in set(sweeps.id)


def test_cells_carry_parameters_and_dimensionless_numbers(client, done):
    df = client.cells(done["id"])
    assert df.position.tolist() == [0, 1]
    assert df.eta_lo_pa_s_m.tolist() == pytest.approx([1e-8, 2e-8])
    assert "dimensionless_peclet" in df.columns and (df.runs_succeeded == 2).all()


def test_a_bad_spec_raises_naming_the_field(client):
    spec = small_sweep()
    spec["solver"]["level"] = 99
    spec["seeds"] = {"count": 0, "start": 1}
    with pytest.raises(RaftsweepError) as e:
        client.submit(spec)
    assert e.value.status == 422
    fields = [f for f, _ in e.value.errors]
    assert "/solver/level" in fields and "/seeds/count" in fields
    assert "/solver/level: must be in 1..=7, got 99" in str(e.value)

    with pytest.raises(RaftsweepError) as e:
        client.stats(1, metric="no_such_metric")
    assert e.value.status == 422 and "metric" in str(e.value)
    with pytest.raises(RaftsweepError) as e:
        client.sweep(999999)
    assert e.value.status == 404 and "no sweep 999999" in str(e.value)


def test_submit_takes_a_file_and_an_idempotency_key(client, tmp_path):
    spec = tmp_path / "sweep.json"
    spec.write_text(json.dumps(small_sweep(cells=1, seeds=1, name="file")))
    first = client.submit(spec, idempotency_key="python-test-key")
    again = client.submit(str(spec), idempotency_key="python-test-key")
    assert again["id"] == first["id"] and first["name"] == "file"
    client.wait(first["id"], progress=False, poll_s=0.1, timeout_s=60)


def test_add_seeds_grows_the_runs(client, server):
    sweep = client.submit(small_sweep(cells=1, seeds=2, name="seeds"))
    client.wait(sweep["id"], progress=False, poll_s=0.1, timeout_s=60)
    reply = client.add_seeds(sweep["id"], total=3)
    assert reply["runs_changed"] == 1 and reply["sweep"]["runs"] == 3
    assert client.add_seeds(sweep["id"], seeds=[3])["runs_changed"] == 0
    assert client.add_seeds(sweep["id"], seeds=[10, 11])["runs_changed"] == 2
    view = client.wait(sweep["id"], progress=False, poll_s=0.1, timeout_s=60)
    # Seeds 1 and 2 of this cell ran in `done` already: a server that reuses results
    # counts them `reused`.
    with_result = view["counts"]["succeeded"] + view["counts"].get("reused", 0)
    assert view["runs"] == 5 and with_result == 5, server.logs()
    assert sorted(client.runs(sweep["id"]).seed) == [1, 2, 3, 10, 11]
    assert (client.stats(sweep["id"]).n_seeds == 5).all()
    with pytest.raises(RaftsweepError) as e:
        client.add_seeds(sweep["id"], total=2)
    assert e.value.status == 422 and "/total" in str(e.value)


def test_a_repeated_sweep_reuses_results_and_pools_across_sweeps(client):
    def spec(name, start):
        # Viscosities no other test uses: these cells' runs are this test's only.
        doc = small_sweep(name=name)
        doc["eta_lo_pa_s_m"] = [7e-8, 8e-8]
        doc["seeds"] = {"count": 2, "start": start}
        return doc

    for name, start in (("first", 1), ("later seeds", 20)):
        view = client.wait(client.submit(spec(name, start))["id"], progress=False, poll_s=0.1, timeout_s=60)
        assert view["counts"]["succeeded"] == 4
    # The first again: every run served from its results, completed at once.
    again = client.submit(spec("again", 1))
    assert again["state"] == "completed" and again["counts"]["reused"] == 4
    assert again["normalized"]["estimate"]["reused_runs"] == 4
    runs = client.runs(again["id"])
    assert (runs.state == "reused").all() and runs.reused_from.notna().all()
    own = client.stats(again["id"])
    assert (own.n_seeds == 2).all()
    # Pooled by identity: the four distinct seeds, the reused copies counted once.
    pooled = client.stats(again["id"], pool=True)
    assert (pooled.n_seeds == 4).all() and list(pooled.identity) == list(own.identity)
    cells = client.cells(again["id"]).cell_id
    contrast = client.contrasts(again["id"], a=cells[0], b=cells[1], pool=True)
    assert contrast.attrs["pool"] == "identity" and (contrast.n_a == 4).all()


def test_envelope_compares_observations_with_the_band(client, done):
    stats = client.stats(done["id"])
    cell0 = stats.cell_id.iloc[0]
    at = stats[(stats.cell_id == cell0) & (stats.output_index == 1)].iloc[0]
    observed = pd.DataFrame([
        {"t_s": 0.1, "metric": "domain_count", "value": at.domain_count_mean,
         "cell_id": cell0, "label": "inside"},
        {"t_s": 0.15, "metric": "domain_count", "value": 1000.0, "cell_id": None,
         "label": "far"},
    ])
    stored = client.observe(done["id"], observed, replace=True)
    assert stored["stored"] == 2
    assert len(client.observations(done["id"])) == 2

    env = client.envelope(done["id"])
    # The first row is compared with its cell, the second with both.
    assert len(env) == 3
    for col in ["observation_id", "cell_id", "label", "t_s", "value", "n_seeds",
                "min", "mean", "max", "inside"]:
        assert col in env.columns, col
    assert env[env.label == "inside"].inside.tolist() == [True]
    assert env[env.label == "far"].inside.tolist() == [False, False]
    assert env.attrs["overall"]["compared"] == 3 and env.attrs["overall"]["inside"] == 1
    assert {f["key"] for f in env.attrs["by_label"]} == {"inside", "far"}
    only = client.envelope(done["id"], cell_id=cell0)
    assert set(only.cell_id) == {cell0} and len(only) == 2
    # Scored: both cells (the "far" row meets both), ranked, cell 0 first (it also has
    # the row on its mean).
    scores = client.scores(done["id"])
    assert list(scores["rank"]) == [1, 2] and scores.cell_id.iloc[0] == cell0
    assert (scores.crps.diff().dropna() >= 0).all() and "CRPS" in scores.attrs["score"]

    with pytest.raises(RaftsweepError) as e:
        client.observe(done["id"], [{"t_s": -1, "metric": "domain_count", "value": 1}])
    assert e.value.status == 422 and any(f.startswith("/0") for f, _ in e.value.errors)
    assert client.delete_observations(done["id"])["deleted"] == 2
    assert client.envelope(done["id"]).empty


def test_contrasts_of_two_cells(client, done):
    a, b = client.cells(done["id"]).cell_id
    df = client.contrasts(done["id"], a=a, b=b)
    assert len(df) == OUTPUTS
    assert list(df.columns[:9]) == ["t_s", "n_a", "n_b", "mean_a", "mean_b", "difference",
                                    "ci_low", "ci_high", "df"]
    assert (df.difference == df.mean_a - df.mean_b).all()
    assert df.attrs["method"] == "paired" and df.attrs["confidence"] == 0.95
    assert df.attrs["a"]["cell_id"] == a and df.attrs["b"]["cell_id"] == b
    with pytest.raises(RaftsweepError) as e:
        client.contrasts(done["id"], a=a, b="nope")
    assert e.value.status == 422 and e.value.errors[0][0] == "b"
    assert "summary" not in df.attrs
    s = client.contrasts(done["id"], a=a, b=b, window=(0, T_FINAL_S), margin=1e6).attrs["summary"]
    assert (s["from_s"], s["to_s"], s["n"], s["margin"]) == (0, T_FINAL_S, 2, 1e6)
    assert s["permutations"] == 4 and s["exact"]
    with pytest.raises(RaftsweepError) as e:
        client.contrasts(done["id"], a=a, b=b, window=(0, T_FINAL_S), margin=0)
    assert e.value.status == 422 and e.value.errors[0][0] == "margin"


def test_wait_shows_progress_with_and_without_tqdm(client, done, capsys, monkeypatch):
    client.wait(done["id"], progress=True, poll_s=0.1)
    assert f"sweep {done['id']}" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "tqdm", None)
    monkeypatch.setitem(sys.modules, "tqdm.auto", None)
    client.wait(done["id"], progress=True, poll_s=0.1)
    err = capsys.readouterr().err
    assert f"sweep {done['id']}: 4/4 runs finished, completed (4 succeeded)" in err


def test_actions_and_wait_raises_on_a_cancelled_sweep(client, done):
    sweep = client.submit(small_sweep(cells=1, seeds=1, t_final_s=4000, every_s=1000,
                                      name="cancelled"))
    assert client.pause(sweep["id"])["sweep"]["state"] == "paused"
    assert client.resume(sweep["id"])["sweep"]["state"] == "active"
    assert client.cancel(sweep["id"])["sweep"]["state"] == "cancelled"
    with pytest.raises(RaftsweepError) as e:
        client.resume(sweep["id"])
    assert e.value.status == 409
    # Nothing failed in the finished sweep: retry requeues nothing.
    assert client.retry(done["id"])["runs_changed"] == 0
    with pytest.raises(SweepError) as e:
        client.wait(sweep["id"], progress=False, poll_s=0.1, timeout_s=30)
    assert e.value.sweep["state"] == "cancelled" and "cancelled" in str(e.value)


def test_tokens_are_found_like_the_cli(server, monkeypatch, tmp_path):
    for var in ("RAFTSWEEP_SERVER", "RAFTSWEEP_TOKEN", "RAFTSWEEP_TOKEN_FILE"):
        monkeypatch.delenv(var, raising=False)
    assert Client().url == raftsweep.DEFAULT_SERVER == "http://127.0.0.1:8080"

    monkeypatch.setenv("RAFTSWEEP_SERVER", server.url + "/")
    anonymous = Client()
    assert anonymous.url == server.url and anonymous.token is None
    assert anonymous.health()["status"] == "ok"  # open without a token
    with pytest.raises(RaftsweepError) as e:
        anonymous.sweeps()
    assert e.value.status == 401 and "Bearer" in str(e.value)

    monkeypatch.setenv("RAFTSWEEP_TOKEN", server.read_token)
    reader = Client()
    assert isinstance(reader.sweeps(), pd.DataFrame)
    with pytest.raises(RaftsweepError) as e:
        reader.submit(small_sweep())
    assert e.value.status == 403 and "python-read" in str(e.value)

    token_file = tmp_path / "token"
    token_file.write_text(server.submit_token + "\n")
    monkeypatch.setenv("RAFTSWEEP_TOKEN_FILE", str(token_file))
    with pytest.raises(RaftsweepError, match="not both"):
        Client()
    monkeypatch.delenv("RAFTSWEEP_TOKEN")
    assert Client().token == server.submit_token
    # An explicit token wins over the environment.
    assert Client(token=server.read_token).token == server.read_token
    token_file.write_text("two words\n")
    with pytest.raises(RaftsweepError, match="alone on one line"):
        Client()


def test_an_unreachable_server_raises(monkeypatch):
    monkeypatch.delenv("RAFTSWEEP_TOKEN", raising=False)
    monkeypatch.delenv("RAFTSWEEP_TOKEN_FILE", raising=False)
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(RaftsweepError, match="cannot reach"):
        Client(f"http://127.0.0.1:{port}").sweep(1)


def calibration_spec(observations, points=3, t_final_s=T_FINAL_S, every_s=EVERY_S,
                     name="python calibration"):
    """A calibration over D of one level-1 `ch` cell, 2 seeds per point."""
    base = small_sweep(cells=1, t_final_s=t_final_s, every_s=every_s)
    del base["seeds"], base["name"]
    return {
        "name": name,
        "base": base,
        "free": [{"param": "diffusivity_cm2_s", "min": 1e-6, "max": 1e-4}],
        "seeds_per_point": 3,
        "budget": {"points": points},
        "batch": 2,
        "target": {"metric": "energy_ch", "observations": observations},
    }


@pytest.fixture(scope="session")
def observed(server, done):
    """The mean energy of `done`'s first cell at each output after t = 0: a target a
    calibration over D can meet."""
    c = Client(server.url, token=server.submit_token)
    stats = c.stats(done["id"], metric="energy_ch")
    first = stats[(stats.cell_id == stats.cell_id.iloc[0]) & (stats.t_s > 0)]
    return [{"t_s": float(t), "value": float(v)}
            for t, v in zip(first.t_s, first.energy_ch_mean)]


def test_a_calibration_runs_to_its_budget_with_its_points_best_and_region(
        client, server, observed, capsys, monkeypatch):
    cal = client.calibrate(calibration_spec(observed))
    assert cal["state"] == "running" and cal["calibration"]["seeds_per_point"] == 3
    assert cal["progress"]["issued"] == 2  # the first batch, queued at once
    first = client.sweep(cal["points"][0]["sweep_id"])
    assert (first["cells"], first["runs"]) == (1, 3)

    view = client.wait_calibration(cal["id"], progress=False, poll_s=0.2, timeout_s=120)
    assert view["state"] == "completed", server.logs()
    assert view["progress"]["issued"] == view["progress"]["evaluated"] == 3

    df = client.calibration_points(cal["id"])
    assert list(df.columns) == ["index", "sweep_id", "diffusivity_cm2_s", "state", "objective",
                                "std_error", "crps", "speed_term", "ordering_term",
                                "fraction_inside", "seeds",
                                "in_region", "best"]
    assert df["index"].tolist() == [1, 2, 3] and (df.state == "evaluated").all()
    assert df.diffusivity_cm2_s.between(1e-6, 1e-4).all() and df.diffusivity_cm2_s.is_unique
    assert (df.objective >= 0).all() and df.std_error.notna().all() and (df.seeds == 3).all()
    best = df[df.best]
    assert len(best) == 1 and best.objective.iloc[0] == df.objective.min()
    assert best["index"].iloc[0] == df.attrs["best"] == view["best"]
    assert bool(best.in_region.iloc[0])
    assert set(df[df.in_region]["index"]) == set(df.attrs["region"]["members"])
    assert "CRPS" in df.attrs["objective"]

    listed = client.calibrations()
    row = listed[listed.id == cal["id"]].iloc[0]
    assert row.state == "completed" and row.free == ["diffusivity_cm2_s"]
    assert row.best_objective == df.objective.min() and row.progress_evaluated == 3
    assert row.best_x == [best.diffusivity_cm2_s.iloc[0]]

    # The progress line without tqdm: points scored of the budget, and the best.
    monkeypatch.setitem(sys.modules, "tqdm", None)
    monkeypatch.setitem(sys.modules, "tqdm.auto", None)
    client.wait_calibration(cal["id"], progress=True, poll_s=0.1)
    err = capsys.readouterr().err
    assert f"calibration {cal['id']}: 3/3 points scored, completed (3 evaluated, 0 pending, best J " in err

    # A completed calibration grows with its budget (a total, not below what was
    # issued); cancelled, waiting for it raises.
    with pytest.raises(RaftsweepError) as e:
        client.calibration_budget(cal["id"], points=2)
    assert e.value.status == 422 and e.value.errors[0][0] == "/points"
    assert "below the 3 points" in str(e.value)
    grown = client.calibration_budget(cal["id"], points=4)
    assert grown["state"] == "running" and grown["calibration"]["budget"] == {"points": 4}
    assert client.calibration_action(cal["id"], "cancel")["state"] == "cancelled"
    with pytest.raises(CalibrationError) as e:
        client.wait_calibration(cal["id"], progress=False, poll_s=0.1, timeout_s=30)
    assert e.value.calibration["state"] == "cancelled" and "cancelled" in str(e.value)


def test_calibration_actions_budget_and_validation_errors(client, observed):
    # Points long enough to be running throughout (level 1 to 4000 s takes a second).
    spec = calibration_spec(observed, points=6, t_final_s=1000, every_s=100, name="actions")
    spec["base"]["solver"]["level"] = 3
    cal = client.calibrate(spec)
    id = cal["id"]
    assert client.calibration(id)["name"] == "actions"
    paused = client.calibration_action(id, "pause")
    assert paused["state"] == "paused"
    assert client.sweep(paused["points"][0]["sweep_id"])["state"] == "paused"
    with pytest.raises(RaftsweepError) as e:
        client.calibration_action(id, "pause")
    assert e.value.status == 409 and "cannot pause" in str(e.value)
    assert client.calibration_action(id, "resume")["state"] == "running"
    # One limit given: the other is kept.
    both = client.calibration_budget(id, core_hours=50)
    assert both["calibration"]["budget"] == {"points": 6, "core_hours": 50.0}
    assert client.calibration_budget(id, points=8)["calibration"]["budget"] == \
        {"points": 8, "core_hours": 50.0}
    with pytest.raises(ValueError):
        client.calibration_budget(id)
    with pytest.raises(RaftsweepError) as e:
        client.calibration_budget(id, points=10, core_hours=-1)
    assert e.value.status == 422 and "/core_hours" in [f for f, _ in e.value.errors]
    cancelled = client.calibration_action(id, "cancel")
    assert cancelled["state"] == "cancelled"
    assert all(p["state"] == "cancelled" for p in cancelled["points"]), cancelled["points"]
    with pytest.raises(RaftsweepError) as e:
        client.calibration_action(id, "resume")
    assert e.value.status == 409
    with pytest.raises(RaftsweepError) as e:
        client.calibration_budget(id, points=9)
    assert e.value.status == 409 and "cancelled" in str(e.value)
    with pytest.raises(ValueError, match="pause, resume, cancel"):
        client.calibration_action(id, "stop")

    bad = calibration_spec(observed)
    bad["free"][0]["min"] = 0
    bad["seeds_per_point"] = 1
    bad["base"]["seeds"] = {"count": 2, "start": 1}
    with pytest.raises(RaftsweepError) as e:
        client.calibrate(bad)
    fields = [f for f, _ in e.value.errors]
    assert e.value.status == 422
    assert {"/free/0/min", "/seeds_per_point", "/base/seeds"} <= set(fields), fields
    empty = calibration_spec([])
    with pytest.raises(RaftsweepError) as e:
        client.calibrate(empty)
    assert e.value.status == 422 and e.value.errors[0][0] == "/target"
    with pytest.raises(RaftsweepError) as e:
        client.calibration(999999)
    assert e.value.status == 404 and "no calibration 999999" in str(e.value)


@pytest.fixture
def stub(monkeypatch):
    """A stub server answering each request with the next of ``stub.replies``
    ``(status, body)`` (with ``Retry-After: 0``; ``None`` closes the connection without
    a reply); ``stub.seen`` records method, path
    and Idempotency-Key of each request."""
    import http.server
    import threading

    monkeypatch.delenv("RAFTSWEEP_TOKEN", raising=False)
    monkeypatch.delenv("RAFTSWEEP_TOKEN_FILE", raising=False)

    class Handler(http.server.BaseHTTPRequestHandler):
        def reply(self):
            self.rfile.read(int(self.headers.get("Content-Length") or 0))
            server.seen.append((self.command, self.path, self.headers.get("Idempotency-Key")))
            reply = server.replies.pop(0)
            if reply is None:  # a dropped connection
                self.close_connection = True
                return
            status, body = reply
            data = json.dumps(body).encode()
            self.send_response(status)
            self.send_header("Content-Length", str(len(data)))
            self.send_header("Retry-After", "0")
            self.end_headers()
            self.wfile.write(data)

        do_GET = do_POST = reply

        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    server.replies, server.seen = [], []
    server.url = f"http://127.0.0.1:{server.server_address[1]}"
    threading.Thread(target=server.serve_forever, args=(0.05,), daemon=True).start()
    yield server
    server.shutdown()
    server.server_close()


BUSY = (503, {"type": "/problems/unavailable", "title": "busy", "status": 503})


def test_reads_and_submit_are_retried_with_the_same_key(stub):
    ok = (200, {"id": 7, "state": "active"})
    stub.replies = [BUSY, ok, BUSY, ok, BUSY]
    c = Client(stub.url)
    assert c.sweep(7)["id"] == 7
    assert c.submit(small_sweep())["id"] == 7
    with pytest.raises(RaftsweepError) as e:
        c.cancel(7)  # sent once
    assert e.value.status == 503 and str(e.value) == "503 busy"
    assert [s[:2] for s in stub.seen] == [("GET", "/api/v1/sweeps/7")] * 2 + \
        [("POST", "/api/v1/sweeps")] * 2 + [("POST", "/api/v1/sweeps/7/cancel")]
    key = stub.seen[2][2]
    assert key and stub.seen[3][2] == key


def test_wait_polls_on_while_the_server_is_busy(stub, capsys, monkeypatch):
    counts = {"queued": 0, "running": 0, "retry_wait": 0, "succeeded": 0, "failed": 0,
              "cancelled": 0}
    # A state this client does not know (`reused`) counts as finished.
    running = {"id": 7, "state": "active", "runs": 3, "counts": dict(counts, running=2, reused=1)}
    failed = {"id": 7, "state": "completed", "runs": 2,
              "counts": dict(counts, succeeded=1, failed=1)}
    stub.replies = [(200, running)] + [BUSY] * 3 + [None] * 3 + [(200, failed)]
    monkeypatch.setitem(sys.modules, "tqdm", None)
    monkeypatch.setitem(sys.modules, "tqdm.auto", None)
    c = Client(stub.url)
    c.retry_wait_s = 0.01
    with pytest.raises(SweepError) as e:
        c.wait(7, poll_s=0.01)
    assert e.value.sweep == failed and "1 failed runs" in str(e.value)
    err = capsys.readouterr().err.splitlines()
    assert err[:2] == ["sweep 7: 1/3 runs finished, active (1 reused, 2 running)",
                       "sweep 7: 503 busy"]
    assert err[2].startswith(f"sweep 7: cannot reach the raftsweep server at {stub.url}")
    assert err[3:] == ["sweep 7: 2/2 runs finished, completed (1 succeeded, 1 failed)"]
    # Without check, the view comes back; a first poll that fails raises.
    stub.replies = [(200, failed)]
    assert Client(stub.url).wait(7, progress=False, check=False) == failed
    stub.replies = [(404, {"type": "/problems/not-found", "title": "Not Found",
                           "status": 404, "detail": "no sweep 8"})]
    with pytest.raises(RaftsweepError, match="no sweep 8"):
        Client(stub.url).wait(8, progress=False)
