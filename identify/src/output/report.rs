//! `pouch-id fit --report DIR`: what a person checks a fit by.
//!
//! - `residuals.parquet`: per recording and row, `t_s`, measured and simulated position (mm)
//!   and pressures (mbar gauge; null where not recorded), and the weighted residuals that the
//!   fit minimised (`(sim − measured)/σ` of the channel);
//! - `overlay_<k>_<recording>.png/.svg`: measured against simulated, position above and
//!   pressures below;
//! - `profile_<parameter>.png/.svg`: the profile `Δχ²` against the parameter, the
//!   95 % threshold 3.84 and the interval it gives.
//!
//! Every file is written under a temporary name and the set is renamed into place together,
//! in a locked folder ([`crate::output::folder`]); existing files are refused without `force`.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use pouch_parquet::prelude::{Column, DataFrame};

use pouch_sim::model::units::{PA_PER_MBAR, m_to_mm};

use crate::command::cli::IdError;
use crate::estimate::fit::{CHI2_95, FitResult};
use crate::estimate::problem::FitProblem;

static FONT: Once = Once::new();

/// Registers the workspace's bundled DejaVu Sans as `sans-serif` (once).
pub fn register_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../assets/DejaVuSans.ttf");
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, bytes);
    });
}

fn write_err(path: &Path) -> impl Fn(String) -> IdError + '_ {
    move |message| IdError::write_other(path, message)
}

fn stem(path: &str) -> String {
    Path::new(path)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "recording".into())
}

/// The files a report of `result` writes, in `dir`.
pub fn report_files(problem: &FitProblem, result: &FitResult, dir: &Path) -> Vec<PathBuf> {
    let mut v = vec![dir.join("residuals.parquet")];
    v.extend(overlay_files(problem, dir));
    for p in &result.parameters {
        for ext in ["png", "svg"] {
            v.push(dir.join(format!("profile_{}.{ext}", p.name)));
        }
    }
    v
}

/// Refuses existing report files unless `force`.
pub fn check_report(
    problem: &FitProblem,
    result: &FitResult,
    dir: &Path,
    force: bool,
) -> Result<(), IdError> {
    if !force
        && let Some(f) = report_files(problem, result, dir)
            .into_iter()
            .find(|f| f.exists())
    {
        return Err(IdError::Exists(f.display().to_string()));
    }
    Ok(())
}

/// Writes `df` to `tmp` (to be renamed to `target`, which errors name) with `provenance`
/// ([`pouch_parquet`]: signed integers, plain strings, the file system's own error).
pub(crate) fn write_parquet(
    tmp: &Path,
    target: &Path,
    df: &DataFrame,
    provenance: &str,
) -> Result<(), IdError> {
    let file = std::fs::File::create(tmp).map_err(|e| IdError::write_io(target, &e))?;
    pouch_parquet::write(file, df, &[(pouch_parquet::PROVENANCE_KEY, provenance)]).map_err(|e| {
        match e {
            pouch_parquet::WriteError::Io(io) => IdError::write_io(target, &io),
            other => IdError::write_other(target, other.to_string()),
        }
    })
}

/// Writes `df` to `target` alone, whole or not at all (staged beside it, then renamed; an
/// existing file is replaced only with `replace`), with `provenance` in its metadata.
pub fn write_parquet_file(
    target: &Path,
    df: &DataFrame,
    provenance: &str,
    replace: bool,
) -> Result<(), IdError> {
    let mut encode_error = None;
    let written = pouch_sim::output::staging::write_file(target, replace, |w| {
        pouch_parquet::write(w, df, &[(pouch_parquet::PROVENANCE_KEY, provenance)]).map_err(|e| {
            match e {
                pouch_parquet::WriteError::Io(io) => io,
                other => {
                    let m = other.to_string();
                    encode_error = Some(m.clone());
                    std::io::Error::other(m)
                }
            }
        })
    });
    match (written, encode_error) {
        (Ok(()), _) => Ok(()),
        (Err(_), Some(m)) => Err(IdError::write_other(target, m)),
        (Err(e), None) => Err(e.into()),
    }
}

