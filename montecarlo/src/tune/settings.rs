//! `[tune]`: which gains `pouch-mc tune` searches, over which ranges, for which objective.
//!
//! ```toml
//! [tune]
//! objective = "p95"          # RMSE quantile over the samples: "p<q>" (0 < q < 100) or "mean"
//! min_fraction_ok = 0.95     # chance constraint: the Clopper–Pearson lower bound of the
//! confidence = 0.95          #   fraction ok (two-sided interval at `confidence`) ≥ this
//! budget = 80                # candidates simulated per controller (--budget overrides)
//! starts = 6                 # Latin-hypercube starts of the bounds (besides the study's gains)
//! validation_factor = 4      # fresh samples for validation: this × N (at least 4)
//! prune_rho = 1.5            # optional: skip candidates whose linearised loop has ρ above this
//! [tune.simplified]          # a controller by kind, or by 1-based position
//! k1 = [20, 2000]            # a range: searched on a log scale
//! alpha = [1, 400]
//! beta = 300                 # a number: fixed at that value
//! [tune.pid]
//! kp = [0.02, 0.5]
//! p_mid = { low = 100, high = 200, scale = "linear" }
//! ```
//! Every error names the file, the table (`[tune]` or `[tune.<controller>]`) and the key.

use pouch_sim::StudyError;
use pouch_sim::controller::ControllerSpec;
use pouch_sim::study::Study;

/// What the search minimises over the samples' RMSE (diverged runs count as +∞).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Objective {
    /// The `p`-quantile (type 7), `0 < p < 1`.
    Quantile(f64),
    /// The mean.
    Mean,
}

impl Objective {
    /// The name as written in `[tune] objective` (`p95`, `mean`).
    pub fn name(&self) -> String {
        match self {
            Objective::Quantile(p) => format!("p{}", 100.0 * p),
            Objective::Mean => "mean".into(),
        }
    }

    fn parse(text: &str) -> Option<Self> {
        if text == "mean" {
            return Some(Objective::Mean);
        }
        let q: f64 = text.strip_prefix('p')?.parse().ok()?;
        (q > 0.0 && q < 100.0).then_some(Objective::Quantile(q / 100.0))
    }
}

/// One searched gain and its range.
#[derive(Debug, Clone, PartialEq)]
pub struct GainRange {
    /// The gain's name in files.
    pub name: String,
    /// Lower bound.
    pub low: f64,
    /// Upper bound.
    pub high: f64,
    /// Searched on a log scale (the default), else linear.
    pub log: bool,
}

impl GainRange {
    /// The gain at `u ∈ [0, 1]` of the range (geometric on a log scale).
    pub fn at(&self, u: f64) -> f64 {
        let u = u.clamp(0.0, 1.0);
        if self.log {
            (self.low.ln() + u * (self.high / self.low).ln()).exp()
        } else {
            self.low + u * (self.high - self.low)
        }
    }

    /// Where `value` lies in the range, in `[0, 1]` (clamped).
    pub fn position(&self, value: f64) -> f64 {
        let u = if self.log {
            (value / self.low).ln() / (self.high / self.low).ln()
        } else {
            (value - self.low) / (self.high - self.low)
        };
        if u.is_finite() {
            u.clamp(0.0, 1.0)
        } else {
            0.0
        }
    }
}

/// What is tuned of one controller.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerTune {
    /// Controller index (study order).
    pub controller: usize,
    /// The searched gains.
    pub ranges: Vec<GainRange>,
    /// Gains held at a value other than the study's.
    pub fixed: Vec<(String, f64)>,
}

impl ControllerTune {
    /// The study's controller with the fixed gains and the searched ones at `values` (in
    /// [`Self::ranges`] order).
    pub fn spec(&self, study: &Study, values: &[f64]) -> ControllerSpec {
        let mut spec = study.controllers[self.controller];
        for (name, v) in &self.fixed {
            spec.set_gain(name, *v).expect("checked when read");
        }
        for (r, v) in self.ranges.iter().zip(values) {
            spec.set_gain(&r.name, *v).expect("checked when read");
        }
        spec
    }

    /// The study's own value of each searched gain (the baseline), in range order.
    pub fn baseline(&self, study: &Study) -> Vec<f64> {
        let gains = study.controllers[self.controller].gains();
        self.ranges
            .iter()
            .map(|r| {
                gains
                    .iter()
                    .find(|(n, _)| *n == r.name)
                    .map(|(_, v)| *v)
                    .expect("a gain of the law")
            })
            .collect()
    }
}

