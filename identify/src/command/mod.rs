//! The commands of `pouch-id` over the library: fit, grid, validate, simulate.

pub mod cli;
pub mod fit;
pub mod grid;
pub mod simulate;
pub mod validate;
