//! `[uncertainty] from_fit`: the draws an identified fit allows.
//!
//! A fit file ([`pouch_sim::config::fit_file`]) that points at posterior samples (`pouch-id fit
//! --posterior N`) is resampled: each sample of the study picks one of them with its own
//! uniform, so sample `i` still depends only on `(seed, i)`, and its Δχ² goes into
//! `runs.parquet` ([`crate::sampling::uncertainty::DELTA_CHI2_COLUMN`]). Without samples, a draw is
//! `exp(ln μ + L z)` with `L Lᵀ` the log covariance and `z` standard normal: the fit's normal in
//! log space, where its ridges `ν · C²` are straight lines and every draw is positive.

use std::path::Path;

use serde::{Deserialize, Serialize};

use pouch_sim::config::fit_file::FitFile;

use crate::sampling::special::normal_quantile;
use crate::sampling::uncertainty::UncertaintyError;

/// What `from_fit` draws from: an identified fit's posterior samples, or else its normal in
/// log space.
#[derive(Debug, Clone, PartialEq)]
pub struct FitDraw {
    /// Parameter names.
    pub names: Vec<String>,
    /// Estimates.
    pub mean: Vec<f64>,
    /// Their logs.
    pub log_mean: Vec<f64>,
    /// Lower Cholesky factor of the log covariance (row-major, n × n).
    pub chol: Vec<f64>,
    /// Posterior samples, when the fit points at them.
    pub samples: Option<PosteriorSamples>,
    /// Where the fit and its samples came from.
    pub provenance: FitProvenance,
}

/// Posterior samples of a fit: one row per draw.
#[derive(Debug, Clone, PartialEq)]
pub struct PosteriorSamples {
    /// `rows[d]`: draw `d`'s values in the fit's name order.
    pub rows: Vec<Vec<f64>>,
    /// Each draw's Δχ² from the estimate.
    pub delta_chi2: Vec<f64>,
}

/// The fit file (and its samples) a study drew from, for the manifest.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FitProvenance {
    /// The fit file as the study names it, resolved against the study's folder.
    pub path: String,
    /// SHA-256 of the fit file.
    pub sha256: String,
    /// The posterior samples' file, when used.
    pub posterior: Option<String>,
    /// Its SHA-256.
    pub posterior_sha256: Option<String>,
}

impl FitDraw {
    /// Uniforms a draw takes: one to pick a posterior sample, else one per parameter.
    pub fn dimensions(&self) -> usize {
        if self.samples.is_some() {
            1
        } else {
            self.names.len()
        }
    }

    /// The draw for uniforms `u` ([`FitDraw::dimensions`] of them): a posterior sample picked
    /// by `u[0]`, with its Δχ² last, or `exp(ln μ + L z)` with `z` the normal quantiles of `u`.
    pub fn values(&self, u: &[f64]) -> Vec<f64> {
        match &self.samples {
            Some(s) => {
                let d = ((u[0] * s.rows.len() as f64) as usize).min(s.rows.len() - 1);
                let mut v = s.rows[d].clone();
                v.push(s.delta_chi2[d]);
                v
            }
            None => {
                let n = self.names.len();
                let z: Vec<f64> = u.iter().map(|&p| normal_quantile(p)).collect();
                (0..n)
                    .map(|r| {
                        (self.log_mean[r]
                            + (0..=r).map(|c| self.chol[r * n + c] * z[c]).sum::<f64>())
                        .exp()
                    })
                    .collect()
            }
        }
    }
}

