//! The parameter space of a calibration: one bound per free parameter, each mapped to
//! [0, 1] so that the optimizer, the duplicate tolerance and the distances all work in
//! one unit cube.
//!
//! Linear: u = (x − min)/(max − min). Log: u = (log₁₀ x − log₁₀ min)/(log₁₀ max − log₁₀ min),
//! so that a factor is the same step anywhere in the range (line tensions and
//! diffusivities span decades). Both clamp to [0, 1] on the way in and to [min, max] on
//! the way out (10^u rounds a hair past the bounds), so a point never leaves the box.
//! A degenerate bound (min = max) maps to u = 0 and back to min. Rejected: optimizing in
//! physical units, where a GP's single length scale cannot fit both 1 and 424.

use serde::{Deserialize, Serialize};

/// How a parameter is spread over its range.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scale {
    Linear,
    Log,
}

/// The range of one parameter.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bound {
    pub min: f64,
    pub max: f64,
    pub scale: Scale,
}

/// Why a space cannot be calibrated over.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SpaceError {
    #[error("the space has no parameter")]
    Empty,
    #[error("parameter {index}: bounds must be finite with min <= max (got [{min}, {max}])")]
    Bounds { index: usize, min: f64, max: f64 },
    #[error("parameter {index}: a log-scale bound must be positive (got [{min}, {max}])")]
    LogNotPositive { index: usize, min: f64, max: f64 },
}

impl Bound {
    /// (a, b) with u = (f(x) − a)/(b − a), f the identity or log₁₀.
    fn ends(&self) -> (f64, f64) {
        match self.scale {
            Scale::Linear => (self.min, self.max),
            Scale::Log => (self.min.log10(), self.max.log10()),
        }
    }

    /// `x` in unit coordinates, clamped to [0, 1] (NaN and −∞ to 0, +∞ to 1).
    pub fn to_unit(&self, x: f64) -> f64 {
        let (a, b) = self.ends();
        let f = match self.scale {
            Scale::Linear => x,
            // log10 of 0 is −∞ and of a negative NaN: both clamp to the lower end.
            Scale::Log => x.log10(),
        };
        if !(b > a) {
            return 0.0;
        }
        let u = (f - a) / (b - a);
        if u.is_nan() { 0.0 } else { u.clamp(0.0, 1.0) }
    }

    /// Unit coordinate `u` (clamped to [0, 1], NaN as 0) back to a value in [min, max].
    pub fn from_unit(&self, u: f64) -> f64 {
        let u = if u.is_nan() { 0.0 } else { u.clamp(0.0, 1.0) };
        let (a, b) = self.ends();
        let f = a + u * (b - a);
        let x = match self.scale {
            Scale::Linear => f,
            Scale::Log => 10f64.powf(f),
        };
        // Exact ends, and rounding (10^log10(max) > max) kept inside.
        if u == 0.0 {
            self.min
        } else if u == 1.0 {
            self.max
        } else {
            x.clamp(self.min, self.max)
        }
    }

    /// Whether `x` lies in [min, max].
    pub fn contains(&self, x: f64) -> bool {
        self.min <= x && x <= self.max
    }
}

/// The free parameters of a calibration, in order.
#[derive(Clone, Debug, PartialEq)]
pub struct Space {
    pub bounds: Vec<Bound>,
}

impl Space {
    pub fn dim(&self) -> usize {
        self.bounds.len()
    }

    /// Physical values -> unit cube [0,1]^d (log10 for Log), clamped.
    pub fn to_unit(&self, x: &[f64]) -> Vec<f64> {
        self.bounds
            .iter()
            .zip(x)
            .map(|(b, &v)| b.to_unit(v))
            .collect()
    }

    /// Unit cube -> physical values, inside the bounds.
    pub fn from_unit(&self, u: &[f64]) -> Vec<f64> {
        self.bounds
            .iter()
            .zip(u)
            .map(|(b, &v)| b.from_unit(v))
            .collect()
    }