/// Writes the report of `result` into `dir`.
pub fn write_report(
    problem: &FitProblem,
    result: &FitResult,
    dir: &Path,
    force: bool,
) -> Result<(), IdError> {
    check_report(problem, result, dir, force)?;
    let folder = crate::output::folder::OutFolder::open(dir)?;
    // Checked again under the lock: another run may have written here meanwhile.
    check_report(problem, result, dir, force)?;
    let mut set = folder.staging();
    register_font();
    let theta: Vec<f64> = result.parameters.iter().map(|p| p.estimate.ln()).collect();
    let params = problem
        .params(&theta)
        .map_err(|e| IdError::Fit(e.to_string()))?;
    let sims = problem
        .simulate(&params)
        .map_err(|e| IdError::Fit(e.to_string()))?;
    let p_atm = params
        .resolve()
        .map_err(|e| IdError::Fit(e.to_string()))?
        .p_atm;
    let gauge = |p: f64| (p - p_atm) / PA_PER_MBAR;
    // Residuals table.
    let target = dir.join("residuals.parquet");
    let df =
        residual_frame(problem, &sims, &gauge).map_err(|e| write_err(&target)(e.to_string()))?;
    let tmp = set.path("residuals.parquet")?;
    let paths: Vec<String> = problem.recordings.iter().map(|r| r.path.clone()).collect();
    let fitted: serde_json::Map<String, serde_json::Value> = result
        .parameters
        .iter()
        .map(|p| (p.name.clone(), serde_json::json!(p.estimate)))
        .collect();
    let provenance = crate::output::provenance::provenance(
        "fit",
        &paths,
        serde_json::json!({ "estimates": fitted }),
    );
    write_parquet(&tmp, &target, &df, &provenance)?;
    set.sync("residuals.parquet")?;
    write_overlays(problem, &sims, p_atm, &mut set)?;
    // Profiles.
    for p in &result.parameters {
        let name = format!("profile_{}", p.name);
        save(
            &mut set,
            &name,
            (760, 480),
            |root| profile(root, p),
            |root| profile(root, p),
        )?;
    }
    folder.commit(set)
}

/// The overlay files of `problem`'s recordings in `dir` (PNG and SVG of each).
pub fn overlay_files(problem: &FitProblem, dir: &Path) -> Vec<PathBuf> {
    problem
        .recordings
        .iter()
        .enumerate()
        .flat_map(|(k, r)| {
            let name = format!("overlay_{}_{}", k + 1, stem(&r.path));
            ["png", "svg"].map(|e| dir.join(format!("{name}.{e}")))
        })
        .collect()
}

/// Draws measured against simulated (`sims`, one per recording) for each recording of
/// `problem` into the staging `set`, pressures as gauge against `p_atm`.
pub fn write_overlays(
    problem: &FitProblem,
    sims: &[Vec<[f64; 4]>],
    p_atm: f64,
    set: &mut pouch_sim::output::staging::Staging,
) -> Result<(), IdError> {
    register_font();
    let gauge = |p: f64| (p - p_atm) / PA_PER_MBAR;
    for (k, (r, sim)) in problem.recordings.iter().zip(sims).enumerate() {
        let name = format!("overlay_{}_{}", k + 1, stem(&r.path));
        save(
            set,
            &name,
            (900, 640),
            |root| overlay(root, r, sim, &gauge),
            |root| overlay(root, r, sim, &gauge),
        )?;
    }
    Ok(())
}

