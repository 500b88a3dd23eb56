//! What a run means (MODEL.md §7–8): error statistics and status, the oscillating /
//! saturated / poorly-tracking verdicts, analytic bounds and the linearised sampled loop.

pub mod classify;
pub mod linearize;
pub mod metrics;
pub mod sampled_stability;
pub mod theory;
