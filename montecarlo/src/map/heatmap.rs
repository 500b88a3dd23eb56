//! Heatmaps of a gain map (PNG and SVG), one per controller and setting of its third and
//! further axes: the first gain across, the sampling period (or the second axis) up. Only the
//! **ok** cells (≥ 95 % of samples ok) are coloured, by their p95 RMSE (log scale, viridis);
//! the others are a neutral grey with the letter of their dominant failure (D diverged,
//! O oscillating, S saturated, T poor tracking). Every cell shows its share of ok samples and
//! the 95 % interval of that share, with `?` where the interval straddles the 95 % line (the
//! verdict could go either way with more samples); the title gives the samples per cell and
//! says when no cell is ok. A red frame marks a cell predicted unstable (ρ ≥ 1), `!` a
//! disagreement of prediction and simulation. On an `alpha` axis the article's condition
//! `α > α_min` (MODEL.md §8) is drawn as a dashed line, interpolated between grid values on a
//! log scale. A controller that the sweep gives no axis has a single cell and no heatmap.

use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;
use plotters::style::text_anchor;

use crate::McError;
use crate::map::gain_limits::OK_SHARE;
use crate::map::gain_map::{CellSummary, MapResult};
use crate::map::sweep::Axis;

/// One figure: which axes go across and up, and the cells at one setting of the others.
struct Figure<'a> {
    title: String,
    file: String,
    x_name: String,
    x_values: Vec<f64>,
    y_name: String,
    y_values: Vec<f64>,
    cells: Vec<(usize, usize, &'a CellSummary)>,
}

fn draw_err(path: &Path) -> impl Fn(String) -> McError + '_ {
    move |e| McError::Write {
        path: path.display().to_string(),
        source: std::io::Error::other(e),
    }
}

fn sorted(values: &[f64]) -> Vec<f64> {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v
}

fn fmt(v: f64) -> String {
    if v != 0.0 && (v.abs() < 1e-4 || v.abs() >= 1e5) {
        format!("{v:.1e}")
    } else {
        format!("{}", (v * 1e7).round() / 1e7)
    }
}

/// Which axes of a controller's figures go across (the first gain, else the first axis) and
/// up (`ts`, else another axis, if any), and the rest (one figure per setting of them).
fn layout(axes: &[Axis]) -> (usize, Option<usize>, Vec<usize>) {
    let x = axes.iter().position(|a| a.gain).unwrap_or(0);
    let y = axes
        .iter()
        .position(|a| a.name == "ts")
        .filter(|&i| i != x)
        .or_else(|| (0..axes.len()).find(|&i| i != x));
    let rest: Vec<usize> = (0..axes.len())
        .filter(|&i| i != x && Some(i) != y)
        .collect();
    (x, y, rest)
}

/// A figure's title: the controller, the setting of the other axes, what is coloured (or that
/// nothing is), and the samples per cell.
fn title(kind: &str, label: &[String], none_ok: bool, n: &str) -> String {
    format!(
        "{kind}{}: {}, n = {n} per cell",
        if label.is_empty() {
            String::new()
        } else {
            format!(" ({})", label.join(", "))
        },
        if none_ok {
            "NO OK CELL (≥ 95 % of samples ok)"
        } else {
            "p95 RMSE of ok cells, % of samples ok"
        }
    )
}

