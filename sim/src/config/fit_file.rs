//! `fit.toml`: an identified fit, as `pouch-id fit --out` writes it and `pouch-mc`'s
//! `[uncertainty] from_fit` reads it — one serde type for both sides.
//!
//! ```toml
//! nu = 4.21                      # estimates at top level (MODEL.md names, SI)
//! damping = 78.2
//! [fit]
//! names = ["nu", "damping"]
//! std_error = [0.5, 10.0]        # delta method, natural units
//! ci95_low = [2.9, 62.5]         # profile-likelihood 95 % intervals
//! ci95_high = [11.9, 104.8]
//! identifiable = [false, false]
//! verdict = ["only_in_combination", "only_in_combination"]
//! reduced_chi2 = 0.82
//! variance_scale = 1.04          # s² of the likelihood exp(−|r|²/2s²)
//! covariance = [[…], […]]        # natural units: C_ij = p_i p_j C^log_ij
//! log_covariance = [[…], […]]    # of ln p (what from_fit draws from without samples)
//! posterior = "fit.posterior.parquet"   # optional: posterior samples, relative to this file
//! [[fit.combinations]]           # what the data determine of a non-separable pair
//! of = ["nu", "conductance2"]
//! exponent = 1.9997
//! value = 8.04e-21
//! relative_std_error = 6e-4
//! ```
//! A value that is not finite (a singular Jacobian leaves a standard error infinite, a constant
//! channel a NaN) is written as TOML's `nan` / `inf`, which TOML 1.0 defines, and reads back
//! as the same value ([`FitFile::to_toml`], [`FitFile::from_toml`], round-trip tested).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::model::params::PlantParams;

/// A whole fit file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitFile {
    /// The estimates, by MODEL.md name (top-level keys).
    #[serde(flatten)]
    pub estimates: BTreeMap<String, f64>,
    /// Their uncertainty.
    pub fit: FitSection,
}

/// The `[fit]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitSection {
    /// Fitted parameters, in the order of every list and matrix below.
    pub names: Vec<String>,
    /// Standard errors (delta method), natural units.
    #[serde(default)]
    pub std_error: Vec<f64>,
    /// Lower ends of the 95 % profile intervals.
    #[serde(default)]
    pub ci95_low: Vec<f64>,
    /// Upper ends of the 95 % profile intervals.
    #[serde(default)]
    pub ci95_high: Vec<f64>,
    /// Per parameter: identifiable alone.
    #[serde(default)]
    pub identifiable: Vec<bool>,
    /// Per parameter: `identifiable`, `only_in_combination`, `not_identifiable`.
    #[serde(default)]
    pub verdict: Vec<String>,
    /// Reduced χ² at the estimate.
    #[serde(default = "nan")]
    pub reduced_chi2: f64,
    /// Variance scale s² of the likelihood `exp(−|r|²/2s²)` (weighted residuals `r`).
    #[serde(default = "nan")]
    pub variance_scale: f64,
    /// Covariance of the estimates, natural units.
    pub covariance: Vec<Vec<f64>>,
    /// Covariance of the log estimates (absent in older files: derived from `covariance`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub log_covariance: Option<Vec<Vec<f64>>>,
    /// Posterior samples (Parquet, one row per draw, MODEL.md names and `delta_chi2`), relative
    /// to the fit file's folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub posterior: Option<String>,
    /// The recordings fitted.
    #[serde(default)]
    pub sources: Vec<String>,
    /// Combinations `p_i · p_j^a` the data determine where a pair is not separable.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub combinations: Vec<FitCombination>,
}

/// A determined combination `of[0] · of[1]^exponent`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitCombination {
    /// The two parameters.
    pub of: [String; 2],
    /// The exponent of the second.
    pub exponent: f64,
    /// The combination's value.
    pub value: f64,
    /// Its relative standard error (one sd of its log).
    pub relative_std_error: f64,
}

fn nan() -> f64 {
    f64::NAN
}

/// A fit file that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct FitFileError(pub String);

impl FitFile {
    /// The TOML text (with a comment line naming what it is first).
    pub fn to_toml(&self) -> String {
        let body = toml::to_string(self).expect("a fit file serializes");
        format!(
            "# pouch-id fit of {}\n# estimates (MODEL.md names, SI); [fit] holds their uncertainty\n{body}",
            self.fit.sources.join(", ")
        )
    }

