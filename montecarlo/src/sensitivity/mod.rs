//! Global sensitivity: Sobol' indices of each controller's error and failures.
pub mod design;
pub mod estimators;
pub mod sequence;
