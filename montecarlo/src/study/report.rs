//! What `pouch-mc run` and `merge` print: a table for people, or one JSON object.

use serde_json::{Value, json};

use pouch_sim::analysis::theory;

use crate::study::run::StudyResult;
use crate::study::stats::METRICS;

fn label(r: &StudyResult, index: usize) -> String {
    let kind = r.study.controllers[index].kind().id();
    let repeated = r
        .study
        .controllers
        .iter()
        .filter(|c| c.kind().id() == kind)
        .count()
        > 1;
    if repeated {
        format!("{kind}#{}", index + 1)
    } else {
        kind.to_string()
    }
}

/// The result as one JSON object.
pub fn to_json(r: &StudyResult, out: &str) -> Value {
    let p = &r.provenance;
    let controllers: Vec<Value> = r
        .summaries
        .iter()
        .map(|s| {
            let spec = &r.study.controllers[s.index];
            let mut o = json!({
                "controller": spec.kind().id(),
                "position": s.index + 1,
                "gains": spec.gains().into_iter().map(|(k, v)| (k.to_string(), json!(v))).collect::<serde_json::Map<_, _>>(),
                "n": s.n,
                "n_ok": s.n_ok,
                "n_diverged": s.n_failed[0],
                "n_oscillating": s.n_failed[1],
                "n_saturated": s.n_failed[2],
                "n_poor_tracking": s.n_failed[3],
                "n_not_diverged": s.n_not_diverged,
                "note": s.note(),
                "fraction_ok": s.fraction_ok,
                "fraction_ok_ci95": [s.fraction_ok_ci95.0, s.fraction_ok_ci95.1],
                "bound_rho_mm": theory::bound(spec, &r.study.model, &r.study.theory).map(|b| b.rho_m * 1e3),
            });
            for (k, m) in METRICS.iter().enumerate() {
                o[*m] = serde_json::to_value(s.metrics[k]).expect("serializes");
                o[format!("ok_{m}")] = serde_json::to_value(s.metrics_ok[k]).expect("serializes");
            }
            o
        })
        .collect();
    let paired: Vec<Value> = r
        .pairs
        .iter()
        .map(|q| {
            json!({
                "a": label(r, q.a), "b": label(r, q.b),
                "not_diverged": q.not_diverged, "ok": q.ok,
            })
        })
        .collect();
    json!({
        "study": p.origin.study, "study_sha256": p.origin.study_sha256, "seed": p.origin.seed, "samples": p.samples,
        "shard": p.shard, "samples_done": p.samples_done, "complete": p.complete,
        "seconds": r.seconds, "merged_shards": r.merged_shards, "reread": r.reread, "out": out,
        "controllers": controllers, "paired": paired, "warnings": p.warnings,
    })
}

/// The result as a table.
pub fn to_table(r: &StudyResult, out: &str) -> String {
    let mut s = title_line(r);
    s.push_str(&summary_lines(r));
    s.push_str(&failure_lines(r));
    s.push('\n');
    s.push_str(&pair_lines(r));
    s.push_str(&format!("\noutputs in {out}: runs.parquet, summary.parquet, paired.parquet, manifest.json, rmse_*.png/.svg\n"));
    s
}

/// The table's first line: the study, the samples done, the seed, the time or shards.
fn title_line(r: &StudyResult) -> String {
    let p = &r.provenance;
    format!(
        "study {}: {} of {} samples{}, seed {}, {}{}\n\n",
        p.origin.study,
        p.samples_done,
        p.end_sample - p.first_sample,
        p.shard
            .map(|[k, n]| format!(" (shard {k}/{n})"))
            .unwrap_or_default(),
        p.origin.seed,
        if r.merged_shards > 0 {
            format!("merged from {} shards", r.merged_shards)
        } else if r.reread {
            "read back from the finished run's folder".to_string()
        } else {
            format!("{:.1} s", r.seconds)
        },
        if p.complete {
            ""
        } else {
            "  — INTERRUPTED: partial results"
        }
    )
}

/// One line per controller: fraction ok with its interval, RMSE, max|e| and peak pressure.
fn summary_lines(r: &StudyResult) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "{:<14}{:>8} {:>17}  {:>10} {:>10} {:>10} {:>10}  {:>10} {:>10}  {:>10}  {:>10}\n",
        "controller",
        "ok %",
        "95% CI",
        "RMSE mean",
        "p50",
        "p95",
        "p99",
        "ok p50",
        "ok p95",
        "max|e| p95",
        "peak P p95"
    ));
    for sm in &r.summaries {
        let (rm, me, ok) = (&sm.metrics[0], &sm.metrics[2], &sm.metrics_ok[0]);
        let peak = sm.metrics[3].p95.max(sm.metrics[4].p95);
        s.push_str(&format!(
            "{:<14}{:>8.2} {:>17}  {:>10.5} {:>10.5} {:>10.5} {:>10.5}  {:>10.5} {:>10.5}  {:>10.4}  {:>10.1}\n",
            label(r, sm.index),
            100.0 * sm.fraction_ok,
            format!(
                "[{:.2}, {:.2}]",
                100.0 * sm.fraction_ok_ci95.0,
                100.0 * sm.fraction_ok_ci95.1
            ),
            rm.mean,
            rm.p50,
            rm.p95,
            rm.p99,
            ok.p50,
            ok.p95,
            me.p95,
            peak
        ));
    }
    s.push_str(
        "  (RMSE and max|e| in mm from t_on over the runs that did not diverge; ok p50/p95: over \
         the ok runs only; max|e| is often the drift at t_on, before the controller acts; peak P \
         p95: the larger of the two pouches' p95 peak pressures, mbar gauge)\n",
    );
    s
}

/// One line per controller with runs that were not ok: the count of each failure.
fn failure_lines(r: &StudyResult) -> String {
    let mut s = String::new();
    for sm in r.summaries.iter().filter(|sm| sm.n_ok < sm.n) {
        let [d, o, sat, t] = sm.n_failed;
        s.push_str(&format!(
            "  not ok, {}: {d} diverged, {o} oscillating, {sat} saturated, {t} poor tracking{}\n",
            label(r, sm.index),
            sm.note().map(|n| format!(" ({n})")).unwrap_or_default()
        ));
    }
    s
}

/// The paired comparisons: mean RMSE difference with its interval and who wins how often,
/// where neither diverged and where both are ok.
fn pair_lines(r: &StudyResult) -> String {
    let mut s = String::new();
    for q in &r.pairs {
        for (c, what) in [(&q.not_diverged, "neither diverged"), (&q.ok, "both ok")] {
            if c.n_pairs == 0 {
                s.push_str(&format!(
                    "{} − {}: no sample where {what}\n",
                    label(r, q.a),
                    label(r, q.b)
                ));
                continue;
            }
            s.push_str(&format!(
                "{} − {}: mean ΔRMSE {:+.5} mm [{:+.5}, {:+.5}] over {} samples where {what}; {} better in {:.1} %, {} in {:.1} %\n",
                label(r, q.a),
                label(r, q.b),
                c.mean_rmse_diff_mm,
                c.ci95_mm.0,
                c.ci95_mm.1,
                c.n_pairs,
                label(r, q.a),
                100.0 * c.fraction_a_wins,
                label(r, q.b),
                100.0 * c.fraction_b_wins
            ));
        }
    }
    s
}
