//! Gain maps (`[sweep]`): the grid of gains, the runs of each cell, the gain limits as ranges
//! and the heatmaps.

pub mod cell;
pub mod gain_limits;
pub mod gain_map;
pub mod heatmap;
pub mod output;
mod runs;
pub mod sweep;
