//! Step recordings: CSV files whose columns are found by name, with the unit in the name.
//!
//! Columns (format of `../shared/data/README.md`): time `t_<unit>` (s, ms), set points
//! `p1_cmd_<unit>`, `p2_cmd_<unit>` and optional pouch pressures `p1_<unit>`, `p2_<unit>`
//! (mbar, bar, kpa, pa — gauge), position `x_<unit>` (mm, m, um); a unit may also be written in
//! brackets or parentheses (`t [s]`, `x (mm)`, `p1 cmd [mbar]`, [`normalized_header`]). The
//! delimiter is `,`, `;` or a tab ([`delimiter_of`]); with `;`, decimal commas are read as
//! points. Blank lines and lines starting with `#` are skipped. Each row's set points hold
//! until the next row; the first row gives the initial state (at rest). Everything is
//! converted to SI (absolute pressure) here, once.

use std::path::Path;

use pouch_sim::Plant;

use crate::recording::recording_csv::CsvTable;
pub use crate::recording::recording_csv::{delimiter_of, normalized_header};

/// One recording in SI.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// Where it came from.
    pub path: String,
    /// Sample times, s.
    pub t: Vec<f64>,
    /// Regulator set points (absolute Pa), each held until the next row.
    pub cmd: Vec<[f64; 2]>,
    /// Position, m.
    pub x: Vec<f64>,
    /// Pouch pressures (absolute Pa), when recorded.
    pub p: Option<[Vec<f64>; 2]>,
}

/// A recording that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// Unreadable file or malformed CSV.
    #[error("{path}: {message}")]
    Read {
        /// File.
        path: String,
        /// Why.
        message: String,
    },
    /// A required column is absent.
    #[error("{path}: no column for {what} (expected a header like `{example}`)")]
    MissingColumn {
        /// File.
        path: String,
        /// The quantity.
        what: String,
        /// A header that would do.
        example: String,
    },
    /// Two columns for one quantity.
    #[error("{path}: columns `{first}` and `{second}` both give {what}; keep one")]
    AmbiguousColumn {
        /// File.
        path: String,
        /// The quantity.
        what: String,
        /// The first header.
        first: String,
        /// The second header.
        second: String,
    },
    /// A column whose unit suffix is not known.
    #[error("{path}: column `{column}` has unknown unit `{unit}` (known: {known})")]
    UnknownUnit {
        /// File.
        path: String,
        /// Header.
        column: String,
        /// Its suffix.
        unit: String,
        /// Known units.
        known: String,
    },
    /// A cell that is empty or not a finite number.
    #[error("{path}: line {line}, column `{column}`: {problem}")]
    BadCell {
        /// File.
        path: String,
        /// 1-based line of the file (the header's is 1 unless blank lines precede it).
        line: usize,
        /// Header.
        column: String,
        /// What is wrong.
        problem: String,
    },
    /// Time that does not increase.
    #[error(
        "{path}: line {line}: `{column}` = {t} does not increase (the line before has {previous})"
    )]
    TimeNotIncreasing {
        /// File.
        path: String,
        /// 1-based line of the file.
        line: usize,
        /// The time column's header.
        column: String,
        /// Time there, in the column's unit.
        t: f64,
        /// Time before, in the column's unit.
        previous: f64,
    },
    /// Too few rows to fit anything.
    #[error("{path}: {rows} data rows; at least {min} are needed")]
    TooFewRows {
        /// File.
        path: String,
        /// Rows found.
        rows: usize,
        /// Rows needed.
        min: usize,
    },
}

/// Fewest rows accepted.
pub const MIN_ROWS: usize = 10;

/// How far (in strokes) a recorded position may lie beyond the plant's stroke ends: a little,
/// for an encoder's zero set off the model's calibration point.
pub const STROKE_SLACK: f64 = 0.05;

/// The longest recording accepted, s: a step test lasts seconds (the shared ones 3 s), and a
/// fit simulates every recording thousands of times; longer is most often times written in ms
/// under a `t_s` header.
pub const MAX_SPAN_S: f64 = 600.0;

/// The range of the regulators' set points, mbar gauge (MODEL.md §5: a DAC over 0–9000 mbar).
pub const SET_POINT_RANGE_MBAR: (f64, f64) = (0.0, 9000.0);

