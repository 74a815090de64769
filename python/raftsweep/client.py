"""The HTTP client of a raftsweep server (``/api/v1``), returning dicts and DataFrames.

Everything goes through :class:`Client`. Replies the server sends as JSON objects
(a sweep, a calibration, the reply to an action) come back as ``dict``; tables (runs,
cells, statistics, envelopes, contrasts, CSV exports, calibration points) as
``pandas.DataFrame``.
"""

from __future__ import annotations

import http.client
import io
import json
import os
import sys
import time
import urllib.error
import urllib.parse
import urllib.request
import uuid
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Union

import pandas as pd

#: The CLI's default server (``cli/src/commands/mod.rs``).
DEFAULT_SERVER = "http://127.0.0.1:8080"
API_PREFIX = "/api/v1"

#: Sweep states after which nothing more runs.
FINAL_STATES = ("completed", "cancelled")

#: Calibration states after which no point is proposed (until a budget grows).
CALIBRATION_FINAL_STATES = ("completed", "cancelled")

#: What :meth:`Client.calibration_action` may ask.
CALIBRATION_ACTIONS = ("pause", "resume", "cancel")

# Columns of timeseries.csv and results.csv read as text whatever they look like: a
# cell id is 16 hex digits, which pandas would read as a number when it has no letter.
_TEXT_COLUMNS = {c: str for c in ("cell_id", "composition", "model", "state", "error")}

Spec = Union[Mapping[str, Any], str, "os.PathLike[str]"]


class RaftsweepError(Exception):
    """A request the server refused or could not answer.

    ``status`` is the HTTP status (``None`` when the server could not be reached);
    ``problem`` the ``application/problem+json`` document as a dict; ``errors`` its
    field errors as ``(field, reason)`` pairs, each field a JSON pointer into what was
    sent (``/solver/level``) or a query parameter's name (``metric``).
    """

    def __init__(
        self,
        message: str,
        status: Optional[int] = None,
        problem: Optional[Dict[str, Any]] = None,
    ):
        super().__init__(message)
        self.status = status
        self.problem = problem or {}
        self.errors = [
            (e.get("field", ""), e.get("reason", ""))
            for e in self.problem.get("errors", [])
            if isinstance(e, dict)
        ]

    @classmethod
    def from_reply(cls, status: int, body: bytes) -> "RaftsweepError":
        """The error of an HTTP error reply: ``422 Invalid request: 2 fields failed
        validation; /seeds/count: must be in 1..=1000000, got 0; ...`` (the server's
        own wording, as the CLI prints it)."""
        try:
            problem = json.loads(body.decode("utf-8"))
            if not isinstance(problem, dict):
                raise ValueError
        except ValueError:
            text = body.decode("utf-8", "replace").strip()[:500]
            return cls(f"{status}: {text or 'no body'}", status)
        message = f"{problem.get('status', status)} {problem.get('title', '')}".rstrip()
        if problem.get("detail"):
            message += f": {problem['detail']}"
        for e in problem.get("errors", []):
            if isinstance(e, dict):
                message += f"; {e.get('field', '')}: {e.get('reason', '')}"
        return cls(message, status, problem)


class SweepError(RaftsweepError):
    """A sweep :meth:`Client.wait` waited for ended cancelled or with failed runs;
    ``sweep`` is its final view (``status`` is ``None``)."""

    def __init__(self, message: str, sweep: Dict[str, Any]):
        super().__init__(message)
        self.sweep = sweep


class CalibrationError(RaftsweepError):
    """A calibration :meth:`Client.wait_calibration` waited for was cancelled or ended
    with no point evaluated; ``calibration`` is its final view (``status`` is
    ``None``)."""

    def __init__(self, message: str, calibration: Dict[str, Any]):
        super().__init__(message)
        self.calibration = calibration


def resolve_token(
    token: Optional[str] = None, token_file: Optional[Union[str, "os.PathLike[str]"]] = None
) -> Optional[str]:
    """The bearer token the client sends, found as the CLI finds it
    (``api/src/token.rs``): ``token``, else ``token_file``, else the environment,
    ``RAFTSWEEP_TOKEN`` or the file named by ``RAFTSWEEP_TOKEN_FILE`` (both set is an
    error, as in the CLI). A file must hold the token alone on one line. Blank values
    count as unset. ``None``: no token (a server that never had one needs none)."""
    if token is not None and token.strip():
        return token.strip()
    if token_file is None:
        env_token = os.environ.get("RAFTSWEEP_TOKEN", "").strip()
        env_file = os.environ.get("RAFTSWEEP_TOKEN_FILE", "").strip()
        if env_token and env_file:
            raise RaftsweepError(
                "give the token with RAFTSWEEP_TOKEN or RAFTSWEEP_TOKEN_FILE, not both"
            )
        if env_token:
            return env_token
        token_file = env_file or None
    if token_file is None:
        return None
    try:
        with open(token_file, encoding="utf-8") as f:
            text = f.read().strip()
    except OSError as e:
        raise RaftsweepError(f"token file {os.fspath(token_file)}: {e}") from e
    if not text or any(c.isspace() for c in text):
        raise RaftsweepError(
            f"token file {os.fspath(token_file)}: must hold the token alone on one line"
        )
    return text


