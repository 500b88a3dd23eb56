//! `pouch-mc trace`: one run, its time series, and the summary it prints.

pub mod report;
pub mod run;
