//! `pouch-id`: identification of pouch-motor model parameters from step recordings.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use pouch_identify::cli::{
    FitOptions, IdError, build_problem, check_file_destination, check_parameter_name, fit_table,
    fit_toml, read_params, run_fit, write_file,
};
use std::io::IsTerminal;

use pouch_identify::grid;
use pouch_identify::posterior::{check_posterior_options, posterior_file, sample_posterior};
use pouch_identify::report::write_parquet_file;
use pouch_identify::report::{overlay_files, write_overlays};
use pouch_identify::synth::{SENSOR_RANGE_MBAR, StepTest, step_recording};
use pouch_identify::validate::{fitted_params, held_out_problem, validate, validation_table};

#[derive(Parser)]
#[command(
    name = "pouch-id",
    version,
    about = "Identify pouch-motor model parameters from step recordings"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fit parameters to one or more recordings, with standard errors, correlations and
    /// profile-likelihood intervals.
    Fit {
        /// Recordings (CSV).
        #[arg(required = true)]
        data: Vec<PathBuf>,
        /// Values of the parameters not fitted, and the start of those fitted (TOML).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Parameters to fit (MODEL.md names).
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "nu,damping,conductance1,conductance2"
        )]
        fit: Vec<String>,
        /// Fit the position channel only, even where pressures were recorded.
        #[arg(long)]
        position_only: bool,
        /// Inflow and outflow conductances separately (adds conductance1_out, conductance2_out
        /// for each fitted conductance).
        #[arg(long)]
        directional: bool,
        /// Latin-hypercube starts besides the given one.
        #[arg(long, default_value_t = 8)]
        starts: usize,
        /// Seed of the starts.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Write the estimates and their uncertainty here (TOML).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also draw about N posterior samples (affine-invariant ensemble MCMC in log space;
        /// N = 4000 when omitted), written beside --out as STEM.posterior.parquet, which the
        /// fit file points at.
        #[arg(long, value_name = "N", num_args = 0..=1, default_missing_value = "4000")]
        posterior: Option<usize>,
        /// Walkers of the posterior's ensemble (even, at least 4).
        #[arg(long, default_value_t = pouch_identify::posterior::DEFAULT_WALKERS)]
        walkers: usize,
        /// Write overlay and profile plots and the residuals (Parquet) into this folder.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
        /// Replace an existing output.
        #[arg(long)]
        force: bool,
    },
    /// The article's grid search: the fit's cost and each channel's RMSE over one parameter,
    /// every other one fixed.
    Grid {
        /// Recordings (CSV).
        #[arg(required = true)]
        data: Vec<PathBuf>,
        /// The parameter (MODEL.md name).
        #[arg(long)]
        param: String,
        /// First value.
        #[arg(long)]
        from: f64,
        /// Last value (included).
        #[arg(long)]
        to: f64,
        /// Spacing.
        #[arg(long)]
        step: f64,
        /// Values of every other parameter (TOML; MODEL.md defaults otherwise).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Use the position channel only.
        #[arg(long)]
        position_only: bool,
        /// Output folder for grid.parquet and the plot (default results/grid_<param>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
        /// Replace existing outputs.
        #[arg(long)]
        force: bool,
    },
    /// A fitted model against held-out recordings: χ²/n and RMSE per channel, a verdict.
    Validate {
        /// The fit file (`pouch-id fit --out`).
        fit: PathBuf,
        /// Held-out recordings (CSV).
        #[arg(required = true)]
        data: Vec<PathBuf>,
        /// Values of the parameters not in the fit file (TOML; MODEL.md defaults otherwise).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Use the position channel only.
        #[arg(long)]
        position_only: bool,
        /// Write measured-vs-simulated overlays (PNG, SVG) into this folder.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
        /// Replace existing overlays.
        #[arg(long)]
        force: bool,
    },
    /// Write a synthetic step recording made with given parameters.
    Simulate {
        /// Parameters (TOML; MODEL.md defaults otherwise).
        #[arg(long)]
        params: Option<PathBuf>,
        /// A step, mbar gauge: `P1,P2` (at 0.5 s) or `T:P1,P2` (at T s); repeat for a sequence.
        #[arg(long, default_value = "30,350")]
        step: Vec<String>,
        /// Sample rate, Hz.
        #[arg(long, default_value_t = 100.0)]
        rate: f64,
        /// Record exact values instead of the sensors' noise and quantization.
        #[arg(long)]
        no_noise: bool,
        /// Length, s.
        #[arg(long, default_value_t = 3.0)]
        duration: f64,
        /// Seed of the noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output CSV.
        #[arg(long)]
        out: PathBuf,
        /// Replace an existing output.
        #[arg(long)]
        force: bool,
    },
}

