//! Reproducible randomness: the named seeded generator every promised seed goes through, and the
//! one Latin hypercube that studies, tuning and fits draw their points from.

pub mod rng;
pub mod sampling;