fn figures(r: &MapResult) -> Vec<Figure<'_>> {
    let mut out = Vec::new();
    for (c, axes) in r.sweep.axes.iter().enumerate() {
        if axes.is_empty() {
            // Nothing swept for this controller: one cell, nothing to map.
            continue;
        }
        let kind = r.study.controllers[c].kind().id();
        let (x, y, rest) = layout(axes);
        let mine: Vec<&CellSummary> = r.cells.iter().filter(|s| s.cell.controller == c).collect();
        // Settings of the remaining axes, in first-seen order.
        let mut settings: Vec<Vec<f64>> = Vec::new();
        for s in &mine {
            let key: Vec<f64> = rest.iter().map(|&i| s.cell.values[i]).collect();
            if !settings.contains(&key) {
                settings.push(key);
            }
        }
        let xs = sorted(&axes[x].values);
        let ys = y.map(|y| sorted(&axes[y].values)).unwrap_or(vec![0.0]);
        for key in settings {
            let label: Vec<String> = rest
                .iter()
                .zip(&key)
                .map(|(&i, v)| format!("{}={}", axes[i].name, fmt(*v)))
                .collect();
            let cells: Vec<(usize, usize, &CellSummary)> = mine
                .iter()
                .filter(|s| rest.iter().zip(&key).all(|(&i, v)| s.cell.values[i] == *v))
                .map(|s| {
                    let i = xs
                        .iter()
                        .position(|v| *v == s.cell.values[x])
                        .expect("on grid");
                    let j = y
                        .map(|y| {
                            ys.iter()
                                .position(|v| *v == s.cell.values[y])
                                .expect("grid")
                        })
                        .unwrap_or(0);
                    (i, j, *s)
                })
                .collect();
            let suffix = if label.is_empty() {
                String::new()
            } else {
                format!("_{}", label.join("_"))
            };
            let none_ok = !cells.iter().any(|c| c.2.cell_ok);
            out.push(Figure {
                title: title(kind, &label, none_ok, &cells_n(&cells)),
                file: format!("map_{}_{kind}{suffix}", c + 1),
                x_name: axes[x].name.clone(),
                x_values: xs.clone(),
                y_name: y.map(|y| axes[y].name.clone()).unwrap_or_default(),
                y_values: ys.clone(),
                cells,
            });
        }
    }
    out
}

/// The samples per cell (a range when cells differ, as after an interrupt).
fn cells_n(cells: &[(usize, usize, &CellSummary)]) -> String {
    let lo = cells.iter().map(|c| c.2.n).min().unwrap_or(0);
    let hi = cells.iter().map(|c| c.2.n).max().unwrap_or(0);
    if lo == hi {
        lo.to_string()
    } else {
        format!("{lo}–{hi}")
    }
}

/// Position of `v` on an index axis of sorted grid `values` (cell centres at i + 0.5),
/// interpolated on a log scale; `None` outside the grid's span.
fn position(values: &[f64], v: f64) -> Option<f64> {
    if !(v.is_finite() && v > 0.0) || values.iter().any(|g| *g <= 0.0) {
        return None;
    }
    if values.len() == 1 {
        return None;
    }
    for k in 0..values.len() - 1 {
        let (a, b) = (values[k], values[k + 1]);
        if v >= a && v <= b {
            let f = (v.ln() - a.ln()) / (b.ln() - a.ln());
            return Some(k as f64 + 0.5 + f);
        }
    }
    None
}

fn failure_mark(s: &CellSummary) -> &'static str {
    s.dominant_failure().map_or("", |f| f.letter())
}

/// Whether the 95 % interval of the cell's fraction ok straddles the ok line.
fn straddles(s: &CellSummary) -> bool {
    s.fraction_ok_ci.0 < OK_SHARE && s.fraction_ok_ci.1 >= OK_SHARE
}

/// The colour of a cell: by p95 RMSE if it is ok, else the neutral fill.
fn cell_value(s: &CellSummary) -> f64 {
    if s.cell_ok { s.rmse_p95_mm } else { f64::NAN }
}

/// `v` to three significant digits, without an exponent (0.0525, 1.11, 12.3).
fn three_digits(v: f64) -> String {
    let decimals = (2 - v.abs().log10().floor() as i32).clamp(0, 12) as usize;
    format!("{v:.decimals$}")
}

/// The text of a drawing error.
fn area_err<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> String {
    e.to_string()
}

/// The chart of a figure: one unit square per cell.
type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The colour scale, spanning the log10 p95 RMSE of the ok cells (none: both infinite).
#[derive(Clone, Copy)]
struct Scale {
    lo: f64,
    hi: f64,
}

