//! When to renew a factorization that preconditions GMRES on slowly changing systems
//! (docs/numerics.md, “Preconditioning and solves”: reuse factors across steps where that beats refactoring).
//!
//! A rent-or-buy rule: keeping a stale factor costs, per solve, the iterations beyond
//! what a fresh factor would need; renewing it costs one factorization, priced in
//! iterations from the factor's flops. The factor is renewed once the excess paid so far
//! reaches that price, so the iterations lost to staleness never exceed the cost of
//! renewing, at any mesh level and without a per-level threshold. Rejected: a fixed
//! iteration threshold alone, which has to be tuned per level. See docs/numerics.md,
//! section “Stokes factor renewal”.

use super::factor::SymmetricFactor;

/// Time per flop of a numeric factorization relative to that of a GMRES iteration: the
/// factorization works on dense supernodal blocks, the iteration (single-precision
/// triangular solves, a symmetric product) is memory-bound, so a factorization flop
/// costs about a ninth of an iteration flop. Measured from the phase timers of long
/// runs; see docs/numerics.md, section “Stokes factor renewal”.
pub const FACTOR_FLOP_TIME: f64 = 0.11;

/// The cost of one factorization of `factor` in GMRES iterations on a matrix of `nnz`
/// stored entries (lower half): flops of the factorization over those of one iteration
/// (a solve with the factor and a symmetric product, 4 flops per stored entry), scaled
/// by [`FACTOR_FLOP_TIME`]. Taken from the symbolic structure rather than from timers,
/// so that the renewal schedule, and with it every result, does not depend on the
/// machine's load.
pub fn factorization_price(factor: &SymmetricFactor, nnz: usize) -> f64 {
    let (factorization, solve) = factor.flops();
    FACTOR_FLOP_TIME * factorization / (solve + 4.0 * nnz as f64)
}

/// The rent-or-buy account of the current factorization.
///
/// The first solve after a factorization is not charged: it is made with that solve's
/// own matrix, so its iteration count is no measure of the factor's cost on later
/// systems, and counting it as the fresh baseline would read ordinary iterations as
/// staleness (see docs/numerics.md, section “Stokes factor renewal”).
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
pub struct FactorRenewal {
    /// The price of a factorization in iterations ([`factorization_price`]).
    price: f64,
    /// The solve on the factor's own matrix has been seen.
    own_matrix_solved: bool,
    /// The fewest iterations of a later solve: what a fresh factor costs.
    fresh_iterations: Option<usize>,
    /// Iterations spent above `fresh_iterations` by the later solves.
    excess_iterations: usize,
}

impl FactorRenewal {
    /// An account for a new factorization, renewed at `price` iterations of excess.
    pub fn new(price: f64) -> Self {
        Self {
            price,
            own_matrix_solved: false,
            fresh_iterations: None,
            excess_iterations: 0,
        }
    }

    pub fn price(&self) -> f64 {
        self.price
    }

    /// Opens a new account after a refactorization (same price).
    pub fn restart(&mut self) {
        *self = Self::new(self.price);
    }

    /// Charges a solve of `iterations` to the factor; true once the excess has reached
    /// the price, i.e. when the factor should be renewed before the next solve.
    pub fn charge(&mut self, iterations: usize) -> bool {
        if !self.own_matrix_solved {
            self.own_matrix_solved = true;
            return false;
        }
        let fresh = self
            .fresh_iterations
            .map_or(iterations, |f| f.min(iterations));
        self.fresh_iterations = Some(fresh);
        self.excess_iterations += iterations - fresh;
        self.excess_iterations as f64 >= self.price
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The factor is renewed once the iterations beyond a fresh factor's reach the
    /// price of a factorization, counted against the fewest seen since it was made,
    /// the first solve (on the factor's own matrix) aside.
    #[test]
    fn renewal_waits_until_the_excess_iterations_pay_for_a_factorization() {
        let mut r = FactorRenewal::new(10.0);
        // Exact first solve (1), fresh 2; then 5 each (3 in excess): 3, 6, 9 < 10, 12 ≥ 10.
        let due: Vec<bool> = [1, 2, 5, 5, 5, 5].iter().map(|&i| r.charge(i)).collect();
        assert_eq!(due, [false, false, false, false, false, true]);
        // The exact first solve is no baseline, however low: steady 7s never renew.
        let mut r = FactorRenewal::new(10.0);
        assert!(!r.charge(1));
        assert!((0..100).all(|_| !r.charge(7)));
        // A later solve below the fresh count lowers it for what follows.
        let mut r = FactorRenewal::new(10.0);
        assert!(!r.charge(1));
        assert!(!r.charge(4));
        assert!(!r.charge(2));
        assert_eq!((r.fresh_iterations, r.excess_iterations), (Some(2), 0));
        assert!(r.charge(12));
        // A restart forgets the account but keeps the price.
        r.restart();
        assert!(!r.charge(1) && !r.charge(2) && r.price() == 10.0);
        // A price below one iteration renews at the first charged excess.
        let mut r = FactorRenewal::new(0.5);
        assert!(!r.charge(1));
        assert!(!r.charge(3));
        assert!(r.charge(4));
    }
}
