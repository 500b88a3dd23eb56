//! Reproducible randomness: the named seeded generator every promised seed goes through, the
//! one Latin hypercube that studies, tuning and fits draw their points from, and standard
//! normal draws in blocks (the sensor noise).

pub mod normals;
pub mod rng;
pub mod sampling;
