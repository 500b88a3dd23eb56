//! Where a `pouch-id` table came from: the tool, its version, the command, each recording (its
//! name in the tables, its path and SHA-256), stored as JSON in the Parquet metadata under
//! [`pouch_parquet::PROVENANCE_KEY`], as `pouch-mc` stores its own.

use std::path::Path;

use serde_json::{Value, json};

/// Name of each recording in tables: its file stem, or `<k>_<stem>` (1-based position) when two
/// recordings share a stem.
pub fn recording_names(paths: &[String]) -> Vec<String> {
    let stem = |p: &str| {
        Path::new(p)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "recording".into())
    };
    let stems: Vec<String> = paths.iter().map(|p| stem(p)).collect();
    stems
        .iter()
        .enumerate()
        .map(|(k, s)| {
            if stems.iter().filter(|t| *t == s).count() > 1 {
                format!("{}_{s}", k + 1)
            } else {
                s.clone()
            }
        })
        .collect()
}

/// The provenance JSON of `command` over `recordings` (paths as given), with `details`
/// (parameters, grid) merged in.
pub fn provenance(command: &str, recordings: &[String], details: Value) -> String {
    let names = recording_names(recordings);
    let files: Vec<Value> = recordings
        .iter()
        .zip(&names)
        .map(|(path, name)| {
            // A recording that cannot be read again has no fingerprint, not a made-up one.
            let sha = std::fs::read(path)
                .ok()
                .map(|b| pouch_parquet::sha256_hex(&b));
            json!({ "name": name, "path": path, "sha256": sha })
        })
        .collect();
    let mut v = json!({
        "tool": "pouch-id",
        "version": env!("CARGO_PKG_VERSION"),
        "command": command,
        "recordings": files,
    });
    if let (Some(map), Value::Object(extra)) = (v.as_object_mut(), details) {
        map.extend(extra);
    }
    v.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recordings_are_named_by_stem_and_told_apart_when_stems_repeat() {
        let paths = ["/a/rig_a_up.csv", "/b/step.csv", "/c/step.csv"].map(String::from);
        assert_eq!(recording_names(&paths), ["rig_a_up", "2_step", "3_step"]);
        let p: Value =
            serde_json::from_str(&provenance("grid", &paths[..1], json!({"k": 1}))).unwrap();
        assert_eq!(p["recordings"][0]["path"], "/a/rig_a_up.csv");
        assert_eq!(
            p["recordings"][0]["sha256"],
            Value::Null,
            "no such file here"
        );
        assert_eq!(p["k"], 1);
        assert_eq!(p["tool"], "pouch-id");
    }
}
