//! Exact solutions on the unit sphere, as small types (docs/verification.md).
//!
//! Each solution lives on Γ = {|y| = 1}; the discrete solution is compared with its
//! extension constant along normals, u^e(x) = u(π(x)), π(x) = x/|x|, whose gradient is
//! ∇u^e(x) = ∇_Γ u(π(x)) / |x|.

use crate::cut::tangential;
use nalgebra::Vector3;

/// A scalar function on the unit sphere with its surface gradient and the data f of
/// −Δ_Γ u + u = f.
pub trait SurfaceSolution: Sync {
    fn value(&self, y: &Vector3<f64>) -> f64;
    /// ∇_Γ u(y) (tangential).
    fn surface_grad(&self, y: &Vector3<f64>) -> Vector3<f64>;
    /// f = −Δ_Γ u + u.
    fn rhs(&self, y: &Vector3<f64>) -> f64;
}

/// u = xy, a degree-2 spherical harmonic: −Δ_Γ u = 6u, so f = 7xy.
pub struct LbXy;

impl SurfaceSolution for LbXy {
    fn value(&self, y: &Vector3<f64>) -> f64 {
        y.x * y.y
    }
    fn surface_grad(&self, y: &Vector3<f64>) -> Vector3<f64> {
        tangential(y, &Vector3::new(y.y, y.x, 0.0))
    }
    fn rhs(&self, y: &Vector3<f64>) -> f64 {
        7.0 * y.x * y.y
    }
}

/// u = Re((x + i y)^l), a harmonic homogeneous polynomial, hence a degree-l spherical
/// harmonic on the unit sphere: −Δ_Γ u = l(l+1) u.
pub struct LbHarmonic {
    pub l: u32,
}

impl LbHarmonic {
    /// (x + i y)^k as (re, im).
    fn power(y: &Vector3<f64>, k: u32) -> (f64, f64) {
        let (mut re, mut im) = (1.0, 0.0);
        for _ in 0..k {
            (re, im) = (re * y.x - im * y.y, re * y.y + im * y.x);
        }
        (re, im)
    }
}

impl SurfaceSolution for LbHarmonic {
    fn value(&self, y: &Vector3<f64>) -> f64 {
        Self::power(y, self.l).0
    }
    fn surface_grad(&self, y: &Vector3<f64>) -> Vector3<f64> {
        let (re, im) = Self::power(y, self.l - 1);
        let l = f64::from(self.l);
        tangential(y, &Vector3::new(l * re, -l * im, 0.0))
    }
    fn rhs(&self, y: &Vector3<f64>) -> f64 {
        let l = f64::from(self.l);
        (l * (l + 1.0) + 1.0) * self.value(y)
    }
}

/// An orthonormal tangent basis (t₁, t₂) of the unit sphere at y, for the
/// finite-difference checks of the exact data.
#[cfg(test)]
pub(crate) fn tangent_basis(y: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let a = if y.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let t1 = (a - y * y.dot(&a)).normalize();
    (t1, y.cross(&t1))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// −Δ_Γ u = −div_Γ ∇_Γ u checked by central differences of the surface gradient
    /// along tangent directions (div_Γ v = Σ_i t_i·∂_{t_i} v for an orthonormal tangent basis).
    fn laplacian_fd(u: &dyn SurfaceSolution, y: Vector3<f64>) -> f64 {
        let (t1, t2) = crate::verify::exact::tangent_basis(&y);
        let d = 1e-5;
        let mut div = 0.0;
        for t in [t1, t2] {
            let p = (y + t * d).normalize();
            let m = (y - t * d).normalize();
            div += t.dot(&(u.surface_grad(&p) - u.surface_grad(&m))) / (2.0 * d);
        }
        div
    }

    #[test]
    fn right_hand_sides_match_the_surface_laplacian() {
        let y = Vector3::new(0.3, -0.5, 0.7).normalize();
        for u in [
            &LbXy as &dyn SurfaceSolution,
            &LbHarmonic { l: 3 },
            &LbHarmonic { l: 5 },
        ] {
            let f = -laplacian_fd(u, y) + u.value(&y);
            assert!((f - u.rhs(&y)).abs() < 1e-6, "{f} vs {}", u.rhs(&y));
        }
    }
}
