-- A cell's identity across sweeps (`api::spec::Cell::identity`: its configuration but
-- the seed, and the solver version) so that cells can be pooled across sweeps, and a
-- run may be served from an earlier run's result (`reused_from`) instead of computed.
--
-- `identity` is computed in Rust (SHA-256), so rows stored before this migration are
-- filled in when the server starts (`store::cells::fill_identities`). A reused run is
-- stored as `succeeded` with `reused_from` naming the run that computed the result and
-- `current_attempt` that run's attempt: its samples are the source's, read through
-- `COALESCE(reused_from, id)`, never copied. Rejected: a `reused` state in the CHECK of
-- `runs`, which would need the table (and its four indexes and the tables that refer
-- to it) rebuilt, and every query that means "done" taught a second state.

ALTER TABLE cells ADD COLUMN identity TEXT;
CREATE INDEX cells_by_identity ON cells (identity);

ALTER TABLE runs ADD COLUMN reused_from INTEGER REFERENCES runs (id);
-- The reuse lookup: a cell's runs by seed.
CREATE INDEX runs_by_cell_seed ON runs (cell_id, seed);
