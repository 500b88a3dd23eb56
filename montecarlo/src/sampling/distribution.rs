//! Distributions of uncertain parameters, as study files write them, and their quantiles.
//!
//! ```toml
//! damping = { dist = "uniform", rel = 0.1 }             # nominal × U(0.9, 1.1)
//! mass = { dist = "uniform", low = 0.055, high = 0.065 } # absolute bounds
//! nu = { dist = "normal", rel_sd = 0.05 }               # N(nominal, (0.05 nominal)²); or sd =
//! kappa1 = { dist = "lognormal", sigma = 0.1 }          # nominal × exp(σ Z), median nominal
//! conductance1 = { dist = "truncated_normal", rel_sd = 0.2, low = 1e-11, high = 1e-10 }
//! ```
//! Every draw is `quantile(u)` of a uniform `u`, so random and Latin-hypercube plans share one
//! path; `mean`/`median` default to the nominal value.

use pouch_sim::config::tagged_table::{Numbers, TableError};
use serde::Deserialize;

use crate::sampling::special::{normal_cdf, normal_quantile};

/// `uniform`: `rel` (± relative to nominal) or `low` and `high`.
#[derive(Debug, Clone)]
pub struct UniformSpec {
    rel: Option<f64>,
    low: Option<f64>,
    high: Option<f64>,
}

/// `normal`: `sd` or `rel_sd`, optional `mean`.
#[derive(Debug, Clone)]
pub struct NormalSpec {
    mean: Option<f64>,
    sd: Option<f64>,
    rel_sd: Option<f64>,
}

/// `lognormal`: `sigma` of ln, optional `median`.
#[derive(Debug, Clone)]
pub struct LogNormalSpec {
    median: Option<f64>,
    sigma: f64,
}

/// `truncated_normal`: as `normal`, cut to `[low, high]` (each optional).
#[derive(Debug, Clone)]
pub struct TruncatedNormalSpec {
    mean: Option<f64>,
    sd: Option<f64>,
    rel_sd: Option<f64>,
    low: Option<f64>,
    high: Option<f64>,
}

/// A distribution as written in `[uncertainty]`: `dist` and that distribution's fields.
///
/// Read by [`pouch_sim::config::tagged_table`], so that errors name their keys.
#[derive(Debug, Clone)]
pub enum DistSpec {
    /// Uniform.
    Uniform(UniformSpec),
    /// Normal.
    Normal(NormalSpec),
    /// Log-normal.
    Lognormal(LogNormalSpec),
    /// Truncated normal.
    TruncatedNormal(TruncatedNormalSpec),
}

/// The `dist = "…"` names.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "snake_case")]
enum DistKind {
    Uniform,
    Normal,
    Lognormal,
    TruncatedNormal,
}

impl<'de> Deserialize<'de> for DistSpec {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        pouch_sim::config::tagged_table::deserialize_tagged(
            deserializer,
            "dist",
            "a distribution table: `dist` and its fields",
            DistSpec::from_table,
        )
    }
}

impl DistSpec {
    /// The distribution `kind` with `fields` (read key by key, [`pouch_sim::config::tagged_table`]).
    fn from_table(kind: DistKind, fields: Numbers) -> Result<Self, TableError> {
        let allowed: &'static [&'static str] = match kind {
            DistKind::Uniform => &["rel", "low", "high"],
            DistKind::Normal => &["mean", "sd", "rel_sd"],
            DistKind::Lognormal => &["median", "sigma"],
            DistKind::TruncatedNormal => &["mean", "sd", "rel_sd", "low", "high"],
        };
        if let Some((key, _)) = fields.iter().find(|(k, _)| !allowed.contains(&k.as_str())) {
            return Err(TableError::UnknownField(key.clone(), allowed));
        }
        let get = |name: &str| fields.iter().find(|(k, _)| k == name).map(|&(_, v)| v);
        Ok(match kind {
            DistKind::Uniform => DistSpec::Uniform(UniformSpec {
                rel: get("rel"),
                low: get("low"),
                high: get("high"),
            }),
            DistKind::Normal => DistSpec::Normal(NormalSpec {
                mean: get("mean"),
                sd: get("sd"),
                rel_sd: get("rel_sd"),
            }),
            DistKind::Lognormal => DistSpec::Lognormal(LogNormalSpec {
                median: get("median"),
                sigma: get("sigma").ok_or(TableError::MissingField("sigma"))?,
            }),
            DistKind::TruncatedNormal => DistSpec::TruncatedNormal(TruncatedNormalSpec {
                mean: get("mean"),
                sd: get("sd"),
                rel_sd: get("rel_sd"),
                low: get("low"),
                high: get("high"),
            }),
        })
    }
}

