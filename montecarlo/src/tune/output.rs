//! The output folder of `pouch-mc tune`: `tune.parquet`, `best.toml`, `manifest.json` and per
//! controller `search_<kind>.png/.svg` and `validation_<kind>.png/.svg`.
//!
//! - `tune.parquet`: one row per candidate (`stage = "search"`) and two per controller for
//!   the validation (`stage = "validation"`, `phase` = `winner` or `baseline`): `controller`,
//!   `controller_position`, `evaluation`, `phase`, one column per gain (null where a law lacks
//!   it), `objective_mm`, `cost`, `feasible`, `best`, `fraction_ok` (+ `_low`, `_high`), `n`,
//!   `n_<status>` for every status, `rmse_p50_mm`, `rmse_p95_mm`, `spectral_radius`,
//!   `predicted_stable`, `pruned`;
//! - `best.toml`: a ready-to-paste `[[controller]]` block per controller, under comments with
//!   the validated figures (a block whose gains meet no constraint is commented out).
//!
//! Everything is staged ([`crate::output::write::Staging`]) and moved into place together; a folder
//! with an earlier tuning is refused without `force`.

use std::fmt::Write as _;

use pouch_parquet::prelude::{Column, DataFrame, PolarsError};

use pouch_sim::RunStatus;
use pouch_sim::controller::ControllerSpec;

use crate::McError;
use crate::output::folder::ResultFolder;
use crate::study::run::polars_err;
use crate::study::stats::PairedSummary;
use crate::tune::objective::CandidateFigures;
use crate::tune::run::{ControllerResult, TuneResult};

/// The files every tuning writes (besides its plots).
pub const TUNE_OUTPUTS: [&str; 3] = ["tune.parquet", "best.toml", "manifest.json"];

/// Whether `name` is one of the plots a tuning writes.
pub fn is_tune_plot(name: &str) -> bool {
    (name.starts_with("search_") || name.starts_with("validation_"))
        && (name.ends_with(".png") || name.ends_with(".svg"))
}

/// The label of a tuned controller in file names: its kind, with its position when the study
/// has that kind twice.
pub fn label(r: &TuneResult, c: &ControllerResult) -> String {
    crate::output::plots::rmse_plot_name(&r.study, c.tune.controller, "x")
        .trim_start_matches("rmse_")
        .trim_end_matches(".x")
        .to_string()
}

struct Row<'a> {
    controller: usize,
    evaluation: Option<u32>,
    stage: &'static str,
    phase: String,
    spec: ControllerSpec,
    figures: &'a CandidateFigures,
    rho: Option<f64>,
    predicted_stable: Option<bool>,
    pruned: bool,
    best: bool,
}

