//! Affine-invariant ensemble MCMC (Goodman & Weare 2010, the "stretch move" of emcee).
//!
//! `W` walkers `x_1 … x_W` in `ℝᵈ` move in two halves: each walker `x_k` of one half picks a
//! walker `x_j` of the other and a stretch `z` with density `g(z) ∝ 1/√z` on `[1/a, a]`
//! (`z = ((a − 1)u + 1)²/a`, `u` uniform), proposes `y = x_j + z (x_k − x_j)` and accepts it
//! with probability `min(1, z^{d−1} p(y)/p(x_k))`. The move is invariant under every affine map
//! of the space, so a narrow straight ridge (the log-space `ν · C₂² = const` of the pouch
//! fit) is sampled as well as a round ball, and the half's proposals are independent of each
//! other: they are evaluated as one batch ([`LogDensity::log_density_many`], four lanes and
//! rayon for the pouch model). Every random number comes from a generator seeded by
//! `(seed, step, walker)`, so a run is reproducible for any thread count.
//!
//! **Global moves.** Along a long ridge the stretch move still needs tens of steps per
//! autocorrelation time (measured on the pouch fit: τ ≈ 21 steps). Where a normal
//! approximation of the target is known (the fit's estimate and covariance), every other step
//! is instead an independence Metropolis–Hastings move of each walker: a proposal `y` from a
//! multivariate t (`dof` degrees of freedom, heavier-tailed than the target) centred on the
//! estimate with the covariance's scale, accepted with probability
//! `min(1, p(y) q(x) / (p(x) q(y)))`. Each kind of step leaves the ensemble's target invariant,
//! so their alternation does too; where the approximation is good the walkers decorrelate in
//! a step or two, where it is poor the global moves are rejected and the stretch moves remain
//! (the acceptance of each kind is reported).
//!
//! [`crate::mcmc::diagnostics`] measures the chains (acceptance, R̂, effective sample size).

use pouch_sim::random::rng::{SeededRng, seeded};
use rand::{Rng, RngExt};

/// The stretch scale `a` (Goodman & Weare's and emcee's default).
pub const STRETCH: f64 = 2.0;

/// A log density known up to a constant.
pub trait LogDensity: Sync {
    /// `ln p(x)` at each point (`−∞` outside the support), in order.
    fn log_density_many(&self, points: &[Vec<f64>]) -> Vec<f64>;
}

impl<F: Fn(&[f64]) -> f64 + Sync> LogDensity for F {
    fn log_density_many(&self, points: &[Vec<f64>]) -> Vec<f64> {
        points.iter().map(|p| self(p)).collect()
    }
}

/// An independence proposal: a multivariate t around `centre` with scale matrix `L Lᵀ`.
#[derive(Debug, Clone, PartialEq)]
pub struct GlobalProposal {
    /// Its centre.
    pub centre: Vec<f64>,
    /// Lower Cholesky factor of its scale matrix (row-major, d × d).
    pub chol: Vec<f64>,
    /// Degrees of freedom of the t.
    pub dof: f64,
}

impl GlobalProposal {
    fn dim(&self) -> usize {
        self.centre.len()
    }

    /// A draw from `rng`.
    fn draw(&self, rng: &mut SeededRng) -> Vec<f64> {
        let d = self.dim();
        let z: Vec<f64> = (0..d)
            .map(|_| rand_distr::Distribution::sample(&rand_distr::StandardNormal, rng))
            .collect();
        let chi2: f64 = rand_distr::Distribution::sample(
            &rand_distr::ChiSquared::new(self.dof).expect("dof > 0"),
            rng,
        );
        let w = (self.dof / chi2).sqrt();
        (0..d)
            .map(|r| self.centre[r] + w * (0..=r).map(|c| self.chol[r * d + c] * z[c]).sum::<f64>())
            .collect()
    }

    /// `ln q(x)` up to a constant.
    pub fn log_density(&self, x: &[f64]) -> f64 {
        let d = self.dim();
        // u = L⁻¹ (x − centre), forward substitution.
        let mut u = vec![0.0; d];
        for r in 0..d {
            let s: f64 = (0..r).map(|c| self.chol[r * d + c] * u[c]).sum();
            u[r] = (x[r] - self.centre[r] - s) / self.chol[r * d + r];
        }
        let q: f64 = u.iter().map(|v| v * v).sum();
        -0.5 * (self.dof + d as f64) * (1.0 + q / self.dof).ln()
    }
}

