-- Run snapshots through the service: at each of a run's `snapshot_times_s` the worker
-- uploads the field as rendered (a PNG with a colour bar and the time) and as the VTU
-- file (for ParaView). The bytes are files beside the database (`<db>.snapshots/`),
-- written and synced before the row that names them commits, as checkpoints are; a file
-- no row names is removed by the reaper.

CREATE TABLE snapshots (
    run_id         INTEGER NOT NULL REFERENCES runs (id),
    -- The position in the run's `snapshot_times_s`.
    snapshot_index INTEGER NOT NULL,
    -- The attempt that uploaded the latest file (a later attempt replaces it).
    attempt        INTEGER NOT NULL,
    t_s            REAL    NOT NULL,
    png_file       TEXT,
    png_bytes      INTEGER,
    vtu_file       TEXT,
    vtu_bytes      INTEGER,
    updated_at_ms  INTEGER NOT NULL,
    PRIMARY KEY (run_id, snapshot_index),
    CHECK ((png_file IS NULL) = (png_bytes IS NULL)),
    CHECK ((vtu_file IS NULL) = (vtu_bytes IS NULL))
) WITHOUT ROWID;