/// A progress bar on stderr (hidden unless `show`).
fn progress_bar(show: bool) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(0);
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} posterior steps (ETA {eta})",
        )
        .expect("valid template"),
    );
    pb
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!(
                "pouch-id: error: {}",
                pouch_sim::error::excerpt(&e.to_string())
            );
            ExitCode::from(e.exit_code())
        }
    }
}

fn run(cli: Cli) -> Result<(), IdError> {
    match cli.command {
        Command::Fit {
            data,
            params,
            fit,
            position_only,
            directional,
            starts,
            seed,
            out,
            posterior,
            walkers,
            report,
            json,
            force,
        } => {
            let posterior_path = match (posterior, &out) {
                (None, _) => None,
                (Some(_), None) => {
                    return Err(IdError::Usage(
                        "--posterior writes its samples beside the fit file: give --out FIT.toml"
                            .into(),
                    ));
                }
                (Some(n), Some(o)) => {
                    check_posterior_options(n, walkers)?;
                    let p = posterior_file(o);
                    if p.exists() && !force {
                        return Err(IdError::Exists(p.display().to_string()));
                    }
                    Some(p)
                }
            };
            if let Some(o) = &out
                && o.exists()
                && !force
            {
                return Err(IdError::Exists(o.display().to_string()));
            }
            // Where the outputs cannot go is known before the fit: say so before it runs.
            if let Some(d) = &report
                && d.exists()
                && !d.is_dir()
            {
                return Err(IdError::Usage(format!(
                    "--report {}: exists and is not a folder",
                    d.display()
                )));
            }
            if let Some(o) = &out {
                check_file_destination(o)?;
            }
            if let Some(d) = &report
                && !force
                && d.join("residuals.parquet").exists()
            {
                return Err(IdError::Exists(
                    d.join("residuals.parquet").display().to_string(),
                ));
            }
            let opts = FitOptions {
                data: data.clone(),
                params,
                fit,
                position_only,
                directional,
                starts,
                seed,
            };
            let (problem, result) = run_fit(&opts)?;
            if let Some(d) = &report {
                pouch_identify::report::check_report(&problem, &result, d, force)?;
            }
            if let Some(d) = &report {
                pouch_identify::report::write_report(&problem, &result, d, force)?;
            }
            let post = match (posterior, &posterior_path) {
                (Some(n), Some(p)) => {
                    let bar = progress_bar(std::io::stderr().is_terminal() && !json);
                    let post =
                        sample_posterior(&problem, &result, n, walkers, seed, |done, total| {
                            bar.set_length(total as u64);
                            bar.set_position(done as u64);
                        })
                        .map_err(IdError::Fit)?;
                    bar.finish_and_clear();
                    let df = post
                        .frame()
                        .map_err(|e| IdError::write_other(p, e.to_string()))?;
                    let recordings: Vec<String> =
                        problem.recordings.iter().map(|r| r.path.clone()).collect();
                    let provenance = pouch_identify::provenance::provenance(
                        "posterior",
                        &recordings,
                        serde_json::json!({
                            "draws": n, "walkers": walkers, "seed": seed,
                            "rng": pouch_sim::rng::RNG_NAME,
                        }),
                    );
                    write_parquet_file(p, &df, &provenance, force)?;
                    Some(post)
                }
                _ => None,
            };
            if let Some(o) = &out {
                let relative = posterior_path
                    .as_ref()
                    .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()));
                write_file(o, &fit_toml(&result, &data, relative), force)?;
            }
            if json {
                let mut v = serde_json::to_value(&result).expect("serializes");
                if let (Some(p), Some(path)) = (&post, &posterior_path) {
                    v["posterior"] = serde_json::to_value(p).expect("serializes");
                    v["posterior"]["file"] = path.display().to_string().into();
                }
                println!("{v}");
            } else {
                print!("{}", fit_table(&result));
                if let (Some(p), Some(path)) = (&post, &posterior_path) {
                    print!("{}", p.table());
                    println!("→ {}", path.display());
                }
            }
            Ok(())
        }
        Command::Grid {
            data,
            param,
            from,
            to,
            step,
            params,
            position_only,
            out,
            json,
            force,
        } => {
            check_parameter_name("--param", &param)?;
            let values = grid::grid_values(from, to, step)?;
            let out = out.unwrap_or_else(|| PathBuf::from("results").join(format!("grid_{param}")));
            let opts = FitOptions {
                data,
                params,
                fit: vec![param.clone()],
                position_only,
                directional: false,
                starts: 0,
                seed: 0,
            };
            let problem = build_problem(&opts)?;
            let points = grid::run_grid(&problem, &values);
            let recordings: Vec<String> =
                problem.recordings.iter().map(|r| r.path.clone()).collect();
            grid::write_grid(&out, &param, &points, problem.len(), &recordings, force)?;
            if json {
                println!(
                    "{}",
                    serde_json::json!({
                        "param": param,
                        "out": out.display().to_string(),
                        "best": grid::best(&points).map(|b| b.value),
                        "warnings": grid::warnings(&param, &points, problem.len()),
                        "points": points,
                    })
                );
            } else {
                print!("{}", grid::grid_table(&param, &points, problem.len()));
                println!("→ {}", out.display());
            }
            Ok(())
        }
        Command::Validate {
            fit,
            data,
            params,
            position_only,
            report,
            json,
            force,
        } => {
            let base = fitted_params(&fit, params.as_deref())?;
            let problem = held_out_problem(base, &data, position_only)?;
            if let Some(d) = &report {
                if d.exists() && !d.is_dir() {
                    return Err(IdError::Usage(format!(
                        "--report {}: exists and is not a folder",
                        d.display()
                    )));
                }
                if !force
                    && let Some(f) = overlay_files(&problem, d).into_iter().find(|f| f.exists())
                {
                    return Err(IdError::Exists(f.display().to_string()));
                }
            }
            let (v, sims) = validate(&problem, &fit)?;
            if let Some(d) = &report {
                let folder = pouch_identify::folder::OutFolder::open(d)?;
                let p_atm = problem
                    .spec
                    .base
                    .resolve()
                    .map_err(|e| IdError::Usage(e.to_string()))?
                    .p_atm;
                let mut set = folder.staging();
                write_overlays(&problem, &sims, p_atm, &mut set)?;
                folder.commit(set)?;
            }
            if json {
                println!("{}", serde_json::to_string(&v).expect("serializes"));
            } else {
                print!("{}", validation_table(&v));
            }
            Ok(())
        }
        Command::Simulate {
            params,
            step,
            rate,
            no_noise,
            duration,
            seed,
            out,
            force,
        } => {
            let steps = parse_steps(&step)?;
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
            check_file_destination(&out)?;
            let plant = read_params(params.as_deref())?
                .resolve()
                .map_err(|e| IdError::Usage(e.to_string()))?;
            let test = StepTest {
                steps,
                duration,
                ts: 1.0 / rate,
                noise: !no_noise,
                seed,
                ..StepTest::default()
            };
            let rec = step_recording(&plant, &test).map_err(|t| {
                IdError::Fit(format!("the simulation stopped being finite at t = {t} s"))
            })?;
            write_file(&out, &rec.csv, force)?;
            for (ch, t) in &rec.clipped {
                eprintln!(
                    "pouch-id: warning: {ch} leaves the sensor's range 0..{SENSOR_RANGE_MBAR} mbar \
                     at t = {t} s: the recorded values are clipped there"
                );
            }
            Ok(())
        }
    }
}

/// `--step` values: `P1,P2` (at 0.5 s) or `T:P1,P2`, times increasing, set points within
/// vacuum and the regulators' range.
fn parse_steps(steps: &[String]) -> Result<Vec<(f64, [f64; 2])>, IdError> {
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
