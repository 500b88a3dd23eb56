//! A study file read once: the text as written (hashed into every output's provenance) and
//! the [`Study`] parsed from it, under the name the user gave. `pouch-mc` reads the file here
//! and passes it on, so a run and the provenance it writes see the same bytes.

use std::path::Path;

use pouch_sim::study::Study;

use crate::McError;

/// A study file as read: its name, its text and its study.
#[derive(Debug, Clone)]
pub struct StudySource {
    /// The path as given (for messages and the provenance).
    pub name: String,
    /// The file's text.
    pub text: String,
    /// The study parsed and validated from it.
    pub study: Study,
}

impl StudySource {
    /// Reads (at most [`pouch_sim::files::MAX_TEXT_BYTES`]) and validates the study at `path`.
    pub fn read(path: &Path) -> Result<Self, McError> {
        let (study, text) = Study::read(path)?;
        Ok(Self {
            name: path.display().to_string(),
            text,
            study,
        })
    }
}
