//! The inputs of a study's sensitivity analysis, and the `[sensitivity]` table.
//!
//! ```toml
//! [sensitivity]
//! samples = 1024        # base points N (N·(k + 2) runs); --samples overrides
//! bootstrap = 1000      # bootstrap resamples of the 95 % intervals
//! noise = true          # the sensor noise's realisation as one input (default: when there is noise)
//! disturbance = true    # a random disturbance's realisation as one input (default: when random)
//! [sensitivity.groups]  # inputs that move together count as one
//! flow = ["conductance1", "conductance2"]
//! ```
//!
//! The inputs are the study's `[uncertainty]` draws, each one input (those of `from_fit`, which
//! are correlated, together as one input `from_fit`: Sobol' indices need independent inputs,
//! and the fit's independent normals behind them are), plus two realisations given by a seed:
//! `noise`, every `[digital]` sensor noise of the run, and `disturbance`, the signal of a
//! `[run] disturbance = "random"`. A seed is one uniform coordinate of the design, hashed; an
//! input that is not varied keeps one seed for every run.

use std::collections::BTreeMap;

use serde::Deserialize;

use pouch_sim::config::study::{DisturbanceKind, Study, TimeKind};
use pouch_sim::config::toml_error;

use super::design::Factor;
use crate::McError;
use crate::sampling::uncertainty::Uncertainty;

/// The input name of the sensor-noise realisation.
pub const NOISE: &str = "noise";
/// The input name of the random disturbance's realisation.
pub const DISTURBANCE: &str = "disturbance";
/// The input name of a fit's jointly drawn parameters.
pub const FROM_FIT: &str = "from_fit";
/// Bootstrap resamples unless told.
pub const DEFAULT_BOOTSTRAP: usize = 1000;
/// The most bootstrap resamples (each costs one pass over the runs per output).
pub const MAX_BOOTSTRAP: usize = 100_000;

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct SensitivityFile {
    samples: Option<u64>,
    bootstrap: Option<usize>,
    noise: Option<bool>,
    disturbance: Option<bool>,
    #[serde(default)]
    groups: BTreeMap<String, Vec<String>>,
}

/// The validated `[sensitivity]` table (defaults when absent).
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// Base points N, if the table gives them.
    pub samples: Option<u64>,
    /// Bootstrap resamples.
    pub bootstrap: usize,
    /// Whether the noise realisation is an input (none: when the study has sensor noise).
    pub noise: Option<bool>,
    /// Whether the disturbance realisation is an input (none: when it is random).
    pub disturbance: Option<bool>,
    /// Named groups of inputs.
    pub groups: Vec<(String, Vec<String>)>,
}

impl Settings {
    /// Reads `[sensitivity]` of `study`.
    pub fn from_study(study: &Study) -> Result<Self, McError> {
        let file: SensitivityFile = match &study.sensitivity {
            None => SensitivityFile::default(),
            Some(t) => t.clone().try_into().map_err(|e: toml::de::Error| {
                let shown = toml_error::in_table::<SensitivityFile>(&study.text, "sensitivity");
                usage(
                    study,
                    "",
                    shown.as_deref().unwrap_or(e.to_string().trim_end()),
                )
            })?,
        };
        if file.samples == Some(0) {
            return Err(usage(study, ".samples", "must be at least 2"));
        }
        let bootstrap = file.bootstrap.unwrap_or(DEFAULT_BOOTSTRAP);
        if !(1..=MAX_BOOTSTRAP).contains(&bootstrap) {
            return Err(usage(
                study,
                ".bootstrap",
                &format!("must be between 1 and {MAX_BOOTSTRAP}, got {bootstrap}"),
            ));
        }
        Ok(Self {
            samples: file.samples,
            bootstrap,
            noise: file.noise,
            disturbance: file.disturbance,
            groups: file.groups.into_iter().collect(),
        })
    }
}

fn usage(study: &Study, key: &str, message: &str) -> McError {
    McError::Usage(format!("{}: [sensitivity{key}] {message}", study.path))
}

