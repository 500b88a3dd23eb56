//! `[uncertainty]`: what varies from sample to sample, and the draws (issue: Monte-Carlo).
//!
//! ```toml
//! [uncertainty]
//! plan = "latin_hypercube"            # or "random"
//! from_fit = "fit.toml"               # optional: multivariate normal of an identified fit
//! [uncertainty.plant]                 # MODEL.md §1 names of the true plant
//! damping = { dist = "uniform", rel = 0.1 }
//! [uncertainty.disturbance]           # [run] disturbance amplitudes, drawn per sample
//! disturbance_amplitude = { dist = "uniform", low = -0.2, high = 0.2 }
//! ```
//! Every controller runs on the same sampled plants, disturbances and sensor-noise seeds
//! (common random numbers). Sample `i` of the `random` plan depends only on `(seed, i)`; the
//! Latin hypercube ([`pouch_sim::random::sampling`]) also on the sample count N, whose strata it
//! permutes (per dimension, from the seed alone), so shards of one study draw the same samples
//! as the whole. Every generator is the named [`pouch_sim::random::rng::SeededRng`].
//!
//! `from_fit` draws from an identified fit: its posterior samples, or its normal in log space
//! ([`crate::sampling::fit_draw`]).

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use pouch_sim::config::study::{RunSection, Study, disturbance_of};
use pouch_sim::config::toml_error;
use pouch_sim::model::params::{Plant, PlantParams};
use pouch_sim::random::rng::seeded;
use pouch_sim::random::sampling::{LatinHypercube, open01};
use pouch_sim::run::disturbance::Disturbance;

use crate::sampling::distribution::{Dist, DistSpec};
pub use crate::sampling::fit_draw::{FitDraw, FitProvenance, PosteriorSamples, cholesky, read_fit};
use crate::sampling::support::{check_joint_support, check_support};

/// `[run]` keys that may be drawn per sample.
pub const DISTURBANCE_KEYS: [&str; 4] = [
    "disturbance_amplitude",
    "disturbance_time",
    "disturbance_frequency",
    "disturbance_rate",
];

/// How the uniforms behind the draws are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Plan {
    /// Independent uniforms.
    #[default]
    Random,
    /// One sample in each of N strata per dimension.
    LatinHypercube,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct UncertaintyFile {
    #[serde(default)]
    plan: Plan,
    from_fit: Option<String>,
    #[serde(default)]
    plant: BTreeMap<String, DistSpec>,
    #[serde(default)]
    disturbance: BTreeMap<String, DistSpec>,
}

/// The column of a run's Δχ² when `from_fit` resamples a posterior.
pub const DELTA_CHI2_COLUMN: &str = "fit_delta_chi2";

/// The validated `[uncertainty]` of a study.
#[derive(Debug, Clone, PartialEq)]
pub struct Uncertainty {
    /// The plan.
    pub plan: Plan,
    /// Plant parameters with their distributions, by name.
    pub plant: Vec<(String, Dist)>,
    /// `[run]` disturbance keys with their distributions.
    pub disturbance: Vec<(String, Dist)>,
    /// A fit to draw from.
    pub fit: Option<FitDraw>,
}

/// What is wrong with `[uncertainty]`.
#[derive(Debug, thiserror::Error)]
#[error("{path}: [uncertainty{section}] {message}")]
pub struct UncertaintyError {
    /// The study (or fit) file.
    pub path: String,
    /// `.plant.damping` and the like.
    pub section: String,
    /// What is wrong.
    pub message: String,
}

impl Uncertainty {
    /// No uncertainty: every sample is the nominal plant.
    pub fn none() -> Self {
        Self {
            plan: Plan::Random,
            plant: Vec::new(),
            disturbance: Vec::new(),
            fit: None,
        }
    }

