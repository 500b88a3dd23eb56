//! `pouch-id simulate`: a synthetic step recording as a command — its flags
//! ([`SimulateArgs`]), the checks of the steps, rate and length ([`parse_steps`]), the
//! recording ([`crate::recording::synth::step_recording`]) and its file.

use std::path::PathBuf;

use crate::command::cli::{IdError, check_file_destination, read_params, write_file};
use crate::recording::synth::{SENSOR_RANGE_MBAR, StepTest, step_recording};

/// The flags of `pouch-id simulate`.
#[derive(clap::Args, Debug, Clone)]
pub struct SimulateArgs {
    /// Parameters (TOML; MODEL.md defaults otherwise).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// A step, mbar gauge: `P1,P2` (at 0.5 s) or `T:P1,P2` (at T s); repeat for a sequence.
    #[arg(long, default_value = "30,350")]
    pub step: Vec<String>,
    /// Sample rate, Hz.
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// Record exact values instead of the sensors' noise and quantization.
    #[arg(long)]
    pub no_noise: bool,
    /// Length, s.
    #[arg(long, default_value_t = 3.0)]
    pub duration: f64,
    /// Seed of the noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output CSV.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing output.
    #[arg(long)]
    pub force: bool,
}

/// Runs `pouch-id simulate`: checks the flags, simulates the steps and writes the CSV. Returns
/// the warnings to print (a channel clipped at the sensor's range).
pub fn simulate_command(args: &SimulateArgs) -> Result<Vec<String>, IdError> {
    let (rate, duration) = (args.rate, args.duration);
    let steps = parse_steps(&args.step)?;
    if !(rate.is_finite() && (1.0..=100_000.0).contains(&rate)) {
        return Err(IdError::Usage(format!(
            "--rate must be 1 to 100000 Hz, got {rate}"
        )));
    }
    if !(duration.is_finite() && duration > steps.last().map_or(0.0, |s| s.0)) {
        return Err(IdError::Usage(format!(
            "--duration must exceed the last step's time {} s, got {duration}",
            steps.last().map_or(0.0, |s| s.0)
        )));
    }
    // A day at 100 Hz is 8.6 million rows; beyond that is a typo, not a test.
    if duration * rate > 8.64e6 {
        return Err(IdError::Usage(format!(
            "--duration × --rate is at most 8.64 million rows (a day at 100 Hz), got {:.0}",
            duration * rate
        )));
    }
    check_file_destination(&args.out)?;
    let plant = read_params(args.params.as_deref())?
        .resolve()
        .map_err(|e| IdError::Usage(e.to_string()))?;
    let test = StepTest {
        steps,
        duration,
        ts: 1.0 / rate,
        noise: !args.no_noise,
        seed: args.seed,
        ..StepTest::default()
    };
    let rec = step_recording(&plant, &test)
        .map_err(|t| IdError::Fit(format!("the simulation stopped being finite at t = {t} s")))?;
    write_file(&args.out, &rec.csv, args.force)?;
    Ok(rec
        .clipped
        .iter()
        .map(|(ch, t)| {
            format!(
                "{ch} leaves the sensor's range 0..{SENSOR_RANGE_MBAR} mbar at t = {t} s: the \
                 recorded values are clipped there"
            )
        })
        .collect())
}

/// `--step` values: `P1,P2` (at 0.5 s) or `T:P1,P2`, times increasing, set points within
/// vacuum and the regulators' range.
pub fn parse_steps(steps: &[String]) -> Result<Vec<(f64, [f64; 2])>, IdError> {
    let mut out: Vec<(f64, [f64; 2])> = Vec::new();
    for s in steps {
        let bad = |why: &str| {
            IdError::Usage(format!(
                "--step `{s}`: {why} (expected P1,P2 or T:P1,P2 in s and mbar gauge)"
            ))
        };
        let (t, p) = match s.split_once(':') {
            Some((t, p)) => (
                t.trim()
                    .parse::<f64>()
                    .map_err(|_| bad("time is not a number"))?,
                p,
            ),
            None => (0.5, s.as_str()),
        };
        let p: Vec<f64> = p
            .split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| bad("set points are not numbers"))?;
        if p.len() != 2 || p.iter().any(|v| !v.is_finite()) || !t.is_finite() || t < 0.0 {
            return Err(bad("need a time ≥ 0 and two finite set points"));
        }
        // A set point below vacuum or beyond the regulators' range is a typo.
        if p.iter().any(|v| !(-1000.0..=9000.0).contains(v)) {
            return Err(bad(
                "set points must be within -1000..9000 mbar gauge (vacuum to the regulators' range)",
            ));
        }
        if let Some((last, _)) = out.last()
            && t <= *last
        {
            return Err(bad("step times must increase"));
        }
        out.push((t, [p[0], p[1]]));
    }
    Ok(out)
}
