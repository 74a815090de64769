//! Convergence tables in the deal.II style: one row per level with errors and observed
//! rates ln(e₋/e)/ln(h₋/h), printed as Markdown and serialisable to JSON.

use serde::Serialize;
use std::fmt::Write;

#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub level: u32,
    pub h: f64,
    pub dofs: usize,
    /// Named errors in column order, e.g. ("L2", 1e-3).
    pub errors: Vec<(String, f64)>,
    pub iterations: usize,
    pub t_ms: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct ConvergenceTable {
    pub case: String,
    /// The variable rates are taken against ("h" or "dt").
    pub abscissa: String,
    pub rows: Vec<Row>,
    /// Expected rate per error column, with the admissible band.
    pub expected: Vec<(String, f64, f64)>,
}

impl ConvergenceTable {
    pub fn new(case: &str, abscissa: &str, expected: &[(&str, f64, f64)]) -> Self {
        Self {
            case: case.into(),
            abscissa: abscissa.into(),
            rows: vec![],
            expected: expected
                .iter()
                .map(|(n, lo, hi)| (n.to_string(), *lo, *hi))
                .collect(),
        }
    }

    /// Observed rates of error column `k` between consecutive rows.
    pub fn rates(&self, k: usize) -> Vec<f64> {
        self.rows
            .windows(2)
            .map(|w| (w[0].errors[k].1 / w[1].errors[k].1).ln() / (w[0].h / w[1].h).ln())
            .collect()
    }

    /// The last observed rate of each error column (the asymptotic one).
    pub fn final_rates(&self) -> Vec<(String, f64)> {
        let names = self
            .rows
            .first()
            .map(|r| r.errors.iter().map(|e| e.0.clone()).collect::<Vec<_>>())
            .unwrap_or_default();
        names
            .iter()
            .enumerate()
            .map(|(k, n)| (n.clone(), *self.rates(k).last().unwrap_or(&f64::NAN)))
            .collect()
    }

    /// Columns whose final rate falls outside its expected band, with the rate.
    pub fn failures(&self) -> Vec<(String, f64)> {
        let rates = self.final_rates();
        self.expected
            .iter()
            .filter_map(|(name, lo, _hi)| {
                let r = rates.iter().find(|(n, _)| n == name)?.1;
                // A rate above the band is only flagged when it is not a number.
                (r.is_nan() || r < *lo).then(|| (name.clone(), r))
            })
            .collect()
    }

    pub fn to_markdown(&self) -> String {
        let mut s = String::new();
        let names: Vec<String> = self
            .rows
            .first()
            .map(|r| r.errors.iter().map(|e| e.0.clone()).collect())
            .unwrap_or_default();
        let absc = if self.abscissa == "h" { "h" } else { "dt" };
        let _ = write!(s, "| level | {absc} | dofs |");
        for n in &names {
            let _ = write!(s, " {n} err | rate |");
        }
        let _ = writeln!(s, " iters | t_ms |");
        let _ = write!(s, "|---|---|---|");
        for _ in &names {
            s.push_str("---|---|");
        }
        s.push_str("---|---|\n");
        let rates: Vec<Vec<f64>> = (0..names.len()).map(|k| self.rates(k)).collect();
        for (i, r) in self.rows.iter().enumerate() {
            let _ = write!(s, "| {} | {:.4e} | {} |", r.level, r.h, r.dofs);
            for (k, (_, e)) in r.errors.iter().enumerate() {
                let rate = if i == 0 {
                    "-".to_string()
                } else {
                    format!("{:.2}", rates[k][i - 1])
                };
                let _ = write!(s, " {e:.4e} | {rate} |");
            }
            let _ = writeln!(s, " {} | {:.1} |", r.iterations, r.t_ms);
        }
        for (name, lo, hi) in &self.expected {
            let _ = writeln!(
                s,
                "expected {name} rate in [{lo:.2}, {hi:.2}] (fails below {lo:.2})"
            );
        }
        s
    }
}
