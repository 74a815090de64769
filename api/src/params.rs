//! The seven parameters that tell a sweep's cells apart (model, level, k, the
//! potential's middle root a, η_lo, η_ld, σ_γ), read the same way from runs, cell statistics and cell listings, so every table,
//! legend and cell selector names them alike and shows only the ones that vary.

use crate::Model;
use crate::types::{CellScore, CellStats, CellView, RunSummaryView};

/// A cell's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellParams {
    pub model: Model,
    pub level: u32,
    pub k: f64,
    pub root: f64,
    pub eta_lo: f64,
    pub eta_ld: f64,
    pub sigma: f64,
}

macro_rules! from_view {
    ($($t:ty),*) => {$(
        impl From<&$t> for CellParams {
            fn from(c: &$t) -> Self {
                Self {
                    model: c.model,
                    level: c.level,
                    k: c.line_tension_scale,
                    root: c.potential_root,
                    eta_lo: c.eta_lo_pa_s_m,
                    eta_ld: c.eta_ld_pa_s_m,
                    sigma: c.line_tension_pn,
                }
            }
        }
    )*};
}
from_view!(RunSummaryView, CellStats, CellView, CellScore);

/// One of the seven.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Param {
    Model,
    Level,
    K,
    Root,
    EtaLo,
    EtaLd,
    Sigma,
}

impl Param {
    pub const ALL: [Param; 7] = [
        Param::Model,
        Param::Level,
        Param::K,
        Param::Root,
        Param::EtaLo,
        Param::EtaLd,
        Param::Sigma,
    ];
    /// η_lo, η_ld and σ_γ: what a label shows when nothing varies.
    pub const PHYSICAL: [Param; 3] = [Param::EtaLo, Param::EtaLd, Param::Sigma];

    /// The column title in tables.
    pub fn header(self) -> &'static str {
        match self {
            Param::Model => "model",
            Param::Level => "level",
            Param::K => "k",
            Param::Root => "a",
            Param::EtaLo => "η_lo (Pa·s·m)",
            Param::EtaLd => "η_ld (Pa·s·m)",
            Param::Sigma => "σ_γ (pN)",
        }
    }

    /// The value as a table shows it.
    pub fn value(self, c: &CellParams) -> String {
        match self {
            Param::Model => c.model.as_str().to_string(),
            Param::Level => c.level.to_string(),
            _ => number(self.number(c).unwrap_or(f64::NAN)),
        }
    }

    /// The value as a legend shows it: `nsch`, `level 3`, `k = 50`, `a = 0.125`,
    /// `η_lo = 1e-8 Pa·s·m`.
    pub fn label(self, c: &CellParams) -> String {
        match self {
            Param::Model => c.model.as_str().to_string(),
            Param::Level => format!("level {}", c.level),
            Param::K => format!("k = {}", self.value(c)),
            Param::Root => format!("a = {}", self.value(c)),
            Param::EtaLo => format!("η_lo = {} Pa·s·m", self.value(c)),
            Param::EtaLd => format!("η_ld = {} Pa·s·m", self.value(c)),
            Param::Sigma => format!("σ_γ = {} pN", self.value(c)),
        }
    }

    /// The numeric value (every parameter but the model).
    pub fn number(self, c: &CellParams) -> Option<f64> {
        match self {
            Param::Model => None,
            Param::Level => Some(f64::from(c.level)),
            Param::K => Some(c.k),
            Param::Root => Some(c.root),
            Param::EtaLo => Some(c.eta_lo),
            Param::EtaLd => Some(c.eta_ld),
            Param::Sigma => Some(c.sigma),
        }
    }

    /// The short key a selector, `--param` or `?param=` takes (`model`, `level`, `k`,
    /// `a`, `eta_lo`, `eta_ld`, `sigma`); [`Param::from_key`] reads it back.
    pub fn key(self) -> &'static str {
        match self {
            Param::Model => "model",
            Param::Level => "level",
            Param::K => "k",
            Param::Root => "a",
            Param::EtaLo => "eta_lo",
            Param::EtaLd => "eta_ld",
            Param::Sigma => "sigma",
        }
    }

    /// The parameter a selector key names (`k`, `eta_lo`, …, or the API's field names).
    pub fn from_key(key: &str) -> Option<Param> {
        Some(match key {
            "model" => Param::Model,
            "level" => Param::Level,
            "k" | "line_tension_scale" => Param::K,
            "a" | "potential_root" => Param::Root,
            "eta_lo" | "eta_lo_pa_s_m" => Param::EtaLo,
            "eta_ld" | "eta_ld_pa_s_m" => Param::EtaLd,
            "sigma" | "line_tension_pn" => Param::Sigma,
            _ => return None,
        })
    }
}

