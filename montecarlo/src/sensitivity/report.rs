//! The indices as a table: `sensitivity.parquet`, the text on stdout and `--json`.
//!
//! `sensitivity.parquet` has one row per (controller, output, factor): `controller`,
//! `controller_position`, `output`, `input`, `s1`, `s1_low`, `s1_high`, `st`, `st_low`,
//! `st_high`, the screening measures `mu_star` and `sigma` ([`super::screening`]; output
//! units), `n` (base points) and `note` (why an output has no indices; its numbers are then
//! null).

use pouch_parquet::prelude::{Column, DataFrame, PolarsError};
use serde_json::{Value, json};

use super::run::{IndexRow, SensitivityResult};
use super::screening::Screening;

/// A screening measure per row, null where it is not finite.
fn finite(rows: &[IndexRow], f: impl Fn(&Screening) -> f64) -> Vec<Option<f64>> {
    rows.iter()
        .map(|r| Some(f(&r.screening)).filter(|v| v.is_finite()))
        .collect()
}

/// The indices as a DataFrame.
pub fn indices_frame(rows: &[IndexRow], n: u64) -> Result<DataFrame, PolarsError> {
    let num = |f: &dyn Fn(&super::estimators::FactorIndices) -> f64| -> Vec<Option<f64>> {
        rows.iter()
            .map(|r| r.indices.as_ref().ok().map(f))
            .collect()
    };
    let cols = vec![
        Column::new(
            "controller".into(),
            rows.iter()
                .map(|r| r.controller.as_str())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "controller_position".into(),
            rows.iter().map(|r| r.position as u32).collect::<Vec<_>>(),
        ),
        Column::new(
            "output".into(),
            rows.iter().map(|r| r.output).collect::<Vec<_>>(),
        ),
        Column::new(
            "input".into(),
            rows.iter().map(|r| r.input.as_str()).collect::<Vec<_>>(),
        ),
        Column::new("s1".into(), num(&|i| i.s1.value)),
        Column::new("s1_low".into(), num(&|i| i.s1.low)),
        Column::new("s1_high".into(), num(&|i| i.s1.high)),
        Column::new("st".into(), num(&|i| i.st.value)),
        Column::new("st_low".into(), num(&|i| i.st.low)),
        Column::new("st_high".into(), num(&|i| i.st.high)),
        Column::new("mu_star".into(), finite(rows, |s| s.mu_star)),
        Column::new("sigma".into(), finite(rows, |s| s.sigma)),
        Column::new("n".into(), vec![n; rows.len()]),
        Column::new(
            "note".into(),
            rows.iter()
                .map(|r| r.indices.as_ref().err().map(|u| u.to_string()))
                .collect::<Vec<_>>(),
        ),
    ];
    DataFrame::new_infer_height(cols)
}

/// One line of what was run.
fn headline(r: &SensitivityResult, out: &str) -> String {
    let p = &r.provenance;
    let what = match (p.run.shard, r.merged_shards) {
        (Some([k, n]), _) => format!(
            "shard {k}/{n}: runs {}..{} (merge the shards for the indices)",
            p.run.first_sample, p.run.end_sample
        ),
        (None, 0) => String::new(),
        (None, m) => format!("{m} shards merged; "),
    };
    format!(
        "pouch-mc sensitivity: {} -> {out}\n{what}N = {} base points x {} = {} runs of {} \
         ({} done{}), {} inputs, seed {}, {:.1} s\n",
        p.run.origin.study,
        p.base_samples,
        p.factors.len() + 2,
        p.run.samples,
        match p.run.controllers.len() {
            1 => "1 controller".to_string(),
            n => format!("{n} controllers"),
        },
        p.run.samples_done,
        if p.run.complete {
            ""
        } else {
            ", INTERRUPTED: indices over the complete base points"
        },
        p.factors.len(),
        p.run.origin.seed,
        r.seconds
    )
}

/// The indices as text: per controller and output, S1 and ST with their intervals.
pub fn to_table(r: &SensitivityResult, out: &str) -> String {
    let mut s = headline(r, out);
    let width = r
        .rows
        .iter()
        .map(|x| x.input.len())
        .max()
        .unwrap_or(5)
        .max(5);
    let mut last = None;
    for row in &r.rows {
        let key = (row.position, row.output);
        if last != Some(key) {
            last = Some(key);
            s.push_str(&format!(
                "\n{} ({}), {}\n  {:width$}  {:>24}  {:>24}  {:>10}\n",
                row.controller, row.position, row.output, "input", "S1 [95 %]", "ST [95 %]", "mu*"
            ));
            if let Err(why) = row.indices {
                s.push_str(&format!("  no indices: {why}\n"));
            }
        }
        if let Ok(ix) = row.indices {
            let f = |e: super::estimators::Estimate| {
                format!("{:6.3} [{:6.3}, {:6.3}]", e.value, e.low, e.high)
            };
            s.push_str(&format!(
                "  {:width$}  {:>24}  {:>24}  {:>10.4}\n",
                row.input,
                f(ix.s1),
                f(ix.st),
                row.screening.mu_star
            ));
        }
    }
    s
}

/// The result as one JSON object: the provenance (without the study text), the output folder,
/// the wall time and the indices.
pub fn to_json(r: &SensitivityResult, out: &str) -> Value {
    let mut prov = serde_json::to_value(&r.provenance).expect("serializes");
    if let Some(m) = prov.as_object_mut() {
        m.remove("study_text");
    }
    let rows: Vec<Value> = r
        .rows
        .iter()
        .map(|row| {
            let (ix, note) = match &row.indices {
                Ok(i) => (Some(i), None),
                Err(u) => (None, Some(u.to_string())),
            };
            json!({
                "controller": row.controller,
                "controller_position": row.position,
                "output": row.output,
                "input": row.input,
                "s1": ix.map(|i| i.s1.value),
                "s1_low": ix.map(|i| i.s1.low),
                "s1_high": ix.map(|i| i.s1.high),
                "st": ix.map(|i| i.st.value),
                "st_low": ix.map(|i| i.st.low),
                "st_high": ix.map(|i| i.st.high),
                "mu_star": Some(row.screening.mu_star).filter(|v| v.is_finite()),
                "sigma": Some(row.screening.sigma).filter(|v| v.is_finite()),
                "note": note,
            })
        })
        .collect();
    json!({
        "out": out,
        "seconds": r.seconds,
        "merged_shards": r.merged_shards,
        "provenance": prov,
        "indices": rows,
    })
}
