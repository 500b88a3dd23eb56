//! The plots of a tuning, per controller (PNG and SVG, the bundled font of [`crate::output::plots`]):
//!
//! - `search_<kind>`: the objective of every candidate over the evaluations, feasible ones as
//!   dots, infeasible or pruned ones as crosses along the top edge, and the best feasible so
//!   far as a line;
//! - `validation_<kind>`: the RMSE distributions of the winner and the baseline on the fresh
//!   samples (histograms on common bins; diverged runs are counted in the legend).

use plotters::coord::{CoordTranslate, Shift};
use plotters::prelude::*;

use pouch_sim::RunStatus;

use crate::McError;
use crate::output::plots::{histogram, register_font};
use crate::output::write::Staging;
use crate::tune::output::{label, show};
use crate::tune::run::{ControllerResult, TuneResult};

const BLUE: RGBColor = RGBColor(40, 100, 170);
const ORANGE: RGBColor = RGBColor(220, 120, 30);
const RED: RGBColor = RGBColor(190, 30, 30);

fn err(file: &str) -> impl Fn(String) -> McError + '_ {
    move |e| McError::Write {
        path: file.to_string(),
        source: std::io::Error::other(e),
    }
}

/// Draws the series' legend at `position`.
fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(position)
        .draw()
        .map_err(|e| e.to_string())
}

fn search_plot<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    r: &TuneResult,
    c: &ControllerResult,
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    area.fill(&WHITE).map_err(e)?;
    let objective: Vec<(f64, Option<f64>)> = c
        .candidates
        .iter()
        .enumerate()
        .map(|(i, k)| {
            let y = k.figures.objective_mm;
            ((i + 1) as f64, (k.figures.feasible && y > 0.0).then_some(y))
        })
        .collect();
    let ys: Vec<f64> = objective.iter().filter_map(|p| p.1).collect();
    // A linear axis over the feasible objectives, with a band on top for the others.
    let (lo, hi) = if ys.is_empty() {
        (0.0, 1.0)
    } else {
        let lo = ys.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = ys.iter().copied().fold(0.0, f64::max);
        let span = (hi - lo).max(0.05 * hi).max(1e-9);
        ((lo - 0.1 * span).max(0.0), hi + 0.35 * span)
    };
    let kind = r.study.controllers[c.tune.controller].kind();
    let title = format!(
        "{kind}: {} RMSE of {} candidates on {} samples",
        r.settings.objective.name(),
        c.candidates.len(),
        r.provenance.samples
    );
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(0.5..(c.candidates.len() as f64 + 0.5), lo..hi)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("evaluation")
        .y_desc(format!(
            "{} RMSE (mm), feasible candidates",
            r.settings.objective.name()
        ))
        .axis_desc_style(("sans-serif", 16))
        .label_style(("sans-serif", 13))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.4}"))
        .draw()
        .map_err(e)?;
    chart
        .draw_series(
            objective
                .iter()
                .filter_map(|(x, y)| y.map(|y| Circle::new((*x, y), 4, BLUE.filled()))),
        )
        .map_err(e)?
        .label("feasible candidate")
        .legend(|(x, y)| Circle::new((x + 8, y), 4, BLUE.filled()));
    chart
        .draw_series(
            objective
                .iter()
                .filter(|p| p.1.is_none())
                .map(|(x, _)| Cross::new((*x, hi - 0.04 * (hi - lo)), 4, RED.stroke_width(2))),
        )
        .map_err(e)?
        .label("misses the constraint (or pruned), drawn at the top")
        .legend(|(x, y)| Cross::new((x + 8, y), 4, RED.stroke_width(2)));
    let mut best = f64::INFINITY;
    let line: Vec<(f64, f64)> = objective
        .iter()
        .filter_map(|(x, y)| {
            if let Some(y) = y {
                best = best.min(*y);
            }
            best.is_finite().then_some((*x, best))
        })
        .collect();
    chart
        .draw_series(LineSeries::new(line, BLACK.stroke_width(2)))
        .map_err(e)?
        .label("best feasible so far")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK.stroke_width(2)));
    legend(&mut chart, SeriesLabelPosition::MiddleRight)?;
    area.present().map_err(e)
}

