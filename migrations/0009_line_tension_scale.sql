-- The line-tension convention became a number, the scale k of Σ = k·σ_γ/R
-- (`contract::config::RunConfig::line_tension_scale`): `paper` is k = 1, `physical`
-- k = 6√2/ε̂ = 3√2·d/ε with ε̂ = ε/R = 2ε/d. Every stored cell gets its scale in place of
-- the name, so listings and CSV files read one column; cell keys stay as they were.

UPDATE cells
SET cell_json = json_remove(
        json_set(
            cell_json,
            '$.solver.line_tension_scale',
            CASE json_extract(cell_json, '$.solver.line_tension_convention')
                WHEN 'physical' THEN 4.242640687119285
                    * json_extract(cell_json, '$.solver.diameter_um')
                    / json_extract(cell_json, '$.solver.epsilon_um')
                ELSE COALESCE(json_extract(cell_json, '$.solver.line_tension_scale'), 1.0)
            END
        ),
        '$.solver.line_tension_convention'
    );
