//! What a study cannot mean as written, said before its numbers are read: warning lines for
//! stderr, the JSON output and the manifest.
//!
//! - a `[digital]` table in a continuous-time study ([`pouch_sim::config::study::Study::warnings`]);
//! - more than one sample when nothing varies from sample to sample — no `[uncertainty]`, no
//!   sensor noise (`[digital] position_noise`, `pressure_noise`), no `random` disturbance: the
//!   samples are copies of one run, so the intervals of `fraction_ok` are those of N
//!   independent trials that did not happen, and paired differences have zero width.
//!
//! (An implausible sampling period is refused, not warned: [`pouch_sim::run::digital::MAX_TS`].)

use pouch_sim::config::study::{DisturbanceKind, Study, TimeKind};

use crate::sampling::uncertainty::Uncertainty;

/// Whether anything in `study` differs from one sample to the next.
pub fn anything_random(study: &Study, unc: &Uncertainty) -> bool {
    let noisy = study.run.time == TimeKind::Digital
        && (study.digital.position_noise > 0.0 || study.digital.pressure_noise > 0.0);
    unc.dimensions() > 0 || noisy || study.run.disturbance == DisturbanceKind::Random
}

/// The warnings of a run of `samples` samples (per cell, for a map) of `study`.
pub fn study_warnings(study: &Study, unc: &Uncertainty, samples: u64) -> Vec<String> {
    let mut w = study.warnings();
    if samples > 1 && !anything_random(study, unc) {
        w.push(format!(
            "{}: nothing varies from sample to sample (no [uncertainty], no sensor noise, no random disturbance): the {samples} samples are copies of one run, and their intervals and paired comparisons describe no spread; use --samples 1, or add [uncertainty]",
            study.path
        ));
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    fn warnings(text: &str, samples: u64) -> Vec<String> {
        let study = Study::from_str(
            &format!("{text}\n[[controller]]\nkind = \"pid\"\n"),
            "s.toml",
        )
        .unwrap();
        let unc = Uncertainty::from_study(&study).unwrap();
        study_warnings(&study, &unc, samples)
    }

    #[test]
    fn copies_and_ignored_tables_are_named() {
        let w = warnings("", 50);
        assert_eq!(w.len(), 1);
        assert!(w[0].contains("the 50 samples are copies"), "{w:?}");
        assert!(warnings("", 1).is_empty());
        let unc = "[uncertainty]\n[uncertainty.plant]\ndamping = { dist = \"uniform\", rel = 0.1 }";
        assert!(warnings(unc, 50).is_empty());
        let noise = "[run]\ntime = \"digital\"\n[digital]\npressure_noise = 0.5";
        assert!(warnings(noise, 50).is_empty());
        // Noise in a continuous study is ignored with the rest of [digital]: both are said.
        let w = warnings("[digital]\npressure_noise = 0.5", 50);
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(w[0].contains("[digital] is ignored"), "{w:?}");
        let random = "[run]\ndisturbance = \"random\"";
        assert!(warnings(random, 50).is_empty());
    }
}
