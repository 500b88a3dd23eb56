//! The files a user writes or a fit leaves: the TOML study, tagged tables, the fit file.

pub mod fit_file;
pub mod study;
pub mod study_sections;
pub mod tagged_table;
pub mod toml_error;