class Client:
    """A client of one raftsweep server.

    ``url`` defaults to ``RAFTSWEEP_SERVER``, then ``http://127.0.0.1:8080`` (the
    CLI's default); the token comes from :func:`resolve_token`. Every request sends it
    as ``Authorization: Bearer TOKEN``. ``timeout_s`` bounds each request; listings are
    read ``page_size`` items a request (the server allows 1 to 500); a retry waits
    what ``Retry-After`` says, else ``retry_wait_s``, doubled at each further retry.
    """

    page_size = 500
    retry_wait_s = 1.0

    def __init__(
        self,
        url: Optional[str] = None,
        token: Optional[str] = None,
        *,
        token_file: Optional[Union[str, "os.PathLike[str]"]] = None,
        timeout_s: float = 60.0,
    ):
        self.url = (url or os.environ.get("RAFTSWEEP_SERVER") or DEFAULT_SERVER).rstrip("/")
        self.token = resolve_token(token, token_file)
        self.timeout_s = timeout_s

    def __repr__(self) -> str:
        return f"Client({self.url!r}, token={'set' if self.token else 'none'})"

    # ---- transport ----

    def _request(
        self,
        method: str,
        path: str,
        *,
        query: Optional[Mapping[str, Any]] = None,
        body: Any = None,
        headers: Optional[Mapping[str, str]] = None,
        tries: int = 1,
        prefix: str = API_PREFIX,
    ) -> bytes:
        """Sends one request and returns the reply's body; raises RaftsweepError on
        a 4xx/5xx or when the server cannot be reached. With ``tries`` > 1 it retries
        what may not have arrived (timeouts, dropped connections, 429, 5xx), waiting as
        ``Retry-After`` asks (else ``retry_wait_s``, 2x, 4x)."""
        url = self.url + prefix + path
        params = {k: v for k, v in (query or {}).items() if v is not None}
        if params:
            url += "?" + urllib.parse.urlencode(params)
        head = {"Accept": "application/json"}
        if self.token:
            head["Authorization"] = f"Bearer {self.token}"
        data = None
        if body is not None:
            data = json.dumps(body).encode("utf-8")
            head["Content-Type"] = "application/json"
        head.update(headers or {})
        for attempt in range(1, tries + 1):
            req = urllib.request.Request(url, data=data, headers=head, method=method)
            wait_s = self.retry_wait_s * 2 ** (attempt - 1)
            try:
                with urllib.request.urlopen(req, timeout=self.timeout_s) as reply:
                    return reply.read()
            except urllib.error.HTTPError as e:
                err = RaftsweepError.from_reply(e.code, e.read())
                if attempt == tries or not (e.code == 429 or e.code >= 500):
                    raise err from None
                try:
                    wait_s = float(e.headers.get("Retry-After", wait_s))
                except ValueError:
                    pass
            except (urllib.error.URLError, OSError, http.client.HTTPException) as e:
                reason = getattr(e, "reason", e)
                refused = isinstance(reason, ConnectionRefusedError)
                if attempt == tries or refused:
                    raise RaftsweepError(
                        f"cannot reach the raftsweep server at {self.url}: {reason}"
                    ) from None
            time.sleep(min(wait_s, 30.0))
        raise AssertionError("unreachable")

    def _get(self, path: str, **query: Any) -> Any:
        return json.loads(self._request("GET", path, query=query, tries=3))

    def _post(self, path: str, body: Any = None) -> Any:
        return json.loads(self._request("POST", path, body=body))

    def _csv(self, path: str, **query: Any) -> pd.DataFrame:
        raw = self._request("GET", path, query=query, tries=3)
        return pd.read_csv(io.BytesIO(raw), dtype=_TEXT_COLUMNS)

    def _pages(self, path: str, **query: Any) -> List[Dict[str, Any]]:
        """Every item of a paged listing, following ``next_cursor``."""
        items: List[Dict[str, Any]] = []
        cursor = None
        while True:
            page = self._get(path, limit=self.page_size, cursor=cursor, **query)
            items.extend(page["items"])
            cursor = page.get("next_cursor")
            if not cursor:
                return items

    # ---- sweeps ----

    def health(self) -> Dict[str, Any]:
        """``GET /healthz`` (needs no token): ``{"status": "ok", "version": ...}``."""
        return json.loads(self._request("GET", "/healthz", prefix="", tries=3))

    def submit(self, spec: Spec, idempotency_key: Optional[str] = None) -> Dict[str, Any]:
        """Submits a sweep specification and returns the new sweep (a dict: ``id``,
        ``state``, ``cells``, ``runs``, ``counts``, ``normalized``, ``warnings``, ...).

        ``spec`` is a dict, a JSON text, or the path of a JSON file, sent as written.
        As in the CLI, a lost reply is retried with the same ``Idempotency-Key`` (a
        fresh UUID unless given), so one call never creates two sweeps; a key used
        before for the same document returns the sweep it created.
        """
        doc = _document(spec)
        key = idempotency_key or str(uuid.uuid4())
        raw = self._request(
            "POST", "/sweeps", body=doc, headers={"Idempotency-Key": key}, tries=4
        )
        return json.loads(raw)

    def sweep(self, id: int) -> Dict[str, Any]:
        """The sweep ``id``: spec, state, counts per run state, progress, ETA (a dict)."""
        return self._get(f"/sweeps/{int(id)}")

    def sweeps(self, state: Optional[str] = None, name: Optional[str] = None) -> pd.DataFrame:
        """Every sweep, newest first (all pages), optionally in one ``state`` or with
        ``name`` in its name: one row each, run counts as ``counts_<state>``."""
        items = self._pages("/sweeps", state=state, name=name)
        return _frame(items, ["id", "name", "state", "created_at", "runs", "progress"])

    def wait(
        self,
        id: int,
        progress: bool = True,
        poll_s: float = 2.0,
        timeout_s: Optional[float] = None,
        check: bool = True,
    ) -> Dict[str, Any]:
        """Polls sweep ``id`` every ``poll_s`` seconds until it is completed or
        cancelled and returns its final view (a dict).

        With ``progress``, shows runs finished of runs in total on a tqdm bar (a status
        line on stderr without tqdm). With ``check``, raises :class:`SweepError` if
        the sweep was cancelled or finished with failed runs (``.sweep`` holds the
        view; ``Client.retry`` requeues failed runs). Raises ``TimeoutError`` after
        ``timeout_s`` seconds. A paused sweep is waited for like any other. After the
        first poll, a server that cannot be reached or answers 5xx (restarting, busy)
        is polled on, as the CLI does, and the bar says so.
        """
        view = _poll(
            lambda: self.sweep(id),
            FINAL_STATES,
            _ProgressBar(f"sweep {id}") if progress else None,
            lambda bar, v: bar.show(v),
            lambda v: f"sweep {id} is still {v['state']} after {timeout_s} s "
            f"({_counts_line(v['counts'])})",
            poll_s,
            timeout_s,
        )
        counts = view["counts"]
        if check and view["state"] == "cancelled":
            raise SweepError(f"sweep {id} was cancelled ({_counts_line(counts)})", view)
        if check and counts.get("failed", 0) > 0:
            raise SweepError(
                f"sweep {id} completed with {counts['failed']} failed runs "
                f"({_counts_line(counts)}); see Client.runs({id}, state='failed') for "
                f"the errors and Client.retry({id}) to run them again",
                view,
            )
        return view

    def cancel(self, id: int) -> Dict[str, Any]:
        """Cancels the sweep; returns ``{"sweep": view, "runs_changed": n}``."""
        return self._post(f"/sweeps/{int(id)}/cancel")

    def pause(self, id: int) -> Dict[str, Any]:
        """Pauses the sweep; returns ``{"sweep": view, "runs_changed": n}``."""
        return self._post(f"/sweeps/{int(id)}/pause")

    def resume(self, id: int) -> Dict[str, Any]:
        """Resumes a paused sweep; returns ``{"sweep": view, "runs_changed": n}``."""
        return self._post(f"/sweeps/{int(id)}/resume")

    def retry(self, id: int) -> Dict[str, Any]:
        """Requeues the failed runs; returns ``{"sweep": view, "runs_changed": n}``."""
        return self._post(f"/sweeps/{int(id)}/retry")

    def add_seeds(
        self, id: int, total: Optional[int] = None, seeds: Optional[Iterable[int]] = None
    ) -> Dict[str, Any]:
        """Adds seeds to every cell of the sweep (give one of the two): ``total``
        brings each cell to that many seeds, ``seeds`` adds those listed. A completed
        sweep runs again for them. Returns ``{"sweep": view, "runs_changed": runs
        added}``; asking for what is there adds nothing."""
        body: Dict[str, Any] = {}
        if total is not None:
            body["total"] = int(total)
        if seeds is not None:
            body["seeds"] = [int(s) for s in seeds]
        return self._post(f"/sweeps/{int(id)}/seeds", body)

    # ---- calibrations ----

    def calibrate(self, spec: Spec) -> Dict[str, Any]:
        """Starts a calibration and returns its view (a dict: ``id``, ``state``,
        ``calibration`` with every default filled in, ``progress``, ``points`` with the
        first batch queued, ...). ``spec`` is a dict, a JSON text or the path of a JSON
        file, sent as written. Sent once: the endpoint takes no
        idempotency key, so a retry after a lost reply could start a second one."""
        return self._post("/calibrations", _document(spec))

    def calibration(self, id: int) -> Dict[str, Any]:
        """The calibration ``id``: its points with objective and seed noise, ``best``
        (a point index), ``region`` and ``progress`` (a dict)."""
        return self._get(f"/calibrations/{int(id)}")

    def calibration_points(self, id: int) -> pd.DataFrame:
        """The calibration's points, one row each in the order proposed: ``index``,
        ``sweep_id``, a column per free parameter by name (``diffusivity_cm2_s``, ...),
        ``state``, ``objective``, ``std_error``, ``crps``, ``speed_term``,
        ``ordering_term``, ``fraction_inside``, ``seeds``, ``in_region`` and ``best``. ``df.attrs`` holds
        ``best`` (an index or ``None``), ``region``, ``objective`` (the rule), ``state``
        and ``free`` (the parameters with their bounds)."""
        view = self.calibration(id)
        names = [f["param"] for f in view["calibration"]["free"]]
        numeric = ["objective", "std_error", "crps", "speed_term", "ordering_term",
                   "fraction_inside"]
        rows = []
        for p in view["points"]:
            row: Dict[str, Any] = {"index": p["index"], "sweep_id": p["sweep_id"]}
            row.update(zip(names, p["x"]))
            row["state"] = p["state"]
            for k in numeric + ["seeds"]:
                row[k] = p.get(k)
            row["in_region"] = bool(p["in_region"])
            row["best"] = p["index"] == view.get("best")
            rows.append(row)
        columns = ["index", "sweep_id", *names, "state", *numeric, "seeds", "in_region", "best"]
        df = pd.DataFrame(rows, columns=columns)
        for c in numeric:
            df[c] = df[c].astype(float)
        for k in ("best", "region", "objective", "state"):
            df.attrs[k] = view.get(k)
        df.attrs["free"] = view["calibration"]["free"]
        return df

    def calibrations(self) -> pd.DataFrame:
        """The newest 200 calibrations, one row each: ``id``, ``name``, ``state``,
        ``created_at``, ``free`` (the parameter names), ``best_objective``, ``best_x``
        (values in the order of ``free``) and the progress as ``progress_issued``,
        ``progress_evaluated``, ``progress_failed``, ``progress_pending``,
        ``progress_core_hours_issued``."""
        items = self._get("/calibrations")["calibrations"]
        df = _frame(items, ["id", "name", "state", "created_at", "free", "best_objective", "best_x"])
        for c in ("best_objective", "best_x"):
            if c not in df.columns:
                df[c] = None
        return df

    def calibration_action(self, id: int, action: str) -> Dict[str, Any]:
        """``pause`` (no new points, the points' sweeps paused), ``resume`` or
        ``cancel`` (for good: the points' unfinished sweeps cancelled); returns the new
        view. A state that does not allow it raises with status 409."""
        if action not in CALIBRATION_ACTIONS:
            raise ValueError(f"action must be one of {', '.join(CALIBRATION_ACTIONS)}, got {action!r}")
        return self._post(f"/calibrations/{int(id)}/{action}", {})

    def calibration_budget(
        self, id: int, points: Optional[int] = None, core_hours: Optional[float] = None
    ) -> Dict[str, Any]:
        """Sets the calibration's budget to these totals (not increments; points not
        below those issued); a completed calibration runs again. The server replaces
        the whole budget, so a limit left ``None`` keeps its current value (read
        first). Returns the new view."""
        if points is None and core_hours is None:
            raise ValueError("give points, core_hours or both")
        budget = dict(self.calibration(id)["calibration"]["budget"])
        if points is not None:
            budget["points"] = int(points)
        if core_hours is not None:
            budget["core_hours"] = float(core_hours)
        return self._post(f"/calibrations/{int(id)}/budget", budget)

    def wait_calibration(
        self,
        id: int,
        progress: bool = True,
        poll_s: float = 2.0,
        timeout_s: Optional[float] = None,
        check: bool = True,
    ) -> Dict[str, Any]:
        """Polls calibration ``id`` every ``poll_s`` seconds until it is completed or
        cancelled and returns its final view (a dict), as :meth:`wait` does for a
        sweep.

        With ``progress``, shows the points scored (evaluated or failed) of the
        budget's points on a tqdm bar (a status line on stderr without tqdm), with the
        best objective so far. With ``check``, raises :class:`CalibrationError` if it
        was cancelled or no point was evaluated. Raises ``TimeoutError`` after
        ``timeout_s`` seconds; a paused calibration is waited for like any other.
        After the first poll, a server that cannot be reached or answers 5xx is polled
        on."""
        view = _poll(
            lambda: self.calibration(id),
            CALIBRATION_FINAL_STATES,
            _ProgressBar(f"calibration {id}", unit="point") if progress else None,
            lambda bar, v: bar.update(
                *_points_scored(v), _calibration_line(v), "points scored"
            ),
            lambda v: f"calibration {id} is still {v['state']} after {timeout_s} s: "
            f"{_calibration_line(v)}",
            poll_s,
            timeout_s,
        )
        if check and view["state"] == "cancelled":
            raise CalibrationError(
                f"calibration {id} was cancelled: {_calibration_line(view)}", view
            )
        if check and view["progress"]["evaluated"] == 0:
            raise CalibrationError(
                f"calibration {id} completed with no point evaluated: "
                f"{_calibration_line(view)}; see Client.calibration_points({id})",
                view,
            )
        return view

    # ---- tables ----

    def runs(self, id: int, state: Optional[str] = None) -> pd.DataFrame:
        """The sweep's runs (all pages), one row each by run id: ``id``, ``cell_id``,
        ``seed``, ``state``, the cell's parameters, ``progress_t_s``,
        ``progress_t_final_s``, ``progress_wall_s``, ``attempts_used``,
        ``domain_count`` (latest output) and ``error``. ``state`` keeps one run state."""
        items = self._pages(f"/sweeps/{int(id)}/runs", state=state)
        return _frame(items, ["id", "cell_id", "seed", "state"])

    def run(self, run_id: int) -> Dict[str, Any]:
        """One run: its cell, solver configuration, attempts and provenance (a dict)."""
        return self._get(f"/runs/{int(run_id)}")

    def cells(self, id: int) -> pd.DataFrame:
        """The sweep's cells in product order: ``cell_id``, ``position``, parameters,
        ``runs``, ``runs_succeeded`` and the dimensionless numbers
        (``dimensionless_peclet``, ``dimensionless_viscosity_ratio``, ...)."""
        return _frame(self._get(f"/sweeps/{int(id)}/cells")["cells"], ["cell_id", "position"])

    def timeseries(self, id: int) -> pd.DataFrame:
        """``timeseries.csv``: one row per run per output (current attempts), by run
        id then ``output_index``: the run's parameters, then ``t_s`` and every metric."""
        return self._csv(f"/sweeps/{int(id)}/timeseries.csv")

    def results(self, id: int) -> pd.DataFrame:
        """``results.csv``: one row per run: parameters, ``state``, ``attempts_used``,
        ``outputs``, ``wall_s`` (0 for a reused run), ``error``, ``reused_from`` (the run that
        computed a reused run's result) and the last output's metrics (``final_*``)."""
        return self._csv(f"/sweeps/{int(id)}/results.csv")

    def stats(
        self,
        id: int,
        metric: Union[str, Sequence[str], None] = "domain_count",
        pool: bool = False,
    ) -> pd.DataFrame:
        """Cross-seed statistics, one row per cell per output time: the cell's
        ``cell_id`` and parameters, ``output_index``, ``t_s``, ``n_seeds``, then for each
        metric ``<metric>_mean``, ``_min``, ``_max`` and ``_std`` (NaN for one seed),
        the column names of ``stats.csv``. ``metric`` is a time-series column, a list of
        them, or ``None`` for all. Live while the sweep runs (finished and running
        runs; failed and cancelled ones are left out). ``pool=True`` pools each cell
        with every sweep's cells of the same identity (configuration and solver
        version), one run per seed."""
        if isinstance(metric, str) or metric is None:
            asked = metric
        else:
            asked = ",".join(metric)
        doc = self._get(f"/sweeps/{int(id)}/stats", metric=asked, pool=_pool(pool))
        rows = []
        for cell in doc["cells"]:
            params = {k: v for k, v in cell.items() if k != "points"}
            for p in cell["points"]:
                row = dict(params)
                row.update(output_index=p["output_index"], t_s=p["t_s"], n_seeds=p["n_seeds"])
                for name, s in p["metrics"].items():
                    for stat in ("mean", "min", "max", "std"):
                        row[f"{name}_{stat}"] = s.get(stat)
                rows.append(row)
        df = pd.DataFrame(rows)
        if df.empty:
            return df
        for c in df.columns:
            if c.endswith(("_mean", "_min", "_max", "_std")):
                df[c] = df[c].astype(float)
        return df

    # ---- observations, envelope, contrasts ----

    def observe(
        self,
        id: int,
        observations: Union[pd.DataFrame, Iterable[Mapping[str, Any]]],
        replace: bool = False,
    ) -> Dict[str, Any]:
        """Stores measured values beside the sweep: a DataFrame or dicts with
        ``t_s``, ``metric``, ``value`` and optionally ``cell_id`` (compare with that
        cell only) and ``label``. ``replace`` deletes the sweep's observations first.
        Nothing is stored if a row is bad (the error names each). Returns
        ``{"sweep_id", "stored", "deleted"}``."""
        if isinstance(observations, pd.DataFrame):
            records = observations.to_dict("records")
        else:
            records = [dict(o) for o in observations]
        body = [
            {k: _plain(v) for k, v in r.items() if not _missing(v)} for r in records
        ]
        raw = self._request(
            "POST",
            f"/sweeps/{int(id)}/observations",
            query={"replace": "true" if replace else None},
            body=body,
        )
        return json.loads(raw)

    def observations(self, id: int, metric: Optional[str] = None) -> pd.DataFrame:
        """The sweep's stored observations: ``id``, ``t_s``, ``metric``, ``value``,
        ``cell_id``, ``label``."""
        doc = self._get(f"/sweeps/{int(id)}/observations", metric=metric)
        return _frame(doc["observations"], ["id", "t_s", "metric", "value", "cell_id", "label"])

    def delete_observations(self, id: int, label: Optional[str] = None) -> Dict[str, Any]:
        """Deletes the sweep's observations (only ``label``'s if given); returns
        ``{"sweep_id", "stored": 0, "deleted"}``."""
        raw = self._request(
            "DELETE", f"/sweeps/{int(id)}/observations", query={"label": label}
        )
        return json.loads(raw)

    def envelope(
        self,
        id: int,
        metric: str = "domain_count",
        cell_id: Optional[str] = None,
        pool: bool = False,
    ) -> pd.DataFrame:
        """Each observation of ``metric`` against the cross-seed band of its cell (or
        of every cell, for observations without one) at its time: one row per
        observation and cell, ``observation_id``, ``cell_id``, ``label``, ``t_s``,
        ``value``, ``n_seeds``, ``min``, ``mean``, ``max``, ``inside`` (NaN/None when
        the time lies outside the computed outputs). ``df.attrs`` holds the fractions
        inside: ``overall``, ``by_label``, ``by_cell`` (dicts with ``key``,
        ``compared``, ``inside``, ``fraction``), and ``metric``, ``interpolation``.
        ``pool`` as in :meth:`stats`."""
        doc = self._get(
            f"/sweeps/{int(id)}/envelope", metric=metric, cell_id=cell_id, pool=_pool(pool)
        )
        df = _frame(
            doc["rows"],
            ["observation_id", "cell_id", "label", "t_s", "value", "n_seeds",
             "min", "mean", "max", "inside"],
        )
        for k in ("sweep_id", "metric", "interpolation", "overall", "by_label", "by_cell"):
            df.attrs[k] = doc[k]
        return df

    def scores(self, id: int, metric: str = "domain_count", pool: bool = False) -> pd.DataFrame:
        """The cells ranked by the mean fair CRPS of their seeds against the sweep's
        observations of ``metric`` (lower is better): ``rank``, ``cell_id``, parameters,
        ``compared``, ``seeds``, ``crps``, ``std_error`` (jackknife over seeds),
        ``inside``, ``fraction_inside``. ``df.attrs["score"]`` states the rule."""
        doc = self._get(f"/sweeps/{int(id)}/scores", metric=metric, pool=_pool(pool))
        df = _frame(
            doc["cells"],
            ["rank", "cell_id", "compared", "seeds", "crps", "std_error", "inside", "fraction_inside"],
        )
        df["std_error"] = df["std_error"].astype(float)
        for k in ("sweep_id", "metric", "pool", "score"):
            df.attrs[k] = doc[k]
        return df

    def contrasts(
        self,
        id: int,
        a: str,
        b: str,
        metric: str = "domain_count",
        b_sweep: Optional[int] = None,
        pool: bool = False,
        window: Optional[Sequence[float]] = None,
        margin: Optional[float] = None,
    ) -> pd.DataFrame:
        """Cell ``a`` minus cell ``b`` (cell ids, see :meth:`cells`; ``b`` of sweep
        ``b_sweep`` if given) of ``metric`` at every output time both have: ``t_s``,
        ``n_a``, ``n_b``, ``mean_a``, ``mean_b``, ``difference``, ``ci_low``,
        ``ci_high``, ``df`` (the 95 % interval; NaN with fewer than two seeds).
        ``df.attrs`` holds ``method`` (``paired`` or ``welch``), ``method_reason``,
        ``confidence``, ``a`` and ``b`` (sweep, cell and label), ``alignment`` and
        ``unmatched_times``. ``pool`` as in :meth:`stats`.

        ``window=(from_s, to_s)`` adds ``df.attrs["summary"]``, the summary contrast:
        each seed's time average over the window (the value held from each output to
        the next), their difference with a permutation p-value and a 95 % interval,
        and with ``margin`` (the metric's units) an equivalence test (``p_tost``,
        ``equivalent``); docs/service.md, "Cells and contrasts"."""
        from_s = to_s = None
        if window is not None:
            from_s, to_s = (float(t) for t in window)
        doc = self._get(
            f"/sweeps/{int(id)}/contrasts",
            metric=metric,
            a=a,
            b=b,
            b_sweep=b_sweep,
            pool=_pool(pool),
            from_s=from_s,
            to_s=to_s,
            margin=margin,
        )
        df = _frame(
            doc["points"],
            ["t_s", "n_a", "n_b", "mean_a", "mean_b", "difference", "ci_low", "ci_high", "df"],
        )
        for c in ("ci_low", "ci_high", "df"):
            df[c] = df[c].astype(float)
        for k, v in doc.items():
            if k != "points":
                df.attrs[k] = v
        return df