/// The chains of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Chains {
    /// `points[s][w]`: walker `w` after step `s`.
    pub points: Vec<Vec<Vec<f64>>>,
    /// `ln p` of each.
    pub log_density: Vec<Vec<f64>>,
    /// Proposals accepted, per walker.
    pub accepted: Vec<u64>,
    /// Proposals made, per walker.
    pub proposed: Vec<u64>,
    /// Global (independence) proposals accepted and made, over all walkers.
    pub global: [u64; 2],
}

impl Chains {
    /// Fraction of global proposals accepted (NaN without them).
    pub fn global_acceptance(&self) -> f64 {
        self.global[0] as f64 / self.global[1] as f64
    }

    /// Fraction of stretch proposals accepted over all walkers.
    pub fn acceptance(&self) -> f64 {
        self.accepted.iter().sum::<u64>() as f64 / self.proposed.iter().sum::<u64>().max(1) as f64
    }

    /// Walker `w`'s values of coordinate `d` from step `from` on.
    pub fn trace(&self, w: usize, d: usize, from: usize) -> Vec<f64> {
        self.points[from..].iter().map(|s| s[w][d]).collect()
    }
}

/// A uniform in (0, 1) from the generator of `(seed, step, walker)`.
fn generator(seed: u64, step: usize, walker: usize) -> SeededRng {
    let mix = |z: u64| {
        let z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        let z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    seeded(mix(seed ^ mix((step as u64) << 20 ^ walker as u64)))
}

/// Runs `steps` steps of the ensemble started at `start` (one point per walker, an even
/// number ≥ 4 of walkers, each with finite density): stretch moves, alternating with
/// independence moves from `global` when given (module docs); calls `progress(step)` after
/// each step.
pub fn sample(
    density: &impl LogDensity,
    start: Vec<Vec<f64>>,
    steps: usize,
    seed: u64,
    global: Option<&GlobalProposal>,
    mut progress: impl FnMut(usize),
) -> Chains {
    let walkers = start.len();
    assert!(
        walkers >= 4 && walkers.is_multiple_of(2),
        "an even number ≥ 4 of walkers"
    );
    let d = start[0].len();
    let mut x = start;
    let mut lp = density.log_density_many(&x);
    let mut chains = Chains {
        points: Vec::with_capacity(steps),
        log_density: Vec::with_capacity(steps),
        accepted: vec![0; walkers],
        proposed: vec![0; walkers],
        global: [0, 0],
    };
    let half = walkers / 2;
    for step in 0..steps {
        if let Some(g) = global
            && step % 2 == 1
        {
            let mut draws = Vec::with_capacity(walkers);
            let proposals: Vec<Vec<f64>> = (0..walkers)
                .map(|k| {
                    let mut rng = generator(seed, step, k);
                    let y = g.draw(&mut rng);
                    draws.push(rng.random::<f64>());
                    y
                })
                .collect();
            let lp_new = density.log_density_many(&proposals);
            for (k, ((y, lpy), accept_u)) in
                proposals.into_iter().zip(lp_new).zip(draws).enumerate()
            {
                chains.global[1] += 1;
                let log_ratio = lpy - lp[k] + g.log_density(&x[k]) - g.log_density(&y);
                if lpy.is_finite() && accept_u.ln() < log_ratio {
                    x[k] = y;
                    lp[k] = lpy;
                    chains.global[0] += 1;
                }
            }
            chains.points.push(x.clone());
            chains.log_density.push(lp.clone());
            progress(step + 1);
            continue;
        }
        for (moving, other) in [(0..half, half..walkers), (half..walkers, 0..half)] {
            // Proposals of the moving half from the other half's current positions.
            let mut draws = Vec::with_capacity(half);
            let proposals: Vec<Vec<f64>> = moving
                .clone()
                .map(|k| {
                    let mut rng = generator(seed, step, k);
                    let u: f64 = rng.random();
                    let z = ((STRETCH - 1.0) * u + 1.0).powi(2) / STRETCH;
                    let j = other.start + (rng.next_u64() % other.len() as u64) as usize;
                    let accept_u: f64 = rng.random();
                    draws.push((z, accept_u));
                    x[j].iter()
                        .zip(&x[k])
                        .map(|(xj, xk)| xj + z * (xk - xj))
                        .collect()
                })
                .collect();
            let lp_new = density.log_density_many(&proposals);
            for ((k, y), (lpy, (z, accept_u))) in moving
                .clone()
                .zip(proposals)
                .zip(lp_new.into_iter().zip(draws))
            {
                chains.proposed[k] += 1;
                let log_ratio = (d as f64 - 1.0) * z.ln() + lpy - lp[k];
                if lpy.is_finite() && accept_u.ln() < log_ratio {
                    x[k] = y;
                    lp[k] = lpy;
                    chains.accepted[k] += 1;
                }
            }
        }
        chains.points.push(x.clone());
        chains.log_density.push(lp.clone());
        progress(step + 1);
    }
    chains
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mcmc::diagnostics::Diagnostics;

    /// Starting points spread around `centre` (a small ball: the ensemble must find the
    /// density's own shape).
    fn ball(centre: &[f64], walkers: usize, seed: u64) -> Vec<Vec<f64>> {
        (0..walkers)
            .map(|w| {
                let mut rng = generator(seed, usize::MAX, w);
                centre
                    .iter()
                    .map(|c| c + 0.1 * (rng.random::<f64>() - 0.5))
                    .collect()
            })
            .collect()
    }

    fn moments(chains: &Chains, burn: usize) -> (Vec<f64>, Vec<Vec<f64>>) {
        let pts: Vec<&Vec<f64>> = chains.points[burn..].iter().flatten().collect();
        let d = pts[0].len();
        let n = pts.len() as f64;
        let mean: Vec<f64> = (0..d)
            .map(|k| pts.iter().map(|p| p[k]).sum::<f64>() / n)
            .collect();
        let cov = (0..d)
            .map(|a| {
                (0..d)
                    .map(|b| {
                        pts.iter()
                            .map(|p| (p[a] - mean[a]) * (p[b] - mean[b]))
                            .sum::<f64>()
                            / n
                    })
                    .collect()
            })
            .collect();
        (mean, cov)
    }

    /// A correlated Gaussian (correlation 0.999, sds 1 and 100: a narrow straight ridge, as in
    /// log space for the pouch fit): the ensemble's mean and covariance match the known ones
    /// within their Monte-Carlo error, and the diagnostics say it converged.
    #[test]
    fn a_narrow_gaussian_ridge_has_its_known_moments() {
        let (s1, s2, rho) = (1.0_f64, 100.0_f64, 0.999_f64);
        let density = |x: &[f64]| {
            let (a, b) = (x[0] / s1, x[1] / s2);
            -(a * a - 2.0 * rho * a * b + b * b) / (2.0 * (1.0 - rho * rho))
        };
        let chains = sample(&density, ball(&[0.0, 0.0], 16, 1), 6000, 7, None, |_| {});
        let diag = Diagnostics::of(&chains, 1000);
        let (mean, cov) = moments(&chains, 1000);
        // Monte-Carlo error of a mean: sd / √ESS.
        for (k, s) in [s1, s2].into_iter().enumerate() {
            let se = s / diag.ess[k].sqrt();
            assert!(mean[k].abs() < 4.0 * se, "mean {k}: {} (se {se})", mean[k]);
            let rel = cov[k][k].sqrt() / s - 1.0;
            assert!(rel.abs() < 0.1, "sd {k}: {} vs {s}", cov[k][k].sqrt());
        }
        let r = cov[0][1] / (cov[0][0] * cov[1][1]).sqrt();
        assert!((r - rho).abs() < 0.002, "correlation {r}");
        assert!((0.2..0.9).contains(&diag.acceptance), "{diag:?}");
        assert!(diag.r_hat.iter().all(|r| *r < 1.05), "{diag:?}");
        assert!(diag.ess.iter().all(|e| *e > 500.0), "{diag:?}");
    }

    /// A curved ridge, the "twisted Gaussian" `x ~ N(0, 1)`, `y | x ~ N(b x², σ²)`: known
    /// moments `E[y] = b`, `Var y = 2b² + σ²`, `Cov(x, y) = 0`, `E[x²] = 1`.
    #[test]
    fn a_curved_ridge_has_its_known_moments() {
        // σ = 0.3: curved enough that a random-walk Metropolis with one proposal scale mixes
        // slowly; far narrower ridges that are also curved are hard for the stretch move too
        // (the pouch fit's ridges are straight in log space).
        let (b, sigma) = (1.0_f64, 0.3_f64);
        let density = |x: &[f64]| {
            let r = (x[1] - b * x[0] * x[0]) / sigma;
            -0.5 * x[0] * x[0] - 0.5 * r * r
        };
        let chains = sample(&density, ball(&[0.0, 0.0], 32, 2), 5000, 3, None, |_| {});
        let diag = Diagnostics::of(&chains, 1000);
        let (mean, cov) = moments(&chains, 1000);
        let var_y = 2.0 * b * b + sigma * sigma;
        let se_y = (var_y / diag.ess[1]).sqrt();
        assert!(
            (mean[1] - b).abs() < 4.0 * se_y,
            "E[y] {} ± {se_y}",
            mean[1]
        );
        assert!((cov[0][0] - 1.0).abs() < 0.15, "Var x {}", cov[0][0]);
        assert!(
            (cov[1][1] / var_y - 1.0).abs() < 0.25,
            "Var y {}",
            cov[1][1]
        );
        assert!(diag.r_hat.iter().all(|r| *r < 1.1), "{diag:?}");
    }

    /// A narrow ridge with a global proposal from a rough normal approximation (centre off by
    /// half a sd, scale 1.5×, correlation 0.99 against the target's 0.999): the same known
    /// moments, and a shorter autocorrelation time than the stretch moves' alone.
    #[test]
    fn global_moves_keep_the_target_and_decorrelate() {
        let (s1, s2, rho) = (1.0_f64, 100.0_f64, 0.999_f64);
        let density = |x: &[f64]| {
            let (a, b) = (x[0] / s1, x[1] / s2);
            -(a * a - 2.0 * rho * a * b + b * b) / (2.0 * (1.0 - rho * rho))
        };
        let (g1, g2, gr) = (1.5 * s1, 1.5 * s2, 0.99);
        let global = GlobalProposal {
            centre: vec![0.5, 50.0],
            chol: vec![g1, 0.0, gr * g2, g2 * (1.0 - gr * gr).sqrt()],
            dof: 4.0,
        };
        let chains = sample(
            &density,
            ball(&[0.0, 0.0], 16, 1),
            2000,
            7,
            Some(&global),
            |_| {},
        );
        let diag = Diagnostics::of(&chains, 200);
        let (mean, cov) = moments(&chains, 200);
        for (k, s) in [s1, s2].into_iter().enumerate() {
            assert!(
                mean[k].abs() < 4.0 * s / diag.ess[k].sqrt(),
                "mean {k}: {}",
                mean[k]
            );
            assert!((cov[k][k].sqrt() / s - 1.0).abs() < 0.1, "sd {k}");
        }
        let r = cov[0][1] / (cov[0][0] * cov[1][1]).sqrt();
        assert!((r - rho).abs() < 0.002, "correlation {r}");
        // Against the stretch moves alone on the same target: shorter autocorrelation.
        let alone = Diagnostics::of(
            &sample(&density, ball(&[0.0, 0.0], 16, 1), 2000, 7, None, |_| {}),
            200,
        );
        for k in 0..2 {
            assert!(diag.tau[k] < 0.75 * alone.tau[k], "{diag:?}\n{alone:?}");
        }
        assert!(
            chains.global_acceptance() > 0.05,
            "{}",
            chains.global_acceptance()
        );
    }

    /// The same seed gives the same chains; the density's batching does not matter.
    #[test]
    fn runs_are_reproducible() {
        let density = |x: &[f64]| -0.5 * x.iter().map(|v| v * v).sum::<f64>();
        let a = sample(&density, ball(&[0.0; 3], 8, 1), 50, 11, None, |_| {});
        let b = sample(&density, ball(&[0.0; 3], 8, 1), 50, 11, None, |_| {});
        assert_eq!(a, b);
        let c = sample(&density, ball(&[0.0; 3], 8, 1), 50, 12, None, |_| {});
        assert_ne!(a, c);
    }
}