    /// Reads `[uncertainty]` of `study` (none when absent).
    pub fn from_study(study: &Study) -> Result<Self, UncertaintyError> {
        let Some(table) = &study.uncertainty else {
            return Ok(Self::none());
        };
        let err = |section: &str, message: String| UncertaintyError {
            path: study.path.clone(),
            section: section.to_string(),
            message,
        };
        let file: UncertaintyFile = table.clone().try_into().map_err(|e: toml::de::Error| {
            // Shown at its line when the study's text gives it one.
            let shown = toml_error::in_table::<UncertaintyFile>(&study.text, "uncertainty");
            err(
                "",
                shown.unwrap_or_else(|| e.to_string().trim_end().to_string()),
            )
        })?;
        let mut plant = Vec::new();
        for (name, spec) in &file.plant {
            let section = format!(".plant.{name}");
            if name == "pouches" {
                return Err(err(
                    &section,
                    "`pouches` is a count and cannot be sampled".into(),
                ));
            }
            let nom = study.plant_params.value(name).ok_or_else(|| {
                err(
                    &section,
                    format!(
                        "unknown parameter; known: {}",
                        PlantParams::NAMES.join(", ")
                    ),
                )
            })?;
            let dist = spec.resolve(nom).map_err(|m| err(&section, m))?;
            check_support(study, name, &dist).map_err(|m| err(&section, m))?;
            plant.push((name.clone(), dist));
        }
        check_joint_support(study, &plant).map_err(|m| err(".plant", m))?;
        let mut disturbance = Vec::new();
        for (name, spec) in &file.disturbance {
            let section = format!(".disturbance.{name}");
            let r = &study.run;
            let nom = match name.as_str() {
                "disturbance_amplitude" => r.disturbance_amplitude,
                "disturbance_time" => r.disturbance_time,
                "disturbance_frequency" => r.disturbance_frequency,
                "disturbance_rate" => r.disturbance_rate,
                _ => {
                    return Err(err(
                        &section,
                        format!("unknown key; known: {}", DISTURBANCE_KEYS.join(", ")),
                    ));
                }
            };
            disturbance.push((
                name.clone(),
                spec.resolve(nom).map_err(|m| err(&section, m))?,
            ));
        }
        let fit = match &file.from_fit {
            None => None,
            Some(p) => {
                let base = Path::new(&study.path).parent().unwrap_or(Path::new("."));
                // The fit file's own error, named from the study that asks for it.
                Some(read_fit(&base.join(p)).map_err(|e| {
                    err("", format!("from_fit = \"{p}\": {}: {}", e.path, e.message))
                })?)
            }
        };
        if let Some(f) = &fit
            && let Some(dup) = f.names.iter().find(|n| plant.iter().any(|(m, _)| m == *n))
        {
            return Err(err(
                ".plant",
                format!("`{dup}` is drawn from the fit and from a distribution"),
            ));
        }
        Ok(Self {
            plan: file.plan,
            plant,
            disturbance,
            fit,
        })
    }

    /// Names of the drawn quantities, in column order (a resampled posterior adds each draw's
    /// Δχ², [`DELTA_CHI2_COLUMN`], after the fit's parameters).
    pub fn columns(&self) -> Vec<String> {
        let mut c: Vec<String> = self.plant.iter().map(|(n, _)| n.clone()).collect();
        if let Some(f) = &self.fit {
            c.extend(f.names.iter().cloned());
            if f.samples.is_some() {
                c.push(DELTA_CHI2_COLUMN.into());
            }
        }
        c.extend(self.disturbance.iter().map(|(n, _)| n.clone()));
        c
    }

    /// Number of uniform dimensions per sample (a posterior's resampling takes one).
    pub fn dimensions(&self) -> usize {
        self.plant.len() + self.fit.as_ref().map_or(0, FitDraw::dimensions) + self.disturbance.len()
    }
}

/// SplitMix64: a well-mixed 64-bit hash, for seeding per-sample generators.
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of sample `i`'s generator.
pub fn sample_seed(seed: u64, i: u64) -> u64 {
    splitmix64(seed ^ splitmix64(i.wrapping_add(0x5851_F42D_4C95_7F2D)))
}