/// The validated `[tune]` table.
#[derive(Debug, Clone, PartialEq)]
pub struct TuneSettings {
    /// What is minimised.
    pub objective: Objective,
    /// The chance constraint's least lower bound of the fraction ok (0: none).
    pub min_fraction_ok: f64,
    /// Confidence of the Clopper–Pearson interval.
    pub confidence: f64,
    /// Candidates simulated per controller.
    pub budget: usize,
    /// Latin-hypercube starts.
    pub starts: usize,
    /// Validation samples per search sample.
    pub validation_factor: u64,
    /// Prune candidates whose predicted spectral radius exceeds this.
    pub prune_rho: Option<f64>,
    /// The controllers to tune, in study order.
    pub controllers: Vec<ControllerTune>,
}

/// Defaults of the top-level keys.
pub const DEFAULT_BUDGET: usize = 80;
/// Latin-hypercube starts by default.
pub const DEFAULT_STARTS: usize = 6;
/// The least validation factor the issue allows (fresh samples ≥ 4N).
pub const MIN_VALIDATION_FACTOR: u64 = 4;
/// The most candidates one controller may take (each is N simulations).
pub const MAX_BUDGET: usize = 100_000;

const TOP_KEYS: [&str; 7] = [
    "objective",
    "min_fraction_ok",
    "confidence",
    "budget",
    "starts",
    "validation_factor",
    "prune_rho",
];

fn invalid(study: &Study, table: &str, message: String) -> StudyError {
    StudyError::Invalid {
        path: study.path.clone(),
        section: table.into(),
        message,
    }
}

fn number(v: &toml::Value) -> Option<f64> {
    v.as_float().or_else(|| v.as_integer().map(|i| i as f64))
}

impl TuneSettings {
    /// The `[tune]` of `study`, or an error naming file, table and key (also when there is no
    /// `[tune]`, or it names no gain to search).
    pub fn from_study(study: &Study) -> Result<Self, StudyError> {
        let Some(table) = &study.tune else {
            return Err(invalid(
                study,
                "tune",
                "the study has no [tune] table; add e.g. [tune.simplified] with k1 = [20, 2000]"
                    .into(),
            ));
        };
        let mut s = TuneSettings {
            objective: Objective::Quantile(0.95),
            min_fraction_ok: 0.95,
            confidence: 0.95,
            budget: DEFAULT_BUDGET,
            starts: DEFAULT_STARTS,
            validation_factor: MIN_VALIDATION_FACTOR,
            prune_rho: None,
            controllers: Vec::new(),
        };
        for (key, value) in table {
            if let Some(sub) = value.as_table() {
                s.read_controller(study, key, sub)?;
            } else {
                s.read_top_key(study, key, value)?;
            }
        }
        if s.controllers.is_empty() {
            return Err(invalid(
                study,
                "tune",
                "names no controller gains to tune; add e.g. [tune.simplified] with k1 = [20, 2000]"
                    .into(),
            ));
        }
        s.controllers.sort_by_key(|c| c.controller);
        Ok(s)
    }

    /// Reads a top-level key of `[tune]` (`objective`, `min_fraction_ok`, `confidence`,
    /// `budget`, `starts`, `validation_factor`, `prune_rho`), refusing a bad value or another
    /// key by name.
    fn read_top_key(
        &mut self,
        study: &Study,
        key: &str,
        value: &toml::Value,
    ) -> Result<(), StudyError> {
        let top = |key: &str, m: String| invalid(study, "tune", format!("`{key}` {m}"));
        let s = self;
        let num = || number(value).filter(|v| v.is_finite());
        let count = |lo: i64, hi: i64| {
            value
                .as_integer()
                .filter(|v| (lo..=hi).contains(v))
                .ok_or_else(|| {
                    top(
                        key,
                        format!("must be a whole number in [{lo}, {hi}], got {value}"),
                    )
                })
        };
        match key {
            "objective" => {
                s.objective = value.as_str().and_then(Objective::parse).ok_or_else(|| {
                    top(
                        key,
                        format!(
                            "must be \"p<q>\" (an RMSE quantile, 0 < q < 100, e.g. \"p95\") or \"mean\", got {value}"
                        ),
                    )
                })?
            }
            "min_fraction_ok" => {
                s.min_fraction_ok = num().filter(|v| (0.0..1.0).contains(v)).ok_or_else(|| {
                    top(key, format!("must be a number in [0, 1), got {value}"))
                })?
            }
            "confidence" => {
                s.confidence = num().filter(|v| *v > 0.0 && *v < 1.0).ok_or_else(|| {
                    top(key, format!("must be a number in (0, 1), got {value}"))
                })?
            }
            "budget" => s.budget = count(1, MAX_BUDGET as i64)? as usize,
            "starts" => s.starts = count(0, 1000)? as usize,
            "validation_factor" => {
                s.validation_factor = count(MIN_VALIDATION_FACTOR as i64, 1000)? as u64
            }
            "prune_rho" => {
                s.prune_rho = Some(num().filter(|v| *v >= 1.0).ok_or_else(|| {
                    top(
                        key,
                        format!("must be a number ≥ 1 (a spectral radius), got {value}"),
                    )
                })?)
            }
            _ => {
                return Err(top(
                    key,
                    format!(
                        "is not a [tune] key ({}) nor a [tune.<controller>] table of gains",
                        TOP_KEYS.join(", ")
                    ),
                ));
            }
        }
        Ok(())
    }

