//! Where a result came from: the tool and its version, the study file and its SHA-256, the
//! master seed and the generator behind it. Every output's provenance (a run's manifest, a
//! gain map's, a tuning's, a sensitivity analysis's) starts with these six fields; they are
//! one type, flattened into each (`#[serde(flatten)]`), so the JSON keeps its flat keys.

use serde::{Deserialize, Serialize};

/// The origin fields shared by every provenance record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Origin {
    /// `pouch-mc`, `pouch-mc tune`, …
    pub tool: String,
    /// Its version.
    pub version: String,
    /// The study file as given.
    pub study: String,
    /// SHA-256 of the study file.
    pub study_sha256: String,
    /// Master seed.
    pub seed: u64,
    /// The generator behind the seed ([`pouch_sim::random::rng::RNG_NAME`]; a record without
    /// it was drawn by the same one, rand 0.10's `StdRng`).
    #[serde(default = "rng_name")]
    pub rng: String,
}

impl Origin {
    /// The origin of a result of `tool` (this build's version and generator) from the study
    /// `study` (as given) whose text is `text`, drawn from `seed`.
    pub fn new(tool: &str, study: &str, text: &str, seed: u64) -> Self {
        Self {
            tool: tool.into(),
            version: env!("CARGO_PKG_VERSION").into(),
            study: study.into(),
            study_sha256: pouch_parquet::sha256_hex(text.as_bytes()),
            seed,
            rng: rng_name(),
        }
    }
}

/// The name of the generator behind every seed, as provenance records it.
pub fn rng_name() -> String {
    pouch_sim::random::rng::RNG_NAME.into()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize, Deserialize)]
    struct Record {
        #[serde(flatten)]
        origin: Origin,
        samples: u64,
    }

    #[test]
    fn flattened_origin_keeps_flat_keys_and_reads_records_without_rng() {
        let r = Record {
            origin: Origin::new("pouch-mc", "s.toml", "abc", 7),
            samples: 3,
        };
        let v: serde_json::Value = serde_json::to_value(&r).unwrap();
        // FIPS 180-2's "abc" example.
        assert_eq!(
            v["study_sha256"],
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert_eq!(v["seed"], 7);
        assert_eq!(v["samples"], 3);
        assert_eq!(v["rng"], pouch_sim::random::rng::RNG_NAME);
        let old = r#"{"tool":"pouch-mc","version":"0.1.0","study":"s","study_sha256":"x","seed":1,"samples":2}"#;
        let back: Record = serde_json::from_str(old).unwrap();
        assert_eq!(back.origin.rng, rng_name());
        assert_eq!((back.origin.seed, back.samples), (1, 2));
    }
}