impl Scale {
    /// The scale of the ok cells of `f`; the others are not coloured at all.
    fn of(f: &Figure) -> Self {
        let logs: Vec<f64> = f
            .cells
            .iter()
            .map(|c| cell_value(c.2))
            .filter(|v| v.is_finite() && *v > 0.0)
            .map(f64::log10)
            .collect();
        Self {
            lo: logs.iter().copied().fold(f64::INFINITY, f64::min),
            hi: logs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }

    /// The colour of `v` (a cell's [`cell_value`]): viridis on the log scale, grey for NaN.
    fn colour(self, v: f64) -> RGBColor {
        if !(v.is_finite() && v > 0.0) {
            return RGBColor(215, 215, 215);
        }
        let t = if self.hi > self.lo {
            ((v.log10() - self.lo) / (self.hi - self.lo)).clamp(0.0, 1.0)
        } else {
            0.5
        };
        ViridisRGB::get_color(t)
    }
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, f: &Figure) -> Result<(), String> {
    root.fill(&WHITE).map_err(area_err)?;
    let (nx, ny) = (f.x_values.len() as f64, f.y_values.len() as f64);
    let scale = Scale::of(f);
    let (plot, legend) = root.split_horizontally(root.dim_in_pixel().0 as i32 - 190);
    let mut chart = ChartBuilder::on(&plot)
        .caption(&f.title, ("sans-serif", 17))
        .margin(12)
        .x_label_area_size(56)
        .y_label_area_size(72)
        .build_cartesian_2d(0f64..nx, 0f64..ny)
        .map_err(area_err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(0)
        .y_labels(0)
        .x_desc(f.x_name.as_str())
        .y_desc(if f.y_name == "ts" {
            "ts (s)"
        } else {
            f.y_name.as_str()
        })
        .axis_desc_style(("sans-serif", 16))
        .draw()
        .map_err(area_err)?;
    draw_cells(&mut chart, f, scale)?;
    draw_alpha_min(&mut chart, f)?;
    // Cell labels last, over the α_min line.
    draw_cell_labels(&mut chart, f, scale)?;
    draw_grid_labels(&plot, &chart, f)?;
    draw_legend(&legend, scale)?;
    root.present().map_err(area_err)
}

/// Each cell's fill, and a red frame where it is predicted unstable.
fn draw_cells<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    f: &Figure,
    scale: Scale,
) -> Result<(), String> {
    for (i, j, s) in &f.cells {
        let (x, y) = (*i as f64, *j as f64);
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(x, y), (x + 1.0, y + 1.0)],
                scale.colour(cell_value(s)).filled(),
            )))
            .map_err(area_err)?;
        if s.prediction.is_some_and(|p| !p.stable()) {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x + 0.04, y + 0.04), (x + 0.96, y + 0.96)],
                    RED.stroke_width(3),
                )))
                .map_err(area_err)?;
        }
    }
    Ok(())
}

/// The §8 condition α > α_min, where α runs across: a dashed line per row.
fn draw_alpha_min<DB: DrawingBackend>(chart: &mut Chart<'_, DB>, f: &Figure) -> Result<(), String> {
    if f.x_name != "alpha" {
        return Ok(());
    }
    for j in 0..f.y_values.len() {
        let Some(a_min) = f
            .cells
            .iter()
            .find(|c| c.1 == j)
            .and_then(|c| c.2.bound.map(|b| b.alpha_min))
        else {
            continue;
        };
        if let Some(px) = position(&f.x_values, a_min) {
            chart
                .draw_series(DashedLineSeries::new(
                    [(px, j as f64), (px, j as f64 + 1.0)],
                    6,
                    4,
                    BLACK.stroke_width(3),
                ))
                .map_err(area_err)?;
        }
    }
    Ok(())
}

/// A text style of `size` points, centred on its position.
fn centred(size: u32) -> TextStyle<'static> {
    TextStyle::from(("sans-serif", size).into_font()).pos(text_anchor::Pos::new(
        text_anchor::HPos::Center,
        text_anchor::VPos::Center,
    ))
}

/// Each cell's % ok (with its failure letter and `!`) over its interval (with `?`), in white
/// on dark fills.
fn draw_cell_labels<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    f: &Figure,
    scale: Scale,
) -> Result<(), String> {
    for (i, j, s) in &f.cells {
        let (x, y) = (*i as f64, *j as f64);
        let t = if v_brightness(scale.colour(cell_value(s))) < 0.5 {
            WHITE
        } else {
            BLACK
        };
        let label = format!(
            "{:.0}%{}{}",
            100.0 * s.fraction_ok(),
            failure_mark(s),
            if s.agreement() == Some(false) {
                "!"
            } else {
                ""
            }
        );
        let interval = format!(
            "[{:.0}–{:.0}]{}",
            100.0 * s.fraction_ok_ci.0,
            100.0 * s.fraction_ok_ci.1,
            if straddles(s) { "?" } else { "" }
        );
        chart
            .draw_series([
                Text::new(label, (x + 0.5, y + 0.62), centred(14).color(&t)),
                Text::new(interval, (x + 0.5, y + 0.32), centred(11).color(&t)),
            ])
            .map_err(area_err)?;
    }
    Ok(())
}

