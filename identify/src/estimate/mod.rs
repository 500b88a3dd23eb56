//! The fit of MODEL.md §1's parameters to recordings: weighted residuals, box-bounded
//! Levenberg–Marquardt, multi-start in lockstep batches, profile intervals, the article's grid, and
//! the check of a fitted model against held-out recordings.

pub mod fit;
pub mod grid;
pub mod lm;
pub mod lockstep;
pub mod problem;
pub mod profile;
pub mod sim_count;
pub mod validate;