/// A resolved distribution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Dist {
    /// U(low, high).
    Uniform {
        /// Lower bound.
        low: f64,
        /// Upper bound.
        high: f64,
    },
    /// N(mean, sd²).
    Normal {
        /// Mean.
        mean: f64,
        /// Standard deviation.
        sd: f64,
    },
    /// exp(N(ln median, sigma²)).
    LogNormal {
        /// Median.
        median: f64,
        /// σ of ln.
        sigma: f64,
    },
    /// N(mean, sd²) restricted to [low, high].
    TruncatedNormal {
        /// Mean.
        mean: f64,
        /// Standard deviation.
        sd: f64,
        /// Lower bound (may be −∞).
        low: f64,
        /// Upper bound (may be +∞).
        high: f64,
    },
}

fn spread(sd: Option<f64>, rel_sd: Option<f64>, mean: f64) -> Result<f64, String> {
    match (sd, rel_sd) {
        (Some(_), Some(_)) => Err("give `sd` or `rel_sd`, not both".into()),
        (Some(s), None) => Ok(s),
        (None, Some(r)) => Ok(r * mean.abs()),
        (None, None) => Err("needs `sd` or `rel_sd`".into()),
    }
}

fn check_spread(name: &str, v: f64) -> Result<f64, String> {
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("`{name}` must be a finite number >= 0, got {v}"))
    }
}

impl DistSpec {
    /// The distribution around `nominal`, or what is wrong with the spec.
    pub fn resolve(&self, nominal: f64) -> Result<Dist, String> {
        match self {
            DistSpec::Uniform(u) => match (u.rel, u.low, u.high) {
                (Some(r), None, None) => {
                    let r = check_spread("rel", r)?;
                    let (a, b) = (nominal * (1.0 - r), nominal * (1.0 + r));
                    Ok(Dist::Uniform {
                        low: a.min(b),
                        high: a.max(b),
                    })
                }
                (None, Some(low), Some(high))
                    if low <= high && low.is_finite() && high.is_finite() =>
                {
                    Ok(Dist::Uniform { low, high })
                }
                (None, Some(low), Some(high)) => {
                    Err(format!("`low` ({low}) must not exceed `high` ({high})"))
                }
                _ => Err("uniform needs `rel`, or `low` and `high`".into()),
            },
            DistSpec::Normal(n) => {
                let mean = n.mean.unwrap_or(nominal);
                let sd = check_spread("sd", spread(n.sd, n.rel_sd, mean)?)?;
                Ok(Dist::Normal { mean, sd })
            }
            DistSpec::Lognormal(l) => {
                let median = l.median.unwrap_or(nominal);
                if median.is_nan() || median <= 0.0 {
                    return Err(format!("a log-normal needs a median > 0, got {median}"));
                }
                Ok(Dist::LogNormal {
                    median,
                    sigma: check_spread("sigma", l.sigma)?,
                })
            }
            DistSpec::TruncatedNormal(t) => {
                let mean = t.mean.unwrap_or(nominal);
                let sd = check_spread("sd", spread(t.sd, t.rel_sd, mean)?)?;
                let low = t.low.unwrap_or(f64::NEG_INFINITY);
                let high = t.high.unwrap_or(f64::INFINITY);
                if low.is_nan() || high.is_nan() || low >= high {
                    return Err(format!("`low` ({low}) must be below `high` ({high})"));
                }
                if sd > 0.0 {
                    let (a, b) = (
                        normal_cdf((low - mean) / sd),
                        normal_cdf((high - mean) / sd),
                    );
                    if b - a < 1e-12 {
                        return Err("[low, high] holds no probability of this normal".into());
                    }
                } else if !(low..=high).contains(&mean) {
                    return Err("sd = 0 with the mean outside [low, high]".into());
                }
                Ok(Dist::TruncatedNormal {
                    mean,
                    sd,
                    low,
                    high,
                })
            }
        }
    }
}

