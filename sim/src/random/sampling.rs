//! Latin hypercube sampling of the unit cube, written once for every crate.
//!
//! `n` points of `[0, 1]^dim` (McKay, Beckman & Conover 1979): in each dimension `d` the `n`
//! strata `[k/n, (k+1)/n)` are dealt out by a uniformly random permutation `π_d`, and point
//! `i` lies in stratum `π_d(i)`, at a uniform `u ∈ (0, 1)` within it:
//!
//! ```text
//! x_{i,d} = (π_d(i) + u_{i,d}) / n
//! ```
//!
//! so every stratum of every dimension holds exactly one point. The permutations are
//! Fisher–Yates shuffles by rand's [`SliceRandom::shuffle`] (each of the `n!` orders equally
//! likely: its indices are drawn without the modulo bias of `next_u64() % (k + 1)`), from the
//! caller's generator, normally the named [`crate::random::rng::SeededRng`]: the same seed gives the
//! same points. The coordinates are strictly inside (0, 1), so a quantile function may be
//! applied to them without meeting its infinite ends.
//!
//! Used by `pouch-mc`'s study sampler (`[uncertainty] plan = "latin_hypercube"`: one generator
//! per dimension, so that any sample is drawn alone, and its within-stratum `u` from the
//! sample's own seed), by `pouch-mc tune`'s starts and by `pouch-id fit`'s starts. It lives in
//! `pouch-sim` because both of those crates already build on it and neither on the other; a
//! crate of its own for one type would add a crate to the build and nothing else.

use rand::Rng;
use rand::seq::SliceRandom;

/// A uniform in the open interval (0, 1): the top 53 bits of a word, centred in their cell.
pub fn open01<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    ((rng.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
}

/// The strata of a Latin hypercube: per dimension, the stratum of each point.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LatinHypercube {
    /// `strata[d][i]` = `π_d(i)`, a permutation of `0..n` for each dimension.
    strata: Vec<Vec<u32>>,
    n: usize,
}

impl LatinHypercube {
    /// The most points: strata are stored as `u32`.
    pub const MAX_POINTS: usize = u32::MAX as usize;

    /// `n` points in `dim` dimensions, the permutations drawn one dimension after the other
    /// from `rng`.
    ///
    /// # Panics
    /// When `n` exceeds [`Self::MAX_POINTS`] (callers bound their counts far below it).
    pub fn new<R: Rng + ?Sized>(n: usize, dim: usize, rng: &mut R) -> Self {
        let count = point_count(n);
        let strata = (0..dim).map(|_| permutation(count, rng)).collect();
        Self { strata, n }
    }

    /// `n` points in `dim` dimensions, dimension `d`'s permutation drawn from `rng_of(d)`.
    ///
    /// # Panics
    /// When `n` exceeds [`Self::MAX_POINTS`].
    pub fn from_streams<R: Rng>(n: usize, dim: usize, mut rng_of: impl FnMut(usize) -> R) -> Self {
        let count = point_count(n);
        let strata = (0..dim)
            .map(|d| permutation(count, &mut rng_of(d)))
            .collect();
        Self { strata, n }
    }

    /// Points.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether there are no points.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Dimensions.
    pub fn dim(&self) -> usize {
        self.strata.len()
    }

    /// The stratum of point `i` in dimension `d`, in `0..n`.
    pub fn stratum(&self, i: usize, d: usize) -> usize {
        self.strata[d][i] as usize
    }

    /// Point `i` from its within-stratum uniforms: `u[d]` ∈ (0, 1) becomes
    /// `(π_d(i) + u[d]) / n`, in place.
    pub fn place(&self, i: usize, u: &mut [f64]) {
        debug_assert_eq!(u.len(), self.dim());
        for (d, ud) in u.iter_mut().enumerate() {
            *ud = (self.stratum(i, d) as f64 + *ud) / self.n as f64;
        }
    }

    /// Every point, in order, each placed within its strata by uniforms from `rng` (point
    /// after point, dimension after dimension).
    pub fn points<R: Rng + ?Sized>(&self, rng: &mut R) -> Vec<Vec<f64>> {
        (0..self.n)
            .map(|i| {
                let mut u: Vec<f64> = (0..self.dim()).map(|_| open01(rng)).collect();
                self.place(i, &mut u);
                u
            })
            .collect()
    }
}

fn point_count(n: usize) -> u32 {
    u32::try_from(n).expect("a Latin hypercube of at most u32::MAX points")
}

/// A uniformly random order of the strata `0..count`.
fn permutation<R: Rng + ?Sized>(count: u32, rng: &mut R) -> Vec<u32> {
    let mut p: Vec<u32> = (0..count).collect();
    p.shuffle(rng);
    p
}

