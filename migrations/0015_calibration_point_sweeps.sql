-- A calibration point evaluated on several compositions is one ordinary sweep per
-- composition. `calibration_point_sweeps` lists them in the order of the calibration's
-- compositions (`part` 0, 1, …); a point on one composition has one part, and
-- `calibration_points.sweep_id` stays its part 0 (the first composition's sweep), so
-- every point keeps a sweep to link to. All parts are inserted with the point, in one
-- transaction; the point is scored once every part's sweep is done.

CREATE TABLE calibration_point_sweeps (
    calibration_id  INTEGER NOT NULL,
    point_index     INTEGER NOT NULL,
    part            INTEGER NOT NULL CHECK (part >= 0),
    sweep_id        INTEGER NOT NULL UNIQUE REFERENCES sweeps (id),
    PRIMARY KEY (calibration_id, point_index, part),
    FOREIGN KEY (calibration_id, point_index)
        REFERENCES calibration_points (calibration_id, point_index)
) WITHOUT ROWID;

INSERT INTO calibration_point_sweeps (calibration_id, point_index, part, sweep_id)
SELECT calibration_id, point_index, 0, sweep_id FROM calibration_points;
