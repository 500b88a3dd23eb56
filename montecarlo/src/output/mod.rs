//! The files a study leaves: written whole and never silently replaced, the result folder
//! with its lock and manifest, the origin every provenance starts with, the Parquet tables and
//! the plots.

pub mod folder;
pub mod origin;
pub mod plots;
pub mod tables;
pub mod write;
