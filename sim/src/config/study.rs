//! Study files (TOML): one scenario described completely, for one or more controllers.
//!
//! ```toml
//! [run]
//! duration = 22.0            # s (default: 22 for cubic and hold, 24 for sine)
//! t_on = 4.0                 # s, controller enable time
//! trajectory = "cubic"       # cubic | sine | hold
//! time = "digital"           # continuous | digital
//! disturbance = "paper_log"  # none | paper_log | constant | step | sine | random
//! cycling = 0.0              # MODEL.md §6 parameter-cycling amplitude
//! [digital]                  # MODEL.md §5 knobs (s, mm, mbar); omitted = the rig's defaults
//! ts = 0.01
//! [solver]
//! step = 0.001               # s, an upper bound on the engine's step (omitted: the engine's)
//! [theory]                   # constants of the §8 bounds
//! [classify]                 # thresholds of `oscillating`, `saturated`, `poor_tracking` (crate::analysis::classify)
//! [plant]                    # MODEL.md §1 names; omitted = defaults
//! damping = 100.0
//! [model]                    # what the controllers believe; omitted keys take [plant]'s
//! [[controller]]
//! kind = "nested"            # nested | simplified | pid
//! k1 = 320.0
//! ```
//! Unknown keys and wrong types are rejected with the line and the key; values are checked
//! once, here, and every error names the file, the table and the key.

use std::path::Path;

use serde::Deserialize;

use crate::analysis::classify::ClassifySettings;
use crate::analysis::theory::TheoryConstants;
use crate::controller::ControllerSpec;
use crate::error::StudyError;
use crate::model::params::{Plant, PlantParams};
use crate::model::units::{m_to_mm, mm_to_m, pa_to_mbar_gauge};
use crate::run::closed_loop::{CONTINUOUS_SAMPLE, MAX_ROWS, Scenario, TimeMode};
use crate::run::digital::DigitalSettings;
use crate::run::disturbance::Disturbance;
use crate::run::reference::Trajectory;

pub use crate::config::study_sections::{
    DisturbanceKind, RunSection, SolverSection, TimeKind, TrajectoryKind,
};

/// The file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct StudyFile {
    #[serde(default)]
    run: RunSection,
    #[serde(default)]
    digital: Option<DigitalSettings>,
    #[serde(default)]
    solver: SolverSection,
    #[serde(default)]
    theory: TheoryConstants,
    #[serde(default)]
    classify: ClassifySettings,
    #[serde(default)]
    plant: PlantParams,
    #[serde(default)]
    model: Option<toml::Table>,
    #[serde(default)]
    controller: Vec<ControllerSpec>,
    #[serde(default)]
    uncertainty: Option<toml::Table>,
    #[serde(default)]
    sweep: Option<toml::Table>,
    #[serde(default)]
    tune: Option<toml::Table>,
    sensitivity: Option<toml::Table>,
}

/// A section of the study at `path` that cannot be used, and why.
fn invalid(path: &str, section: &str, message: String) -> StudyError {
    StudyError::Invalid {
        path: path.to_string(),
        section: section.to_string(),
        message,
    }
}

impl StudyFile {
    /// Checks each section on its own, in this order: `[run]`, `[digital]`, `[solver]`,
    /// `[theory]`, `[classify]`, `[[controller]]` (at least one, each valid).
    fn validate(&self, path: &str) -> Result<(), StudyError> {
        let invalid = |section: &str, message: String| invalid(path, section, message);
        self.run.validate().map_err(|m| invalid("run", m))?;
        self.digital
            .unwrap_or_default()
            .validate()
            .map_err(|(k, m)| invalid("digital", format!("`{k}` {m}")))?;
        if let Some(step) = self.solver.step
            && !(step.is_finite() && step > 0.0)
        {
            return Err(invalid(
                "solver",
                format!("`step` must be a finite number > 0, got {step}"),
            ));
        }
        for (key, v) in [
            ("epsilon", self.theory.epsilon),
            ("k_i", self.theory.k_i),
            ("k_j", self.theory.k_j),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(
                    "theory",
                    format!("`{key}` must be a finite number > 0, got {v}"),
                ));
            }
        }
        self.classify
            .validate()
            .map_err(|(k, m)| invalid("classify", format!("`{k}` {m}")))?;
        if self.controller.is_empty() {
            return Err(invalid(
                "controller",
                "the study has no [[controller]]; add one with kind = \"nested\", \"simplified\" or \"pid\"".into(),
            ));
        }
        for (i, c) in self.controller.iter().enumerate() {
            c.validate().map_err(|(key, m)| {
                invalid(&format!("controller.{}", i + 1), format!("`{key}` {m}"))
            })?;
        }
        Ok(())
    }
}

