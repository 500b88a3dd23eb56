//! Bar charts of the indices, one per controller (`sensitivity_<controller>.png`, `.svg`): a
//! panel per output, for each factor its first-order index S1 (blue) and total index ST
//! (orange) with their 95 % bootstrap intervals as whiskers.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use pouch_sim::config::study::Study;

use super::run::{IndexRow, OUTPUTS, SensitivityProvenance};
use crate::McError;
use crate::output::plots::{controller_file_name, draw_err, register_font};
use crate::output::write::Staging;

const S1_COLOUR: RGBColor = RGBColor(40, 100, 170);
const ST_COLOUR: RGBColor = RGBColor(230, 130, 30);

/// The chart file names of `study`'s controllers.
pub fn chart_names(study: &Study) -> Vec<String> {
    (0..study.controllers.len())
        .flat_map(|c| ["png", "svg"].map(|ext| controller_file_name(study, c, "sensitivity", ext)))
        .collect()
}

/// Whether `name` is one of the charts an analysis writes (of any study).
pub fn is_chart(name: &str) -> bool {
    name.starts_with("sensitivity_")
        && !name.starts_with("sensitivity_runs")
        && (name.ends_with(".png") || name.ends_with(".svg"))
}

/// The charts already in `out`.
pub fn earlier_charts(out: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(out) else {
        return Vec::new();
    };
    let mut found: Vec<PathBuf> = entries
        .flatten()
        .filter(|e| is_chart(&e.file_name().to_string_lossy()))
        .map(|e| e.path())
        .collect();
    found.sort();
    found
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    output: &str,
    rows: &[&IndexRow],
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let k = rows.len().max(1) as f64;
    let mut chart = ChartBuilder::on(area)
        .caption(output, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(8)
        .y_label_area_size(44)
        .build_cartesian_2d(-0.5..k - 0.5, -0.15..1.05)
        .map_err(e)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_labels(12)
        .y_desc("index")
        .label_style(("sans-serif", 12))
        .y_label_formatter(&|v| {
            if *v < -0.01 {
                String::new()
            } else {
                format!("{v:.1}")
            }
        })
        .draw()
        .map_err(e)?;
    let label = ("sans-serif", 12)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Top));
    if let Some(Err(why)) = rows.first().map(|r| r.indices) {
        let note = ("sans-serif", 15)
            .into_font()
            .color(&RGBColor(150, 30, 30))
            .pos(Pos::new(HPos::Center, VPos::Center));
        chart
            .draw_series([Text::new(
                format!("no indices: {why}"),
                ((k - 1.0) / 2.0, 0.5),
                note,
            )])
            .map_err(e)?;
    }
    for (x, r) in rows.iter().enumerate() {
        let x = x as f64;
        chart
            .draw_series([Text::new(r.input.clone(), (x, -0.03), label.clone())])
            .map_err(e)?;
        let Ok(ix) = r.indices else { continue };
        for (est, colour, left) in [(ix.s1, S1_COLOUR, x - 0.38), (ix.st, ST_COLOUR, x + 0.02)] {
            let clip = |v: f64| v.clamp(-0.02, 1.05);
            chart
                .draw_series([Rectangle::new(
                    [(left, 0.0), (left + 0.36, clip(est.value))],
                    colour.mix(0.8).filled(),
                )])
                .map_err(e)?;
            if est.low.is_finite() && est.high.is_finite() {
                let mid = left + 0.18;
                chart
                    .draw_series([PathElement::new(
                        vec![(mid, clip(est.low)), (mid, clip(est.high))],
                        BLACK.stroke_width(2),
                    )])
                    .map_err(e)?;
            }
        }
    }
    Ok(())
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    rows: &[&IndexRow],
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let root = root.titled(title, ("sans-serif", 20)).map_err(e)?;
    let (body, legend) = root.split_vertically(root.dim_in_pixel().1 - 28);
    for (area, output) in body.split_evenly((2, 2)).iter().zip(OUTPUTS) {
        let mine: Vec<&IndexRow> = rows
            .iter()
            .copied()
            .filter(|r| r.output == output)
            .collect();
        panel(area, output, &mine)?;
    }
    let style = ("sans-serif", 14).into_font();
    for (i, (text, colour)) in [
        ("S1: first order", S1_COLOUR),
        ("ST: total (whiskers: 95 % bootstrap interval)", ST_COLOUR),
    ]
    .into_iter()
    .enumerate()
    {
        let x = 20 + i as i32 * 220;
        legend
            .draw(&Rectangle::new([(x, 6), (x + 14, 20)], colour.filled()))
            .map_err(e)?;
        legend
            .draw(&Text::new(text, (x + 20, 6), style.clone()))
            .map_err(e)?;
    }
    root.present().map_err(e)
}

/// Stages every controller's chart into `set`.
pub fn draw_charts(
    study: &Study,
    rows: &[IndexRow],
    provenance: &SensitivityProvenance,
    set: &mut Staging,
) -> Result<(), McError> {
    register_font();
    for (c, spec) in study.controllers.iter().enumerate() {
        let mine: Vec<&IndexRow> = rows.iter().filter(|r| r.position == c + 1).collect();
        let title = format!(
            "{}: Sobol' indices, N = {} base points, {} runs",
            spec.kind().id(),
            provenance.base_samples,
            provenance.run.samples_done
        );
        for ext in ["png", "svg"] {
            let name = controller_file_name(study, c, "sensitivity", ext);
            let tmp = set.path(&name)?;
            let size = (1200, 860);
            let result = if ext == "png" {
                draw(
                    &BitMapBackend::new(&tmp, size).into_drawing_area(),
                    &title,
                    &mine,
                )
            } else {
                draw(
                    &SVGBackend::new(&tmp, size).into_drawing_area(),
                    &title,
                    &mine,
                )
            };
            result.map_err(draw_err(Path::new(&name)))?;
            set.sync(&name)?;
        }
    }
    Ok(())
}
