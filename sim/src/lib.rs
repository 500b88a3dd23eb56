//! # pouch-sim — the antagonistic pouch-motor pair, its controllers and its loop
//!
//! This crate implements `MODEL.md` §1–8 (Hussain & Franco, Actuators 2026, 15, 332):
//!
//! The folders are the layers, each using only those above it: **model** → **controller** →
//! **numeric** → **run** → **analysis**, with **config**, **random** and **output** beside them.
//!
//! | module | MODEL.md | what |
//! |---|---|---|
//! | [`model::params`] | §1 | typed parameters, derived κ and conductances |
//! | [`model::flow`] | §2.1–2.2 | ISO 6358 flow law (17) with its laminar branch, and its inverse (19) |
//! | [`model::plant`] | §2 | geometry, force (11)–(12), dynamics (13)–(16), stroke ends |
//! | [`model::kernel`] | §2 (13)–(17) | the plant's right-hand side folded for the hot path |
//! | [`model::units`] | — | mm and mbar gauge at the edges, SI inside |
//! | [`controller`] | §4 | `nested` (25), `simplified` (33) and `pid` behind one trait |
//! | [`controller::observer`] | §3 | the immersion-and-invariance disturbance observer (20)–(22) |
//! | [`numeric::integrator`] | §5 | fixed-step exponential Runge–Kutta 4 (ETDRK4) |
//! | [`numeric::step_rule`] | §5 | the integrator step the flow law allows |
//! | [`numeric::lanes`] | — | the lane type: one run (`f64`) or four at once (`F4`), bit-identical |
//! | [`numeric::stepper`] | §2.4, §5, §6 | plant integration between events, stability sub-steps, stroke ends, for one run or four in lockstep |
//! | [`run::closed_loop`] | §4.4, §5, §6 | scenarios, outcomes, recording; `simulate`, `simulate_batch` |
//! | `run::continuous` (crate) | §4.4, §5 | the continuous-time run, one or four in lockstep |
//! | [`run::digital_loop`] | §5 | the sampled loop, one control period at a time; the digital run, one or four in lockstep |
//! | [`run::digital`] | §5 | quantizers, noise, DAC, latency, regulator lag of the digital loop |
//! | [`run::open_loop`] | §9 | the plant under a schedule of set points (step tests, fits), one or four in lockstep |
//! | [`run::reference`](mod@run::reference), [`run::disturbance`] | §6 | trajectories, disturbances |
//! | [`analysis::metrics`] | §7 | error statistics and run status |
//! | [`analysis::classify`] | §7+ | oscillating, saturated and poorly tracking runs |
//! | [`analysis::theory`] | §8 | analytic ultimate bounds and gain conditions |
//! | [`analysis::linearize`], [`analysis::sampled_stability`] | §8 | the linearised sampled loop and its spectral radius |
//! | [`config::study`], [`config::study_sections`] | §5, §6 | the TOML study file of one scenario, its `[run]` and `[solver]` sections |
//! | [`config::tagged_table`], [`config::fit_file`] | — | tagged TOML tables; the fit file `pouch-id` writes |
//! | [`random::rng`], [`random::sampling`] | — | the named generator behind every seed; the one Latin hypercube |
//! | [`output::files`], [`output::staging`], [`output::folder_lock`] | — | what the binaries write: unusable paths, result sets written whole, one writer per folder |
//!
//! Everything inside is SI (m, s, kg, N, Pa absolute); [`model::units`] converts mm and mbar gauge at
//! the edges.
#![warn(missing_docs)]
pub mod analysis;
pub mod config;
pub mod controller;
pub mod error;
pub mod model;
pub mod numeric;
pub mod output;
pub mod random;
pub mod run;

pub use analysis::metrics::{Metrics, RunStatus};
pub use controller::{Controller, ControllerKind, ControllerSpec};
pub use error::{ParamError, StudyError};
pub use model::params::{Plant, PlantParams};
pub use run::closed_loop::{RunOutcome, Sample, Scenario, TimeMode, simulate};