/// A sampling interval this many times the recording's median (and over a second) is a bad
/// timestamp, not a pause: the fit would simulate the whole gap.
pub const GAP_FACTOR: f64 = 100.0;

/// Refuses sample times (s, increasing) with one interval far beyond the others, or a span
/// beyond [`MAX_SPAN_S`]; `line_of(i)` is the file line of row `i`.
fn check_timing(
    t: &[f64],
    name: &str,
    t_col: &(String, f64),
    line_of: &dyn Fn(usize) -> usize,
) -> Result<(), DataError> {
    let bad = |i: usize, problem: String| DataError::BadCell {
        path: name.to_string(),
        line: line_of(i),
        column: t_col.0.clone(),
        problem,
    };
    let dt: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    let at = |i: usize| as_written(t[i] / t_col.1);
    let mut sorted = dt.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    if let Some(k) = dt.iter().position(|&d| d > GAP_FACTOR * median && d > 1.0) {
        return Err(bad(
            k + 1,
            format!(
                "time jumps from {} to {} (the median interval is {} s): a bad timestamp?",
                at(k),
                at(k + 1),
                as_written(median)
            ),
        ));
    }
    let span = t[t.len() - 1] - t[0];
    if span > MAX_SPAN_S {
        return Err(bad(
            t.len() - 1,
            format!(
                "the recording spans {} s; at most {MAX_SPAN_S} s (a step test lasts seconds: \
                 are the times in ms? then name the column `t_ms`)",
                as_written(span)
            ),
        ));
    }
    Ok(())
}

/// `v` rounded to 12 significant digits: a value converted to SI and back, as the file had it.
fn as_written(v: f64) -> f64 {
    format!("{v:.11e}").parse().unwrap_or(v)
}

/// Reads and checks a recording; pressures become absolute with `p_atm`.
///
/// Positions more than [`STROKE_SLACK`] strokes beyond `plant`'s stroke ends are refused.
pub fn read_recording(path: &Path, plant: &Plant) -> Result<Recording, DataError> {
    let p_atm = plant.p_atm;
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| DataError::Read {
        path: name.clone(),
        message: format!("cannot read: {e}"),
    })?;
    let table = CsvTable::parse(&text, &name)?;
    let t_col = table.need("t", "t", "t_s")?;
    let x_col = table.need("x", "x", "x_mm")?;
    let c1_col = table.need("p1_cmd", "p", "p1_cmd_mbar")?;
    let c2_col = table.need("p2_cmd", "p", "p2_cmd_mbar")?;
    let m1 = table.find("p1", "p")?;
    let m2 = table.find("p2", "p")?;
    let t = table.values(&t_col)?;
    check_times(&t, &table, &t_col)?;
    let x = table.values(&x_col)?;
    check_positions(&x, plant, &table, &x_col)?;
    let (c1, c2) = (table.values(&c1_col)?, table.values(&c2_col)?);
    below_vacuum(p_atm, &table, &c1_col, &c1)?;
    below_vacuum(p_atm, &table, &c2_col, &c2)?;
    // Then the regulators' range (below vacuum is named as such first).
    check_set_point_range(&table, [(&c1_col, &c1), (&c2_col, &c2)])?;
    let cmd = c1
        .iter()
        .zip(&c2)
        .map(|(a, b)| [p_atm + a, p_atm + b])
        .collect();
    let p = match (m1, m2) {
        (Some(a), Some(b)) => {
            let (a_values, b_values) = (table.values(&a)?, table.values(&b)?);
            below_vacuum(p_atm, &table, &a, &a_values)?;
            below_vacuum(p_atm, &table, &b, &b_values)?;
            let (a, b) = (a_values, b_values);
            Some([
                a.iter().map(|v| p_atm + v).collect(),
                b.iter().map(|v| p_atm + v).collect(),
            ])
        }
        _ => None,
    };
    Ok(Recording {
        path: name,
        t,
        cmd,
        x,
        p,
    })
}

