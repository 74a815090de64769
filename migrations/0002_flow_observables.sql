-- Flow observables of the coupled Navier–Stokes–Cahn–Hilliard model (`nsch`), the
-- seven fields `Sample` gained after `wall_s`, in `Sample::COLUMNS` order. They are 0 for
-- the `ch` model, and read as 0 in the samples stored before this migration (the
-- `Sample` JSON of older workers omits them, which also parses as 0). The counters are
-- u64 stored as INTEGER by bit-reinterpretation, like the others in 0001.

ALTER TABLE samples ADD COLUMN max_speed_um_s     REAL    NOT NULL DEFAULT 0;
ALTER TABLE samples ADD COLUMN kinetic_energy     REAL    NOT NULL DEFAULT 0;
ALTER TABLE samples ADD COLUMN energy_total       REAL    NOT NULL DEFAULT 0;
ALTER TABLE samples ADD COLUMN normal_velocity_l2 REAL    NOT NULL DEFAULT 0;
ALTER TABLE samples ADD COLUMN divergence_l2      REAL    NOT NULL DEFAULT 0;
ALTER TABLE samples ADD COLUMN stokes_solves      INTEGER NOT NULL DEFAULT 0;
ALTER TABLE samples ADD COLUMN stokes_iters       INTEGER NOT NULL DEFAULT 0;