/// One sample: the true plant, the disturbance and the noise seed every controller shares.
#[derive(Debug, Clone)]
pub struct Draw {
    /// Sample index.
    pub index: u64,
    /// The drawn values, in [`Uncertainty::columns`] order.
    pub values: Vec<f64>,
    /// The true plant.
    pub plant: Plant,
    /// The disturbance.
    pub disturbance: Disturbance,
    /// Seed of sensor noise and of a random disturbance's knots: [`sample_seed`]`(master, index)`
    /// (recorded as `noise_seed` and `disturbance_seed` in `runs.parquet`).
    pub seed: u64,
}

/// Draws samples of one study.
pub struct Sampler<'a> {
    study: &'a Study,
    unc: &'a Uncertainty,
    seed: u64,
    /// The Latin hypercube's strata (one generator per dimension, from the seed alone), or
    /// none for the `random` plan.
    strata: Option<LatinHypercube>,
}

/// A draw that cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("sample {index}: {message}")]
pub struct DrawError {
    /// The sample.
    pub index: u64,
    /// Why.
    pub message: String,
}

impl<'a> Sampler<'a> {
    /// A sampler of `total` samples from `seed`.
    pub fn new(study: &'a Study, unc: &'a Uncertainty, seed: u64, total: u64) -> Self {
        let strata = match unc.plan {
            Plan::Random => None,
            Plan::LatinHypercube => Some(LatinHypercube::from_streams(
                total as usize,
                unc.dimensions(),
                |d| seeded(splitmix64(seed ^ splitmix64(!(d as u64)))),
            )),
        };
        Self {
            study,
            unc,
            seed,
            strata,
        }
    }

    /// Sample `i`.
    pub fn draw(&self, i: u64) -> Result<Draw, DrawError> {
        let seed = sample_seed(self.seed, i);
        let mut rng = seeded(seed);
        let dims = self.unc.dimensions();
        let mut u: Vec<f64> = (0..dims).map(|_| open01(&mut rng)).collect();
        if let Some(lhs) = &self.strata {
            lhs.place(i as usize, &mut u);
        }
        self.draw_at(i, &u, seed, seed)
    }

