-- Measured data beside a sweep's computed envelope: rows `t_s, metric, value` with an
-- optional cell (the cell a measurement belongs to; NULL compares it with every cell)
-- and an optional label (one per vesicle, say). Deleting a sweep's observations never
-- touches its runs.

CREATE TABLE observations (
    id            INTEGER PRIMARY KEY,
    sweep_id      INTEGER NOT NULL REFERENCES sweeps (id),
    cell_id       INTEGER REFERENCES cells (id),
    label         TEXT,
    metric        TEXT    NOT NULL,
    t_s           REAL    NOT NULL,
    value         REAL    NOT NULL,
    created_at_ms INTEGER NOT NULL
);

CREATE INDEX observations_by_sweep ON observations (sweep_id, metric, t_s);