/// A validated study: everything needed to build each controller's [`Scenario`].
#[derive(Debug, Clone, PartialEq)]
pub struct Study {
    /// Where it came from (for messages).
    pub path: String,
    /// `[run]`.
    pub run: RunSection,
    /// `[digital]`.
    pub digital: DigitalSettings,
    /// Whether the file has a `[digital]` table (see [`Study::warnings`]).
    pub digital_given: bool,
    /// `[solver]`.
    pub solver: SolverSection,
    /// `[theory]`.
    pub theory: TheoryConstants,
    /// `[classify]`.
    pub classify: ClassifySettings,
    /// `[plant]` as written.
    pub plant_params: PlantParams,
    /// `[model]` merged over `[plant]`.
    pub model_params: PlantParams,
    /// The true plant.
    pub plant: Plant,
    /// The controllers' model.
    pub model: Plant,
    /// `[[controller]]`, in file order.
    pub controllers: Vec<ControllerSpec>,
    /// `[uncertainty]` as written; read by the Monte-Carlo engine.
    pub uncertainty: Option<toml::Table>,
    /// `[sweep]` as written; read by the gain-map engine.
    pub sweep: Option<toml::Table>,
    /// `[tune]` as written; read by `pouch-mc tune`.
    pub tune: Option<toml::Table>,
    /// `[sensitivity]` as written; read by `pouch-mc sensitivity`.
    pub sensitivity: Option<toml::Table>,
    /// The text parsed, so that a table read later can show its errors at their lines
    /// ([`crate::config::toml_error::in_table`]).
    pub text: String,
}

impl Study {
    /// Reads and validates a study file.
    pub fn from_path(path: &Path) -> Result<Self, StudyError> {
        Self::read(path).map(|(study, _)| study)
    }

    /// Reads (at most [`crate::output::files::MAX_TEXT_BYTES`]) and validates a study file; returns it
    /// with the text it was parsed from (for a provenance hash).
    pub fn read(path: &Path) -> Result<(Self, String), StudyError> {
        let name = path.display().to_string();
        let text = crate::output::files::read_text(path).map_err(|source| StudyError::Read {
            path: name.clone(),
            source,
        })?;
        Ok((Self::from_str(&text, &name)?, text))
    }

    /// Parses and validates study text; `path` names it in messages.
    pub fn from_str(text: &str, path: &str) -> Result<Self, StudyError> {
        let file: StudyFile = toml::from_str(text).map_err(|e| StudyError::Parse {
            path: path.to_string(),
            message: crate::config::toml_error::at_key(text, &e),
        })?;
        let invalid = |section: &str, message: String| invalid(path, section, message);
        let model_params =
            merge_model(&file.plant, file.model.as_ref()).map_err(|m| invalid("model", m))?;
        let plant = file
            .plant
            .resolve()
            .map_err(|e| invalid("plant", e.to_string()))?;
        let model = model_params
            .resolve()
            .map_err(|e| invalid("model", e.to_string()))?;
        file.validate(path)?;
        let study = Study {
            path: path.to_string(),
            run: file.run,
            digital: file.digital.unwrap_or_default(),
            digital_given: file.digital.is_some(),
            solver: file.solver,
            theory: file.theory,
            classify: file.classify,
            plant_params: file.plant,
            model_params,
            plant,
            model,
            controllers: file.controller,
            uncertainty: file.uncertainty,
            sweep: file.sweep,
            tune: file.tune,
            sensitivity: file.sensitivity,
            text: text.to_string(),
        };
        study.check_whole()?;
        Ok(study)
    }

