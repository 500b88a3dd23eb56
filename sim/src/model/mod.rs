//! The plant of MODEL.md §1–2: parameters, the ISO 6358 flow law, geometry, force and
//! dynamics, and the right-hand side of the integrator's hot path.

pub mod flow;
pub mod kernel;
pub mod params;
pub mod plant;
pub mod units;
