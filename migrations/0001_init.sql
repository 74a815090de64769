-- raftsweep service schema (service.md, "Resources" and "Storage").
--
--   sweep ──< cell ──< run ──< attempt ──< sample
--
-- Times are integer unix milliseconds (`*_ms`). Seeds and the u64 sample counters are
-- stored as SQLite INTEGERs (i64) by bit-reinterpretation, so every u64 round-trips.

CREATE TABLE workers (
    id               INTEGER PRIMARY KEY,
    name             TEXT    NOT NULL,
    host             TEXT    NOT NULL,
    concurrency      INTEGER NOT NULL,
    version          TEXT    NOT NULL,
    registered_at_ms INTEGER NOT NULL,
    last_seen_at_ms  INTEGER NOT NULL
);

CREATE TABLE sweeps (
    id              INTEGER PRIMARY KEY,
    name            TEXT    NOT NULL,
    state           TEXT    NOT NULL
                    CHECK (state IN ('active', 'paused', 'cancelled', 'completed')),
    -- The document as submitted, and the normalized `api::spec::Sweep`.
    spec_json       TEXT    NOT NULL,
    normalized_json TEXT    NOT NULL,
    idempotency_key TEXT    UNIQUE,
    -- SHA-256 of the submitted document's canonical JSON (sorted keys).
    request_hash    TEXT    NOT NULL,
    priority        INTEGER NOT NULL,
    max_attempts    INTEGER NOT NULL,
    created_at_ms   INTEGER NOT NULL,
    updated_at_ms   INTEGER NOT NULL
);

CREATE INDEX sweeps_by_state ON sweeps (state);

CREATE TABLE cells (
    id              INTEGER PRIMARY KEY,
    sweep_id        INTEGER NOT NULL REFERENCES sweeps (id),
    -- `api::spec::Cell::key()`: 16 hex digits of SHA-256 over the canonical cell JSON.
    cell_key        TEXT    NOT NULL,
    -- Order of the cell in the sweep's Cartesian product (η_lo outermost).
    position        INTEGER NOT NULL,
    eta_lo_pa_s_m   REAL    NOT NULL,
    eta_ld_pa_s_m   REAL    NOT NULL,
    line_tension_pn REAL    NOT NULL,
    cell_json       TEXT    NOT NULL,
    UNIQUE (sweep_id, position),
    UNIQUE (sweep_id, cell_key)
);

CREATE TABLE runs (
    id                  INTEGER PRIMARY KEY,
    sweep_id            INTEGER NOT NULL REFERENCES sweeps (id),
    cell_id             INTEGER NOT NULL REFERENCES cells (id),
    seed                INTEGER NOT NULL,
    state               TEXT    NOT NULL
                        CHECK (state IN ('queued', 'running', 'retry_wait',
                                         'succeeded', 'failed', 'cancelled')),
    priority            INTEGER NOT NULL,
    -- `api::spec::Cell::run_config(seed)`: what the worker executes.
    config_json         TEXT    NOT NULL,
    -- Attempts spent; released attempts give theirs back.
    attempts_used       INTEGER NOT NULL DEFAULT 0,
    max_attempts        INTEGER NOT NULL,
    -- The attempt of the latest lease (NULL before the first claim); its samples are
    -- the run's time series.
    current_attempt     INTEGER,
    lease_token         TEXT,
    lease_expires_at_ms INTEGER,
    worker_id           INTEGER REFERENCES workers (id),
    -- A run in retry_wait is claimable from this time on.
    not_before_ms       INTEGER,
    t_s                 REAL    NOT NULL DEFAULT 0,
    t_final_s           REAL    NOT NULL,
    steps               INTEGER NOT NULL DEFAULT 0,
    wall_s              REAL    NOT NULL DEFAULT 0,
    error               TEXT,
    -- The solver's RunSummary (run.json) sent with `complete`: the provenance.
    summary_json        TEXT,
    created_at_ms       INTEGER NOT NULL,
    started_at_ms       INTEGER,
    finished_at_ms      INTEGER,
    CHECK (state <> 'running' OR (lease_token IS NOT NULL AND lease_expires_at_ms IS NOT NULL))
);

-- The claim query: claimable runs by priority, then id.
CREATE INDEX runs_claimable ON runs (priority DESC, id)
    WHERE state IN ('queued', 'retry_wait');
-- The reaper: running runs by lease expiry.
CREATE INDEX runs_leased ON runs (lease_expires_at_ms) WHERE state = 'running';
-- Listings and counts per sweep.
CREATE INDEX runs_by_sweep_state ON runs (sweep_id, state);
CREATE INDEX runs_by_sweep ON runs (sweep_id, id);
CREATE INDEX runs_by_cell ON runs (cell_id);

CREATE TABLE attempts (
    run_id        INTEGER NOT NULL REFERENCES runs (id),
    attempt       INTEGER NOT NULL,
    worker_id     INTEGER NOT NULL REFERENCES workers (id),
    started_at_ms INTEGER NOT NULL,
    ended_at_ms   INTEGER,
    outcome       TEXT    NOT NULL
                  CHECK (outcome IN ('running', 'succeeded', 'failed', 'expired',
                                     'released', 'cancelled')),
    error_class   TEXT    CHECK (error_class IN ('divergence', 'invalid_input', 'infrastructure')),
    error         TEXT,
    PRIMARY KEY (run_id, attempt)
) WITHOUT ROWID;

-- One row per run, attempt and output time; columns are `Sample`'s fields.
CREATE TABLE samples (
    run_id           INTEGER NOT NULL,
    attempt          INTEGER NOT NULL,
    output_index     INTEGER NOT NULL,
    t_s              REAL    NOT NULL,
    dt_s             REAL    NOT NULL,
    step             INTEGER NOT NULL,
    rejected_steps   INTEGER NOT NULL,
    area_fraction    REAL    NOT NULL,
    perimeter_r      REAL    NOT NULL,
    isoline_length_r REAL    NOT NULL,
    domains_lo       INTEGER NOT NULL,
    domains_ld       INTEGER NOT NULL,
    domain_count     INTEGER NOT NULL,
    energy_ch        REAL    NOT NULL,
    krylov_iters     INTEGER NOT NULL,
    wall_s           REAL    NOT NULL,
    PRIMARY KEY (run_id, attempt, output_index),
    FOREIGN KEY (run_id, attempt) REFERENCES attempts (run_id, attempt)
) WITHOUT ROWID;