fn validation_plot<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    r: &TuneResult,
    c: &ControllerResult,
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    area.fill(&WHITE).map_err(e)?;
    let finite = |v: &[f64]| {
        v.iter()
            .copied()
            .filter(|x| x.is_finite())
            .collect::<Vec<_>>()
    };
    let w = finite(&c.winner_validated.rmse_sorted_mm);
    let b = finite(&c.baseline_validated.rmse_sorted_mm);
    let all: Vec<f64> = w.iter().chain(&b).copied().collect();
    let bins = 40;
    // Common bins: the histogram of both, then each counted into them.
    let edges = histogram(&all, bins);
    let count = |v: &[f64]| -> Vec<u32> {
        let mut n = vec![0u32; edges.len()];
        for x in v {
            if let Some(k) = edges.iter().position(|(a, z, _)| x >= a && x <= z) {
                n[k] += 1;
            }
        }
        n
    };
    let (wn, bn) = (count(&w), count(&b));
    let top = wn.iter().chain(&bn).copied().max().unwrap_or(1).max(1);
    let (lo, hi) = match (edges.first(), edges.last()) {
        (Some(a), Some(z)) => (a.0, z.1),
        _ => (0.0, 1.0),
    };
    let kind = r.study.controllers[c.tune.controller].kind();
    let title = format!(
        "{kind}: RMSE on {} fresh samples, tuned vs baseline",
        r.provenance.validation_samples
    );
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(lo..hi, 0u32..(top + top / 5 + 1))
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("RMSE of x_d − x from t_on (mm)")
        .y_desc("samples")
        .axis_desc_style(("sans-serif", 16))
        .label_style(("sans-serif", 13))
        .x_label_formatter(&|v| format!("{v:.4}"))
        .draw()
        .map_err(e)?;
    let label_of = |name: &str, f: &crate::tune::objective::CandidateFigures| {
        format!(
            "{name}: {} {} mm, {} diverged",
            r.settings.objective.name(),
            show(f.objective_mm),
            f.count(RunStatus::Diverged)
        )
    };
    for (counts, colour, text) in [
        (&bn, ORANGE, label_of("baseline", &c.baseline_validated)),
        (&wn, BLUE, label_of("tuned", &c.winner_validated)),
    ] {
        chart
            .draw_series(
                edges.iter().zip(counts.iter()).map(|(&(a, z, _), &n)| {
                    Rectangle::new([(a, 0), (z, n)], colour.mix(0.5).filled())
                }),
            )
            .map_err(e)?
            .label(text)
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 14, y + 5)], colour.mix(0.5).filled())
            });
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    area.present().map_err(e)
}

/// Stages the plots of every tuned controller into `set`.
pub fn draw(r: &TuneResult, set: &mut Staging) -> Result<(), McError> {
    register_font();
    for c in &r.controllers {
        let l = label(r, c);
        for ext in ["png", "svg"] {
            for kind in ["search", "validation"] {
                let file = format!("{kind}_{l}.{ext}");
                let tmp = set.path(&file)?;
                let result = match (ext, kind) {
                    ("png", "search") => search_plot(
                        &BitMapBackend::new(&tmp, (900, 540)).into_drawing_area(),
                        r,
                        c,
                    ),
                    ("png", _) => validation_plot(
                        &BitMapBackend::new(&tmp, (900, 540)).into_drawing_area(),
                        r,
                        c,
                    ),
                    (_, "search") => {
                        search_plot(&SVGBackend::new(&tmp, (900, 540)).into_drawing_area(), r, c)
                    }
                    _ => validation_plot(
                        &SVGBackend::new(&tmp, (900, 540)).into_drawing_area(),
                        r,
                        c,
                    ),
                };
                result.map_err(err(&file))?;
                set.sync(&file)?;
            }
        }
    }
    Ok(())
}
