//! What a gain-limit map writes and prints: `gain_map.parquet` (one row per controller and
//! cell, [`map_frame`]), `gain_limits.parquet` (the ok ranges of each gain, [`limits_frame`]),
//! the heatmaps ([`crate::map::heatmap`]), staged and committed with the manifest
//! ([`crate::output::folder`]), and the table ([`to_table`]) and JSON object ([`to_json`]) that
//! `pouch-mc` prints. Column meanings are the README's (Gain-limit maps).

use pouch_parquet::prelude::{Column, DataFrame, PolarsError};

use pouch_sim::RunStatus;

use crate::McError;
use crate::map::cell::{CellSummary, finite};
use crate::map::gain_limits::{GainLimit, OK_SHARE, OkRanges};
use crate::map::gain_map::MapResult;
use crate::study::run::polars_err;

/// `gain_map.parquet`: one row per (controller, cell).
pub fn map_frame(r: &MapResult) -> Result<DataFrame, PolarsError> {
    let mut cols = cell_columns(r);
    cols.extend(figure_columns(&r.cells));
    let (study, cells) = (&r.study, &r.cells);
    cols.push(Column::new(
        "dominant_failure".into(),
        cells
            .iter()
            .map(|s| s.dominant_failure().map(RunStatus::as_str))
            .collect::<Vec<Option<&str>>>(),
    ));
    cols.push(Column::new(
        "note".into(),
        cells
            .iter()
            .map(|s| s.note(&study.classify))
            .collect::<Vec<String>>(),
    ));
    DataFrame::new_infer_height(cols)
}

/// The columns that name each cell: its controller, position and swept knobs.
fn cell_columns(r: &MapResult) -> Vec<Column> {
    let study = &r.study;
    let cells = &r.cells;
    let mut cols = vec![
        Column::new(
            "controller".into(),
            cells
                .iter()
                .map(|s| study.controllers[s.cell.controller].kind().id())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "controller_position".into(),
            cells
                .iter()
                .map(|s| s.cell.controller as u32 + 1)
                .collect::<Vec<_>>(),
        ),
    ];
    for k in &r.sweep.knobs {
        cols.push(Column::new(
            k.as_str().into(),
            cells
                .iter()
                .map(|s| r.sweep.value(&s.cell, k))
                .collect::<Vec<_>>(),
        ));
    }
    cols
}

/// The columns of each cell's figures: counts, fraction ok, RMSE, oscillation, §8 bound and
/// prediction.
fn figure_columns(cells: &[CellSummary]) -> Vec<Column> {
    let f = |name: &str, g: &dyn Fn(&CellSummary) -> f64| {
        Column::new(name.into(), cells.iter().map(g).collect::<Vec<f64>>())
    };
    let fo = |name: &str, g: &dyn Fn(&CellSummary) -> Option<f64>| {
        Column::new(
            name.into(),
            cells.iter().map(g).collect::<Vec<Option<f64>>>(),
        )
    };
    let u = |name: &str, g: &dyn Fn(&CellSummary) -> u64| {
        Column::new(name.into(), cells.iter().map(g).collect::<Vec<u64>>())
    };
    let b = |name: &str, g: &dyn Fn(&CellSummary) -> Option<bool>| {
        Column::new(
            name.into(),
            cells.iter().map(g).collect::<Vec<Option<bool>>>(),
        )
    };
    vec![
        f("fraction_ok", &|s| s.fraction_ok()),
        f("fraction_ok_low", &|s| s.fraction_ok_ci.0),
        f("fraction_ok_high", &|s| s.fraction_ok_ci.1),
        b("cell_ok", &|s| Some(s.cell_ok)),
        u("n", &|s| s.n),
        u("n_ok", &|s| s.n_ok),
        u("n_diverged", &|s| s.n_diverged),
        u("n_oscillating", &|s| s.n_oscillating),
        u("n_saturated", &|s| s.n_saturated),
        u("n_poor_tracking", &|s| s.n_poor_tracking),
        fo("rmse_p50_mm", &|s| finite(s.rmse_p50_mm)),
        fo("rmse_p95_mm", &|s| finite(s.rmse_p95_mm)),
        fo("oscillation_hz", &|s| finite(s.oscillation_hz)),
        fo("oscillation_error_p50_mm", &|s| {
            finite(s.oscillation_error_p50_mm)
        }),
        fo("bound_rho_mm", &|s| s.bound.map(|b| b.rho_m * 1e3)),
        fo("alpha_min", &|s| s.bound.map(|b| b.alpha_min)),
        b("k2_exceeds_k1", &|s| s.bound.map(|b| b.k2_exceeds_k1)),
        b("conditions_met", &|s| s.bound.map(|b| b.conditions_met)),
        fo("spectral_radius", &|s| s.prediction.map(|p| p.rho_max)),
        fo("spectral_radius_median", &|s| {
            s.prediction.map(|p| p.rho_median)
        }),
        fo("predicted_hz", &|s| {
            s.prediction.and_then(|p| finite(p.frequency_hz))
        }),
        b("predicted_stable", &|s| s.prediction.map(|p| p.stable())),
        b("agreement", &|s| s.agreement()),
    ]
}

