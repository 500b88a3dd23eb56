//! `pouch-id grid`: the article's identification, a grid search over one parameter with every
//! other one fixed, as a curve of the fit's cost and of each channel's RMSE — for comparison
//! with [`crate::estimate::fit`].
//!
//! Output folder: `grid.parquet` (one row per grid value: `value`, `cost` = ½ Σ weighted
//! residuals², `chi2` = 2·cost / residuals, and one RMSE column per recording and channel) and
//! `grid.png`/`grid.svg` (position RMSE of each recording against the value, best marked).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use pouch_parquet::prelude::{Column, DataFrame};
use rayon::prelude::*;

use crate::command::cli::IdError;
use crate::estimate::problem::FitProblem;

/// One grid point.
#[derive(Debug, Clone, serde::Serialize)]
pub struct GridPoint {
    /// The parameter's value.
    pub value: f64,
    /// ½ Σ r², weighted as in the fit (NaN where the model could not be simulated).
    pub cost: f64,
    /// RMSE per recording and channel (mm, mbar).
    pub rmse: Vec<(String, f64)>,
}

/// The grid `from, from + step, …, ≤ to` (the end included within rounding).
pub fn grid_values(from: f64, to: f64, step: f64) -> Result<Vec<f64>, IdError> {
    if !(from.is_finite() && to.is_finite() && step.is_finite() && step > 0.0 && to >= from) {
        return Err(IdError::Usage(format!(
            "--from {from} --to {to} --step {step}: need finite from ≤ to and step > 0"
        )));
    }
    let n = ((to - from) / step + 1e-9).floor() as usize + 1;
    if n > 100_000 {
        return Err(IdError::Usage(format!("{n} grid points is too many")));
    }
    Ok((0..n).map(|i| from + i as f64 * step).collect())
}

/// Evaluates `problem` (one fitted name) at every value, in parallel.
pub fn run_grid(problem: &FitProblem, values: &[f64]) -> Vec<GridPoint> {
    values
        .par_iter()
        .map(|&v| {
            let theta = [v.ln()];
            let cost = problem
                .residuals(&theta)
                .map(|r| 0.5 * r.iter().map(|x| x * x).sum::<f64>())
                .unwrap_or(f64::NAN);
            let rmse = problem
                .params(&theta)
                .and_then(|p| problem.channel_rmse(&p))
                .unwrap_or_default();
            GridPoint {
                value: v,
                cost,
                rmse,
            }
        })
        .collect()
}

/// The best grid point (lowest cost).
pub fn best(points: &[GridPoint]) -> Option<&GridPoint> {
    points
        .iter()
        .filter(|p| p.cost.is_finite())
        .min_by(|a, b| a.cost.total_cmp(&b.cost))
}

/// A reduced χ² of the best point above this says the model does not fit the recordings
/// with the other parameters where they are (noise alone gives about 1).
pub const POOR_FIT_CHI2: f64 = 10.0;

/// What a reader of the grid should be warned of: a lowest cost on the grid's edge (the
/// minimum may lie beyond it), or a best point that still fits badly.
pub fn warnings(name: &str, points: &[GridPoint], residuals: usize) -> Vec<String> {
    let mut out = Vec::new();
    let Some(b) = best(points) else {
        out.push("no grid value could be simulated".into());
        return out;
    };
    let finite: Vec<&GridPoint> = points.iter().filter(|p| p.cost.is_finite()).collect();
    if finite.len() > 1 && (b.value == finite[0].value || b.value == finite[finite.len() - 1].value)
    {
        out.push(format!(
            "the lowest cost is at the grid's edge ({name} = {}): the minimum may lie beyond; \
             widen --from/--to",
            b.value
        ));
    }
    let chi2 = 2.0 * b.cost / residuals.max(1) as f64;
    if chi2 > POOR_FIT_CHI2 {
        out.push(format!(
            "χ²/n = {chi2:.1} at the lowest cost (about 1 for noise alone): with the other \
             parameters at their values (--params) the model does not fit these recordings"
        ));
    }
    out
}

