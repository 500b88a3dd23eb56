//! What `pouch-mc tune` prints: a table for people, or one JSON object.

use serde_json::{Value, json};

use pouch_sim::RunStatus;

use crate::tune::objective::CandidateFigures;
use crate::tune::output::{gains_text, paired_text, show};
use crate::tune::run::TuneResult;

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

fn figures_json(f: &CandidateFigures) -> Value {
    let mut o = json!({
        "n": f.n,
        "objective_mm": finite(f.objective_mm),
        "rmse_p50_mm": finite(f.rmse_p50_mm),
        "rmse_p95_mm": finite(f.rmse_p95_mm),
        "fraction_ok": f.fraction_ok(),
        "fraction_ok_ci": [f.fraction_ok_ci.0, f.fraction_ok_ci.1],
        "feasible": f.feasible,
    });
    for s in RunStatus::ALL {
        o[format!("n_{}", s.as_str())] = json!(f.count(s));
    }
    o
}

fn gains_json(spec: &pouch_sim::controller::ControllerSpec) -> Value {
    Value::Object(
        spec.gains()
            .into_iter()
            .map(|(k, v)| (k.to_string(), json!(v)))
            .collect(),
    )
}

/// The result as one JSON object.
pub fn to_json(r: &TuneResult, out: &str) -> Value {
    let controllers: Vec<Value> = r
        .controllers
        .iter()
        .map(|c| {
            let best = &c.candidates[c.best];
            json!({
                "controller": r.study.controllers[c.tune.controller].kind().id(),
                "position": c.tune.controller + 1,
                "tuned": c.tune.ranges.iter().map(|g| json!({"gain": g.name, "low": g.low, "high": g.high, "scale": if g.log { "log" } else { "linear" }})).collect::<Vec<_>>(),
                "evaluations": c.candidates.len(),
                "pruned": c.pruned(),
                "stop": c.stop.as_str(),
                "winner": gains_json(&c.winner),
                "baseline": gains_json(&c.baseline),
                "search_best": figures_json(&best.figures),
                "validated_winner": figures_json(&c.winner_validated),
                "validated_baseline": figures_json(&c.baseline_validated),
                "winner_spectral_radius": c.winner_prediction.map(|p| p.rho_max),
                "baseline_spectral_radius": c.baseline_prediction.map(|p| p.rho_max),
                "paired": {
                    "n_pairs": c.paired.not_diverged.n_pairs,
                    "mean_rmse_diff_mm": finite(c.paired.not_diverged.mean_rmse_diff_mm),
                    "ci95_mm": [finite(c.paired.not_diverged.ci95_mm.0), finite(c.paired.not_diverged.ci95_mm.1)],
                    "fraction_tuned_lower": finite(c.paired.not_diverged.fraction_a_wins),
                },
                "at_bounds": c.at_bounds(),
                "verdict": c.verdict,
                "verdict_text": c.verdict.describe(),
            })
        })
        .collect();
    json!({
        "out": out,
        "provenance": r.provenance,
        "seconds": r.seconds,
        "controllers": controllers,
    })
}

/// A table for people.
pub fn to_table(r: &TuneResult, out: &str) -> String {
    let p = &r.provenance;
    let mut s = format!(
        "{}: tuned on {} samples, validated on {} fresh ones, in {:.1} s{} → {out}\n\
         objective: {} RMSE; constraint: lower end of the {} % Clopper–Pearson interval of the fraction ok ≥ {}\n",
        p.origin.study,
        p.samples,
        p.validation_samples,
        r.seconds,
        if p.complete {
            ""
        } else {
            " (INTERRUPTED: best so far)"
        },
        p.objective,
        100.0 * p.confidence,
        p.min_fraction_ok,
    );
    for c in &r.controllers {
        let kind = r.study.controllers[c.tune.controller].kind();
        let pruned = match (c.pruned(), r.settings.prune_rho) {
            (0, _) => String::new(),
            (n, Some(limit)) => format!(", {n} pruned (predicted ρ > {limit}, not simulated)"),
            (n, None) => format!(", {n} pruned"),
        };
        s.push_str(&format!(
            "\n{kind}: {} candidates ({}){pruned}; {}\n",
            c.candidates.len(),
            c.stop.as_str(),
            c.verdict.describe()
        ));
        let width = gains_text(&c.winner)
            .chars()
            .count()
            .max(gains_text(&c.baseline).chars().count());
        s.push_str(&format!(
            "  {:<10}  {:<width$} {:>12}  {:>8}  {:>5}  {:<14}  ρ\n",
            "", "gains", "objective mm", "p50 mm", "ok %", "[95 % CI]"
        ));
        for (name, spec, f, rho) in [
            ("tuned", &c.winner, &c.winner_validated, c.winner_prediction),
            (
                "baseline",
                &c.baseline,
                &c.baseline_validated,
                c.baseline_prediction,
            ),
        ] {
            s.push_str(&format!(
                "  {:<10}  {:<width$} {:>12}  {:>8}  {:>5.1}  [{:>5.1}, {:>5.1}]  {}\n",
                name,
                gains_text(spec),
                show(f.objective_mm),
                show(f.rmse_p50_mm),
                100.0 * f.fraction_ok(),
                100.0 * f.fraction_ok_ci.0,
                100.0 * f.fraction_ok_ci.1,
                rho.map(|p| format!("{:.3}", p.rho_max))
                    .unwrap_or("-".into())
            ));
        }
        if let Some(text) = paired_text(&c.paired) {
            s.push_str(&format!("  paired {text}\n"));
        }
        let edges = c.at_bounds();
        if !edges.is_empty() {
            s.push_str(&format!(
                "  note: {} — the optimum may lie beyond; widen the range\n",
                edges.join(", ")
            ));
        }
    }
    s
}
