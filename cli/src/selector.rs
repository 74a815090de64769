//! Naming a cell by what varies instead of its 16-hex id: `nsch`, `k=50`,
//! `model=ch,eta_lo=2e-8`. A selector must match exactly one cell of the sweep.

use raftsweep_api::params::{CellParams, Param};
use raftsweep_api::types::CellView;

/// The parameters of a cell a selector can name, with the names it accepts.
const KEYS: &str = "model, level, k, a, eta_lo, eta_ld, sigma";

/// The id of the one cell of `cells` that `selector` names: a cell id as it is, or
/// comma-separated terms (`key=value`, or a bare model name) that must all hold.
pub fn resolve(cells: &[CellView], selector: &str) -> Result<String, String> {
    let selector = selector.trim();
    if let Some(c) = cells.iter().find(|c| c.cell_id == selector) {
        return Ok(c.cell_id.clone());
    }
    let mut terms = Vec::new();
    for term in selector.split(',').map(str::trim).filter(|t| !t.is_empty()) {
        terms.push(parse_term(term)?);
    }
    if terms.is_empty() {
        return Err("an empty cell selector; give a cell id or terms such as k=50".into());
    }
    let matching: Vec<&CellView> = cells
        .iter()
        .filter(|c| terms.iter().all(|t| t.holds(c)))
        .collect();
    match matching.as_slice() {
        [one] => Ok(one.cell_id.clone()),
        [] => Err(format!(
            "no cell matches {selector:?}; the cells are {}",
            cells.iter().map(describe).collect::<Vec<_>>().join("; ")
        )),
        many => Err(format!(
            "{selector:?} matches {} cells ({}); add a term to tell them apart",
            many.len(),
            many.iter()
                .map(|c| describe(c))
                .collect::<Vec<_>>()
                .join("; ")
        )),
    }
}

/// A cell's id and parameters, as a selector would name them.
pub fn describe(c: &CellView) -> String {
    format!(
        "{} (model={}, level={}, k={}, a={}, eta_lo={:e}, eta_ld={:e}, sigma={})",
        c.cell_id,
        c.model.as_str(),
        c.level,
        c.line_tension_scale,
        c.potential_root,
        c.eta_lo_pa_s_m,
        c.eta_ld_pa_s_m,
        c.line_tension_pn
    )
}

enum Term {
    Model(String),
    Number(Param, f64),
}

fn parse_term(term: &str) -> Result<Term, String> {
    let Some((key, value)) = term.split_once('=') else {
        return match term {
            "nsch" | "ch" => Ok(Term::Model(term.to_string())),
            _ => Err(format!(
                "{term:?} is neither a cell id nor key=value (keys: {KEYS}) nor a model (nsch, ch)"
            )),
        };
    };
    let (key, value) = (key.trim(), value.trim());
    let param = match Param::from_key(key) {
        Some(Param::Model) => return Ok(Term::Model(value.to_string())),
        Some(p) => p,
        None => return Err(format!("unknown key {key:?} in {term:?}; keys: {KEYS}")),
    };
    let x: f64 = value
        .parse()
        .map_err(|_| format!("{value:?} in {term:?} is not a number"))?;
    Ok(Term::Number(param, x))
}

impl Term {
    fn holds(&self, c: &CellView) -> bool {
        let c = CellParams::from(c);
        match self {
            Term::Model(m) => c.model.as_str() == m,
            Term::Number(p, x) => p
                .number(&c)
                .is_some_and(|v| (v - x).abs() <= 1e-9 * v.abs().max(x.abs())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use raftsweep_api::Model;

    fn cell(id: &str, model: Model, k: f64, eta_lo: f64) -> CellView {
        CellView {
            cell_id: id.into(),
            position: 0,
            model,
            level: 3,
            line_tension_scale: k,
            potential_root: 0.5,
            eta_lo_pa_s_m: eta_lo,
            eta_ld_pa_s_m: 3e-9,
            line_tension_pn: 1.4,
            area_fraction: 0.3,
            runs: 3,
            runs_succeeded: 3,
            dimensionless: raftsweep_api::Dimensionless::of(&raftsweep_api::RunConfig::default()),
        }
    }

    fn cells() -> Vec<CellView> {
        vec![
            cell("aaaaaaaaaaaaaaaa", Model::Nsch, 1.0, 1e-8),
            cell("bbbbbbbbbbbbbbbb", Model::Ch, 1.0, 1e-8),
            cell("cccccccccccccccc", Model::Nsch, 50.0, 1e-8),
        ]
    }

    #[test]
    fn a_selector_names_one_cell_by_what_varies() {
        let c = cells();
        assert_eq!(resolve(&c, "ch").unwrap(), "bbbbbbbbbbbbbbbb");
        assert_eq!(resolve(&c, "k=50").unwrap(), "cccccccccccccccc");
        assert_eq!(resolve(&c, "nsch, k=1").unwrap(), "aaaaaaaaaaaaaaaa");
        assert_eq!(
            resolve(&c, "model=nsch,eta_lo=1e-8,k=1.0").unwrap(),
            "aaaaaaaaaaaaaaaa"
        );
        assert_eq!(resolve(&c, "cccccccccccccccc").unwrap(), "cccccccccccccccc");
    }

    #[test]
    fn an_ambiguous_or_unknown_selector_says_what_the_cells_are() {
        let c = cells();
        let e = resolve(&c, "nsch").unwrap_err();
        assert!(e.contains("matches 2 cells") && e.contains("k=50"), "{e}");
        let e = resolve(&c, "k=7").unwrap_err();
        assert!(
            e.contains("no cell matches") && e.contains("bbbbbbbbbbbbbbbb"),
            "{e}"
        );
        assert!(
            resolve(&c, "viscosity=2")
                .unwrap_err()
                .contains("unknown key")
        );
        assert!(resolve(&c, "k=fast").unwrap_err().contains("not a number"));
        assert!(resolve(&c, "ncsh").unwrap_err().contains("neither"));
    }
}
