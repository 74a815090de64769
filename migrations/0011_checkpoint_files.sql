-- Checkpoint bytes move out of the database into files beside it (`<db>.checkpoints/`,
-- server/src/store/checkpoint_files.rs): an upload streams to disk and the writer holds
-- only the row. A row names its file; rows stored before keep their bytes in `data` and
-- are still served. The table is rebuilt to make `data` optional (SQLite cannot drop a
-- NOT NULL).

PRAGMA defer_foreign_keys = ON;

CREATE TABLE checkpoints_kept AS SELECT * FROM checkpoints;

DROP TABLE checkpoints;

CREATE TABLE checkpoints (
    run_id        INTEGER PRIMARY KEY REFERENCES runs (id),
    attempt       INTEGER NOT NULL,
    t_s           REAL    NOT NULL,
    outputs       INTEGER NOT NULL,
    sha256        TEXT    NOT NULL,
    size_bytes    INTEGER NOT NULL,
    -- Exactly one of the two: the file's name in the checkpoint directory, or (rows from
    -- before the move) the bytes themselves.
    file          TEXT,
    data          BLOB,
    created_at_ms INTEGER NOT NULL,
    CHECK ((file IS NULL) <> (data IS NULL))
);

INSERT INTO checkpoints (run_id, attempt, t_s, outputs, sha256, size_bytes, file, data,
                         created_at_ms)
SELECT run_id, attempt, t_s, outputs, sha256, size_bytes, NULL, data, created_at_ms
FROM checkpoints_kept;

DROP TABLE checkpoints_kept;
