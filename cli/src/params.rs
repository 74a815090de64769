//! The six parameters that tell a sweep's cells apart (model, level, k, η_lo, η_ld,
//! σ_γ), read the same way from runs, cell statistics and cell listings, so every table,
//! legend and cell selector names them alike and shows only the ones that vary.

use crate::format;
use raftsweep_api::Model;
use raftsweep_api::types::{CellStats, CellView, RunSummaryView};

/// A cell's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellParams {
    pub model: Model,
    pub level: u32,
    pub k: f64,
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
                    eta_lo: c.eta_lo_pa_s_m,
                    eta_ld: c.eta_ld_pa_s_m,
                    sigma: c.line_tension_pn,
                }
            }
        }
    )*};
}
from_view!(RunSummaryView, CellStats, CellView);

/// One of the six.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Param {
    Model,
    Level,
    K,
    EtaLo,
    EtaLd,
    Sigma,
}

impl Param {
    pub const ALL: [Param; 6] = [
        Param::Model,
        Param::Level,
        Param::K,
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
            _ => format::number(self.number(c).unwrap_or(f64::NAN)),
        }
    }

    /// The value as a legend shows it: `nsch`, `level 3`, `k = 50`, `η_lo = 1e-8 Pa·s·m`.
    pub fn label(self, c: &CellParams) -> String {
        match self {
            Param::Model => c.model.as_str().to_string(),
            Param::Level => format!("level {}", c.level),
            Param::K => format!("k = {}", self.value(c)),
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
            Param::EtaLo => Some(c.eta_lo),
            Param::EtaLd => Some(c.eta_ld),
            Param::Sigma => Some(c.sigma),
        }
    }

    /// The parameter a selector key names (`k`, `eta_lo`, …, or the API's field names).
    pub fn from_key(key: &str) -> Option<Param> {
        Some(match key {
            "model" => Param::Model,
            "level" => Param::Level,
            "k" | "line_tension_scale" => Param::K,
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

/// [`varying`], or [`Param::PHYSICAL`] when nothing varies (one cell, say).
pub fn shown(cells: &[CellParams]) -> Vec<Param> {
    let v = varying(cells);
    if v.is_empty() {
        Param::PHYSICAL.to_vec()
    } else {
        v
    }
}
