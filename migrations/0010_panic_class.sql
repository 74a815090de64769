-- A solver that panics fails its run with class `panic`, not retried: the solver is
-- deterministic, so the next attempt would panic the same way. The attempts table is
-- rebuilt to widen its CHECK, as in 0004 and 0008 (SQLite cannot alter a CHECK).

PRAGMA defer_foreign_keys = ON;

CREATE TABLE attempts_kept AS SELECT * FROM attempts;

DROP TABLE attempts;

CREATE TABLE attempts (
    run_id           INTEGER NOT NULL REFERENCES runs (id),
    attempt          INTEGER NOT NULL,
    worker_id        INTEGER NOT NULL REFERENCES workers (id),
    started_at_ms    INTEGER NOT NULL,
    ended_at_ms      INTEGER,
    outcome          TEXT    NOT NULL
                     CHECK (outcome IN ('running', 'succeeded', 'failed', 'expired',
                                        'released', 'cancelled')),
    error_class      TEXT    CHECK (error_class IN ('divergence', 'invalid_input',
                                                    'infrastructure', 'wall_limit',
                                                    'crashed', 'panic')),
    error            TEXT,
    -- Where the attempt started: NULL from t = 0, else the checkpoint's simulated time.
    resumed_from_t_s REAL,
    PRIMARY KEY (run_id, attempt)
) WITHOUT ROWID;

INSERT INTO attempts (run_id, attempt, worker_id, started_at_ms, ended_at_ms, outcome,
                      error_class, error, resumed_from_t_s)
SELECT run_id, attempt, worker_id, started_at_ms, ended_at_ms, outcome, error_class, error,
       resumed_from_t_s
FROM attempts_kept;

DROP TABLE attempts_kept;