# ---- helpers ----


def _document(spec: Spec) -> Any:
    """A specification given as a dict, a JSON text or the path of a JSON file."""
    if isinstance(spec, Mapping):
        return dict(spec)
    if isinstance(spec, str) and spec.lstrip().startswith("{"):
        return json.loads(spec)
    with open(spec, encoding="utf-8") as f:
        return json.load(f)


def _points_scored(view: Mapping[str, Any]) -> "tuple[int, int]":
    """Points scored (evaluated or failed) and what the budget allows (the points
    issued when only core-hours bound it)."""
    p = view["progress"]
    budget = view["calibration"]["budget"].get("points")
    total = max(budget if budget is not None else p["issued"], p["issued"])
    return p["evaluated"] + p["failed"], total


def _calibration_line(view: Mapping[str, Any]) -> str:
    """``running (3 evaluated, 2 pending, best J 0.1234 ± 0.01)``."""
    p = view["progress"]
    parts = [f"{p['evaluated']} evaluated"]
    if p["failed"]:
        parts.append(f"{p['failed']} failed")
    parts.append(f"{p['pending']} pending")
    best = next((q for q in view["points"] if q["index"] == view.get("best")), None)
    if best is not None and best.get("objective") is not None:
        j = f"best J {best['objective']:.4g}"
        if best.get("std_error") is not None:
            j += f" ± {best['std_error']:.2g}"
        parts.append(j)
    return f"{view['state']} ({', '.join(parts)})"


