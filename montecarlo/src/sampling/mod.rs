//! What a sample is drawn from: the distribution families, the study's `[uncertainty]`
//! sampler (random or Latin hypercube), what its distributions can draw, draws from a fit's
//! posterior, and the distribution functions the intervals need.

pub mod distribution;
pub mod fit_draw;
pub mod special;
pub mod support;
pub mod uncertainty;