/// Reads a fit file for `from_fit` ([`pouch_sim::config::fit_file::FitFile`]) and the posterior
/// samples it points at.
pub fn read_fit(path: &Path) -> Result<FitDraw, UncertaintyError> {
    let name = path.display().to_string();
    let err = |message: String| UncertaintyError {
        path: name.clone(),
        section: ".from_fit".into(),
        message,
    };
    let text =
        pouch_sim::output::files::read_text(path).map_err(|e| err(format!("cannot read: {e}")))?;
    let file = FitFile::from_toml(&text).map_err(|e| err(e.0))?;
    let names = file.fit.names.clone();
    let n = names.len();
    let mean = file.mean();
    if let Some((nm, v)) = names
        .iter()
        .zip(&mean)
        .find(|(_, v)| !(v.is_finite() && **v > 0.0))
    {
        return Err(err(format!(
            "the estimate of `{nm}` is {v}: from_fit draws positive parameters"
        )));
    }
    let log_cov: Vec<f64> = file.log_covariance().into_iter().flatten().collect();
    let chol = cholesky(&log_cov, n).ok_or_else(|| {
        err(
            "covariance is not symmetric positive definite (a singular fit: its Jacobian leaves \
             some combination free); re-fit fewer parameters"
                .into(),
        )
    })?;
    let mut provenance = FitProvenance {
        path: name.clone(),
        sha256: crate::study::run::sha256_hex(text.as_bytes()),
        posterior: None,
        posterior_sha256: None,
    };
    let samples = match &file.fit.posterior {
        None => None,
        Some(p) => {
            let ppath = path.parent().unwrap_or(Path::new(".")).join(p);
            let (samples, sha) = read_posterior(&ppath, &names).map_err(|m| UncertaintyError {
                path: ppath.display().to_string(),
                section: ".from_fit".into(),
                message: m,
            })?;
            provenance.posterior = Some(ppath.display().to_string());
            provenance.posterior_sha256 = Some(sha);
            Some(samples)
        }
    };
    Ok(FitDraw {
        names,
        log_mean: mean.iter().map(|v| v.ln()).collect(),
        mean,
        chol,
        samples,
        provenance,
    })
}

/// Posterior samples (Parquet: a column per name and `delta_chi2`) and the file's SHA-256.
fn read_posterior(path: &Path, names: &[String]) -> Result<(PosteriorSamples, String), String> {
    use polars::prelude::{ParquetReader, SerReader};
    let bytes =
        std::fs::read(path).map_err(|e| format!("cannot read the posterior samples: {e}"))?;
    let df = ParquetReader::new(std::io::Cursor::new(&bytes))
        .finish()
        .map_err(|e| format!("posterior samples: {e}"))?;
    let column = |c: &str| -> Result<Vec<f64>, String> {
        let s = df
            .column(c)
            .map_err(|_| format!("posterior samples have no column `{c}`"))?;
        let ca = s.f64().map_err(|e| format!("column `{c}`: {e}"))?;
        (0..ca.len())
            .map(|i| (i, ca.get(i)))
            .map(|(i, v)| match v {
                Some(v) if v.is_finite() => Ok(v),
                _ => Err(format!("column `{c}`, row {}: not a finite number", i + 1)),
            })
            .collect()
    };
    let cols: Vec<Vec<f64>> = names.iter().map(|n| column(n)).collect::<Result<_, _>>()?;
    let delta_chi2 = column("delta_chi2")?;
    if delta_chi2.is_empty() {
        return Err("posterior samples: no rows".into());
    }
    if let Some((nm, _)) = names
        .iter()
        .zip(&cols)
        .find(|(_, c)| c.iter().any(|v| *v <= 0.0))
    {
        return Err(format!("column `{nm}`: a sample is not positive"));
    }
    let rows = (0..delta_chi2.len())
        .map(|d| cols.iter().map(|c| c[d]).collect())
        .collect();
    Ok((
        PosteriorSamples { rows, delta_chi2 },
        crate::study::run::sha256_hex(&bytes),
    ))
}

/// Lower Cholesky factor of a symmetric positive-definite n × n matrix (row-major).
pub fn cholesky(a: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            if (a[i * n + j] - a[j * n + i]).abs()
                > 1e-9 * (a[i * n + j].abs() + a[j * n + i].abs())
            {
                return None;
            }
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            if i == j {
                if s.is_nan() || s <= 0.0 {
                    return None;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    Some(l)
}