    /// Checks that the space can be optimized over: at least one parameter, finite
    /// bounds with min ≤ max, positive bounds on a log scale.
    pub fn validate(&self) -> Result<(), SpaceError> {
        if self.bounds.is_empty() {
            return Err(SpaceError::Empty);
        }
        for (index, b) in self.bounds.iter().enumerate() {
            let (min, max) = (b.min, b.max);
            if !(min.is_finite() && max.is_finite() && min <= max) {
                return Err(SpaceError::Bounds { index, min, max });
            }
            if b.scale == Scale::Log && !(min > 0.0) {
                return Err(SpaceError::LogNotPositive { index, min, max });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn space() -> Space {
        Space {
            bounds: vec![
                Bound {
                    min: 1.0,
                    max: 424.0,
                    scale: Scale::Log,
                },
                Bound {
                    min: -2.0,
                    max: 6.0,
                    scale: Scale::Linear,
                },
            ],
        }
    }

    #[test]
    fn points_round_trip_through_the_unit_cube() {
        let s = space();
        assert_eq!(s.dim(), 2);
        for x in [[1.0, -2.0], [424.0, 6.0], [10.0, 0.0], [37.3, 5.9]] {
            let u = s.to_unit(&x);
            assert!(u.iter().all(|v| (0.0..=1.0).contains(v)));
            let back = s.from_unit(&u);
            for (a, b) in back.iter().zip(&x) {
                assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{a} vs {b}");
            }
        }
        // The ends map exactly.
        assert_eq!(s.from_unit(&[0.0, 0.0]), vec![1.0, -2.0]);
        assert_eq!(s.from_unit(&[1.0, 1.0]), vec![424.0, 6.0]);
    }

    #[test]
    fn a_log_scale_spreads_factors_evenly() {
        let s = space();
        // Linear: the midpoint of [−2, 6] is 2.
        assert_eq!(s.to_unit(&[1.0, 2.0])[1], 0.5);
        // Log: √424 is the middle of [1, 424]; a factor 10 is log10(10)/log10(424).
        let mid = s.to_unit(&[424f64.sqrt(), 0.0])[0];
        assert!((mid - 0.5).abs() < 1e-12);
        let ten = s.to_unit(&[10.0, 0.0])[0];
        assert!((ten - 1.0 / 424f64.log10()).abs() < 1e-12);
        let (a, b) = (s.to_unit(&[2.0, 0.0])[0], s.to_unit(&[20.0, 0.0])[0]);
        assert!((b - a - ten).abs() < 1e-12);
        assert!((s.from_unit(&[0.5, 0.5])[0] - 424f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn values_outside_the_bounds_are_clamped() {
        let s = space();
        assert_eq!(s.to_unit(&[0.5, -10.0]), vec![0.0, 0.0]);
        assert_eq!(s.to_unit(&[1e6, 60.0]), vec![1.0, 1.0]);
        assert_eq!(s.to_unit(&[0.0, f64::NAN]), vec![0.0, 0.0]);
        assert_eq!(s.to_unit(&[-3.0, f64::INFINITY]), vec![0.0, 1.0]);
        assert_eq!(s.from_unit(&[-0.5, 1.5]), vec![1.0, 6.0]);
        // Every unit coordinate lands inside the bounds, rounding included.
        for i in 0..=1000 {
            let x = s.from_unit(&[i as f64 / 1000.0, i as f64 / 1000.0]);
            assert!(s.bounds.iter().zip(&x).all(|(b, v)| b.contains(*v)));
        }
        // A degenerate bound.
        let one = Bound {
            min: 3.0,
            max: 3.0,
            scale: Scale::Log,
        };
        assert_eq!((one.to_unit(3.0), one.from_unit(0.7)), (0.0, 3.0));
    }

    #[test]
    fn bounds_read_and_write_lowercase_scales() {
        let b: Bound =
            serde_json::from_str(r#"{"min": 1, "max": 424, "scale": "log"}"#).expect("a bound");
        assert_eq!(
            b,
            Bound {
                min: 1.0,
                max: 424.0,
                scale: Scale::Log
            }
        );
        assert_eq!(
            serde_json::to_string(&Scale::Linear).expect("json"),
            r#""linear""#
        );
        assert!(serde_json::from_str::<Scale>(r#""Log""#).is_err());
    }

    #[test]
    fn invalid_spaces_are_rejected() {
        assert_eq!(Space { bounds: vec![] }.validate(), Err(SpaceError::Empty));
        let bad = |min, max, scale| Space {
            bounds: vec![Bound { min, max, scale }],
        };
        assert!(bad(2.0, 1.0, Scale::Linear).validate().is_err());
        assert!(bad(0.0, f64::INFINITY, Scale::Linear).validate().is_err());
        assert!(bad(0.0, 1.0, Scale::Log).validate().is_err());
        assert!(bad(-1.0, 1.0, Scale::Linear).validate().is_ok());
        assert!(space().validate().is_ok());
    }
}
