//! The surface Γ as the zero set of a level set function (docs/numerics.md, “Quadrature and stabilization”).
//!
//! Γ is the sphere |x − x₀| = R. The solver only ever sees Γ through
//! [`Sphere::phi`] (interpolated at mesh vertices, giving the discrete surface Γ_h),
//! [`Sphere::normal`] (the exact normal n = (x − x₀)/|x − x₀|, used at quadrature
//! points on Γ_h and in the band) and [`Sphere::project`] (the closest point map,
//! used to evaluate exact solutions extended constantly along normals).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A sphere with centre `centre` and radius `radius` (scaled units: R = 1 for vesicles).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sphere {
    pub centre: [f64; 3],
    pub radius: f64,
}

impl Default for Sphere {
    fn default() -> Self {
        Self::unit()
    }
}

impl Sphere {
    /// The unit sphere at the origin: the scaled vesicle.
    pub fn unit() -> Self {
        Self {
            centre: [0.0; 3],
            radius: 1.0,
        }
    }

    pub fn centre(&self) -> Vector3<f64> {
        Vector3::from(self.centre)
    }

    /// Signed distance φ(x) = |x − x₀| − R (negative inside).
    #[inline]
    pub fn phi(&self, x: &Vector3<f64>) -> f64 {
        (x - self.centre()).norm() - self.radius
    }

    /// Exact unit normal n(x) = (x − x₀)/|x − x₀|, defined off the centre.
    #[inline]
    pub fn normal(&self, x: &Vector3<f64>) -> Vector3<f64> {
        (x - self.centre()).normalize()
    }

    /// Closest point on Γ: x₀ + R n(x).
    #[inline]
    pub fn project(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.centre() + self.radius * self.normal(x)
    }

    /// Exact area 4πR².
    pub fn area(&self) -> f64 {
        4.0 * std::f64::consts::PI * self.radius * self.radius
    }
}
