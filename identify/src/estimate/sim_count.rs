//! Counts of a fit's simulations: what the fit costs, stage by stage.
//!
//! Nearly all of a fit's CPU is open-loop simulation of four-lane batches
//! ([`pouch_sim::run::open_loop::simulate_open_loop_batch`]: four plants in lockstep, a batch of
//! one plant costs as much as one of four), so the number of batches is the fit's cost and the
//! number of plant runs what it asks for. [`SimCount`] counts both for every simulation of a
//! [`crate::estimate::problem::FitProblem`] (shared by its clones); [`StageCounts`] is what each
//! stage of [`crate::estimate::fit::fit`] took.

use std::sync::atomic::{AtomicU64, Ordering};

use serde::Serialize;

/// Simulations made so far: plant runs (one parameter set over every recording) and four-lane
/// batches (per recording).
#[derive(Debug, Default)]
pub struct SimCount {
    runs: AtomicU64,
    batches: AtomicU64,
}

/// A reading of a [`SimCount`], or the difference of two.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Simulations {
    /// Plant runs: parameter sets simulated over all the recordings.
    pub runs: u64,
    /// Four-lane batches, per recording: the cost.
    pub batches: u64,
}

impl SimCount {
    /// `runs` parameter sets simulated in `batches` four-lane batches.
    pub fn add(&self, runs: usize, batches: usize) {
        self.runs.fetch_add(runs as u64, Ordering::Relaxed);
        self.batches.fetch_add(batches as u64, Ordering::Relaxed);
    }

    /// The counts so far.
    pub fn read(&self) -> Simulations {
        Simulations {
            runs: self.runs.load(Ordering::Relaxed),
            batches: self.batches.load(Ordering::Relaxed),
        }
    }
}

impl std::ops::Sub for Simulations {
    type Output = Simulations;
    fn sub(self, rhs: Self) -> Self {
        Simulations {
            runs: self.runs - rhs.runs,
            batches: self.batches - rhs.batches,
        }
    }
}

/// The simulations of each stage of a fit ([`crate::estimate::fit`]'s steps 1–4).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct StageCounts {
    /// Step 1: the multistart's local fits.
    pub global: Simulations,
    /// Step 2: residuals and the central-difference Jacobian at the optimum.
    pub uncertainty: Simulations,
    /// Step 3: the profiles' re-fits.
    pub profiles: Simulations,
    /// Step 4 and the rest: the verdicts and the channels' RMSE.
    pub verdicts: Simulations,
}

impl StageCounts {
    /// All stages together.
    pub fn total(&self) -> Simulations {
        let all = [self.global, self.uncertainty, self.profiles, self.verdicts];
        Simulations {
            runs: all.iter().map(|s| s.runs).sum(),
            batches: all.iter().map(|s| s.batches).sum(),
        }
    }
}
