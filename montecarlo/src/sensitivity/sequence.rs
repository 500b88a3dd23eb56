//! The scrambled Sobol' sequence behind a sensitivity design.
//!
//! Point `j`, coordinate `d` is the Owen-scrambled Sobol' sequence of Burley (2020, "Practical
//! hash-based Owen scrambling"; crate `sobol_burley`, Joe–Kuo direction numbers), seeded from
//! the study's seed. Its values are multiples of 2⁻²⁴ in [0, 1); half a step is added, so that
//! every coordinate lies in the open interval (0, 1) where every quantile function is finite.
//! The crate's limits are this module's: at most [`MAX_POINTS`] points and [`MAX_DIMENSIONS`]
//! coordinates.

use crate::sampling::uncertainty::splitmix64;

/// The most points of one sequence (2¹⁶).
pub const MAX_POINTS: u64 = 1 << 16;

/// The most coordinates of one point.
pub const MAX_DIMENSIONS: usize = sobol_burley::NUM_DIMENSIONS as usize;

/// One seeded, scrambled Sobol' sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SobolSequence {
    seed: u32,
}

impl SobolSequence {
    /// The sequence scrambled by `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            seed: (splitmix64(seed ^ 0x50B0_1500_0000_0001) >> 32) as u32,
        }
    }

    /// Coordinate `d` of point `j`, in (0, 1). `j < MAX_POINTS`, `d < MAX_DIMENSIONS`
    /// (checked by the design that asks).
    pub fn value(&self, j: u64, d: usize) -> f64 {
        debug_assert!(j < MAX_POINTS && d < MAX_DIMENSIONS);
        f64::from(sobol_burley::sample(j as u32, d as u32, self.seed)) + 0.5 / (1u64 << 24) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_coordinate_is_stratified_and_inside_the_open_interval() {
        let s = SobolSequence::new(7);
        let n = 256u64;
        for d in [0, 1, 5, 40] {
            // A scrambled Sobol' sequence puts one of its first 2^m points in each of the 2^m
            // equal intervals of every coordinate.
            let mut cells: Vec<u64> = (0..n).map(|j| (s.value(j, d) * n as f64) as u64).collect();
            cells.sort();
            assert_eq!(cells, (0..n).collect::<Vec<_>>(), "dimension {d}");
            assert!((0..n).all(|j| s.value(j, d) > 0.0 && s.value(j, d) < 1.0));
        }
        // The first two coordinates together: one point in each of the 16 × 16 squares.
        let mut squares: Vec<u64> = (0..n)
            .map(|j| (s.value(j, 0) * 16.0) as u64 * 16 + (s.value(j, 1) * 16.0) as u64)
            .collect();
        squares.sort();
        assert_eq!(squares, (0..n).collect::<Vec<_>>());
        assert_ne!(s.value(3, 0), SobolSequence::new(8).value(3, 0), "seeded");
    }
}
