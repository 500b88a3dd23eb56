//! Stability of a sampled-data loop from its one-period map.
//!
//! A sampled loop carries a state `z_k` from update to update: `z_{k+1} = Φ_k(z_k)`. Its
//! small-signal behaviour near `z_k` is that of the Jacobian `J_k = ∂Φ_k/∂z`, here by central
//! differences with steps `10⁻⁶ s_i` from typical magnitudes `s_i`, computed in the scaled
//! coordinates `z_i / s_i` (a similarity, so the eigenvalues are unchanged and the matrix is
//! well balanced). The loop is locally (frozen-time) stable when the spectral radius
//! `ρ(J) = max |λ_i(J)| < 1`; `ρ > 1` predicts growth by `ρ` per period, and the angle of the
//! dominant eigenvalue gives the frequency `f = |arg λ| / (2π T_s)` of the oscillation.

use nalgebra::DMatrix;

/// A loop that can be run one period from a given state.
pub trait SampledLoop {
    /// The state carried from one update to the next, at the current period.
    fn state(&self) -> Vec<f64>;
    /// Typical magnitudes of the state's components (for scaling), all > 0.
    fn scales(&self) -> Vec<f64>;
    /// Finite-difference steps, all > 0 (default `10⁻⁶` times the scales).
    fn fd_steps(&self) -> Vec<f64> {
        self.scales().iter().map(|s| 1e-6 * s).collect()
    }
    /// The state one period after `z`, from the current period (which must not advance).
    fn period_map(&mut self, z: &[f64]) -> Vec<f64>;
}

/// `J = ∂Φ/∂z` at the loop's current state, in scaled coordinates `z_i / s_i`.
pub fn period_jacobian(l: &mut impl SampledLoop) -> DMatrix<f64> {
    let z0 = l.state();
    let s = l.scales();
    let steps = l.fd_steps();
    let n = z0.len();
    let mut j = DMatrix::zeros(n, n);
    for c in 0..n {
        let h = steps[c];
        let mut zp = z0.clone();
        zp[c] += h;
        let fp = l.period_map(&zp);
        zp[c] = z0[c] - h;
        let fm = l.period_map(&zp);
        for r in 0..n {
            // d(z_r/s_r)/d(z_c/s_c) = (s_c/s_r) ∂Φ_r/∂z_c
            j[(r, c)] = (fp[r] - fm[r]) / (2.0 * h) * s[c] / s[r];
        }
    }
    j
}

/// The dominant eigenvalue of `j`: its modulus (the spectral radius) and its angle, rad.
pub fn dominant_eigenvalue(j: &DMatrix<f64>) -> (f64, f64) {
    if j.nrows() == 0 || !j.iter().all(|v| v.is_finite()) {
        return (f64::NAN, f64::NAN);
    }
    j.complex_eigenvalues()
        .iter()
        .map(|l| (l.norm(), l.im.atan2(l.re).abs()))
        .fold((0.0, 0.0), |best, e| if e.0 > best.0 { e } else { best })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// z_{k+1} = A z_k with a known spectrum, written as a loop.
    struct Linear(DMatrix<f64>);

    impl SampledLoop for Linear {
        fn state(&self) -> Vec<f64> {
            vec![1.0, -2.0]
        }
        fn scales(&self) -> Vec<f64> {
            vec![1e-3, 1e5]
        }
        fn period_map(&mut self, z: &[f64]) -> Vec<f64> {
            (&self.0 * nalgebra::DVector::from_column_slice(z))
                .iter()
                .copied()
                .collect()
        }
    }

    #[test]
    fn jacobian_and_spectrum_of_a_linear_map() {
        // Rotation by 0.3 rad scaled by 0.9, in badly scaled coordinates.
        let (r, th) = (0.9f64, 0.3f64);
        let a = DMatrix::from_row_slice(
            2,
            2,
            &[
                r * th.cos(),
                -r * th.sin() * 1e-8,
                r * th.sin() * 1e8,
                r * th.cos(),
            ],
        );
        let mut l = Linear(a);
        let j = period_jacobian(&mut l);
        let (rho, angle) = dominant_eigenvalue(&j);
        assert!((rho - 0.9).abs() < 1e-6, "{rho}");
        assert!((angle - 0.3).abs() < 1e-6, "{angle}");
        assert!(dominant_eigenvalue(&DMatrix::zeros(0, 0)).0.is_nan());
    }
}
