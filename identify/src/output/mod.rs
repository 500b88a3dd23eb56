//! What `pouch-id` writes: the report a person checks a fit by, its folders, provenance.

pub mod folder;
pub mod provenance;
pub mod report;
