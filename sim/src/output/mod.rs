//! What the binaries write and how: unusable paths, result sets written whole, one writer per folder.

pub mod files;
pub mod folder_lock;
pub mod staging;