impl Dist {
    /// The value at probability `u` ∈ (0, 1).
    pub fn quantile(&self, u: f64) -> f64 {
        match *self {
            Dist::Uniform { low, high } => low + u * (high - low),
            Dist::Normal { mean, sd } => mean + sd * normal_quantile(u),
            Dist::LogNormal { median, sigma } => median * (sigma * normal_quantile(u)).exp(),
            Dist::TruncatedNormal {
                mean,
                sd,
                low,
                high,
            } => {
                if sd == 0.0 {
                    return mean;
                }
                let a = normal_cdf((low - mean) / sd);
                let b = normal_cdf((high - mean) / sd);
                (mean + sd * normal_quantile(a + u * (b - a))).clamp(low, high)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> DistSpec {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn specs_resolve_around_the_nominal_value() {
        let Dist::Uniform { low, high } = spec("dist = \"uniform\"\nrel = 0.1")
            .resolve(100.0)
            .unwrap()
        else {
            panic!("not uniform")
        };
        assert!((low - 90.0).abs() < 1e-12 && (high - 110.0).abs() < 1e-12);
        assert_eq!(
            spec("dist = \"normal\"\nrel_sd = 0.05")
                .resolve(2.0)
                .unwrap(),
            Dist::Normal { mean: 2.0, sd: 0.1 }
        );
        let d = spec("dist = \"lognormal\"\nsigma = 0.2")
            .resolve(3.0)
            .unwrap();
        assert!((d.quantile(0.5) - 3.0).abs() < 1e-12, "median is nominal");
        let t = spec("dist = \"truncated_normal\"\nsd = 1.0\nlow = 0.0")
            .resolve(0.0)
            .unwrap();
        assert!(t.quantile(1e-9) >= 0.0);
        // Half-normal median: Φ⁻¹(0.75).
        assert!((t.quantile(0.5) - 0.674_489_750_196_081_7).abs() < 1e-9);
    }

    #[test]
    fn bad_specs_are_refused() {
        assert!(toml::from_str::<DistSpec>("dist = \"cauchy\"\nscale = 1.0").is_err());
        // A wrong type names its key.
        let err = toml::from_str::<DistSpec>("dist = \"lognormal\"\nsigma = \"wide\"").unwrap_err();
        assert!(err.to_string().contains("sigma"), "{err}");
        let err = toml::from_str::<DistSpec>("dist = \"lognormal\"\nmedian = 1.0").unwrap_err();
        assert!(err.to_string().contains("missing field `sigma`"), "{err}");
        assert!(toml::from_str::<DistSpec>("dist = \"normal\"\nsdd = 1.0").is_err());
        assert!(spec("dist = \"uniform\"\nrel = -0.1").resolve(1.0).is_err());
        assert!(spec("dist = \"normal\"\nsd = -1.0").resolve(1.0).is_err());
        assert!(spec("dist = \"normal\"").resolve(1.0).is_err());
        assert!(
            spec("dist = \"uniform\"\nlow = 2.0\nhigh = 1.0")
                .resolve(1.0)
                .is_err()
        );
        assert!(
            spec("dist = \"lognormal\"\nsigma = 0.1")
                .resolve(-1.0)
                .is_err()
        );
    }
}
