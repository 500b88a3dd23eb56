//! RMSE distribution plots, one per controller (PNG and SVG), with a bundled font (DejaVu
//! Sans, `assets/`), so that labels render on any machine.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use pouch_sim::study::Study;

use crate::McError;
use crate::stats::Statistics;

static FONT: Once = Once::new();

/// Registers the bundled font as `sans-serif` (once per process).
pub fn register_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../assets/DejaVuSans.ttf");
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, bytes);
    });
}

/// A drawing error as a failed write of `path`.
pub(crate) fn draw_err(path: &Path) -> impl Fn(String) -> McError + '_ {
    move |e| McError::Write {
        path: path.display().to_string(),
        source: std::io::Error::other(e),
    }
}

/// Histogram bins of `values`: (left, right, count); [`RMSE_BINS`](crate::stats::RMSE_BINS)
/// equal bins from the least to the greatest value (NaN left out of the range).
pub fn histogram(values: &[f64], bins: usize) -> Vec<(f64, f64, u32)> {
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut h = Histogram::new(lo, hi, bins);
    values.iter().for_each(|&v| h.add(v));
    h.bins()
}

/// A histogram filled one value at a time, over a range known beforehand (the least and
/// greatest value: a streaming pass finds them first).
#[derive(Debug, Clone)]
pub struct Histogram {
    lo: f64,
    width: f64,
    counts: Vec<u32>,
}

impl Histogram {
    /// `bins` equal bins from `lo` to `hi` (widened a little when they are equal; none when
    /// `lo` > `hi`, the range of no value).
    pub fn new(lo: f64, hi: f64, bins: usize) -> Self {
        if lo > hi {
            return Histogram {
                lo,
                width: 0.0,
                counts: Vec::new(),
            };
        }
        let (lo, hi) = if hi > lo {
            (lo, hi)
        } else {
            (lo * 0.95 - 1e-12, hi * 1.05 + 1e-12)
        };
        Histogram {
            lo,
            width: (hi - lo) / bins as f64,
            counts: vec![0; bins],
        }
    }

    /// Counts `v`.
    pub fn add(&mut self, v: f64) {
        let bins = self.counts.len();
        if bins > 0 {
            let k = (((v - self.lo) / self.width) as usize).min(bins - 1);
            self.counts[k] += 1;
        }
    }

    /// The bins: (left, right, count).
    pub fn bins(&self) -> Vec<(f64, f64, u32)> {
        let (lo, w) = (self.lo, self.width);
        self.counts
            .iter()
            .enumerate()
            .map(|(k, c)| (lo + k as f64 * w, lo + (k + 1) as f64 * w, *c))
            .collect()
    }
}

fn draw<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    bins: &[(f64, f64, u32)],
    empty_note: &str,
) -> Result<(), String> {
    area.fill(&WHITE).map_err(|e| e.to_string())?;
    let (lo, hi) = match (bins.first(), bins.last()) {
        (Some(a), Some(b)) => (a.0, b.1),
        _ => (0.0, 1.0),
    };
    let top = bins.iter().map(|b| b.2).max().unwrap_or(1).max(1);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(lo..hi, 0u32..(top + top / 10 + 1))
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("RMSE of x_d − x from t_on (mm)")
        .y_desc("samples")
        .axis_desc_style(("sans-serif", 16))
        .label_style(("sans-serif", 13))
        .x_label_formatter(&|v| format!("{v:.4}"))
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(bins.iter().map(|&(a, b, c)| {
            Rectangle::new([(a, 0), (b, c)], RGBColor(40, 100, 170).mix(0.75).filled())
        }))
        .map_err(|e| e.to_string())?;
    if bins.is_empty() {
        // Empty axes alone would read as a plot that failed; say why there is nothing.
        let (w, h) = area.dim_in_pixel();
        let style = ("sans-serif", 18)
            .into_font()
            .color(&RGBColor(150, 30, 30))
            .pos(Pos::new(HPos::Center, VPos::Center));
        area.draw(&Text::new(
            empty_note.to_string(),
            (w as i32 / 2, h as i32 / 2),
            style,
        ))
        .map_err(|e| e.to_string())?;
    }
    area.present().map_err(|e| e.to_string())
}

/// The file name of controller `c`'s RMSE plot with extension `ext`: `rmse_<kind>.<ext>`, with
/// the position (1-based) added when the study has that kind more than once.
pub fn rmse_plot_name(study: &Study, c: usize, ext: &str) -> String {
    controller_file_name(study, c, "rmse", ext)
}

/// `<prefix>_<kind>.<ext>` for controller `c`, with the position (1-based) added when the study
/// has that kind more than once.
pub fn controller_file_name(study: &Study, c: usize, prefix: &str, ext: &str) -> String {
    let spec = &study.controllers[c];
    let kind = spec.kind().id();
    let repeated = study
        .controllers
        .iter()
        .filter(|s| s.kind() == spec.kind())
        .count()
        > 1;
    if repeated {
        format!("{prefix}_{kind}_{}.{ext}", c + 1)
    } else {
        format!("{prefix}_{kind}.{ext}")
    }
}

