-- A calibration's target may order two compositions (fewer domains in one than in the
-- other over a window); a point's objective then has a third part, the mean
-- discordance of those orderings before its weight. NULL for the points of a
-- calibration without orderings, and for every point scored before this column.
--
-- `observations_compared` counts the observations alone (`compared` counts the speed
-- targets and orderings too), so that the envelope fraction, inside / observations,
-- is not diluted by targets that have no envelope. NULL for points scored before it.

ALTER TABLE calibration_points ADD COLUMN ordering_term REAL;
ALTER TABLE calibration_points ADD COLUMN observations_compared INTEGER;