    /// The checks of the sections together: `t_on` within the run, the digital loop within
    /// the run, each PID's `p_mid` within the set-point limits, pressures above vacuum and the
    /// reference within the stroke, and the run's size.
    fn check_whole(&self) -> Result<(), StudyError> {
        let invalid = |section: &str, message: String| invalid(&self.path, section, message);
        if self.duration() < self.run.t_on {
            return Err(invalid(
                "run",
                format!(
                    "`t_on` = {} is after the end of the run ({} s)",
                    self.run.t_on,
                    self.duration()
                ),
            ));
        }
        if let TimeKind::Digital = self.run.time {
            self.digital
                .fits_in(self.duration())
                .map_err(|(k, m)| invalid("digital", format!("`{k}` {m}")))?;
        }
        for (i, c) in self.controllers.iter().enumerate() {
            if let ControllerSpec::Pid(g) = c
                && !(self.run.p_min..=self.run.p_max).contains(&g.p_mid)
            {
                return Err(invalid(
                    &format!("controller.{}", i + 1),
                    format!(
                        "`p_mid` = {} mbar is outside the set-point limits [{}, {}] mbar",
                        g.p_mid, self.run.p_min, self.run.p_max
                    ),
                ));
            }
        }
        self.check_physical_range().map_err(|m| invalid("run", m))?;
        self.check_size()
    }

    /// Refuses a run that would not end in reasonable time or memory rather than leave it to
    /// hang: more than [`MAX_ROWS`] recorded samples, [`MAX_STEPS`] integrator steps or
    /// [`MAX_KNOTS`] knots of a random disturbance.
    fn check_size(&self) -> Result<(), StudyError> {
        let invalid = |section: &str, message: String| invalid(&self.path, section, message);
        let study = self;
        let sample = match study.run.time {
            // Control updates are bounded by `DigitalSettings::fits_in`.
            TimeKind::Digital => study.digital.ts,
            TimeKind::Continuous => CONTINUOUS_SAMPLE,
        };
        let rows = study.duration() / CONTINUOUS_SAMPLE;
        if study.run.time == TimeKind::Continuous && rows > MAX_ROWS {
            return Err(invalid(
                "run",
                format!(
                    "`duration` = {} s is {rows:.3e} recorded samples at one per ms; at most \
                     {MAX_ROWS:e} (a {} s run)",
                    study.duration(),
                    MAX_ROWS * CONTINUOUS_SAMPLE
                ),
            ));
        }
        if study.run.disturbance == DisturbanceKind::Random {
            let knots = study.duration() / study.run.disturbance_spacing;
            if knots > MAX_KNOTS {
                return Err(invalid(
                    "run",
                    format!(
                        "`disturbance_spacing` = {} s is {knots:.3e} knots of the random \
                         disturbance over the run's {} s; at most {MAX_KNOTS:e}",
                        study.run.disturbance_spacing,
                        study.duration()
                    ),
                ));
            }
        }
        let longest = study.solver.longest_step();
        let steps = study.duration() / longest.min(sample);
        if steps > MAX_STEPS {
            return Err(invalid(
                "solver",
                format!(
                    "`step` = {} s over the run's {} s is {steps:.3e} steps; at most {MAX_STEPS:e} \
                     (a 22 s run at 1 ms is 22 000)",
                    longest.min(sample),
                    study.duration()
                ),
            ));
        }
        Ok(())
    }

