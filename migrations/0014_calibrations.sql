-- Calibrations: a search for the parameters that reproduce measurements. Each point
-- the optimizer proposes is an ordinary sweep (one cell × the calibration's seeds),
-- inserted in the same transaction as its `calibration_points` row, so a crash never
-- leaves a point without its sweep or a sweep without its point. A point's objective
-- is written once its sweep is done; the optimizer's next proposals are a function of
-- the stored points and the calibration's seed alone, so a restart proposes what the
-- stopped server would have.

CREATE TABLE calibrations (
    id              INTEGER PRIMARY KEY,
    name            TEXT    NOT NULL,
    state           TEXT    NOT NULL
                    CHECK (state IN ('running', 'paused', 'cancelled', 'completed')),
    spec_json       TEXT    NOT NULL,
    -- `api::calibration::Calibration`: defaults filled in, the target's values copied.
    normalized_json TEXT    NOT NULL,
    -- Why the last proposal failed, while it keeps failing (shown, retried).
    note            TEXT,
    created_by      TEXT,
    created_at_ms   INTEGER NOT NULL,
    updated_at_ms   INTEGER NOT NULL
);

CREATE TABLE calibration_points (
    calibration_id  INTEGER NOT NULL REFERENCES calibrations (id),
    -- 0-based, in the order proposed.
    point_index     INTEGER NOT NULL,
    sweep_id        INTEGER NOT NULL UNIQUE REFERENCES sweeps (id),
    -- The free parameters' values (a JSON array in the order of `free`).
    x_json          TEXT    NOT NULL,
    -- The sweep's estimated core-hours when it was queued.
    core_hours      REAL    NOT NULL,
    -- NULL while the sweep runs; 'evaluated' with an objective, or 'failed' (no seed
    -- succeeded, or nothing could be compared).
    outcome         TEXT CHECK (outcome IN ('evaluated', 'failed')),
    objective       REAL,
    std_error       REAL,
    crps            REAL,
    speed_term      REAL,
    compared        INTEGER,
    inside          INTEGER,
    seeds           INTEGER,
    evaluated_at_ms INTEGER,
    PRIMARY KEY (calibration_id, point_index),
    CHECK ((outcome = 'evaluated') = (objective IS NOT NULL))
) WITHOUT ROWID;
