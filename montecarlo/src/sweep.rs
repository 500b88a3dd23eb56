//! `[sweep]`: the grid of a gain-limit map.
//!
//! ```toml
//! [sweep]
//! ts = [0.001, 0.002, 0.005, 0.01, 0.02]  # [digital] knobs: crossed with every controller
//! alpha = [2.5, 5, 10, 20, 40]            # a gain here: every controller that has it
//! prediction_spacing = 1.0                # s between linearisation points (default 1)
//! [sweep.pid]                             # a controller by kind, or by 1-based position
//! kd = [0.005, 0.01, 0.02, 0.04]
//! ```
//! Each controller's cells are the Cartesian product of its axes, in the order: its own table's
//! axes, the top-level gains it has, then the digital knobs. Every cell runs the same N samples
//! of `[uncertainty]` (common random numbers across cells and controllers).

use pouch_sim::StudyError;
use pouch_sim::closed_loop::{Scenario, TimeMode};
use pouch_sim::digital::KNOBS;
use pouch_sim::study::{Study, TimeKind};

/// The most cells a `[sweep]` may have over all its controllers (each runs every sample).
pub const MAX_CELLS: usize = 10_000;

/// One swept knob and its grid values.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// The name as in the study file (`k1`, `alpha`, `ts`, …).
    pub name: String,
    /// Grid values, as written.
    pub values: Vec<f64>,
    /// Whether it is a controller gain (otherwise a `[digital]` knob).
    pub gain: bool,
}

/// The parsed `[sweep]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep {
    /// Per controller (study order), its axes.
    pub axes: Vec<Vec<Axis>>,
    /// Every knob swept for some controller, in first-seen order (the map's columns).
    pub knobs: Vec<String>,
    /// Seconds between the operating points of the stability prediction.
    pub prediction_spacing: f64,
}

/// One cell of one controller's grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// Controller index (study order).
    pub controller: usize,
    /// The cell's value of each of the controller's axes, in axis order.
    pub values: Vec<f64>,
}

fn invalid(study: &Study, message: String) -> StudyError {
    StudyError::Invalid {
        path: study.path.clone(),
        section: "sweep".into(),
        message,
    }
}

fn grid(study: &Study, key: &str, v: &toml::Value) -> Result<Vec<f64>, StudyError> {
    let arr = v.as_array().ok_or_else(|| {
        invalid(
            study,
            format!("`{key}` must be an array of numbers, e.g. {key} = [1.0, 2.0]"),
        )
    })?;
    if arr.is_empty() {
        return Err(invalid(study, format!("`{key}` has no values")));
    }
    let mut out = Vec::with_capacity(arr.len());
    for x in arr {
        let f = x
            .as_float()
            .or_else(|| x.as_integer().map(|i| i as f64))
            .ok_or_else(|| invalid(study, format!("`{key}`: `{x}` is not a number")))?;
        if !f.is_finite() {
            return Err(invalid(study, format!("`{key}`: {f} is not finite")));
        }
        if out.contains(&f) {
            return Err(invalid(study, format!("`{key}`: {f} appears twice")));
        }
        out.push(f);
    }
    Ok(out)
}

/// The axes of a `[sweep]` table as its entries are read: each controller's own (from
/// `[sweep.<controller>]`), the top-level gains (for every controller that has them), the
/// `[digital]` knobs (for all), and the prediction's spacing.
struct TableAxes {
    own: Vec<Vec<Axis>>,
    shared_gains: Vec<Axis>,
    digital: Vec<Axis>,
    spacing: f64,
}

impl TableAxes {
    fn new(controllers: usize) -> Self {
        Self {
            own: vec![Vec::new(); controllers],
            shared_gains: Vec::new(),
            digital: Vec::new(),
            spacing: 1.0,
        }
    }

