-- Checkpoints (solver/src/checkpoint.rs): the latest one per run, uploaded by the attempt
-- that holds the lease, so the next attempt resumes instead of starting from t = 0. The
-- samples before it are kept under the attempt that resumes (copied at the claim).

CREATE TABLE checkpoints (
    run_id        INTEGER PRIMARY KEY REFERENCES runs (id),
    attempt       INTEGER NOT NULL,
    t_s           REAL    NOT NULL,
    outputs       INTEGER NOT NULL,
    sha256        TEXT    NOT NULL,
    size_bytes    INTEGER NOT NULL,
    data          BLOB    NOT NULL,
    created_at_ms INTEGER NOT NULL
);

-- Where an attempt started: NULL from t = 0, else the checkpoint's simulated time.
ALTER TABLE attempts ADD COLUMN resumed_from_t_s REAL;