    fn read_controller(
        &mut self,
        study: &Study,
        name: &str,
        sub: &toml::Table,
    ) -> Result<(), StudyError> {
        let table = format!("tune.{name}");
        let hits = study.controllers_named(name);
        let controller = match hits.as_slice() {
            [c] => *c,
            [] => {
                return Err(invalid(
                    study,
                    &table,
                    format!(
                        "the study has no controller `{name}` (name one by kind or 1-based position)"
                    ),
                ));
            }
            _ => {
                return Err(invalid(
                    study,
                    &table,
                    format!(
                        "{} controllers have kind = \"{name}\"; name one by its 1-based position",
                        hits.len()
                    ),
                ));
            }
        };
        if self.controllers.iter().any(|c| c.controller == controller) {
            return Err(invalid(
                study,
                &table,
                format!("controller {} is tuned by two tables", controller + 1),
            ));
        }
        let bad = |key: &str, m: String| invalid(study, &table, format!("`{key}` {m}"));
        let mut ct = ControllerTune {
            controller,
            ranges: Vec::new(),
            fixed: Vec::new(),
        };
        let law = study.controllers[controller];
        for (key, value) in sub {
            if !law.has_gain(key) {
                let mut spec = law;
                let why = spec.set_gain(key, 0.0).unwrap_err();
                return Err(invalid(study, &table, why));
            }
            if let Some(v) = number(value) {
                check_gain(study, law, key, v).map_err(|m| bad(key, m))?;
                ct.fixed.push((key.clone(), v));
                continue;
            }
            let range = parse_range(key, value).map_err(|m| bad(key, m))?;
            for v in [range.low, range.high] {
                check_gain(study, law, key, v).map_err(|m| bad(key, format!("(bound {v}) {m}")))?;
            }
            ct.ranges.push(range);
        }
        // In the law's order of gains (the table's order is alphabetical).
        let order = |name: &str| law.gains().iter().position(|(n, _)| *n == name);
        ct.ranges.sort_by_key(|r| order(&r.name));
        ct.fixed.sort_by_key(|f| order(&f.0));
        if ct.ranges.is_empty() {
            return Err(invalid(
                study,
                &table,
                format!(
                    "has no gains to tune (only fixed values); give one a range, e.g. {} = [low, high]",
                    law.gains()[0].0
                ),
            ));
        }
        self.controllers.push(ct);
        Ok(())
    }
}

/// `[low, high]` (log scale) or `{ low, high, scale = "log" | "linear" }`.
fn parse_range(key: &str, value: &toml::Value) -> Result<GainRange, String> {
    let shape = format!(
        "must be a number (fixed), [low, high] (searched on a log scale) or {{ low = …, high = …, scale = \"linear\" }}, got {value}"
    );
    let (low, high, log) = if let Some(arr) = value.as_array() {
        match arr.as_slice() {
            [a, b] => (number(a), number(b), true),
            _ => return Err(shape),
        }
    } else if let Some(t) = value.as_table() {
        let mut log = true;
        for (k, v) in t {
            match (k.as_str(), v.as_str()) {
                ("low" | "high", _) => {}
                ("scale", Some("log")) => log = true,
                ("scale", Some("linear")) => log = false,
                ("scale", _) => {
                    return Err(format!("`scale` must be \"log\" or \"linear\", got {v}"));
                }
                _ => return Err(format!("has an unknown key `{k}` (low, high, scale)")),
            }
        }
        (
            t.get("low").and_then(number),
            t.get("high").and_then(number),
            log,
        )
    } else {
        return Err(shape);
    };
    let (Some(low), Some(high)) = (low, high) else {
        return Err(shape);
    };
    if !(low.is_finite() && high.is_finite()) {
        return Err(format!("bounds must be finite, got [{low}, {high}]"));
    }
    if low >= high {
        return Err(format!(
            "bounds reversed or empty: low = {low} must be below high = {high}"
        ));
    }
    if log && low <= 0.0 {
        return Err(format!(
            "bounds must be > 0 on a log scale, got [{low}, {high}] (use {{ low = {low}, high = {high}, scale = \"linear\" }})"
        ));
    }
    Ok(GainRange {
        name: key.to_string(),
        low,
        high,
        log,
    })
}