    /// What the study says that it will not do, in words for a warning line: a `[digital]`
    /// table in a continuous-time study (its knobs are ignored).
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        if self.digital_given && self.run.time == TimeKind::Continuous {
            w.push(format!(
                "{}: [digital] is ignored: the study runs in continuous time ([run] time = \"continuous\", the default); set time = \"digital\" to run the sampled loop",
                self.path
            ));
        }
        w
    }

    /// Run length, s.
    pub fn duration(&self) -> f64 {
        self.run.duration.unwrap_or(match self.run.trajectory {
            TrajectoryKind::Sine => 24.0,
            _ => 22.0,
        })
    }

    /// Refuses set-point limits or a rest pressure below vacuum, and a reference that leaves
    /// the plant's stroke (runs that could only fail).
    fn check_physical_range(&self) -> Result<(), String> {
        let r = &self.run;
        let vacuum_mbar = pa_to_mbar_gauge(0.0, self.plant.p_atm);
        for (key, v) in [("p_min", r.p_min), ("p_rest", r.p_rest)] {
            if v < vacuum_mbar {
                return Err(format!(
                    "`{key}` = {v} mbar gauge is below vacuum ({vacuum_mbar} mbar at the \
                     plant's p_atm)"
                ));
            }
        }
        self.reference_within_stroke(&self.plant)
    }

    /// Refuses a reference of `[run]` that leaves the stroke of `plant` (the study's, or a
    /// plant an `[uncertainty]` can draw).
    pub fn reference_within_stroke(&self, plant: &Plant) -> Result<(), String> {
        let r = &self.run;
        let (key, lo, hi) = match r.trajectory {
            TrajectoryKind::Cubic | TrajectoryKind::Sine => {
                ("amplitude", -mm_to_m(r.amplitude), mm_to_m(r.amplitude))
            }
            TrajectoryKind::Hold => (
                "hold_position",
                mm_to_m(r.hold_position),
                mm_to_m(r.hold_position),
            ),
        };
        let (x_min, x_max) = (plant.x_min(), plant.x_max());
        if lo < x_min || hi > x_max {
            return Err(format!(
                "`{key}` takes the reference to {} mm, beyond the stroke ({:.4}..{:.4} mm from \
                 the calibration point)",
                m_to_mm(if lo < x_min { lo } else { hi }),
                m_to_mm(x_min),
                m_to_mm(x_max)
            ));
        }
        Ok(())
    }

    /// The reference of `[run]`.
    pub fn trajectory(&self) -> Trajectory {
        let r = &self.run;
        match r.trajectory {
            TrajectoryKind::Cubic => Trajectory::Cubic {
                amplitude: mm_to_m(r.amplitude),
                start: r.trajectory_start,
            },
            TrajectoryKind::Sine => Trajectory::Sine {
                amplitude: mm_to_m(r.amplitude),
                frequency: r.frequency,
                start: r.trajectory_start,
            },
            TrajectoryKind::Hold => Trajectory::Hold {
                position: mm_to_m(r.hold_position),
            },
        }
    }

    /// The disturbance of `[run]`, random ones drawn from `seed`.
    pub fn disturbance(&self, seed: u64) -> Disturbance {
        disturbance_of(&self.run, self.duration(), seed)
    }

    /// The nominal scenario of controller `index` (0-based, file order).
    pub fn scenario(&self, index: usize) -> Scenario {
        let r = &self.run;
        Scenario {
            plant: self.plant,
            model: self.model,
            controller: self.controllers[index],
            trajectory: self.trajectory(),
            disturbance: self.disturbance(r.seed),
            duration: self.duration(),
            t_on: r.t_on,
            cycling: r.cycling,
            p_min_mbar: r.p_min,
            p_max_mbar: r.p_max,
            p_rest_mbar: r.p_rest,
            time: match r.time {
                TimeKind::Continuous => TimeMode::Continuous,
                TimeKind::Digital => TimeMode::Digital(self.digital),
            },
            step: self.solver.longest_step(),
            fixed_step: false,
            seed: r.seed,
            classify: self.classify,
        }
    }

    /// Indices of the controllers `name` addresses: a 1-based position (one), or a kind (every
    /// controller of it); empty when none matches.
    pub fn controllers_named(&self, name: &str) -> Vec<usize> {
        if let Ok(i) = name.parse::<usize>() {
            return if (1..=self.controllers.len()).contains(&i) {
                vec![i - 1]
            } else {
                Vec::new()
            };
        }
        self.controllers
            .iter()
            .enumerate()
            .filter(|(_, c)| c.kind().id() == name)
            .map(|(i, _)| i)
            .collect()
    }

    /// Index of the controller a user names: a kind (`nested`, when only one has it), or a
    /// 1-based position in the file.
    pub fn find_controller(&self, name: &str) -> Result<usize, StudyError> {
        let available = self
            .controllers
            .iter()
            .enumerate()
            .map(|(i, c)| format!("{}: {}", i + 1, c.kind()))
            .collect::<Vec<_>>()
            .join(", ");
        let missing = || StudyError::NoSuchController {
            path: self.path.clone(),
            kind: name.to_string(),
            available: available.clone(),
        };
        let hits = self.controllers_named(name);
        match hits.as_slice() {
            [i] => Ok(*i),
            [] => Err(missing()),
            _ => Err(StudyError::Invalid {
                path: self.path.clone(),
                section: "controller".into(),
                message: format!(
                    "{} controllers have kind = \"{name}\"; name one by its position ({available})",
                    hits.len()
                ),
            }),
        }
    }
}