/// Every plot file name a study's run writes.
pub fn rmse_plot_names(study: &Study) -> Vec<String> {
    (0..study.controllers.len())
        .flat_map(|c| ["png", "svg"].map(|ext| rmse_plot_name(study, c, ext)))
        .collect()
}

/// Whether `name` is one of the RMSE plots a run writes (of any study).
pub fn is_rmse_plot(name: &str) -> bool {
    name.starts_with("rmse_") && (name.ends_with(".png") || name.ends_with(".svg"))
}

/// Stages `rmse_<controller>.png` and `.svg` into `set` ([`rmse_plot_name`]).
pub fn rmse_histograms(
    study: &Study,
    stats: &Statistics,
    set: &mut crate::output::Staging,
) -> Result<(), McError> {
    register_font();
    for (c, spec) in study.controllers.iter().enumerate() {
        let kind = spec.kind().id();
        let runs = stats.summaries[c].n;
        let bins = &stats.rmse_histograms[c];
        let not_diverged = stats.summaries[c].n_not_diverged;
        let n_ok = stats.summaries[c].n_ok;
        let gains: Vec<String> = spec
            .gains()
            .iter()
            .map(|(k, v)| format!("{k} = {v}"))
            .collect();
        let title = format!(
            "{kind} ({}): RMSE of {} of {} samples (not diverged), {n_ok} ok",
            gains.join(", "),
            not_diverged,
            runs,
        );
        let empty_note = format!("every one of the {runs} runs diverged");
        for ext in ["png", "svg"] {
            let tmp = set.path(&rmse_plot_name(study, c, ext))?;
            // Errors name the file in its folder, as it will be called there.
            let target = tmp.with_file_name(rmse_plot_name(study, c, ext));
            let result = if ext == "png" {
                draw(
                    &BitMapBackend::new(&tmp, (900, 540)).into_drawing_area(),
                    &title,
                    bins,
                    &empty_note,
                )
            } else {
                draw(
                    &SVGBackend::new(&tmp, (900, 540)).into_drawing_area(),
                    &title,
                    bins,
                    &empty_note,
                )
            };
            result.map_err(draw_err(&target))?;
            set.sync(&rmse_plot_name(study, c, ext))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_counts_every_value() {
        let v = [1.0, 1.5, 2.0, 2.0, 3.0];
        let h = histogram(&v, 4);
        assert_eq!(h.iter().map(|b| b.2).sum::<u32>(), 5);
        assert_eq!(h[0].0, 1.0);
        assert_eq!(h[3].1, 3.0);
        assert_eq!(
            histogram(&[2.0, 2.0], 3).iter().map(|b| b.2).sum::<u32>(),
            2
        );
    }

    /// A tmpfs, unmounted (and its folder removed) on drop.
    struct Tmpfs(std::path::PathBuf);

    impl Drop for Tmpfs {
        fn drop(&mut self) {
            let _ = std::process::Command::new("umount").arg(&self.0).status();
        }
    }

    #[test]
    fn a_plot_that_cannot_be_written_names_its_full_path() {
        use std::io::Write as _;
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("results");
        std::fs::create_dir(&out).unwrap();
        // A full file system: a small tmpfs filled to its last block (mounting needs root).
        let mounted = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=256k", "tmpfs"])
            .arg(&out)
            .output()
            .is_ok_and(|o| o.status.success());
        if !mounted {
            eprintln!("skipped: cannot mount a tmpfs (needs root) to fill a disk");
            return;
        }
        let _unmount = Tmpfs(out.clone());
        let mut filler = std::fs::File::create(out.join("filler")).unwrap();
        while filler.write_all(&[1u8; 4096]).is_ok() {}
        let study = Study::from_str(
            include_str!("../../studies/paper_rig.toml"),
            "paper_rig.toml",
        )
        .unwrap();
        let mut figures = crate::stats::Figures::with_capacity(3, 2);
        for sample in 0..2 {
            for c in 0..3 {
                figures
                    .push(crate::stats::RunFigures {
                        sample,
                        controller: c,
                        status: pouch_sim::RunStatus::Ok,
                        metrics: [0.01 * (sample + 1) as f64, 0.01, 0.02, 200.0, 150.0],
                    })
                    .unwrap();
            }
        }
        let mut set = crate::output::Staging::new(&out);
        let err = rmse_histograms(&study, &figures.statistics(), &mut set).unwrap_err();
        let msg = err.to_string();
        let png = out.join("rmse_nested.png");
        assert!(msg.contains(&png.display().to_string()), "{msg}");
        drop(set);
        let left: Vec<_> = std::fs::read_dir(&out)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(left, ["filler"], "the staged plot files are gone");
    }
}
