-- A run executes its cell's solver configuration with its own seed
-- (`api::spec::Cell::run_config`), so the configuration is stored once per cell
-- (`cells.cell_json`) instead of once per run: a sweep of 4,000 seeds with a long output
-- grid stored 4,000 copies of it.
--
-- Before the per-run copies go, every one must equal its cell's configuration but for
-- the seed. The insert below fails on the first run that does not (its CHECK fails and
-- the migration rolls back, leaving the database as it was); the constraint's name is
-- the message.

CREATE TABLE run_configs_checked (
    ok INTEGER NOT NULL
       CONSTRAINT every_run_config_equals_its_cells_solver_but_for_the_seed CHECK (ok = 1)
);

INSERT INTO run_configs_checked (ok)
SELECT json_remove(r.config_json, '$.seed')
       = json_remove(json_extract(c.cell_json, '$.solver'), '$.seed')
       -- A seed above 2^63 is stored as a negative integer (`store::to_db`).
       AND (json_extract(r.config_json, '$.seed') = r.seed OR r.seed < 0)
FROM runs r JOIN cells c ON c.id = r.cell_id;

DROP TABLE run_configs_checked;

ALTER TABLE runs DROP COLUMN config_json;