    /// Parses and checks a fit file's text: every name a samplable MODEL.md parameter with an
    /// estimate, every list and matrix as long as `names`.
    pub fn from_toml(text: &str) -> Result<Self, FitFileError> {
        let f: FitFile = toml::from_str(text)
            .map_err(|e| FitFileError(crate::config::toml_error::at_key(text, &e)))?;
        let n = f.fit.names.len();
        for nm in &f.fit.names {
            if nm == "pouches" || !PlantParams::NAMES.contains(&nm.as_str()) {
                return Err(FitFileError(format!(
                    "[fit] names: `{nm}` is not a samplable MODEL.md parameter"
                )));
            }
            if !f.estimates.contains_key(nm) {
                return Err(FitFileError(format!("no estimate for `{nm}` at top level")));
            }
        }
        for (key, len) in [
            ("std_error", f.fit.std_error.len()),
            ("ci95_low", f.fit.ci95_low.len()),
            ("ci95_high", f.fit.ci95_high.len()),
            ("identifiable", f.fit.identifiable.len()),
            ("verdict", f.fit.verdict.len()),
        ] {
            if len != 0 && len != n {
                return Err(FitFileError(format!(
                    "[fit] {key} has {len} entries for {n} names"
                )));
            }
        }
        for (key, m) in [
            ("covariance", Some(&f.fit.covariance)),
            ("log_covariance", f.fit.log_covariance.as_ref()),
        ] {
            let Some(m) = m else { continue };
            if m.len() != n {
                return Err(FitFileError(format!(
                    "[fit] {key} has {} rows for {n} names",
                    m.len()
                )));
            }
            if let Some(i) = m.iter().position(|r| r.len() != n) {
                return Err(FitFileError(format!(
                    "[fit] {key} row {} must have {n} numbers",
                    i + 1
                )));
            }
        }
        Ok(f)
    }

    /// The estimates in `names` order.
    pub fn mean(&self) -> Vec<f64> {
        self.fit.names.iter().map(|n| self.estimates[n]).collect()
    }

    /// The covariance of the log estimates: `log_covariance`, or `covariance` divided by
    /// `p_i p_j` (the delta method backwards).
    pub fn log_covariance(&self) -> Vec<Vec<f64>> {
        if let Some(c) = &self.fit.log_covariance {
            return c.clone();
        }
        let mu = self.mean();
        self.fit
            .covariance
            .iter()
            .enumerate()
            .map(|(i, row)| {
                row.iter()
                    .enumerate()
                    .map(|(j, c)| c / (mu[i] * mu[j]))
                    .collect()
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> FitFile {
        FitFile {
            estimates: [("nu".to_string(), 4.2), ("damping".to_string(), 80.0)]
                .into_iter()
                .collect(),
            fit: FitSection {
                names: vec!["nu".into(), "damping".into()],
                std_error: vec![0.5, f64::INFINITY],
                ci95_low: vec![3.0, 1.0],
                ci95_high: vec![6.0, 5000.0],
                identifiable: vec![true, false],
                verdict: vec!["identifiable".into(), "not_identifiable".into()],
                reduced_chi2: 0.8,
                variance_scale: 1.0,
                covariance: vec![vec![0.25, f64::NAN], vec![f64::NAN, f64::NAN]],
                log_covariance: None,
                posterior: Some("fit.posterior.parquet".into()),
                sources: vec!["a.csv".into()],
                combinations: vec![FitCombination {
                    of: ["nu".into(), "damping".into()],
                    exponent: 2.0,
                    value: 8e-21,
                    relative_std_error: 6e-4,
                }],
            },
        }
    }

    /// Equal, NaN equal to NaN.
    fn same(a: &FitFile, b: &FitFile) -> bool {
        let fa = format!("{a:?}");
        let fb = format!("{b:?}");
        fa == fb
    }

    #[test]
    fn non_finite_values_round_trip() {
        let f = sample();
        let text = f.to_toml();
        assert!(text.contains("nan") && text.contains("inf"), "{text}");
        let back = FitFile::from_toml(&text).unwrap();
        assert!(same(&f, &back), "{text}\n{back:?}");
        assert!(back.fit.std_error[1].is_infinite());
        assert!(back.fit.covariance[1][1].is_nan());
    }

    #[test]
    fn whole_numbers_and_older_files_read() {
        let f = FitFile::from_toml(
            "nu = 4\ndamping = 80.0\n[fit]\nnames = [\"nu\", \"damping\"]\ncovariance = [[0.16, 0], [0, 64]]\n",
        )
        .unwrap();
        assert_eq!(f.mean(), vec![4.0, 80.0]);
        let lc = f.log_covariance();
        assert!((lc[0][0] - 0.01).abs() < 1e-15 && (lc[1][1] - 0.01).abs() < 1e-15);
    }

    #[test]
    fn bad_files_are_named() {
        for (text, what) in [
            (
                "nu = 4.0\n[fit]\nnames = [\"nu\", \"damping\"]\ncovariance = [[1, 0], [0, 1]]\n",
                "no estimate for `damping`",
            ),
            (
                "viscosity = 4.0\n[fit]\nnames = [\"viscosity\"]\ncovariance = [[1]]\n",
                "`viscosity`",
            ),
            (
                "nu = 4.0\n[fit]\nnames = [\"nu\"]\ncovariance = [[1, 0]]\n",
                "row 1",
            ),
            (
                "nu = 4.0\n[fit]\nnames = [\"nu\"]\ncovariance = [[1]]\nstd_error = [1, 2]\n",
                "std_error",
            ),
            ("nu = 4.0\n[fit]\nnames = [\"nu\"]\n", "covariance"),
            (
                "nu = 4.0\n[fit]\nnames = [\"nu\"]\ncovariance = [[\"x\"]]\n",
                "covariance",
            ),
        ] {
            let e = FitFile::from_toml(text).unwrap_err().to_string();
            assert!(e.contains(what), "{what}: {e}");
        }
    }
}