/// The grid values under and beside the cells.
fn draw_grid_labels<DB: DrawingBackend>(
    plot: &DrawingArea<DB, Shift>,
    chart: &Chart<'_, DB>,
    f: &Figure,
) -> Result<(), String> {
    let label_style = TextStyle::from(("sans-serif", 13).into_font()).pos(text_anchor::Pos::new(
        text_anchor::HPos::Center,
        text_anchor::VPos::Top,
    ));
    for (i, v) in f.x_values.iter().enumerate() {
        let (px, py) = chart.backend_coord(&(i as f64 + 0.5, 0.0));
        plot.draw(&Text::new(fmt(*v), (px, py + 6), label_style.clone()))
            .map_err(area_err)?;
    }
    let ylabel = TextStyle::from(("sans-serif", 13).into_font()).pos(text_anchor::Pos::new(
        text_anchor::HPos::Right,
        text_anchor::VPos::Center,
    ));
    if !f.y_name.is_empty() {
        for (j, v) in f.y_values.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(0.0, j as f64 + 0.5));
            plot.draw(&Text::new(fmt(*v), (px - 6, py), ylabel.clone()))
                .map_err(area_err)?;
        }
    }
    Ok(())
}

/// What the legend says under its colour bar.
const LEGEND_NOTES: [&str; 12] = [
    "colour: p95 RMSE (log),",
    "  ok cells only",
    "grey: not ok (< 95 %);",
    "  letter = main failure",
    "% = samples ok",
    "[a–b] its 95 % interval,",
    "  ? straddles 95 %",
    "D diverged, O oscillating,",
    "S saturated, T poor tracking",
    "! disagrees with ρ",
    "red: predicted unstable",
    "dashes: α = α_min (§8)",
];

/// The legend: the colour scale with five ticks (none without an ok cell), and the marks.
fn draw_legend<DB: DrawingBackend>(
    legend: &DrawingArea<DB, Shift>,
    scale: Scale,
) -> Result<(), String> {
    let Scale { lo, hi } = scale;
    let lg = legend.margin(40, 40, 10, 10);
    let (_, h) = lg.dim_in_pixel();
    let bar_h = (h as i32 - 250).max(60);
    // No ok cell: nothing is coloured, so no colour bar.
    for k in (0..bar_h).filter(|_| hi.is_finite()) {
        let t = 1.0 - k as f64 / bar_h as f64;
        lg.draw(&Rectangle::new(
            [(0, k), (22, k + 1)],
            ViridisRGB::get_color(t).filled(),
        ))
        .map_err(area_err)?;
    }
    let small = ("sans-serif", 12).into_font();
    if hi.is_finite() {
        // Five ticks, evenly spaced in log RMSE.
        let ticks = if hi > lo { 4 } else { 0 };
        for k in 0..=ticks {
            let share = if ticks == 0 {
                0.0
            } else {
                k as f64 / ticks as f64
            };
            let value = 10f64.powf(hi - share * (hi - lo));
            let y = (share * (bar_h - 12) as f64) as i32;
            lg.draw(&Text::new(
                format!("{} mm", three_digits(value)),
                (26, y),
                small.clone(),
            ))
            .map_err(area_err)?;
        }
    }
    for (k, n) in LEGEND_NOTES.iter().enumerate() {
        lg.draw(&Text::new(
            *n,
            (0, bar_h + 14 + 18 * k as i32),
            small.clone(),
        ))
        .map_err(area_err)?;
    }
    Ok(())
}

fn v_brightness(c: RGBColor) -> f64 {
    (0.299 * c.0 as f64 + 0.587 * c.1 as f64 + 0.114 * c.2 as f64) / 255.0
}

/// Whether `name` is a heatmap file this module writes.
pub fn is_heatmap(name: &str) -> bool {
    name.starts_with("map_") && (name.ends_with(".png") || name.ends_with(".svg"))
}