    /// Reads the entry `key = value` of `[sweep]`: `prediction_spacing`, a
    /// `[sweep.<controller>]` table, a `[digital]` knob (digital studies only) or a gain of
    /// some controller; anything else is refused, naming the key.
    fn entry(&mut self, study: &Study, key: &str, value: &toml::Value) -> Result<(), StudyError> {
        if key == "prediction_spacing" {
            self.spacing = value
                .as_float()
                .or_else(|| value.as_integer().map(|i| i as f64))
                .filter(|v| v.is_finite() && *v > 0.0)
                .ok_or_else(|| {
                    invalid(
                        study,
                        "`prediction_spacing` must be a number > 0 (s)".into(),
                    )
                })?;
        } else if let Some(sub) = value.as_table() {
            self.controller_table(study, key, sub)?;
        } else if KNOBS.contains(&key) {
            if study.run.time != TimeKind::Digital {
                return Err(invalid(
                    study,
                    format!(
                        "`{key}` is a [digital] knob, but the study runs in continuous time; set [run] time = \"digital\""
                    ),
                ));
            }
            self.digital.push(Axis {
                name: key.to_string(),
                values: grid(study, key, value)?,
                gain: false,
            });
        } else if study.controllers.iter().any(|c| c.has_gain(key)) {
            self.shared_gains.push(Axis {
                name: key.to_string(),
                values: grid(study, key, value)?,
                gain: true,
            });
        } else {
            return Err(invalid(
                study,
                format!(
                    "`{key}` is neither a gain of the study's controllers nor a [digital] knob ({}), nor a [sweep.<controller>] table",
                    KNOBS.join(", ")
                ),
            ));
        }
        Ok(())
    }

    /// `[sweep.<key>]`: a gain axis for each controller `key` names, which must have the gain.
    fn controller_table(
        &mut self,
        study: &Study,
        key: &str,
        sub: &toml::Table,
    ) -> Result<(), StudyError> {
        let targets = controllers_named(study, key)?;
        for (gain, v) in sub {
            let values = grid(study, &format!("{key}.{gain}"), v)?;
            for &c in &targets {
                if !study.controllers[c].has_gain(gain) {
                    let mut spec = study.controllers[c];
                    let why = spec.set_gain(gain, 0.0).unwrap_err();
                    return Err(invalid(study, format!("[sweep.{key}] {why}")));
                }
                self.own[c].push(Axis {
                    name: gain.clone(),
                    values: values.clone(),
                    gain: true,
                });
            }
        }
        Ok(())
    }

    /// Each controller's axes: its own, then the top-level gains it has (unless its own table
    /// sweeps them), then the digital knobs.
    fn per_controller(self, study: &Study) -> Vec<Vec<Axis>> {
        let mut axes = Vec::with_capacity(self.own.len());
        for (c, mut mine) in self.own.into_iter().enumerate() {
            for a in &self.shared_gains {
                if study.controllers[c].has_gain(&a.name) && !mine.iter().any(|m| m.name == a.name)
                {
                    mine.push(a.clone());
                }
            }
            mine.extend(self.digital.iter().cloned());
            axes.push(mine);
        }
        axes
    }
}

/// Refuses a grid of more than [`MAX_CELLS`] cells, counted before any cell is made: a
/// 1000 × 1000 × 1000 grid is refused in microseconds instead of filling the memory.
fn check_cell_count(study: &Study, axes: &[Vec<Axis>]) -> Result<(), StudyError> {
    let total = axes.iter().fold(0usize, |sum, a| {
        let cells = a
            .iter()
            .fold(1usize, |n, axis| n.saturating_mul(axis.values.len()));
        sum.saturating_add(cells)
    });
    if total > MAX_CELLS {
        return Err(invalid(
            study,
            format!(
                "the grid has {total} cells (the product of each controller's axes, summed); \
                 at most {MAX_CELLS} (the bundled gain_limits.toml has 230)"
            ),
        ));
    }
    Ok(())
}