/// Draws one figure as PNG and SVG into the staging `set`.
fn save(
    set: &mut pouch_sim::output::staging::Staging,
    name: &str,
    size: (u32, u32),
    png: impl Fn(&DrawingArea<BitMapBackend, Shift>) -> Result<(), String>,
    svg: impl Fn(&DrawingArea<SVGBackend, Shift>) -> Result<(), String>,
) -> Result<(), IdError> {
    let file = format!("{name}.png");
    let target = set.folder().join(&file);
    let tmp = set.path(&file)?;
    {
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        png(&root).map_err(write_err(&target))?;
    }
    set.sync(&file)?;
    let file = format!("{name}.svg");
    let target = set.folder().join(&file);
    let tmp = set.path(&file)?;
    {
        let root = SVGBackend::new(&tmp, size).into_drawing_area();
        svg(&root).map_err(write_err(&target))?;
    }
    Ok(set.sync(&file)?)
}

fn residual_frame(
    problem: &FitProblem,
    sims: &[Vec<[f64; 4]>],
    gauge: &dyn Fn(f64) -> f64,
) -> Result<DataFrame, pouch_parquet::prelude::PolarsError> {
    let mut rec = Vec::new();
    let mut t = Vec::new();
    let mut x = Vec::new();
    let mut xs = Vec::new();
    let mut xr = Vec::new();
    let mut p: [Vec<Option<f64>>; 2] = [Vec::new(), Vec::new()];
    let mut ps: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    let mut pr: [Vec<Option<f64>>; 2] = [Vec::new(), Vec::new()];
    for ((r, w), sim) in problem.recordings.iter().zip(&problem.weights).zip(sims) {
        for (i, s) in sim.iter().enumerate() {
            rec.push(r.path.clone());
            t.push(r.t[i]);
            x.push(m_to_mm(r.x[i]));
            xs.push(m_to_mm(s[0]));
            xr.push((s[0] - r.x[i]) / w.x);
            for ch in 0..2 {
                let measured = r.p.as_ref().map(|pp| pp[ch][i]);
                p[ch].push(measured.map(gauge));
                ps[ch].push(gauge(s[2 + ch]));
                pr[ch].push(match (measured, w.p) {
                    (Some(m), Some(wp)) => Some((s[2 + ch] - m) / wp[ch]),
                    _ => None,
                });
            }
        }
    }
    let [p1, p2] = p;
    let [p1s, p2s] = ps;
    let [p1r, p2r] = pr;
    DataFrame::new_infer_height(vec![
        Column::new("recording".into(), rec),
        Column::new("t_s".into(), t),
        Column::new("x_mm".into(), x),
        Column::new("x_sim_mm".into(), xs),
        Column::new("x_weighted_residual".into(), xr),
        Column::new("p1_mbar".into(), p1),
        Column::new("p1_sim_mbar".into(), p1s),
        Column::new("p1_weighted_residual".into(), p1r),
        Column::new("p2_mbar".into(), p2),
        Column::new("p2_sim_mbar".into(), p2s),
        Column::new("p2_weighted_residual".into(), p2r),
    ])
}

fn span(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad, hi + pad)
}

/// The chart's series legend at `at`, boxed on a light background, in `size`-point text.
fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    c: &mut ChartContext<'a, DB, CT>,
    at: SeriesLabelPosition,
    size: u32,
) -> Result<(), String> {
    c.configure_series_labels()
        .position(at)
        .label_font(("sans-serif", size))
        .border_style(BLACK)
        .background_style(WHITE.mix(0.85))
        .draw()
        .map_err(|e| e.to_string())
}

/// A recording and the fitted model's simulation of it: position above, pressures below.
fn overlay<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    r: &crate::recording::data::Recording,
    sim: &[[f64; 4]],
    gauge: &dyn Fn(f64) -> f64,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let (top, bottom) = root.split_vertically(root.dim_in_pixel().1 / 2);
    position_panel(&top, r, sim)?;
    pressure_panel(&bottom, r, sim, gauge)?;
    root.present().map_err(e)
}

/// A panel of the overlay: time `t` against `y`, labelled `y_desc`, with its mesh drawn.
fn time_panel<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    caption: Option<&str>,
    t: (f64, f64),
    y: (f64, f64),
    y_desc: &str,
) -> Result<
    ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    String,
> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let mut builder = ChartBuilder::on(area);
    if let Some(caption) = caption {
        builder.caption(caption, ("sans-serif", 18));
    }
    let mut c = builder
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(t.0..t.1, y.0..y.1)
        .map_err(e)?;
    c.configure_mesh()
        .x_desc("t (s)")
        .y_desc(y_desc)
        .axis_desc_style(("sans-serif", 14))
        .draw()
        .map_err(e)?;
    Ok(c)
}

/// The measured position (dots) and the fitted model's (a line), mm.
fn position_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    r: &crate::recording::data::Recording,
    sim: &[[f64; 4]],
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let (t0, t1) = (r.t[0], *r.t.last().expect("rows"));
    let (lo, hi) = span(
        r.x.iter()
            .chain(sim.iter().map(|s| &s[0]))
            .map(|v| m_to_mm(*v)),
    );
    let caption = format!("{}: measured (dots) and fitted model (lines)", r.path);
    let mut c = time_panel(area, Some(&caption), (t0, t1), (lo, hi), "x (mm)")?;
    c.draw_series(
        r.t.iter()
            .zip(&r.x)
            .map(|(t, x)| Circle::new((*t, m_to_mm(*x)), 2, BLACK.mix(0.45).filled())),
    )
    .map_err(e)?
    .label("x measured")
    .legend(|(x, y)| Circle::new((x + 9, y), 3, BLACK.mix(0.45).filled()));
    c.draw_series(LineSeries::new(
        r.t.iter().zip(sim).map(|(t, s)| (*t, m_to_mm(s[0]))),
        RED.stroke_width(2),
    ))
    .map_err(e)?
    .label("x fitted")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED.stroke_width(2)));
    // The legend in the corner the position leaves free at the end of the recording.
    let ends_high = r.x.last().is_some_and(|x| m_to_mm(*x) > 0.5 * (lo + hi));
    let corner = if ends_high {
        SeriesLabelPosition::LowerRight
    } else {
        SeriesLabelPosition::UpperRight
    };
    legend(&mut c, corner, 13)
}

/// The measured pressures (light dots, when recorded) and the fitted model's (dark lines of
/// the same hue), mbar gauge.
fn pressure_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    r: &crate::recording::data::Recording,
    sim: &[[f64; 4]],
    gauge: &dyn Fn(f64) -> f64,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let (t0, t1) = (r.t[0], *r.t.last().expect("rows"));
    let mut all = sim
        .iter()
        .flat_map(|s| [gauge(s[2]), gauge(s[3])])
        .collect::<Vec<_>>();
    if let Some(p) = &r.p {
        all.extend(p[0].iter().chain(&p[1]).map(|v| gauge(*v)));
    }
    let (lo, hi) = span(all.into_iter());
    let mut c = time_panel(area, None, (t0, t1), (lo, hi), "pressure (mbar gauge)")?;
    let channels = [
        (0usize, RGBColor(90, 140, 230), RGBColor(0, 30, 120)),
        (1, RGBColor(110, 200, 110), RGBColor(0, 90, 0)),
    ];
    for (ch, light, dark) in channels {
        if let Some(p) = &r.p {
            c.draw_series(
                r.t.iter()
                    .zip(&p[ch])
                    .map(|(t, v)| Circle::new((*t, gauge(*v)), 2, light.mix(0.6).filled())),
            )
            .map_err(e)?
            .label(format!("P{} measured", ch + 1))
            .legend(move |(x, y)| Circle::new((x + 9, y), 3, light.filled()));
        }
        c.draw_series(LineSeries::new(
            r.t.iter().zip(sim).map(|(t, s)| (*t, gauge(s[2 + ch]))),
            dark.stroke_width(2),
        ))
        .map_err(e)?
        .label(format!("P{} fitted", ch + 1))
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], dark.stroke_width(2)));
    }
    legend(&mut c, SeriesLabelPosition::MiddleRight, 13)
}

/// A value printed with 4 significant digits, in scientific notation outside 1e-3..1e4.
struct Short(f64);