/// Draws every heatmap of `r` as PNG and SVG into `set`, a staging in folder `out`.
pub fn draw_maps(
    r: &MapResult,
    out: &Path,
    set: &mut crate::output::write::Staging,
) -> Result<(), McError> {
    crate::output::plots::register_font();
    for f in figures(r) {
        let size = (
            (190 + 120 + 90 * f.x_values.len() as u32).max(840),
            (140 + 60 * f.y_values.len() as u32).max(420),
        );
        let png = out.join(format!("{}.png", f.file));
        let tmp = set.path(&format!("{}.png", f.file))?;
        {
            let root = BitMapBackend::new(&tmp, size).into_drawing_area();
            draw(&root, &f).map_err(draw_err(&png))?;
        }
        set.sync(&format!("{}.png", f.file))?;
        let svg = out.join(format!("{}.svg", f.file));
        let tmp = set.path(&format!("{}.svg", f.file))?;
        {
            let root = SVGBackend::new(&tmp, size).into_drawing_area();
            draw(&root, &f).map_err(draw_err(&svg))?;
        }
        set.sync(&format!("{}.svg", f.file))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::gain_map::MapProvenance;
    use crate::map::sweep::Sweep;
    use pouch_sim::config::study::Study;

    /// A map of `text`'s sweep whose cells have `n_ok` of `n` samples ok, in cell order.
    fn map(text: &str, n: u64, n_ok: &[u64]) -> MapResult {
        let study = Study::from_str(text, "m.toml").unwrap();
        let sweep = Sweep::from_study(&study).unwrap().unwrap();
        let cells = sweep
            .cells()
            .into_iter()
            .zip(n_ok)
            .map(|(cell, &k)| CellSummary::for_test(cell, n, k))
            .collect();
        MapResult {
            study,
            sweep,
            cells,
            limits: Vec::new(),
            provenance: MapProvenance {
                origin: crate::output::origin::Origin::new("pouch-mc", "m.toml", "", 1),
                samples: n,
                cells: 0,
                cells_done: 0,
                complete: true,
                warnings: Vec::new(),
            },
            seconds: 0.0,
        }
    }

    const TWO: &str = "[run]\ntime = \"digital\"\n[[controller]]\nkind = \"simplified\"\n[[controller]]\nkind = \"pid\"\n";

    #[test]
    fn only_ok_cells_are_coloured_and_titles_say_n_and_no_ok_cell() {
        // simplified: α 5 (10 of 10 ok), 10 (9 of 10); pid: kd 0.01, 0.02 (none ok).
        let r = map(
            &format!(
                "{TWO}[sweep.simplified]\nalpha = [5.0, 10.0]\n[sweep.pid]\nkd = [0.01, 0.02]\n"
            ),
            10,
            &[10, 9, 0, 3],
        );
        let f = figures(&r);
        assert_eq!(f.len(), 2);
        assert!(f[0].title.contains("n = 10 per cell"), "{}", f[0].title);
        assert!(!f[0].title.contains("NO OK CELL"), "{}", f[0].title);
        assert!(f[1].title.contains("NO OK CELL"), "{}", f[1].title);
        let cells = &f[0].cells;
        assert_eq!(cell_value(cells[0].2), 0.1, "ok: coloured by p95 RMSE");
        assert!(cell_value(cells[1].2).is_nan(), "90 % ok: neutral fill");
        assert_eq!(failure_mark(cells[1].2), "O");
        // 10/10: interval [69, 100] straddles 95 %; 9/10 too: more samples would decide.
        assert!(straddles(cells[0].2) && straddles(cells[1].2));
        assert!(!straddles(f[1].cells[0].2), "0/10: [0, 31]");
    }

    #[test]
    fn a_controller_without_an_axis_has_no_figure_and_drawing_does_not_panic() {
        let r = map(
            &format!("{TWO}[sweep.1]\nalpha = [5.0, 10.0]\n"),
            4,
            &[4, 0, 4],
        );
        assert_eq!(
            r.sweep.cells().len(),
            3,
            "pid: one cell at the study's gains"
        );
        let f = figures(&r);
        assert_eq!(f.len(), 1);
        let dir = std::env::temp_dir().join(format!("pouch-heatmap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut set = crate::output::write::Staging::new(&dir);
        draw_maps(&r, &dir, &mut set).unwrap();
        set.0.commit().unwrap();
        assert!(dir.join("map_1_simplified.png").exists());
        assert!(!dir.join("map_2_pid.png").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn scale_ticks_have_three_significant_digits() {
        assert_eq!(three_digits(0.052_47), "0.0525");
        assert_eq!(three_digits(1.114), "1.11");
        assert_eq!(three_digits(12.34), "12.3");
        assert_eq!(three_digits(250.0), "250");
    }

    #[test]
    fn log_positions_between_grid_values() {
        let g = [2.5, 5.0, 10.0, 20.0];
        assert!((position(&g, 5.0).unwrap() - 1.5).abs() < 1e-12);
        assert!((position(&g, 7.0710678).unwrap() - 2.0).abs() < 1e-6);
        assert!(position(&g, 1.0).is_none());
        assert!(position(&g, 40.0).is_none());
    }
}
