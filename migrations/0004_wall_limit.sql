-- A run that exceeds its configuration's `max_wall_s` fails with class `wall_limit`
-- (not retried). SQLite cannot alter a CHECK constraint, so the table is rebuilt under
-- its own name: the rows are kept aside, the table is dropped and created again, and
-- the rows go back. The samples' foreign key to it is deferred to the commit, and
-- putting the rows back settles it (renaming a copy into place would not).

PRAGMA defer_foreign_keys = ON;

CREATE TABLE attempts_kept AS SELECT * FROM attempts;

DROP TABLE attempts;

CREATE TABLE attempts (
    run_id        INTEGER NOT NULL REFERENCES runs (id),
    attempt       INTEGER NOT NULL,
    worker_id     INTEGER NOT NULL REFERENCES workers (id),
    started_at_ms INTEGER NOT NULL,
    ended_at_ms   INTEGER,
    outcome       TEXT    NOT NULL
                  CHECK (outcome IN ('running', 'succeeded', 'failed', 'expired',
                                     'released', 'cancelled')),
    error_class   TEXT    CHECK (error_class IN ('divergence', 'invalid_input', 'infrastructure',
                                                 'wall_limit')),
    error         TEXT,
    PRIMARY KEY (run_id, attempt)
) WITHOUT ROWID;

INSERT INTO attempts (run_id, attempt, worker_id, started_at_ms, ended_at_ms, outcome,
                      error_class, error)
SELECT run_id, attempt, worker_id, started_at_ms, ended_at_ms, outcome, error_class, error
FROM attempts_kept;

DROP TABLE attempts_kept;