/// `gain_limits.parquet`: per controller, gain and setting of the other knobs.
pub fn limits_frame(r: &MapResult) -> Result<DataFrame, PolarsError> {
    let l = &r.limits;
    let mut cols = vec![
        Column::new(
            "controller".into(),
            l.iter()
                .map(|g| r.study.controllers[g.controller].kind().id())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "controller_position".into(),
            l.iter()
                .map(|g| g.controller as u32 + 1)
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "gain".into(),
            l.iter().map(|g| g.gain.as_str()).collect::<Vec<_>>(),
        ),
    ];
    for k in &r.sweep.knobs {
        cols.push(Column::new(
            k.as_str().into(),
            l.iter()
                .map(|g| g.others.iter().find(|(n, _)| n == k).map(|(_, v)| *v))
                .collect::<Vec<_>>(),
        ));
    }
    for (prefix, of) in [
        ("", (|g| &g.simulated) as fn(&GainLimit) -> &OkRanges),
        ("predicted_", |g| &g.predicted),
    ] {
        let col = |name: &str, f: &dyn Fn(&OkRanges) -> Option<f64>| {
            Column::new(
                format!("{prefix}{name}").into(),
                l.iter().map(|g| f(of(g))).collect::<Vec<_>>(),
            )
        };
        let flag = |name: &str, f: &dyn Fn(&OkRanges) -> bool| {
            Column::new(
                format!("{prefix}{name}").into(),
                l.iter().map(|g| f(of(g))).collect::<Vec<_>>(),
            )
        };
        cols.extend([
            col("ok_low", &|r| r.low),
            col("ok_high", &|r| r.high),
            Column::new(
                format!("{prefix}ok_ranges").into(),
                l.iter().map(|g| of(g).ranges_text()).collect::<Vec<_>>(),
            ),
            flag("fails_inside", &|r| r.fails_inside),
            flag("fails_below", &|r| r.fails_below),
            flag("fails_above", &|r| r.fails_above),
        ]);
    }
    cols.extend([
        Column::new(
            "grid_min".into(),
            l.iter().map(|g| g.grid_min).collect::<Vec<_>>(),
        ),
        Column::new(
            "grid_max".into(),
            l.iter().map(|g| g.grid_max).collect::<Vec<_>>(),
        ),
        Column::new(
            "verdict".into(),
            l.iter().map(|g| g.simulated.describe()).collect::<Vec<_>>(),
        ),
    ]);
    DataFrame::new_infer_height(cols)
}

/// Stages the tables and heatmaps and commits them with the manifest ([`crate::output::folder`]).
pub(crate) fn write_map(
    r: &MapResult,
    folder: &mut crate::output::folder::ResultFolder,
) -> Result<(), McError> {
    let prov = serde_json::to_string(&r.provenance).expect("serializes");
    let mut set = folder.staging();
    for (file, df) in [
        ("gain_map.parquet", map_frame(r)),
        ("gain_limits.parquet", limits_frame(r)),
    ] {
        let target = folder.path().join(file);
        let tmp = set.path(file)?;
        let mut df = df.map_err(polars_err(&target))?;
        crate::output::tables::write_parquet(&tmp, &mut df, &prov).map_err(polars_err(&target))?;
        set.sync(file)?;
    }
    crate::map::heatmap::draw_maps(r, folder.path(), &mut set)?;
    folder.commit(set, &r.provenance)
}