impl std::fmt::Display for Short {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.0;
        if (1e-3..1e4).contains(&v.abs()) {
            let decimals = (3 - v.abs().log10().floor() as i32).max(0) as usize;
            write!(f, "{v:.decimals$}")
        } else {
            write!(f, "{v:.3e}")
        }
    }
}

fn profile<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    p: &crate::estimate::fit::ParamResult,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let cap = 4.0 * CHI2_95;
    let pts: Vec<(f64, f64)> = p.profile.iter().filter(|q| q.0 > 0.0).copied().collect();
    let lo = pts
        .iter()
        .map(|q| q.0)
        .chain([p.ci95[0]])
        .fold(f64::INFINITY, f64::min);
    let hi = pts
        .iter()
        .map(|q| q.0)
        .chain([p.ci95[1]])
        .fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if hi > lo {
        (lo / 1.05, hi * 1.05)
    } else {
        (lo * 0.5, lo * 2.0)
    };
    let verdict = p.verdict.words();
    let mut c = ChartBuilder::on(root)
        .caption(
            format!(
                "profile of {}: {verdict}; 95 % interval [{}{}, {}{}]",
                p.name,
                if p.ci95_closed[0] { "" } else { "≤" },
                Short(p.ci95[0]),
                Short(p.ci95[1]),
                if p.ci95_closed[1] { "" } else { "≥" }
            ),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(56)
        .build_cartesian_2d(lo..hi, 0.0..cap)
        .map_err(e)?;
    c.configure_mesh()
        .x_desc(p.name.as_str())
        .y_desc("Δχ² (capped)")
        .axis_desc_style(("sans-serif", 14))
        .x_labels(6)
        .x_label_formatter(&|v| {
            if (1e-3..1e4).contains(&v.abs()) {
                format!("{:.3}", v)
            } else {
                format!("{v:.2e}")
            }
        })
        .draw()
        .map_err(e)?;
    c.draw_series(LineSeries::new(
        pts.iter().map(|q| (q.0, q.1.min(cap))),
        BLUE.stroke_width(2),
    ))
    .map_err(e)?
    .label("profile: the others re-fitted")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE.stroke_width(2)));
    c.draw_series(
        pts.iter()
            .map(|q| Circle::new((q.0, q.1.min(cap)), 3, BLUE.filled())),
    )
    .map_err(e)?;
    c.draw_series(DashedLineSeries::new(
        [(lo, CHI2_95), (hi, CHI2_95)],
        6,
        4,
        RED.stroke_width(2),
    ))
    .map_err(e)?
    .label("Δχ² = 3.84 (95 %)")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED.stroke_width(2)));
    for (i, v) in p.ci95.into_iter().enumerate() {
        let line = c
            .draw_series(LineSeries::new([(v, 0.0), (v, cap)], BLACK.mix(0.6)))
            .map_err(e)?;
        if i == 0 {
            line.label("95 % interval").legend(|(x, y)| {
                PathElement::new(vec![(x + 9, y - 6), (x + 9, y + 6)], BLACK.mix(0.6))
            });
        }
    }
    c.draw_series(std::iter::once(TriangleMarker::new(
        (p.estimate, 0.0),
        8,
        RED.filled(),
    )))
    .map_err(e)?
    .label("estimate")
    .legend(|(x, y)| TriangleMarker::new((x + 9, y), 6, RED.filled()));
    legend(&mut c, SeriesLabelPosition::UpperMiddle, 12)?;
    root.present().map_err(e)
}

#[cfg(test)]
mod tests {
    use super::Short;

    #[test]
    fn short_values_have_four_significant_digits() {
        assert_eq!(Short(4.24805).to_string(), "4.248");
        assert_eq!(Short(0.005_501).to_string(), "0.005501");
        assert_eq!(Short(79.7048).to_string(), "79.70");
        assert_eq!(Short(6.38448e-11).to_string(), "6.384e-11");
    }
}