    /// Sample `i` from given uniforms `u` in (0, 1) ([`Uncertainty::dimensions`] of them, in
    /// [`Uncertainty::columns`] order), with the sensor-noise seed `noise_seed` and the seed of
    /// a random disturbance `disturbance_seed`.
    /// [`Sampler::draw`] is this with its own uniforms and one seed for both; the sensitivity
    /// designs give their own.
    pub fn draw_at(
        &self,
        i: u64,
        u: &[f64],
        noise_seed: u64,
        disturbance_seed: u64,
    ) -> Result<Draw, DrawError> {
        let dims = self.unc.dimensions();
        debug_assert_eq!(u.len(), dims);
        let mut params = self.study.plant_params.clone();
        let mut values = Vec::with_capacity(dims);
        let mut k = 0;
        for (name, dist) in &self.unc.plant {
            let v = dist.quantile(u[k]);
            k += 1;
            params.set(name, v).map_err(|e| DrawError {
                index: i,
                message: e.to_string(),
            })?;
            values.push(v);
        }
        if let Some(fit) = &self.unc.fit {
            let dims = fit.dimensions();
            let x = fit.values(&u[k..k + dims]);
            k += dims;
            for (name, v) in fit.names.iter().zip(&x) {
                params.set(name, *v).map_err(|e| DrawError {
                    index: i,
                    message: e.to_string(),
                })?;
            }
            values.extend(x);
        }
        let mut run: RunSection = self.study.run.clone();
        for (name, dist) in &self.unc.disturbance {
            let v = dist.quantile(u[k]);
            k += 1;
            match name.as_str() {
                "disturbance_amplitude" => run.disturbance_amplitude = v,
                "disturbance_time" => run.disturbance_time = v,
                "disturbance_frequency" => run.disturbance_frequency = v,
                _ => run.disturbance_rate = v.max(0.0),
            }
            values.push(v);
        }
        let plant = params.resolve().map_err(|e| DrawError {
            index: i,
            message: e.to_string(),
        })?;
        let disturbance = disturbance_of(&run, self.study.duration(), disturbance_seed);
        Ok(Draw {
            index: i,
            values,
            plant,
            disturbance,
            seed: noise_seed,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pouch_sim::config::fit_file::FitFile;

    fn study(unc: &str) -> Study {
        Study::from_str(
            &format!("{unc}\n[[controller]]\nkind = \"pid\"\n"),
            "s.toml",
        )
        .unwrap()
    }

    #[test]
    fn draws_depend_only_on_seed_and_index() {
        let s = study(
            "[uncertainty]\n[uncertainty.plant]\ndamping = { dist = \"uniform\", rel = 0.1 }\nnu = { dist = \"normal\", rel_sd = 0.05 }",
        );
        let u = Uncertainty::from_study(&s).unwrap();
        assert_eq!(u.columns(), ["damping", "nu"]);
        let a = Sampler::new(&s, &u, 7, 100).draw(42).unwrap();
        let b = Sampler::new(&s, &u, 7, 5000).draw(42).unwrap();
        assert_eq!(a.values, b.values);
        assert_eq!(a.plant.damping, a.values[0]);
        assert!((90.0..=110.0).contains(&a.values[0]));
        let c = Sampler::new(&s, &u, 8, 100).draw(42).unwrap();
        assert_ne!(a.values, c.values);
    }

    #[test]
    fn latin_hypercube_puts_one_sample_in_each_stratum() {
        let s = study(
            "[uncertainty]\nplan = \"latin_hypercube\"\n[uncertainty.plant]\ndamping = { dist = \"uniform\", low = 0.0, high = 1.0 }\nmass = { dist = \"uniform\", low = 0.0, high = 1.0 }",
        );
        let u = Uncertainty::from_study(&s).unwrap();
        let n = 50;
        let sampler = Sampler::new(&s, &u, 3, n);
        for d in 0..2 {
            let mut strata: Vec<u64> = (0..n)
                .map(|i| (sampler.draw(i).unwrap().values[d] * n as f64) as u64)
                .collect();
            strata.sort();
            assert_eq!(strata, (0..n).collect::<Vec<_>>());
        }
    }

    #[test]
    fn bad_uncertainty_is_named() {
        for (text, what) in [
            (
                "[uncertainty]\n[uncertainty.plant]\nviscosity = { dist = \"uniform\", rel = 0.1 }",
                "viscosity",
            ),
            (
                "[uncertainty]\n[uncertainty.plant]\ndamping = { dist = \"cauchy\", rel = 0.1 }",
                "cauchy",
            ),
            (
                "[uncertainty]\n[uncertainty.plant]\ndamping = { dist = \"uniform\", rel = -0.1 }",
                "rel",
            ),
            (
                "[uncertainty]\n[uncertainty.plant]\ndamping = { dist = \"uniform\", rel = 1.5 }",
                "(the lowest)",
            ),
            (
                "[uncertainty]\n[uncertainty.plant]\nmass = { dist = \"normal\", rel_sd = 0.2 }",
                "`mass` must be a finite number > 0",
            ),
            (
                "[uncertainty]\n[uncertainty.plant]\ncritical_ratio = { dist = \"uniform\", low = 0.5, high = 1.2 }",
                "(the highest)",
            ),
            (
                "[uncertainty]\n[uncertainty.plant]\nx0 = { dist = \"uniform\", low = 0.0004, high = 0.0008 }",
                "beyond the stroke",
            ),
            // Each admissible alone, not together: x0 near the top of a short stroke.
            (
                "[uncertainty]\n[uncertainty.plant]\nx0 = { dist = \"uniform\", low = 0.004, high = 0.0065 }\nstroke = { dist = \"uniform\", low = 0.0075, high = 0.011 }",
                "`stroke` at its lower end, `x0` at its upper end",
            ),
            ("[uncertainty]\nplan = \"sobol\"", "sobol"),
            (
                "[uncertainty]\nfrom_fit = \"missing-fit.toml\"",
                "missing-fit.toml",
            ),
        ] {
            let e = Uncertainty::from_study(&study(text))
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(what) && e.starts_with("s.toml") || e.contains("missing-fit"),
                "{what}: {e}"
            );
        }
    }

    #[test]
    fn distributions_within_the_admissible_range_are_accepted() {
        for text in [
            "damping = { dist = \"uniform\", rel = 1.0 }",
            "mass = { dist = \"normal\", rel_sd = 0.15 }",
            "mass = { dist = \"truncated_normal\", rel_sd = 0.5, low = 0.01 }",
            "nu = { dist = \"lognormal\", sigma = 1.0 }",
        ] {
            let s = study(&format!("[uncertainty]\n[uncertainty.plant]\n{text}"));
            assert!(Uncertainty::from_study(&s).is_ok(), "{text}");
        }
    }

    /// The bundled study draws its identified parameters from the bundled fit of the shared
    /// recordings and its posterior samples: each study sample is one of those draws (picked by
    /// `(seed, i)` alone), over 1000 samples the determined combinations vary by no more than
    /// 3× their stated precision, ≥ 90 % have Δχ² below χ²(4)'s 95 % quantile, and no more
    /// than 8 % lie outside a parameter's 95 % profile interval (5 % for a normal posterior).
    #[test]
    fn rig_noise_resamples_the_bundled_posterior() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../studies/rig_noise.toml");
        let s = Study::from_str(&std::fs::read_to_string(path).unwrap(), path).unwrap();
        let u = Uncertainty::from_study(&s).unwrap();
        let fit = u.fit.as_ref().expect("rig_noise draws from a fit");
        let samples = fit.samples.as_ref().expect("with posterior samples");
        let prov = &fit.provenance;
        assert_eq!(prov.sha256.len(), 64);
        assert!(prov.posterior_sha256.is_some());
        let file = FitFile::from_toml(&std::fs::read_to_string(&prov.path).unwrap()).unwrap();
        let cols = u.columns();
        let at = |n: &str| cols.iter().position(|c| c == n).unwrap();
        let n = 1000;
        let sampler = Sampler::new(&s, &u, 3, n);
        let draws: Vec<Draw> = (0..n).map(|i| sampler.draw(i).unwrap()).collect();
        // Sample i depends only on the seed and i.
        let other = Sampler::new(&s, &u, 3, 7 * n);
        assert_eq!(other.draw(17).unwrap().values, draws[17].values);
        for d in &draws {
            let v: Vec<f64> = fit.names.iter().map(|nm| d.values[at(nm)]).collect();
            let row = samples.rows.iter().position(|r| *r == v);
            let row = row.expect("a posterior sample");
            assert_eq!(d.values[at(DELTA_CHI2_COLUMN)], samples.delta_chi2[row]);
        }
        let k = fit.names.len();
        let q = [3.841_459, 5.991_465, 7.814_728, 9.487_729][k - 1];
        let below = draws
            .iter()
            .filter(|d| d.values[at(DELTA_CHI2_COLUMN)] < q)
            .count() as f64
            / n as f64;
        eprintln!(
            "{:.1} % of {n} draws have Δχ² below χ²({k}) 95 %",
            100.0 * below
        );
        assert!(below >= 0.9, "{below}");
        assert!(!file.fit.combinations.is_empty());
        for c in &file.fit.combinations {
            let logs: Vec<f64> = draws
                .iter()
                .map(|d| d.values[at(&c.of[0])].ln() + c.exponent * d.values[at(&c.of[1])].ln())
                .collect();
            let m = logs.iter().sum::<f64>() / n as f64;
            let sd = (logs.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
            eprintln!(
                "{} · {}^{:.4}: spread {:.3} % over {n} draws, stated ± {:.3} %",
                c.of[0],
                c.of[1],
                c.exponent,
                100.0 * sd,
                100.0 * c.relative_std_error
            );
            assert!(sd <= 3.0 * c.relative_std_error, "{:?}: {sd}", c.of);
        }
        // Outside each 95 % profile interval: 5 % of the draws if the posterior were the
        // profile's normal; refused beyond a few percent more.
        for (j, nm) in file.fit.names.iter().enumerate() {
            let (lo, hi) = (file.fit.ci95_low[j], file.fit.ci95_high[j]);
            let out = draws
                .iter()
                .filter(|d| !(lo..=hi).contains(&d.values[at(nm)]))
                .count() as f64
                / n as f64;
            eprintln!(
                "{nm}: {:.1} % of draws outside [{lo:.4e}, {hi:.4e}]",
                100.0 * out
            );
            assert!(out <= 0.08, "{nm}: {out}");
        }
    }

    /// Without samples, draws are the fit's normal in log space: positive, with the file's log
    /// mean and log standard deviations.
    #[test]
    fn without_samples_draws_are_log_normal() {
        let dir = std::env::temp_dir().join(format!("pouch-lognormal-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("fit.toml");
        // Relative sds 0.5 and 0.2, correlation 0.9: a linear normal would draw ν ≤ 0.
        let (sn, sc) = (0.5 * 4.2, 0.2 * 80.0);
        std::fs::write(
            &f,
            format!(
                "nu = 4.2\ndamping = 80.0\n[fit]\nnames = [\"nu\", \"damping\"]\ncovariance = [[{}, {}], [{}, {}]]\n",
                sn * sn,
                0.9 * sn * sc,
                0.9 * sn * sc,
                sc * sc
            ),
        )
        .unwrap();
        let s = Study::from_str(
            &format!(
                "[uncertainty]\nfrom_fit = {:?}\n[[controller]]\nkind = \"pid\"\n",
                f.display().to_string()
            ),
            "s.toml",
        )
        .unwrap();
        let u = Uncertainty::from_study(&s).unwrap();
        assert_eq!(u.columns(), ["nu", "damping"]);
        let sampler = Sampler::new(&s, &u, 1, 4000);
        let logs: Vec<[f64; 2]> = (0..4000)
            .map(|i| {
                let v = sampler.draw(i).unwrap().values;
                assert!(v.iter().all(|x| *x > 0.0));
                [v[0].ln(), v[1].ln()]
            })
            .collect();
        for (k, (mu, sd)) in [(4.2f64.ln(), 0.5), (80f64.ln(), 0.2)]
            .into_iter()
            .enumerate()
        {
            let m = logs.iter().map(|l| l[k]).sum::<f64>() / 4000.0;
            let v = logs.iter().map(|l| (l[k] - m).powi(2)).sum::<f64>() / 3999.0;
            assert!(
                (m - mu).abs() < 4.0 * sd / 4000f64.sqrt(),
                "{k}: mean {m} vs {mu}"
            );
            assert!(
                (v.sqrt() / sd - 1.0).abs() < 0.05,
                "{k}: sd {} vs {sd}",
                v.sqrt()
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn fit_files_take_whole_numbers_and_name_a_bad_entry() {
        let dir = std::env::temp_dir().join(format!("pouch-fitfile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("fit.toml");
        let head = "nu = 4.2\ndamping = 80.0\n[fit]\nnames = [\"nu\", \"damping\"]\n";
        std::fs::write(&f, format!("{head}covariance = [[0.01, 0], [0, 1]]\n")).unwrap();
        let draw = read_fit(&f).unwrap();
        assert_eq!(draw.names, vec!["nu".to_string(), "damping".to_string()]);
        std::fs::write(&f, format!("{head}covariance = [[0.01, 0], [\"x\", 1]]\n")).unwrap();
        let msg = read_fit(&f).unwrap_err().to_string();
        assert!(
            msg.contains("fit.toml") && msg.contains("covariance"),
            "{msg}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