def _frame(items: List[Dict[str, Any]], columns: List[str]) -> pd.DataFrame:
    """Items as a DataFrame, nested objects flattened with ``_`` (``progress_t_s``);
    ``columns`` first, and present even when there are no items."""
    if not items:
        return pd.DataFrame(columns=columns)
    df = pd.json_normalize(items, sep="_")
    first = [c for c in columns if c in df.columns]
    return df[first + [c for c in df.columns if c not in first]]


def _pool(pool: bool) -> Optional[str]:
    """``?pool=``: ``identity`` when pooling, else absent (the sweep's own runs)."""
    return "identity" if pool else None


def _missing(v: Any) -> bool:
    try:
        return v is None or bool(pd.isna(v))
    except (TypeError, ValueError):
        return False


def _plain(v: Any) -> Any:
    """numpy scalars as the Python numbers json can write."""
    return v.item() if hasattr(v, "item") and not isinstance(v, (str, bytes)) else v


#: Run states still to finish; every other state (succeeded, failed, cancelled, and any
#: the server adds) is an end.
IN_FLIGHT = ("running", "retry_wait", "queued")


def _finished(view: Mapping[str, Any]) -> int:
    """Runs of a sweep view in a final state."""
    return view["runs"] - sum(view["counts"].get(s, 0) for s in IN_FLIGHT)