/// Whether `value` is admissible for gain `key` of `law` in this study.
fn check_gain(study: &Study, law: ControllerSpec, key: &str, value: f64) -> Result<(), String> {
    let mut spec = law;
    spec.set_gain(key, value)?;
    spec.validate().map_err(|(_, m)| m)?;
    if key == "p_mid" && !(study.run.p_min..=study.run.p_max).contains(&value) {
        return Err(format!(
            "= {value} mbar is outside the set-point limits [{}, {}] mbar",
            study.run.p_min, study.run.p_max
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = "[run]\ntime = \"digital\"\n[[controller]]\nkind = \"simplified\"\n[[controller]]\nkind = \"pid\"\n";

    fn study(extra: &str) -> Study {
        Study::from_str(&format!("{BASE}{extra}"), "s.toml").unwrap()
    }

    #[test]
    fn ranges_fixed_gains_and_defaults() {
        let s = study(
            "[tune]\nobjective = \"p90\"\n[tune.simplified]\nk1 = [20, 2000]\nalpha = [1, 400]\nbeta = 250\n[tune.2]\np_mid = { low = 100, high = 200, scale = \"linear\" }\n",
        );
        let t = TuneSettings::from_study(&s).unwrap();
        assert_eq!(t.objective, Objective::Quantile(0.9));
        assert_eq!((t.min_fraction_ok, t.confidence), (0.95, 0.95));
        assert_eq!(t.controllers.len(), 2);
        let c = &t.controllers[0];
        assert_eq!(c.controller, 0);
        assert_eq!(c.ranges[0].name, "k1");
        assert!(c.ranges[0].log);
        assert_eq!(c.fixed, vec![("beta".to_string(), 250.0)]);
        // The geometric middle of [20, 2000] is 200; positions invert `at`.
        assert!((c.ranges[0].at(0.5) - 200.0).abs() < 1e-9);
        assert!((c.ranges[0].position(200.0) - 0.5).abs() < 1e-12);
        let p = &t.controllers[1].ranges[0];
        assert!(!p.log);
        assert_eq!(p.at(0.25), 125.0);
        let spec = c.spec(&s, &[300.0, 20.0]);
        assert_eq!(
            spec.gains(),
            vec![("k1", 300.0), ("alpha", 20.0), ("beta", 250.0)]
        );
        assert_eq!(c.baseline(&s), vec![180.0, 10.0]);
    }

    #[test]
    fn bad_tables_name_file_table_and_key() {
        for (extra, table, key) in [
            (
                "[tune.simplified]\nkp = [1, 2]\n",
                "[tune.simplified]",
                "kp",
            ),
            (
                "[tune.simplified]\nk1 = [2000, 20]\n",
                "[tune.simplified]",
                "reversed",
            ),
            (
                "[tune.simplified]\nk1 = [0, 20]\n",
                "[tune.simplified]",
                "k1",
            ),
            (
                "[tune.simplified]\nk1 = [-5, 20]\n",
                "[tune.simplified]",
                "log scale",
            ),
            (
                "[tune.simplified]\nbeta = 300\n",
                "[tune.simplified]",
                "no gains to tune",
            ),
            ("[tune]\nbudget = 10\n", "[tune]", "no controller gains"),
            (
                "[tune]\nbudjet = 10\n[tune.pid]\nkp = [0.1, 1]\n",
                "[tune]",
                "budjet",
            ),
            (
                "[tune]\nbudget = 0\n[tune.pid]\nkp = [0.1, 1]\n",
                "[tune]",
                "budget",
            ),
            (
                "[tune]\nobjective = \"p100\"\n[tune.pid]\nkp = [0.1, 1]\n",
                "[tune]",
                "objective",
            ),
            (
                "[tune]\nvalidation_factor = 2\n[tune.pid]\nkp = [0.1, 1]\n",
                "[tune]",
                "validation_factor",
            ),
            ("[tune.nested]\nk1 = [1, 2]\n", "[tune.nested]", "nested"),
            (
                "[tune.pid]\np_mid = { low = 10, high = 200, scale = \"linear\" }\n",
                "[tune.pid]",
                "p_mid",
            ),
            ("[tune.pid]\nkd = [0.001]\n", "[tune.pid]", "kd"),
            (
                "[tune.pid]\nkd = { low = 0.001, high = 1, scal = \"log\" }\n",
                "[tune.pid]",
                "scal",
            ),
            ("", "[tune]", "no [tune]"),
        ] {
            let err = TuneSettings::from_study(&study(extra))
                .unwrap_err()
                .to_string();
            assert!(err.starts_with(&format!("s.toml: {table}")), "{err}");
            assert!(err.contains(key), "{key} not in {err}");
        }
    }
}