/// Whether the study's runs have sensor noise (digital time with a noise level above 0).
pub fn has_noise(study: &Study) -> bool {
    study.run.time == TimeKind::Digital
        && (study.digital.position_noise > 0.0 || study.digital.pressure_noise > 0.0)
}

/// The inputs of a study: their names and uniform coordinates, in the order the draws take them
/// ([`Uncertainty::columns`], then `noise`, then `disturbance`).
#[derive(Debug, Clone, PartialEq)]
pub struct Inputs {
    /// The factors of the design (groups merged).
    pub factors: Vec<Factor>,
    /// D: all uniform coordinates.
    pub dims: usize,
    /// The coordinate of the noise seed, if noise is an input.
    pub noise_dim: Option<usize>,
    /// The coordinate of the disturbance seed, if it is an input.
    pub disturbance_dim: Option<usize>,
}

impl Inputs {
    /// The inputs of `study` with `[uncertainty]` `unc` under `settings`.
    pub fn new(study: &Study, unc: &Uncertainty, settings: &Settings) -> Result<Self, McError> {
        // Every input alone first: (name, coordinates).
        let mut single: Vec<(String, Vec<usize>)> = Vec::new();
        let mut d = 0;
        for (name, _) in &unc.plant {
            single.push((name.clone(), vec![d]));
            d += 1;
        }
        if let Some(fit) = &unc.fit {
            single.push((FROM_FIT.into(), (d..d + fit.names.len()).collect()));
            d += fit.names.len();
        }
        for (name, _) in &unc.disturbance {
            single.push((name.clone(), vec![d]));
            d += 1;
        }
        let random = study.run.disturbance == DisturbanceKind::Random;
        let noise_dim = match settings.noise {
            Some(true) if !has_noise(study) => {
                return Err(usage(
                    study,
                    ".noise",
                    "the study's runs have no sensor noise ([run] time = \"digital\" with \
                     [digital] position_noise or pressure_noise above 0)",
                ));
            }
            Some(false) => None,
            _ if has_noise(study) => Some(d),
            _ => None,
        };
        if let Some(n) = noise_dim {
            single.push((NOISE.into(), vec![n]));
            d += 1;
        }
        let disturbance_dim = match settings.disturbance {
            Some(true) if !random => {
                return Err(usage(
                    study,
                    ".disturbance",
                    "the study's disturbance is not random ([run] disturbance = \"random\")",
                ));
            }
            Some(false) => None,
            _ if random => Some(d),
            _ => None,
        };
        if let Some(n) = disturbance_dim {
            single.push((DISTURBANCE.into(), vec![n]));
            d += 1;
        }
        let factors = group(study, single, &settings.groups, unc)?;
        Ok(Self {
            factors,
            dims: d,
            noise_dim,
            disturbance_dim,
        })
    }
}