fn rows(r: &TuneResult) -> Vec<Row<'_>> {
    let mut out = Vec::new();
    for c in &r.controllers {
        for (i, cand) in c.candidates.iter().enumerate() {
            out.push(Row {
                controller: c.tune.controller,
                evaluation: Some(i as u32 + 1),
                stage: "search",
                phase: cand.phase.name(),
                spec: cand.spec,
                figures: &cand.figures,
                rho: cand.prediction.map(|p| p.rho_max),
                predicted_stable: cand.prediction.map(|p| p.stable()),
                pruned: cand.pruned,
                best: i == c.best,
            });
        }
        for (phase, spec, figures, prediction) in [
            ("winner", c.winner, &c.winner_validated, c.winner_prediction),
            (
                "baseline",
                c.baseline,
                &c.baseline_validated,
                c.baseline_prediction,
            ),
        ] {
            out.push(Row {
                controller: c.tune.controller,
                evaluation: None,
                stage: "validation",
                phase: phase.into(),
                spec,
                figures,
                rho: prediction.map(|p| p.rho_max),
                predicted_stable: prediction.map(|p| p.stable()),
                pruned: false,
                best: false,
            });
        }
    }
    out
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// `tune.parquet`.
pub fn tune_frame(r: &TuneResult) -> Result<DataFrame, PolarsError> {
    let rows = rows(r);
    let study = &r.study;
    let mut cols = vec![
        Column::new(
            "controller".into(),
            rows.iter()
                .map(|w| study.controllers[w.controller].kind().id())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "controller_position".into(),
            rows.iter()
                .map(|w| w.controller as u32 + 1)
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "stage".into(),
            rows.iter().map(|w| w.stage).collect::<Vec<_>>(),
        ),
        Column::new(
            "evaluation".into(),
            rows.iter().map(|w| w.evaluation).collect::<Vec<_>>(),
        ),
        Column::new(
            "phase".into(),
            rows.iter().map(|w| w.phase.as_str()).collect::<Vec<_>>(),
        ),
    ];
    let mut gains: Vec<&str> = Vec::new();
    for c in &r.controllers {
        for (g, _) in study.controllers[c.tune.controller].gains() {
            if !gains.contains(&g) {
                gains.push(g);
            }
        }
    }
    for g in gains {
        cols.push(Column::new(
            g.into(),
            rows.iter()
                .map(|w| {
                    w.spec
                        .gains()
                        .iter()
                        .find(|(n, _)| *n == g)
                        .map(|(_, v)| *v)
                })
                .collect::<Vec<_>>(),
        ));
    }
    let f = |name: &str, g: &dyn Fn(&Row) -> Option<f64>| {
        Column::new(name.into(), rows.iter().map(g).collect::<Vec<_>>())
    };
    let b = |name: &str, g: &dyn Fn(&Row) -> Option<bool>| {
        Column::new(name.into(), rows.iter().map(g).collect::<Vec<_>>())
    };
    cols.extend([
        f("objective_mm", &|w| finite(w.figures.objective_mm)),
        f("cost", &|w| Some(w.figures.cost)),
        b("feasible", &|w| Some(w.figures.feasible)),
        b("best", &|w| Some(w.best)),
        f("fraction_ok", &|w| {
            (w.figures.n > 0).then(|| w.figures.fraction_ok())
        }),
        f("fraction_ok_low", &|w| finite(w.figures.fraction_ok_ci.0)),
        f("fraction_ok_high", &|w| finite(w.figures.fraction_ok_ci.1)),
        Column::new(
            "n".into(),
            rows.iter().map(|w| w.figures.n).collect::<Vec<u64>>(),
        ),
    ]);
    for s in RunStatus::ALL {
        cols.push(Column::new(
            format!("n_{}", s.as_str()).into(),
            rows.iter()
                .map(|w| w.figures.count(s))
                .collect::<Vec<u64>>(),
        ));
    }
    cols.extend([
        f("rmse_p50_mm", &|w| finite(w.figures.rmse_p50_mm)),
        f("rmse_p95_mm", &|w| finite(w.figures.rmse_p95_mm)),
        f("spectral_radius", &|w| w.rho),
        b("predicted_stable", &|w| w.predicted_stable),
        b("pruned", &|w| Some(w.pruned)),
    ]);
    DataFrame::new_infer_height(cols)
}

/// A number for a comment: four significant digits, `∞` and `-` as such.
pub fn show(v: f64) -> String {
    if v.is_nan() {
        "-".into()
    } else if v.is_infinite() {
        "∞".into()
    } else {
        format!("{v:.4}")
    }
}