/// `n` points of a Latin hypercube of `[0, 1]^dim` from one generator: the permutations, then
/// the places within the strata.
pub fn latin_hypercube<R: Rng + ?Sized>(n: usize, dim: usize, rng: &mut R) -> Vec<Vec<f64>> {
    LatinHypercube::new(n, dim, rng).points(rng)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::rng::seeded;
    use statrs::distribution::{ChiSquared, ContinuousCDF};

    #[test]
    fn one_point_in_each_stratum_of_each_dimension() {
        for (n, dim) in [(1, 3), (2, 1), (7, 4), (50, 6), (333, 2)] {
            let pts = latin_hypercube(n, dim, &mut seeded(n as u64));
            assert_eq!(pts.len(), n);
            for d in 0..dim {
                let mut seen = vec![false; n];
                for p in &pts {
                    assert_eq!(p.len(), dim);
                    assert!(p[d] > 0.0 && p[d] < 1.0, "{}", p[d]);
                    let k = (p[d] * n as f64).floor() as usize;
                    assert!(!seen[k], "n {n}, dimension {d}: stratum {k} twice");
                    seen[k] = true;
                }
                assert!(
                    seen.iter().all(|&s| s),
                    "n {n}, dimension {d}: a stratum empty"
                );
            }
        }
        assert!(latin_hypercube(0, 3, &mut seeded(1)).is_empty());
    }

    #[test]
    fn place_puts_a_point_in_its_strata() {
        let lhs = LatinHypercube::new(10, 3, &mut seeded(4));
        for i in 0..10 {
            let mut u = vec![0.25, 0.5, 0.999];
            lhs.place(i, &mut u);
            for (d, (x, within)) in u.iter().zip([0.25, 0.5, 0.999]).enumerate() {
                let expected = (lhs.stratum(i, d) as f64 + within) / 10.0;
                assert!((x - expected).abs() < 1e-15, "{x} against {expected}");
            }
        }
    }

    /// Pearson's χ² of the orders `shuffle` gives 4 strata in 24 000 trials, against 1000 of
    /// each of the 24 permutations.
    fn permutation_chi2(mut shuffle: impl FnMut() -> Vec<usize>) -> f64 {
        let trials = 24_000usize;
        let mut counts = std::collections::HashMap::new();
        for _ in 0..trials {
            *counts.entry(shuffle()).or_insert(0usize) += 1;
        }
        let expected = trials as f64 / 24.0;
        let missing = 24 - counts.len();
        counts
            .values()
            .map(|&c| (c as f64 - expected).powi(2) / expected)
            .sum::<f64>()
            + missing as f64 * expected
    }

    /// Every order of 4 strata is equally likely: 24 000 hypercubes (fixed seed) of 4 points in
    /// one dimension. Pearson's χ² with 23 degrees of freedom must stay below its 0.999
    /// quantile, 49.73 (a fair shuffle exceeds it for one seed in a thousand; the seed is
    /// fixed, so the test is deterministic). The test has the power to see a bias: the naive
    /// shuffle that swaps each place with any of the 4 (64 equally likely paths onto 24
    /// orders) fails it.
    #[test]
    fn shuffle_is_uniform_over_permutations() {
        let limit = ChiSquared::new(23.0).unwrap().inverse_cdf(0.999);
        assert!((limit - 49.73).abs() < 0.01, "{limit}");
        let mut rng = seeded(20_260_317);
        let fair = permutation_chi2(|| {
            let lhs = LatinHypercube::new(4, 1, &mut rng);
            (0..4).map(|i| lhs.stratum(i, 0)).collect()
        });
        assert!(fair < limit, "χ² = {fair} over 23 degrees of freedom");
        let mut rng = seeded(20_260_317);
        let naive = permutation_chi2(|| {
            let mut p: Vec<usize> = (0..4).collect();
            for k in 0..4 {
                p.swap(k, rand::RngExt::random_range(&mut rng, 0..4));
            }
            p
        });
        eprintln!("χ²(23): {fair:.1} fair, {naive:.1} naive; limit {limit:.2}");
        assert!(naive > 10.0 * limit, "the naive shuffle: χ² = {naive}");
    }

    /// Each stratum is as likely at each position (n = 10, 20 000 hypercubes of 3 dimensions):
    /// the 100 cells of (position, stratum) in dimension 2, χ² with 81 degrees of freedom below
    /// its 0.999 quantile.
    #[test]
    fn every_position_takes_every_stratum_equally_often() {
        let (n, trials) = (10usize, 20_000usize);
        let mut counts = vec![vec![0usize; n]; n];
        let mut rng = seeded(99);
        for _ in 0..trials {
            let lhs = LatinHypercube::new(n, 3, &mut rng);
            for (i, row) in counts.iter_mut().enumerate() {
                row[lhs.stratum(i, 2)] += 1;
            }
        }
        let expected = trials as f64 / n as f64;
        let chi2: f64 = counts
            .iter()
            .flatten()
            .map(|&c| (c as f64 - expected).powi(2) / expected)
            .sum();
        let limit = ChiSquared::new(81.0).unwrap().inverse_cdf(0.999);
        eprintln!("χ²(81): {chi2:.1}; limit {limit:.2}");
        assert!(chi2 < limit, "χ² = {chi2}, limit {limit}");
    }

    #[test]
    fn reproducible_by_seed() {
        let a = latin_hypercube(20, 5, &mut seeded(11));
        assert_eq!(a, latin_hypercube(20, 5, &mut seeded(11)));
        assert_ne!(a, latin_hypercube(20, 5, &mut seeded(12)));
        // One generator per dimension: dimension d depends on its stream alone.
        let streams = |first: u64| {
            LatinHypercube::from_streams(30, 3, |d| seeded(if d == 0 { first } else { d as u64 }))
        };
        let (x, y) = (streams(100), streams(200));
        assert_ne!(
            (0..30).map(|i| x.stratum(i, 0)).collect::<Vec<_>>(),
            (0..30).map(|i| y.stratum(i, 0)).collect::<Vec<_>>()
        );
        for d in 1..3 {
            for i in 0..30 {
                assert_eq!(x.stratum(i, d), y.stratum(i, d));
            }
        }
    }
}