/// Merges the inputs named by each group into one factor (at the place of its first member).
fn group(
    study: &Study,
    single: Vec<(String, Vec<usize>)>,
    groups: &[(String, Vec<String>)],
    unc: &Uncertainty,
) -> Result<Vec<Factor>, McError> {
    let known: Vec<&str> = single.iter().map(|(n, _)| n.as_str()).collect();
    let mut owner: BTreeMap<&str, &str> = BTreeMap::new();
    for (g, members) in groups {
        let key = format!(".groups.{g}");
        if members.is_empty() {
            return Err(usage(study, &key, "is empty; name the inputs it joins"));
        }
        if known.contains(&g.as_str()) && !(members.len() == 1 && members[0] == *g) {
            return Err(usage(
                study,
                &key,
                &format!("`{g}` is already an input's name; call the group something else"),
            ));
        }
        for m in members {
            if !known.contains(&m.as_str()) {
                let hint = if unc.fit.as_ref().is_some_and(|f| f.names.contains(m)) {
                    format!(
                        " (`{m}` is drawn jointly with the fit's other parameters: the input `{FROM_FIT}`)"
                    )
                } else {
                    String::new()
                };
                return Err(usage(
                    study,
                    &key,
                    &format!(
                        "`{m}` is not an input{hint}; the inputs are: {}",
                        known.join(", ")
                    ),
                ));
            }
            if let Some(other) = owner.insert(m.as_str(), g.as_str()) {
                return Err(usage(
                    study,
                    &key,
                    &format!("`{m}` is in group `{other}` already; an input can be in one group"),
                ));
            }
        }
    }
    let mut factors: Vec<Factor> = Vec::new();
    for (name, dims) in single {
        let label = owner.get(name.as_str()).copied().unwrap_or(name.as_str());
        match factors.iter_mut().find(|f| f.name == label) {
            Some(f) => f.dims.extend(dims),
            None => factors.push(Factor {
                name: label.to_string(),
                dims,
            }),
        }
    }
    Ok(factors)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn study(extra: &str) -> Study {
        Study::from_str(
            &format!(
                "[run]\ntime = \"digital\"\ndisturbance = \"random\"\n[digital]\npressure_noise = 0.5\n\
                 [uncertainty.plant]\ndamping = {{ dist = \"uniform\", rel = 0.1 }}\n\
                 conductance1 = {{ dist = \"uniform\", rel = 0.1 }}\nconductance2 = {{ dist = \"uniform\", rel = 0.1 }}\n\
                 {extra}\n[[controller]]\nkind = \"pid\"\n"
            ),
            "s.toml",
        )
        .unwrap()
    }

    fn inputs(extra: &str) -> Result<Inputs, McError> {
        let s = study(extra);
        let unc = Uncertainty::from_study(&s).unwrap();
        Inputs::new(&s, &unc, &Settings::from_study(&s)?)
    }

    #[test]
    fn inputs_are_the_draws_then_noise_then_disturbance_and_groups_join_them() {
        let i = inputs("").unwrap();
        let names: Vec<&str> = i.factors.iter().map(|f| f.name.as_str()).collect();
        // [uncertainty.plant] is a table: its keys come in name order.
        assert_eq!(
            names,
            [
                "conductance1",
                "conductance2",
                "damping",
                "noise",
                "disturbance"
            ]
        );
        assert_eq!(
            (i.dims, i.noise_dim, i.disturbance_dim),
            (5, Some(3), Some(4))
        );
        let g = inputs("[sensitivity]\nnoise = false\n[sensitivity.groups]\nflow = [\"conductance1\", \"conductance2\"]")
            .unwrap();
        let names: Vec<(&str, &[usize])> = g
            .factors
            .iter()
            .map(|f| (f.name.as_str(), f.dims.as_slice()))
            .collect();
        assert_eq!(
            names,
            [
                ("flow", &[0, 1][..]),
                ("damping", &[2]),
                ("disturbance", &[3])
            ]
        );
        assert_eq!((g.dims, g.noise_dim), (4, None));
    }

    #[test]
    fn bad_groups_and_settings_are_named() {
        for (extra, what) in [
            (
                "[sensitivity.groups]\nflow = [\"conductance3\"]",
                "`conductance3` is not an input",
            ),
            (
                "[sensitivity.groups]\na = [\"damping\"]\nb = [\"damping\"]",
                "in group `a` already",
            ),
            (
                "[sensitivity.groups]\ndamping = [\"noise\"]",
                "already an input's name",
            ),
            ("[sensitivity.groups]\nnone = []", "is empty"),
            ("[sensitivity]\nbootstrap = 0", "[sensitivity.bootstrap]"),
            ("[sensitivity]\nsample = 3", "unknown field `sample`"),
        ] {
            let e = inputs(extra).unwrap_err().to_string();
            assert!(
                e.starts_with("s.toml: [sensitivity") && e.contains(what),
                "{what}: {e}"
            );
        }
        let continuous = Study::from_str(
            "[sensitivity]\nnoise = true\n[[controller]]\nkind = \"pid\"\n",
            "c.toml",
        )
        .unwrap();
        let unc = Uncertainty::from_study(&continuous).unwrap();
        let e = Inputs::new(
            &continuous,
            &unc,
            &Settings::from_study(&continuous).unwrap(),
        );
        assert!(e.unwrap_err().to_string().contains("no sensor noise"));
    }
}
