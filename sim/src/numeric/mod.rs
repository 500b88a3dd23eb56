//! The numerics of MODEL.md §5: the ETDRK4 integrator, the step the flow law allows, the
//! lane arithmetic (one run or four at once) and the steppers that integrate between events.

pub mod integrator;
pub mod lanes;
pub mod step_rule;
pub mod stepper;