/// The grid as a table; each channel's RMSE column is named by its recording's file stem
/// (`rmse step_up:x_mm`, [`crate::output::provenance::recording_names`]), its path is in the file's
/// metadata.
pub fn grid_frame(
    points: &[GridPoint],
    residuals: usize,
    recordings: &[String],
) -> Result<DataFrame, pouch_parquet::prelude::PolarsError> {
    let names = crate::output::provenance::recording_names(recordings);
    let column = |channel: &str| match channel.rsplit_once(':') {
        Some((path, ch)) => match recordings.iter().position(|r| r == path) {
            Some(k) => format!("rmse {}:{ch}", names[k]),
            None => format!("rmse {channel}"),
        },
        None => format!("rmse {channel}"),
    };
    let mut cols = vec![
        Column::new(
            "value".into(),
            points.iter().map(|p| p.value).collect::<Vec<_>>(),
        ),
        Column::new(
            "cost".into(),
            points.iter().map(|p| p.cost).collect::<Vec<_>>(),
        ),
        Column::new(
            "chi2".into(),
            points
                .iter()
                .map(|p| 2.0 * p.cost / residuals.max(1) as f64)
                .collect::<Vec<_>>(),
        ),
    ];
    if let Some(first) = points.iter().find(|p| !p.rmse.is_empty()) {
        for (k, (name, _)) in first.rmse.iter().enumerate() {
            cols.push(Column::new(
                column(name).as_str().into(),
                points
                    .iter()
                    .map(|p| p.rmse.get(k).map(|r| r.1))
                    .collect::<Vec<_>>(),
            ));
        }
    }
    DataFrame::new_infer_height(cols)
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    name: &str,
    points: &[GridPoint],
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let x_series: Vec<usize> = points
        .iter()
        .find(|p| !p.rmse.is_empty())
        .map(|p| {
            p.rmse
                .iter()
                .enumerate()
                .filter(|(_, r)| r.0.ends_with(":x_mm"))
                .map(|(k, _)| k)
                .collect()
        })
        .unwrap_or_default();
    let lo = points.first().map_or(0.0, |p| p.value);
    let hi = points.last().map_or(1.0, |p| p.value).max(lo + 1e-12);
    let top = points
        .iter()
        .flat_map(|p| x_series.iter().filter_map(|&k| p.rmse.get(k).map(|r| r.1)))
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
        * 1.1
        + 1e-12;
    let mut c = ChartBuilder::on(root)
        .caption(
            format!("grid search over {name}: position RMSE"),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(lo..hi, 0.0..top)
        .map_err(e)?;
    c.configure_mesh()
        .x_desc(name)
        .y_desc("RMSE of x (mm)")
        .axis_desc_style(("sans-serif", 14))
        .draw()
        .map_err(e)?;
    for (i, &k) in x_series.iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        let label = points
            .iter()
            .find_map(|p| p.rmse.get(k).map(|r| r.0.clone()))
            .unwrap_or_default();
        c.draw_series(LineSeries::new(
            points
                .iter()
                .filter_map(|p| p.rmse.get(k).map(|r| (p.value, r.1))),
            colour.stroke_width(2),
        ))
        .map_err(e)?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
    }
    if let Some(b) = best(points) {
        c.draw_series(LineSeries::new(
            [(b.value, 0.0), (b.value, top)],
            BLACK.mix(0.5),
        ))
        .map_err(e)?
        .label(format!("lowest weighted cost: {name} = {}", b.value))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.mix(0.5)));
    }
    c.configure_series_labels()
        .label_font(("sans-serif", 13))
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()
        .map_err(e)?;
    root.present().map_err(e)
}