def _counts_line(counts: Mapping[str, int]) -> str:
    """``4 succeeded, 1 running, 3 queued``: the non-zero states, finished ones first
    (the CLI's order), states this client does not know before those in flight."""
    known = ("succeeded", "failed", "cancelled")
    order = [*known, *(s for s in counts if s not in known + IN_FLIGHT), *IN_FLIGHT]
    parts = [f"{counts[s]} {s}" for s in order if counts.get(s)]
    return ", ".join(parts) or "no runs"



def _poll(fetch, final_states, bar, show, timed_out, poll_s, timeout_s):
    """Calls ``fetch`` every ``poll_s`` seconds until the view's ``state`` is one of
    ``final_states`` and returns that view; ``show(bar, view)`` draws each view on
    ``bar`` (if any). After the first poll, a server that cannot be reached or answers
    5xx is polled on (the bar says so); ``TimeoutError(timed_out(view))`` after
    ``timeout_s`` seconds. Shared by :meth:`Client.wait` and
    :meth:`Client.wait_calibration`."""
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    view = None
    try:
        while True:
            try:
                view = fetch()
            except RaftsweepError as e:
                if view is None or (e.status is not None and e.status < 500):
                    raise
                if bar:
                    bar.note(str(e))
            else:
                if bar:
                    show(bar, view)
                if view["state"] in final_states:
                    return view
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(timed_out(view))
            time.sleep(poll_s)
    finally:
        if bar:
            bar.close()