/// A table for people: one line per cell, then the gain limits.
pub fn to_table(r: &MapResult, out: &str) -> String {
    let mut s = String::new();
    let p = &r.provenance;
    s.push_str(&format!(
        "{}: {} cells × {} samples{} in {:.1} s → {out}\n",
        p.origin.study,
        p.cells_done,
        p.samples,
        if p.complete { "" } else { " (INTERRUPTED)" },
        r.seconds
    ));
    s.push_str("\ncontroller  cell                                  ok %  [95 % CI]      p95 RMSE mm   ρ       agree\n");
    for c in &r.cells {
        let axes = &r.sweep.axes[c.cell.controller];
        let cell = axes
            .iter()
            .zip(&c.cell.values)
            .map(|(a, v)| format!("{}={v}", a.name))
            .collect::<Vec<_>>()
            .join(" ");
        s.push_str(&format!(
            "{:<11} {:<37} {:>5.1} [{:>5.1}, {:>5.1}]  {:>11.4}   {:<7} {}\n",
            r.study.controllers[c.cell.controller].kind().id(),
            cell,
            100.0 * c.fraction_ok(),
            100.0 * c.fraction_ok_ci.0,
            100.0 * c.fraction_ok_ci.1,
            c.rmse_p95_mm,
            c.prediction
                .map(|p| format!("{:.3}", p.rho_max))
                .unwrap_or("-".into()),
            match c.agreement() {
                Some(true) => "yes",
                Some(false) => "NO",
                None => "-",
            }
        ));
    }
    s.push_str(&format!(
        "\ngain limits (grid values ok in ≥ {:.0} % of samples; predicted: ρ < 1)\n",
        100.0 * OK_SHARE
    ));
    for g in &r.limits {
        let others = g
            .others
            .iter()
            .map(|(n, v)| format!("{n}={v}"))
            .collect::<Vec<_>>()
            .join(" ");
        s.push_str(&format!(
            "{:<11} {:<6} at {:<24} {}; predicted stable on {}\n",
            r.study.controllers[g.controller].kind().id(),
            g.gain,
            others,
            g.simulated.describe(),
            g.predicted.ranges_text(),
        ));
    }
    s
}

/// One JSON object for scripts.
pub fn to_json(r: &MapResult, out: &str) -> String {
    let cells: Vec<serde_json::Value> = r
        .cells
        .iter()
        .map(|c| {
            let knobs: serde_json::Map<String, serde_json::Value> = r.sweep.axes[c.cell.controller]
                .iter()
                .zip(&c.cell.values)
                .map(|(a, v)| (a.name.clone(), serde_json::json!(v)))
                .collect();
            serde_json::json!({
                "controller": r.study.controllers[c.cell.controller].kind().id(),
                "knobs": knobs,
                "n": c.n,
                "fraction_ok": c.fraction_ok(),
                "fraction_ok_ci95": [c.fraction_ok_ci.0, c.fraction_ok_ci.1],
                "cell_ok": c.cell_ok,
                "n_diverged": c.n_diverged,
                "n_oscillating": c.n_oscillating,
                "n_saturated": c.n_saturated,
                "n_poor_tracking": c.n_poor_tracking,
                "dominant_failure": c.dominant_failure().map(RunStatus::as_str),
                "rmse_p50_mm": finite(c.rmse_p50_mm),
                "rmse_p95_mm": finite(c.rmse_p95_mm),
                "oscillation_hz": finite(c.oscillation_hz),
                "spectral_radius": c.prediction.map(|p| p.rho_max),
                "predicted_stable": c.prediction.map(|p| p.stable()),
                "agreement": c.agreement(),
                "note": c.note(&r.study.classify),
            })
        })
        .collect();
    let limits: Vec<serde_json::Value> = r
        .limits
        .iter()
        .map(|g| {
            let others: serde_json::Map<String, serde_json::Value> = g
                .others
                .iter()
                .map(|(n, v)| (n.clone(), serde_json::json!(v)))
                .collect();
            serde_json::json!({
                "controller": r.study.controllers[g.controller].kind().id(),
                "gain": g.gain,
                "at": others,
                "ok_low": g.simulated.low,
                "ok_high": g.simulated.high,
                "ok_ranges": g.simulated.ranges,
                "fails_inside": g.simulated.fails_inside,
                "fails_below": g.simulated.fails_below,
                "fails_above": g.simulated.fails_above,
                "predicted_ok_ranges": g.predicted.ranges,
                "verdict": g.simulated.describe(),
            })
        })
        .collect();
    serde_json::json!({
        "out": out,
        "provenance": r.provenance,
        "seconds": r.seconds,
        "cells": cells,
        "gain_limits": limits,
    })
    .to_string()
}