/// The parameters whose shown value differs between `cells`, in [`Param::ALL`] order.
pub fn varying(cells: &[CellParams]) -> Vec<Param> {
    Param::ALL
        .into_iter()
        .filter(|p| cells.iter().any(|c| p.value(c) != p.value(&cells[0])))
        .collect()
}

/// The parameters all `cells` share, for an "all cells: …" caption: those not in
/// `varying`, without the potential's root when it is the symmetric well's (every cell
/// but a biased one has it, so naming it says nothing).
pub fn fixed(cells: &[CellParams], varying: &[Param]) -> Vec<Param> {
    Param::ALL
        .into_iter()
        .filter(|p| !varying.contains(p))
        .filter(|p| {
            *p != Param::Root
                || cells
                    .first()
                    .is_some_and(|c| c.root != raftsweep_contract::config::SYMMETRIC_POTENTIAL_ROOT)
        })
        .collect()
}

/// [`varying`], or [`Param::PHYSICAL`] when nothing varies (one cell, say).
pub fn shown(cells: &[CellParams]) -> Vec<Param> {
    let v = varying(cells);
    if v.is_empty() {
        Param::PHYSICAL.to_vec()
    } else {
        v
    }
}

/// A number as tables and legends show it, to six significant digits (a parameter's
/// digits; the float noise of a derived value, 3.0000000000000004e-9, is not): decimal
/// when moderate (`0.25`, `1400`), scientific otherwise (`3e-8`), `0` for zero.
pub fn number(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return if x == 0.0 {
            "0".to_string()
        } else {
            x.to_string()
        };
    }
    let x: f64 = format!("{x:.5e}").parse().unwrap_or(x);
    let a = x.abs();
    if (1e-3..1e6).contains(&a) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// The legend labels of cells with statistics: the parameters that differ between them
/// (model, level, k, a, η_lo, η_ld, σ_γ; `η_lo = 1e-8 Pa·s·m`), or η and σ_γ when none
/// does, then the seeds behind the statistics (`n = 10`).
pub fn cell_labels(cells: &[&CellStats]) -> Vec<String> {
    let params: Vec<CellParams> = cells.iter().map(|c| CellParams::from(*c)).collect();
    let shown = shown(&params);
    cells
        .iter()
        .zip(&params)
        .map(|(c, p)| {
            let mut parts: Vec<String> = shown.iter().map(|s| s.label(p)).collect();
            parts.push(format!("n = {}", c.seeds_succeeded));
            parts.join(", ")
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shared_root_is_named_only_when_biased() {
        let c = |root: f64, eta_lo: f64| CellParams {
            model: Model::Ch,
            level: 3,
            k: 1.0,
            root,
            eta_lo,
            eta_ld: 3e-9,
            sigma: 1.4,
        };
        let symmetric = [c(0.5, 1e-8), c(0.5, 2e-8)];
        let v = varying(&symmetric);
        assert_eq!(v, vec![Param::EtaLo]);
        assert!(!fixed(&symmetric, &v).contains(&Param::Root));
        let biased = [c(0.125, 1e-8), c(0.125, 2e-8)];
        assert!(fixed(&biased, &v).contains(&Param::Root));
        let roots = [c(0.5, 1e-8), c(0.125, 1e-8)];
        assert_eq!(varying(&roots), vec![Param::Root]);
        assert_eq!(Param::Root.label(&roots[1]), "a = 0.125");
        assert_eq!(Param::from_key("potential_root"), Some(Param::Root));
    }

    #[test]
    fn every_key_names_its_parameter() {
        for p in Param::ALL {
            assert_eq!(Param::from_key(p.key()), Some(p));
        }
    }

    #[test]
    fn numbers_keep_six_significant_digits_and_drop_float_noise() {
        assert_eq!(number(3.0000000000000004e-9), "3e-9");
        assert_eq!(number(0.1 + 0.2), "0.3");
        assert_eq!(number(1.4), "1.4");
        assert_eq!(number(424.264068711928), "424.264");
        assert_eq!(number(5e-8), "5e-8");
        assert_eq!(number(3.065e-8), "3.065e-8");
        assert_eq!(number(0.0), "0");
        assert_eq!(number(f64::NAN), "NaN");
        assert_eq!(number(-2.5e6), "-2.5e6");
    }
}