/// The disturbance that `run` describes over `duration` seconds, random ones drawn from `seed`.
pub fn disturbance_of(r: &RunSection, duration: f64, seed: u64) -> Disturbance {
    match r.disturbance {
        DisturbanceKind::None => Disturbance::None,
        DisturbanceKind::PaperLog => Disturbance::PaperLog,
        DisturbanceKind::Constant => Disturbance::Constant(r.disturbance_amplitude),
        DisturbanceKind::Step => Disturbance::Step {
            amplitude: r.disturbance_amplitude,
            time: r.disturbance_time,
        },
        DisturbanceKind::Sine => Disturbance::Sine {
            amplitude: r.disturbance_amplitude,
            frequency: r.disturbance_frequency,
        },
        DisturbanceKind::Random => Disturbance::random(
            r.disturbance_amplitude,
            r.disturbance_rate,
            r.disturbance_spacing,
            duration,
            seed,
        ),
    }
}

/// `[model]` over `[plant]`: keys absent from `[model]` take the plant's values.
fn merge_model(plant: &PlantParams, model: Option<&toml::Table>) -> Result<PlantParams, String> {
    let Some(model) = model else {
        return Ok(plant.clone());
    };
    // Check [model] on its own first, so that its errors are its own.
    model
        .clone()
        .try_into::<PlantParams>()
        .map_err(|e| e.to_string().trim_end().to_string())?;
    let mut merged = toml::Table::try_from(plant).map_err(|e| e.to_string())?;
    for (k, v) in model {
        merged.insert(k.clone(), v.clone());
    }
    merged
        .try_into::<PlantParams>()
        .map_err(|e| e.to_string().trim_end().to_string())
}

/// The most integrator steps one run may take (`duration / step`, the step no longer than the
/// sampling period): about a second of computing alone (~100 ns a step), 450 times the rig's run.
pub const MAX_STEPS: f64 = 1e7;