/// Refuses sample times (s) that are too few ([`MIN_ROWS`]), do not increase, or jump
/// ([`check_timing`]).
fn check_times(t: &[f64], table: &CsvTable, t_col: &(String, f64)) -> Result<(), DataError> {
    let name = &table.name;
    if t.len() < MIN_ROWS {
        return Err(DataError::TooFewRows {
            path: name.clone(),
            rows: t.len(),
            min: MIN_ROWS,
        });
    }
    for i in 1..t.len() {
        if t[i] <= t[i - 1] {
            return Err(DataError::TimeNotIncreasing {
                path: name.clone(),
                line: table.line_of(i),
                column: t_col.0.clone(),
                t: as_written(t[i] / t_col.1),
                previous: as_written(t[i - 1] / t_col.1),
            });
        }
    }
    check_timing(t, name, t_col, &|i| table.line_of(i))
}

/// Refuses a position (m) beyond the stroke of `plant` by more than [`STROKE_SLACK`] strokes:
/// it cannot be fitted, and far beyond, the unit is likely wrong.
fn check_positions(
    x: &[f64],
    plant: &Plant,
    table: &CsvTable,
    x_col: &(String, f64),
) -> Result<(), DataError> {
    let (lo, hi) = (plant.x_min(), plant.x_max());
    let slack = STROKE_SLACK * plant.stroke;
    if let Some(i) = x.iter().position(|&v| v < lo - slack || v > hi + slack) {
        return Err(DataError::BadCell {
            path: table.name.clone(),
            line: table.line_of(i),
            column: x_col.0.clone(),
            problem: format!(
                "position {} mm lies beyond the stroke ({:.3}..{:.3} mm from the calibration \
                 point): is the column's unit right, or the plant's `stroke` and `x0`?",
                x[i] * 1e3,
                lo * 1e3,
                hi * 1e3
            ),
        });
    }
    Ok(())
}

/// Refuses a gauge pressure (Pa) of column `col` below vacuum at `p_atm`.
fn below_vacuum(
    p_atm: f64,
    table: &CsvTable,
    col: &(String, f64),
    v: &[f64],
) -> Result<(), DataError> {
    match v.iter().position(|&g| p_atm + g < 0.0) {
        Some(i) => Err(DataError::BadCell {
            path: table.name.clone(),
            line: table.line_of(i),
            column: col.0.clone(),
            problem: format!(
                "{} mbar gauge is below vacuum ({} mbar): is the column's unit right?",
                v[i] / 100.0,
                -p_atm / 100.0
            ),
        }),
        None => Ok(()),
    }
}

/// Refuses a set point (gauge Pa) outside the regulators' [`SET_POINT_RANGE_MBAR`].
fn check_set_point_range(
    table: &CsvTable,
    set_points: [(&(String, f64), &Vec<f64>); 2],
) -> Result<(), DataError> {
    for (col, v) in set_points {
        let (lo, hi) = SET_POINT_RANGE_MBAR;
        if let Some(i) = v.iter().position(|&g| !(lo..=hi).contains(&(g / 100.0))) {
            return Err(DataError::BadCell {
                path: table.name.clone(),
                line: table.line_of(i),
                column: col.0.clone(),
                problem: format!(
                    "set point {} mbar gauge is outside the regulators' range ({lo}..{hi} mbar, \
                     MODEL.md §5): is the column's unit right?",
                    as_written(v[i] / 100.0)
                ),
            });
        }
    }
    Ok(())
}

/// Noise standard deviation of a channel, from its second differences.
///
/// For white noise of variance σ², `Δ²y_k = y_{k+1} − 2y_k + y_{k−1}` has variance 6σ², and
/// a signal that is smooth on the sampling scale contributes little; the estimate is
/// `√(median(|Δ²y|)² / (0.6745² · 6))` (a median, so steps do not inflate it), floored at the
/// quantization `q/√12`, with q the smallest step between distinct values.
pub fn noise_sd(y: &[f64]) -> f64 {
    let mut d2: Vec<f64> = y
        .windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).abs())
        .collect();
    d2.sort_by(f64::total_cmp);
    let median = if d2.is_empty() { 0.0 } else { d2[d2.len() / 2] };
    let robust = median / 0.674_489_75 / 6f64.sqrt();
    robust.max(quantum(y) / 12f64.sqrt()).max(f64::MIN_POSITIVE)
}

