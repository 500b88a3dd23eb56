//! What parameter sets the recordings accept: the affine-invariant ensemble sampler, its
//! convergence diagnostics, and the posterior samples of a fit.

pub mod diagnostics;
pub mod ensemble;
pub mod posterior;