/// The most knots of a random disturbance (`duration / disturbance_spacing`): 800 kB a run.
pub const MAX_KNOTS: f64 = 1e5;

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = "[[controller]]\nkind = \"pid\"\n";

    #[test]
    fn defaults_and_model_inherits_plant() {
        let text = format!("[plant]\ndamping = 80.0\nnu = 4.0\n[model]\nnu = 3.5\n{MINIMAL}");
        let s = Study::from_str(&text, "s.toml").unwrap();
        assert_eq!(s.plant.damping, 80.0);
        assert_eq!(
            s.model.damping, 80.0,
            "omitted [model] keys take [plant] values"
        );
        assert_eq!(s.plant.nu, 4.0);
        assert_eq!(s.model.nu, 3.5);
        assert_eq!(s.duration(), 22.0);
        assert!(matches!(s.scenario(0).time, TimeMode::Continuous));
    }

    #[test]
    fn errors_name_file_table_and_key() {
        let cases = [
            ("[run]\ndurtion = 3.0\n", "durtion"),
            ("[run]\nduration = \"long\"\n", "duration"),
            ("[run]\nduration = -1.0\n", "duration"),
            ("[digital]\nts = 0.0\n", "ts"),
            ("[plant]\nnu = -2.0\n", "nu"),
            ("[model]\nnuu = 2.0\n", "nuu"),
            ("[run]\ntrajectory = \"square\"\n", "square"),
            ("[solver]\nstep = 0.0\n", "step"),
            ("[run]\np_min = -1500.0\n", "below vacuum"),
            ("[run]\np_rest = -2000.0\n", "`p_rest`"),
            ("[run]\namplitude = 6.0\n", "beyond the stroke"),
            (
                "[run]\ntrajectory = \"hold\"\nhold_position = -5.6\n",
                "hold_position",
            ),
            ("[run]\nduration = 1e300\n", "duration"),
            ("[run]\nduration = 1e5\n", "duration"),
            (
                "[run]\ntime = \"digital\"\n[digital]\nts = 1e-7\n",
                "control updates",
            ),
            (
                "[run]\ndisturbance = \"random\"\ndisturbance_spacing = 1e-9\n",
                "disturbance_spacing",
            ),
            ("[solver]\nstep = 1e-7\n", "step"),
            ("[solver]\nstep = 1e-9\n", "step"),
            ("[[controller]]\nkind = \"pid\"\np_mid = 1e6\n", "p_mid"),
            (
                "[run]\ntime = \"digital\"\n[digital]\nlatency = 100.0\n",
                "latency",
            ),
        ];
        for (bad, key) in cases {
            let err = Study::from_str(&format!("{bad}{MINIMAL}"), "bad.toml").unwrap_err();
            let msg = err.to_string();
            assert!(msg.starts_with("bad.toml"), "{msg}");
            assert!(msg.contains(key), "{key} not in: {msg}");
        }
        let err = Study::from_str("[[controller]]\nkind = \"lqr\"\n", "c.toml").unwrap_err();
        assert!(err.to_string().contains("lqr"), "{err}");
        // In [[controller]] too: a wrong type points at the value's line and names the key, an
        // unknown gain is named with the law's gains.
        let text = "[[controller]]\nkind = \"nested\"\nk1 = \"fast\"\n";
        let msg = Study::from_str(text, "c.toml").unwrap_err().to_string();
        assert!(msg.contains("line 3") && msg.contains("k1"), "{msg}");
        let text = "[[controller]]\nkind = \"pid\"\nk1 = 3.0\n";
        let msg = Study::from_str(text, "c.toml").unwrap_err().to_string();
        assert!(
            msg.contains("`k1` is not a gain of `pid`") && msg.contains("kp"),
            "{msg}"
        );
        // …with the caret on the gain's line, not on `[[controller]]`.
        assert!(
            msg.contains("line 3, column 1") && msg.contains("3 | k1 = 3.0\n  | ^^\n"),
            "{msg}"
        );
        let msg = Study::from_str("[[controller]]\nk1 = 3.0\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("kind"), "{msg}");
        // Integers are numbers, and absent gains take their defaults.
        let s = Study::from_str("[[controller]]\nkind = \"nested\"\nk1 = 300\n", "c.toml").unwrap();
        assert_eq!(
            s.controllers[0].gains(),
            vec![("k1", 300.0), ("k2", 360.0), ("alpha", 10.0)]
        );
        let err = Study::from_str("[run]\nt_on = 1.0\n", "c.toml").unwrap_err();
        assert!(err.to_string().contains("[[controller]]"), "{err}");
    }

    #[test]
    fn controllers_are_found_by_kind_or_position() {
        let text = "[[controller]]\nkind = \"nested\"\n[[controller]]\nkind = \"pid\"\n[[controller]]\nkind = \"pid\"\nkp = 0.2\n";
        let s = Study::from_str(text, "s.toml").unwrap();
        assert_eq!(s.find_controller("nested").unwrap(), 0);
        assert_eq!(s.find_controller("3").unwrap(), 2);
        assert!(s.find_controller("pid").is_err(), "ambiguous");
        assert!(s.find_controller("simplified").is_err());
        assert!(s.find_controller("4").is_err());
    }
}