class _ProgressBar:
    """Runs finished of runs in total: tqdm when installed, else one status line on
    stderr rewritten in place (a new line each time when stderr is not a terminal,
    printed only when it changes)."""

    def __init__(self, desc: str, unit: str = "run"):
        self.desc = desc
        self.unit = unit
        self.last: Optional[str] = None
        self.bar: Any = None
        try:
            from tqdm.auto import tqdm
        except ImportError:
            self.tqdm = None
        else:
            self.tqdm = tqdm

    def show(self, view: Mapping[str, Any]) -> None:
        counts = view["counts"]
        done, total = _finished(view), view["runs"]
        state = f"{view['state']} ({_counts_line(counts)})"
        self.update(done, total, state, "runs finished",
                    postfix=f"{view['state']}: {_counts_line(counts)}")

    def update(
        self, done: int, total: int, state: str, what: str, postfix: Optional[str] = None
    ) -> None:
        """``done`` of ``total`` (``what``: "runs finished"), then ``state``."""
        line = f"{self.desc}: {done}/{total} {what}, {state}"
        if self.tqdm is not None:
            if self.bar is None:
                self.bar = self.tqdm(total=total, desc=self.desc, unit=self.unit)
            if self.bar.total != total:  # seeds were added, or a budget grew
                self.bar.total = total
            self.bar.n = done
            self.bar.set_postfix_str(postfix or state, refresh=False)
            self.bar.refresh()
        elif line != self.last:
            tty = sys.stderr.isatty()
            sys.stderr.write(("\r\x1b[K" if tty else "") + line + ("" if tty else "\n"))
            sys.stderr.flush()
        self.last = line

    def note(self, text: str) -> None:
        """Shows why the last poll failed (the bar keeps its count)."""
        if self.bar is not None:
            self.bar.set_postfix_str(text[:80])
        else:
            tty = sys.stderr.isatty()
            sys.stderr.write(("\r\x1b[K" if tty else "") + f"{self.desc}: {text}")
            sys.stderr.write("" if tty else "\n")
            sys.stderr.flush()
            self.last = None

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.tqdm is None and self.last is not None and sys.stderr.isatty():
            sys.stderr.write("\n")
            sys.stderr.flush()