impl Sweep {
    /// The sweep of `study`, or `None` when it has no `[sweep]`.
    pub fn from_study(study: &Study) -> Result<Option<Self>, StudyError> {
        let Some(table) = &study.sweep else {
            return Ok(None);
        };
        let mut read = TableAxes::new(study.controllers.len());
        for (key, value) in table {
            read.entry(study, key, value)?;
        }
        let spacing = read.spacing;
        let axes = read.per_controller(study);
        let mut knobs: Vec<String> = Vec::new();
        for a in axes.iter().flatten() {
            if !knobs.contains(&a.name) {
                knobs.push(a.name.clone());
            }
        }
        if knobs.is_empty() {
            return Err(invalid(study, "[sweep] names no knob to sweep".into()));
        }
        check_cell_count(study, &axes)?;
        let sweep = Sweep {
            axes,
            knobs,
            prediction_spacing: spacing,
        };
        for cell in sweep.cells() {
            sweep.scenario(study, &cell)?;
        }
        Ok(Some(sweep))
    }

    /// Every cell, controller by controller, the last axis varying fastest.
    pub fn cells(&self) -> Vec<Cell> {
        let mut out = Vec::new();
        for (c, axes) in self.axes.iter().enumerate() {
            let total: usize = axes.iter().map(|a| a.values.len()).product();
            for n in 0..total {
                let mut rem = n;
                let mut values = vec![0.0; axes.len()];
                for (slot, a) in values.iter_mut().zip(axes).rev() {
                    *slot = a.values[rem % a.values.len()];
                    rem /= a.values.len();
                }
                out.push(Cell {
                    controller: c,
                    values,
                });
            }
        }
        out
    }

    /// The nominal scenario of `cell`: the study's, with the cell's gains and knobs.
    pub fn scenario(&self, study: &Study, cell: &Cell) -> Result<Scenario, StudyError> {
        let mut s = study.scenario(cell.controller);
        let mut spec = s.controller;
        let mut digital = study.digital;
        for (axis, &v) in self.axes[cell.controller].iter().zip(&cell.values) {
            if axis.gain {
                spec.set_gain(&axis.name, v)
                    .map_err(|m| invalid(study, m))?;
            } else {
                digital.set(&axis.name, v).map_err(|m| invalid(study, m))?;
            }
        }
        spec.validate().map_err(|(k, m)| {
            invalid(
                study,
                format!(
                    "controller {} (`{}`): `{k}` {m}",
                    cell.controller + 1,
                    spec.kind()
                ),
            )
        })?;
        digital
            .validate()
            .map_err(|(k, m)| invalid(study, format!("`{k}` {m}")))?;
        digital
            .fits_in(s.duration)
            .map_err(|(k, m)| invalid(study, format!("`{k}` {m}")))?;
        s.controller = spec;
        if let TimeMode::Digital(_) = s.time {
            s.time = TimeMode::Digital(digital);
        }
        Ok(s)
    }

    /// The value of knob `name` in `cell`, if that controller sweeps it.
    pub fn value(&self, cell: &Cell, name: &str) -> Option<f64> {
        self.axes[cell.controller]
            .iter()
            .position(|a| a.name == name)
            .map(|i| cell.values[i])
    }
}

