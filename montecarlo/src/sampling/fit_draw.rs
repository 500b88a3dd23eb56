//! `[uncertainty] from_fit`: the draws an identified fit allows.
//!
//! A fit file ([`pouch_sim::config::fit_file`]) that points at posterior samples (`pouch-id fit
//! --posterior N`) is resampled: each sample of the study picks one of them with its own
//! uniform, so sample `i` still depends only on `(seed, i)`, and its Δχ² goes into
//! `runs.parquet` ([`crate::sampling::uncertainty::DELTA_CHI2_COLUMN`]). Without samples, a draw is
//! `exp(ln μ + L z)` with `L Lᵀ` the log covariance and `z` standard normal: the fit's normal in
//! log space, where its ridges `ν · C²` are straight lines and every draw is positive. `L` is
//! nalgebra's Cholesky factor.

use std::path::Path;

use nalgebra::{DMatrix, DVector};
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
    /// Lower Cholesky factor `L` of the log covariance (n × n).
    pub chol: DMatrix<f64>,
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
                let z = DVector::from_iterator(u.len(), u.iter().map(|&p| normal_quantile(p)));
                let lz = &self.chol * z;
                self.log_mean
                    .iter()
                    .zip(lz.iter())
                    .map(|(m, d)| (m + d).exp())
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
    let chol = cholesky(&file.log_covariance()).ok_or_else(|| {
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
    use pouch_parquet::prelude::{ParquetReader, SerReader};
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

/// Lower Cholesky factor `L` (`L Lᵀ = A`) of a symmetric positive-definite matrix given by its
/// rows: nalgebra's [`nalgebra::Cholesky`], after a check that `A` is square and symmetric
/// (nalgebra reads only the lower triangle). `None` when it is not, or not positive definite.
pub fn cholesky(rows: &[Vec<f64>]) -> Option<DMatrix<f64>> {
    let n = rows.len();
    if rows.iter().any(|r| r.len() != n) {
        return None;
    }
    let a = DMatrix::from_fn(n, n, |i, j| rows[i][j]);
    let symmetric = (0..n).all(|i| {
        (0..i).all(|j| (a[(i, j)] - a[(j, i)]).abs() <= 1e-9 * (a[(i, j)].abs() + a[(j, i)].abs()))
    });
    if !symmetric {
        return None;
    }
    nalgebra::Cholesky::new(a).map(|c| c.l())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_reproduces_the_matrix() {
        let rows = vec![
            vec![4.0, 2.0, 0.6],
            vec![2.0, 5.0, 1.0],
            vec![0.6, 1.0, 3.0],
        ];
        let l = cholesky(&rows).unwrap();
        for i in 0..3 {
            for j in (i + 1)..3 {
                assert_eq!(l[(i, j)], 0.0, "lower triangular");
            }
        }
        let back = &l * l.transpose();
        for i in 0..3 {
            for j in 0..3 {
                assert!((back[(i, j)] - rows[i][j]).abs() < 1e-12, "({i}, {j})");
            }
        }
        assert!(
            cholesky(&[vec![1.0, 2.0], vec![2.0, 1.0]]).is_none(),
            "indefinite"
        );
        assert!(
            cholesky(&[vec![1.0, 0.5], vec![0.4, 1.0]]).is_none(),
            "not symmetric"
        );
        assert!(
            cholesky(&[vec![1.0, f64::NAN], vec![f64::NAN, 1.0]]).is_none(),
            "NaN"
        );
        assert!(cholesky(&[vec![1.0, 0.0]]).is_none(), "not square");
    }

    /// A fit whose covariance is not positive definite (correlation 1.2) is refused, naming
    /// the fit file and what to do.
    #[test]
    fn an_indefinite_fit_names_its_file() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("singular_fit.toml");
        std::fs::write(
            &f,
            "nu = 4.2\ndamping = 80.0\n[fit]\nnames = [\"nu\", \"damping\"]\n\
             covariance = [[0.01, 0.12], [0.12, 1.0]]\n",
        )
        .unwrap();
        let msg = read_fit(&f).unwrap_err().to_string();
        assert!(
            msg.contains("singular_fit.toml") && msg.contains("not symmetric positive definite"),
            "{msg}"
        );
    }
}