/// Writes `grid.parquet` and the plot into `dir` (refusing existing files without `force`).
pub fn write_grid(
    dir: &Path,
    name: &str,
    points: &[GridPoint],
    residuals: usize,
    recordings: &[String],
    force: bool,
) -> Result<(), IdError> {
    let files = ["grid.parquet", "grid.png", "grid.svg"].map(|f| dir.join(f));
    if !force && let Some(f) = files.iter().find(|f| f.exists()) {
        return Err(IdError::Exists(f.display().to_string()));
    }
    let werr = |path: &Path, m: String| IdError::write_other(path, m);
    let folder = crate::output::folder::OutFolder::open(dir)?;
    if !force && let Some(f) = files.iter().find(|f| f.exists()) {
        return Err(IdError::Exists(f.display().to_string()));
    }
    let mut set = folder.staging();
    crate::output::report::register_font();
    let tmp = set.path("grid.parquet")?;
    let df =
        grid_frame(points, residuals, recordings).map_err(|e| werr(&files[0], e.to_string()))?;
    let provenance = crate::output::provenance::provenance(
        "grid",
        recordings,
        serde_json::json!({ "parameter": name, "values": points.len() }),
    );
    crate::output::report::write_parquet(&tmp, &files[0], &df, &provenance)?;
    set.sync("grid.parquet")?;
    let tmp = set.path("grid.png")?;
    {
        let root = BitMapBackend::new(&tmp, (820, 500)).into_drawing_area();
        draw(&root, name, points).map_err(|m| werr(&files[1], m))?;
    }
    set.sync("grid.png")?;
    let tmp = set.path("grid.svg")?;
    {
        let root = SVGBackend::new(&tmp, (820, 500)).into_drawing_area();
        draw(&root, name, points).map_err(|m| werr(&files[2], m))?;
    }
    set.sync("grid.svg")?;
    folder.commit(set)
}

/// A table for people.
pub fn grid_table(name: &str, points: &[GridPoint], residuals: usize) -> String {
    let mut s = format!(
        "{:>12}  {:>12}  {:>8}  position RMSE (mm) per recording\n",
        name, "cost", "χ²/n"
    );
    let b = best(points).map(|b| b.value);
    for p in points {
        let xs: Vec<String> = p
            .rmse
            .iter()
            .filter(|r| r.0.ends_with(":x_mm"))
            .map(|r| format!("{:.5}", r.1))
            .collect();
        s.push_str(&format!(
            "{:>12.6}  {:>12.2}  {:>8.3}  {}{}\n",
            p.value,
            p.cost,
            2.0 * p.cost / residuals.max(1) as f64,
            xs.join("  "),
            if Some(p.value) == b {
                "   ← lowest cost"
            } else {
                ""
            }
        ));
    }
    for w in warnings(name, points, residuals) {
        s.push_str(&format!("warning: {w}\n"));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_values_include_the_end() {
        let v = grid_values(1.0, 5.0, 0.1).unwrap();
        assert_eq!(v.len(), 41);
        assert!((v[40] - 5.0).abs() < 1e-9);
        assert!(grid_values(2.0, 1.0, 0.1).is_err());
        assert!(grid_values(1.0, 2.0, 0.0).is_err());
    }

    #[test]
    fn a_minimum_on_the_edge_or_a_poor_fit_is_warned_of() {
        let point = |value: f64, cost: f64| GridPoint {
            value,
            cost,
            rmse: Vec::new(),
        };
        // 100 residuals: χ²/n = cost / 50.
        let inside = [point(1.0, 80.0), point(2.0, 50.0), point(3.0, 70.0)];
        assert!(warnings("nu", &inside, 100).is_empty());
        let edge = [point(1.0, 80.0), point(2.0, 70.0), point(3.0, 50.0)];
        let w = warnings("nu", &edge, 100);
        assert!(
            w.len() == 1 && w[0].contains("grid's edge (nu = 3)"),
            "{w:?}"
        );
        // The last finite point counts as the edge when later ones failed.
        let failed_end = [point(1.0, 80.0), point(2.0, 50.0), point(3.0, f64::NAN)];
        assert_eq!(warnings("nu", &failed_end, 100).len(), 1);
        let poor = [point(1.0, 900.0), point(2.0, 800.0), point(3.0, 900.0)];
        let w = warnings("nu", &poor, 100);
        assert!(w.len() == 1 && w[0].contains("χ²/n = 16.0"), "{w:?}");
    }
}