/// The controllers a `[sweep.<name>]` table addresses: a kind (every controller of it) or a
/// 1-based position.
fn controllers_named(study: &Study, name: &str) -> Result<Vec<usize>, StudyError> {
    let hits = study.controllers_named(name);
    if hits.is_empty() {
        return Err(invalid(
            study,
            format!(
                "[sweep.{name}]: the study has no controller `{name}` (name one by kind or 1-based position)"
            ),
        ));
    }
    Ok(hits)
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = "[run]\ntime = \"digital\"\n[[controller]]\nkind = \"nested\"\n[[controller]]\nkind = \"pid\"\n";

    fn study(extra: &str) -> Study {
        Study::from_str(&format!("{BASE}{extra}"), "s.toml").unwrap()
    }

    #[test]
    fn axes_cross_per_controller() {
        let s = study(
            "[sweep]\nts = [0.005, 0.01]\nalpha = [5, 10, 20]\n[sweep.pid]\nkd = [0.01, 0.02]\n",
        );
        let sw = Sweep::from_study(&s).unwrap().unwrap();
        let names: Vec<Vec<&str>> = sw
            .axes
            .iter()
            .map(|a| a.iter().map(|x| x.name.as_str()).collect())
            .collect();
        assert_eq!(names, vec![vec!["alpha", "ts"], vec!["kd", "ts"]]);
        let cells = sw.cells();
        assert_eq!(cells.len(), 3 * 2 + 2 * 2);
        assert_eq!(cells[0].values, vec![5.0, 0.005]);
        assert_eq!(cells[1].values, vec![5.0, 0.01]);
        let sc = sw.scenario(&s, &cells[5]).unwrap();
        assert_eq!(sc.controller.gains()[2], ("alpha", 20.0));
        assert!(matches!(sc.time, TimeMode::Digital(d) if d.ts == 0.01));
        assert_eq!(sw.knobs, vec!["alpha", "ts", "kd"]);
        assert_eq!(sw.value(&cells[7], "kd"), Some(0.01));
        assert_eq!(sw.value(&cells[7], "alpha"), None);
    }

    #[test]
    fn bad_sweeps_name_the_key() {
        for (extra, key) in [
            ("[sweep]\nzeta = [1.0]\n", "zeta"),
            ("[sweep]\nts = 0.01\n", "ts"),
            ("[sweep]\nts = []\n", "ts"),
            ("[sweep]\nts = [0.0]\n", "ts"),
            ("[sweep.pid]\nalpha = [1.0]\n", "alpha"),
            ("[sweep.lqr]\nk = [1.0]\n", "lqr"),
            ("[sweep]\nalpha = [-1.0]\n", "alpha"),
            ("[sweep]\ndac_bits = [10.5]\n", "dac_bits"),
            ("[sweep]\nts = [1e-7, 0.01]\n", "control updates"),
        ] {
            let err = Sweep::from_study(&study(extra)).unwrap_err().to_string();
            assert!(err.starts_with("s.toml: [sweep]"), "{err}");
            assert!(err.contains(key), "{key} not in {err}");
        }
        let cont = Study::from_str(
            "[[controller]]\nkind = \"pid\"\n[sweep]\nts = [0.01]\n",
            "c.toml",
        )
        .unwrap();
        assert!(
            Sweep::from_study(&cont)
                .unwrap_err()
                .to_string()
                .contains("continuous")
        );
        assert!(Sweep::from_study(&study("")).unwrap().is_none());
    }

    #[test]
    fn a_huge_grid_is_refused_before_it_is_made() {
        // Issue 15: 1000 × 1000 × 1000 cells took 3 GB in 3 s, even in `trace`.
        let axis = |name: &str, scale: f64| {
            let v: Vec<String> = (1..=1000)
                .map(|i| format!("{}", i as f64 * scale))
                .collect();
            format!("{name} = [{}]\n", v.join(", "))
        };
        let extra = format!(
            "[sweep.pid]\n{}{}{}",
            axis("kp", 1e-3),
            axis("ki", 1e-3),
            axis("kd", 1e-5)
        );
        let start = std::time::Instant::now();
        let err = Sweep::from_study(&study(&extra)).unwrap_err().to_string();
        assert!(
            err.contains("has 1000000001 cells") && err.contains("at most 10000"),
            "{err}"
        );
        assert!(start.elapsed().as_secs_f64() < 5.0, "{:?}", start.elapsed());
        // Within the bound a grid is accepted (the nested controller's one cell, 99 × 100 pid).
        let v = |n: usize| {
            let v: Vec<String> = (1..=n).map(|i| format!("{}", i as f64 * 1e-3)).collect();
            v.join(", ")
        };
        let ok = format!("[sweep.pid]\nkp = [{}]\nki = [{}]\n", v(99), v(100));
        let sw = Sweep::from_study(&study(&ok)).unwrap().unwrap();
        assert_eq!(sw.cells().len(), 9901);
    }
}