/// A channel's quantization step: the smallest step between successive distinct values (0
/// for a constant channel).
pub fn quantum(y: &[f64]) -> f64 {
    let q = y
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .filter(|d| *d > 0.0)
        .fold(f64::INFINITY, f64::min);
    if q.is_finite() { q } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::{Distribution, Normal};

    /// The same recording written as users have them: semicolons with decimal commas, tabs,
    /// comment lines, units in brackets or parentheses — read to the same numbers; what is
    /// still wrong is named by file line and the column as written.
    #[test]
    fn recordings_as_users_have_them() {
        let dir = std::env::temp_dir().join(format!("pouch-formats-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let plant = pouch_sim::PlantParams::default().resolve().unwrap();
        let mut plain = String::from("t_s,p1_cmd_mbar,p2_cmd_mbar,x_mm,p1_mbar,p2_mbar\n");
        for k in 0..20 {
            let (c1, c2) = if k < 5 { (150.0, 150.0) } else { (30.0, 350.0) };
            plain.push_str(&format!(
                "{:.2},{c1:.1},{c2:.1},{:.2},{:.3},{:.3}\n",
                k as f64 * 0.01,
                0.01 * k as f64,
                150.0 + k as f64 * 0.5,
                149.5 + k as f64 * 0.25
            ));
        }
        let read = |name: &str, text: &str| {
            let f = dir.join(name);
            std::fs::write(&f, text).unwrap();
            read_recording(&f, &plant)
        };
        let reference = read("plain.csv", &plain).unwrap();
        let rows: Vec<&str> = plain.lines().skip(1).collect();
        let semicolon = format!(
            "# rig A, 16 Dec\nt [s];P1 cmd [mbar];P2 cmd [mbar];x (mm);p1 [mbar];p2 [mbar]\n# set points step at 0.05 s\n{}\n",
            rows.iter()
                .map(|r| r.replace(',', ";").replace('.', ","))
                .collect::<Vec<_>>()
                .join("\n")
        );
        let tab = format!(
            "t_s\tp1_cmd_mbar\tp2_cmd_mbar\tx (mm)\tp1_mbar\tp2_mbar\n{}\n",
            rows.iter()
                .map(|r| r.replace(',', "\t"))
                .collect::<Vec<_>>()
                .join("\n")
        );
        for (name, text) in [("semi.csv", &semicolon), ("tab.tsv", &tab)] {
            let r = read(name, text).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(
                (&r.t, &r.x, &r.cmd, &r.p),
                (&reference.t, &reference.x, &reference.cmd, &reference.p),
                "{name}"
            );
        }
        // A bad cell in the semicolon file: its file line (comments counted) and its header.
        let bad = semicolon.replacen(";0,02;", ";zwei;", 1);
        let e = read("bad.csv", &bad).unwrap_err().to_string();
        assert!(
            e.contains("line 6, column `x (mm)`") && e.contains("`zwei`"),
            "{e}"
        );
        let short = semicolon.replacen(";0,02;", ";", 1);
        let e = read("short.csv", &short).unwrap_err().to_string();
        assert!(e.contains("line 6 has 5 fields, the header has 6"), "{e}");
        assert_eq!(normalized_header(" P1-cmd (mbar) "), "p1_cmd_mbar");
        assert_eq!(normalized_header("x [µm]"), "x_um");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn noise_estimate_recovers_white_noise_on_a_smooth_signal() {
        let mut rng = pouch_sim::random::rng::seeded(1);
        let n = Normal::new(0.0, 0.5).unwrap();
        let y: Vec<f64> = (0..3000)
            .map(|k| 150.0 + 20.0 * (k as f64 * 0.003).sin() + n.sample(&mut rng))
            .collect();
        let s = noise_sd(&y);
        assert!((s - 0.5).abs() < 0.05, "{s}");
        // A quantized constant signal: the floor q/√12.
        let q: Vec<f64> = (0..100)
            .map(|k| if k % 7 == 0 { 0.01 } else { 0.0 })
            .collect();
        assert!((noise_sd(&q) - 0.01 / 12f64.sqrt()).abs() < 1e-12);
    }
}