/// The gains of `spec` as `k = v, …`.
pub fn gains_text(spec: &ControllerSpec) -> String {
    spec.gains()
        .iter()
        .map(|(k, v)| format!("{k} = {v}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// `p95 RMSE 0.0123 mm, p50 …, fraction ok 1.000 [0.991, 1.000], 0 diverged …`.
pub fn figures_text(r: &TuneResult, f: &CandidateFigures) -> String {
    let failures: Vec<String> = RunStatus::ALL
        .iter()
        .filter(|s| **s != RunStatus::Ok)
        .map(|s| format!("{} {}", f.count(*s), s.as_str()))
        .collect();
    format!(
        "{} RMSE {} mm, p50 {} mm, fraction ok {:.3} [{:.3}, {:.3}] ({})",
        r.settings.objective.name(),
        show(f.objective_mm),
        show(f.rmse_p50_mm),
        f.fraction_ok(),
        f.fraction_ok_ci.0,
        f.fraction_ok_ci.1,
        failures.join(", ")
    )
}

/// The paired comparison in words: `over N samples where neither diverged: RMSE tuned −
/// baseline = … mm [lo, hi] (95 % t), tuned lower on …`; none with fewer than two pairs.
pub fn paired_text(p: &PairedSummary) -> Option<String> {
    let q = &p.not_diverged;
    (q.n_pairs > 1).then(|| {
        format!(
            "over {} samples where neither diverged: RMSE tuned − baseline = {} mm [{}, {}] (95 % t), tuned lower on {:.0} % of them",
            q.n_pairs,
            show(q.mean_rmse_diff_mm),
            show(q.ci95_mm.0),
            show(q.ci95_mm.1),
            100.0 * q.fraction_a_wins
        )
    })
}

/// `best.toml`.
pub fn best_toml(r: &TuneResult) -> String {
    let p = &r.provenance;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# pouch-mc tune of {} (sha256 {}): minimise the {} RMSE subject to the lower end of the {} % Clopper–Pearson interval of the fraction ok ≥ {}",
        p.origin.study,
        &p.origin.study_sha256[..12],
        p.objective,
        100.0 * p.confidence,
        p.min_fraction_ok
    );
    let _ = writeln!(
        s,
        "# search: {} samples (seed {}), up to {} candidates per controller; figures below: {} fresh samples (seed {}){}",
        p.samples,
        p.origin.seed,
        p.budget,
        p.validation_samples,
        p.validation_seed,
        if p.complete {
            ""
        } else {
            "; INTERRUPTED: the best found so far"
        }
    );
    for c in &r.controllers {
        let kind = r.study.controllers[c.tune.controller].kind();
        let _ = writeln!(s, "\n# {kind}: {}", c.verdict.describe());
        let _ = writeln!(
            s,
            "#   tuned    ({}): {}",
            gains_text(&c.winner),
            figures_text(r, &c.winner_validated)
        );
        let _ = writeln!(
            s,
            "#   baseline ({}): {}",
            gains_text(&c.baseline),
            figures_text(r, &c.baseline_validated)
        );
        if let Some(text) = paired_text(&c.paired) {
            let _ = writeln!(s, "#   paired {text}");
        }
        let edges = c.at_bounds();
        if !edges.is_empty() {
            let _ = writeln!(
                s,
                "#   note: {} — the optimum may lie beyond; widen the range",
                edges.join(", ")
            );
        }
        let spec = if c.verdict.recommends_winner() {
            c.winner
        } else {
            c.baseline
        };
        let block = format!(
            "[[controller]]\n{}",
            toml::to_string(&spec).expect("a controller serializes")
        );
        if c.verdict == crate::tune::run::Verdict::NoneRobust {
            let _ = writeln!(s, "# (commented out: these gains are not robust)");
            for line in block.lines() {
                let _ = writeln!(s, "# {line}");
            }
        } else {
            s.push_str(&block);
        }
    }
    s
}

/// Writes the folder: the table, `best.toml`, the plots and, last, the manifest.
pub fn write(r: &TuneResult, folder: &mut ResultFolder) -> Result<(), McError> {
    let prov = serde_json::to_string(&r.provenance).expect("serializes");
    let out = folder.path().to_path_buf();
    let mut set = folder.staging();
    let target = out.join("tune.parquet");
    let tmp = set.path("tune.parquet")?;
    let mut df = tune_frame(r).map_err(polars_err(&target))?;
    crate::output::tables::write_parquet(&tmp, &mut df, &prov).map_err(polars_err(&target))?;
    set.sync("tune.parquet")?;
    let best = best_toml(r);
    set.write("best.toml", |w| w.write_all(best.as_bytes()))?;
    crate::tune::plots::draw(r, &mut set)?;
    // The manifest, last: the commit point.
    folder.commit(set, &r.provenance)?;
    // Plots of an earlier tuning in this folder (replaced with --force) would read as this one's.
    let ours: Vec<String> = r
        .controllers
        .iter()
        .flat_map(|c| {
            let l = label(r, c);
            ["search", "validation"]
                .into_iter()
                .flat_map(move |k| ["png", "svg"].map(|e| format!("{k}_{l}.{e}")))
                .collect::<Vec<_>>()
        })
        .collect();
    if let Ok(entries) = std::fs::read_dir(&out) {
        for e in entries.flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            if is_tune_plot(&n) && !ours.contains(&n) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    Ok(())
}
