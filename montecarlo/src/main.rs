//! `pouch-mc`: closed-loop runs of study files — Monte-Carlo studies, shard merges, traces.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Args, Parser, Subcommand};

use pouch_montecarlo::study::run::{RunOptions, StudyResult, run_study};
use pouch_montecarlo::study::source::StudySource;

use pouch_montecarlo::{McError, map::gain_map, sensitivity, study::merge, study::report, trace};

#[derive(Parser)]
#[command(
    name = "pouch-mc",
    version,
    about = "Monte-Carlo robustness studies of pouch-motor controllers",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Args, Clone)]
struct RunArgs {
    /// The study file (TOML). One per run: more are refused with a message that says so.
    #[arg(value_name = "STUDY")]
    studies: Vec<PathBuf>,
    /// Samples of the whole study (every controller runs on each); with `[sweep]`, per cell.
    #[arg(long, default_value_t = 1000)]
    samples: u64,
    /// Output folder (default: results/<study name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Master seed (default: the study's [run] seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Worker threads (default: every core).
    #[arg(long)]
    threads: Option<usize>,
    /// Run only shard K of N (K from 0), e.g. from SLURM_ARRAY_TASK_ID or JOB_COMPLETION_INDEX.
    #[arg(long, value_parser = parse_shard)]
    shard: Option<(u64, u64)>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Replace earlier results in the output folder.
    #[arg(long)]
    force: bool,
    /// Continue the interrupted run in the output folder (same study, seed, samples, shard);
    /// in a folder without one, start it.
    #[arg(long, conflicts_with = "force")]
    resume: bool,
    /// Samples per checkpoint chunk: what a kill can lose at most (see --resume).
    #[arg(long, default_value_t = pouch_montecarlo::study::runner::CHUNK, value_name = "N")]
    checkpoint_every: u64,
    /// No table and no progress bar: errors only (for batch jobs).
    #[arg(long, conflicts_with = "json")]
    quiet: bool,
}

#[derive(Subcommand)]
enum Command {
    /// Run a Monte-Carlo study (the same as giving no subcommand).
    Run(RunArgs),
    /// Join the output folders of a study's shards into one.
    Merge {
        /// Shard output folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
        /// Replace earlier results in the output folder.
        #[arg(long)]
        force: bool,
        /// No table and no notes: errors only (for batch jobs).
        #[arg(long, conflicts_with = "json")]
        quiet: bool,
    },
    /// Search the gains of the study's [tune] table for the best robust objective, validated on fresh samples.
    Tune(TuneArgs),
    /// Sobol' sensitivity indices of each controller's RMSE, MAE, peak pressure and ok-indicator
    /// over the study's uncertain inputs (N·(k + 2) runs).
    Sensitivity(SensitivityArgs),
    /// Run a study's nominal scenario (or one Monte-Carlo sample) for one controller and write its time series.
    Trace {
        /// The study file (TOML).
        study: PathBuf,
        /// Which controller: a kind (nested, simplified, pid) or a 1-based position in the file.
        #[arg(long)]
        controller: String,
        /// Replay sample I (0-based) of a Monte-Carlo run instead of the nominal scenario.
        #[arg(long, value_name = "I")]
        sample: Option<u64>,
        /// With --sample: the run's master seed (default: the study's [run] seed).
        #[arg(long, requires = "sample")]
        seed: Option<u64>,
        /// With --sample: the run's sample count (needed for a Latin hypercube).
        #[arg(long, requires = "sample", value_name = "N")]
        samples: Option<u64>,
        /// Where to write the CSV time series.
        #[arg(long)]
        out: PathBuf,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
        /// Replace an existing output file.
        #[arg(long)]
        force: bool,
    },
}

#[derive(Args, Clone)]
struct TuneArgs {
    /// The study file (TOML), with a [tune] table.
    study: PathBuf,
    /// Tune only this controller: a kind (nested, simplified, pid) or a 1-based position.
    #[arg(long)]
    controller: Option<String>,
    /// Samples every candidate runs on (validation: 4× as many fresh ones, or [tune] validation_factor×).
    #[arg(long, default_value_t = 100)]
    samples: u64,
    /// Candidates simulated per controller (default: [tune] budget).
    #[arg(long)]
    budget: Option<usize>,
    /// Output folder (default: results/<study name>_tune).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Master seed (default: the study's [run] seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Worker threads (default: every core).
    #[arg(long)]
    threads: Option<usize>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Replace an earlier tuning in the output folder.
    #[arg(long)]
    force: bool,
    /// No table and no progress bar: errors only (for batch jobs).
    #[arg(long, conflicts_with = "json")]
    quiet: bool,
}

#[derive(Args, Clone)]
struct SensitivityArgs {
    /// The study file (TOML).
    study: PathBuf,
    /// Base points N (runs: N·(k + 2) for k inputs); default: [sensitivity] samples.
    #[arg(long)]
    samples: Option<u64>,
    /// Bootstrap resamples of the 95 % intervals (default: [sensitivity] bootstrap, else 1000).
    #[arg(long)]
    bootstrap: Option<usize>,
    /// Output folder (default: results/<study name>_sensitivity).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Master seed (default: the study's [run] seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Worker threads (default: every core).
    #[arg(long)]
    threads: Option<usize>,
    /// Run only shard K of N of the base points (K from 0); `pouch-mc merge` the shards.
    #[arg(long, value_parser = parse_shard)]
    shard: Option<(u64, u64)>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Replace earlier results in the output folder.
    #[arg(long)]
    force: bool,
    /// No table and no progress bar: errors only (for batch jobs).
    #[arg(long, conflicts_with = "json")]
    quiet: bool,
}

fn parse_shard(s: &str) -> Result<(u64, u64), String> {
    let (k, n) = s.split_once('/').ok_or("expected K/N, e.g. 0/8")?;
    let k: u64 = k
        .trim()
        .parse()
        .map_err(|_| format!("shard index `{k}` is not a whole number"))?;
    let n: u64 = n
        .trim()
        .parse()
        .map_err(|_| format!("shard count `{n}` is not a whole number"))?;
    if n == 0 || k >= n {
        return Err(format!("need 0 ≤ K < N, got {k}/{n}"));
    }
    Ok((k, n))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!(
                "pouch-mc: error: {}",
                pouch_sim::error::excerpt(&e.to_string())
            );
            ExitCode::from(e.exit_code() as u8)
        }
    }
}

/// A note to the user on stderr (what was found in an output folder).
fn note(text: &str) {
    eprintln!("pouch-mc: {text}");
}

/// Prints each warning on stderr.
fn warn(warnings: &[String]) {
    for w in warnings {
        eprintln!("pouch-mc: warning: {w}");
    }
}

fn print_result(r: &StudyResult, out: &str, json: bool) {
    warn(&r.provenance.warnings);
    if json {
        println!("{}", report::to_json(r, out));
    } else {
        print!("{}", report::to_table(r, out));
    }
}

fn dispatch(cli: Cli) -> Result<ExitCode, McError> {
    match cli.command {
        None => run(cli.run),
        Some(Command::Run(args)) => run(args),
        Some(Command::Merge {
            dirs,
            out,
            json,
            force,
            quiet,
        }) => {
            if dirs
                .first()
                .is_some_and(|d| sensitivity::run::is_sensitivity_folder(d))
            {
                let r = sensitivity::run::merge_sensitivity(&dirs, &out, force, None)?;
                if !quiet {
                    print_sensitivity(&r, &out.display().to_string(), json);
                }
                return Ok(ExitCode::SUCCESS);
            }
            let r = merge::merge(&dirs, &out, force, if quiet { |_| {} } else { note })?;
            if !quiet {
                print_result(&r, &out.display().to_string(), json);
            }
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Tune(args)) => tune(args),
        Some(Command::Sensitivity(args)) => sensitivity(args),
        Some(Command::Trace {
            study,
            controller,
            sample,
            seed,
            samples,
            out,
            json,
            force,
        }) => {
            let replay = sample.map(|sample| trace::run::Replay {
                sample,
                seed,
                samples,
            });
            let plan = trace::run::TracePlan::new(&study, &controller, replay, &out, force)?;
            warn(&plan.warnings());
            let report = plan.run(&out, force)?;
            if json {
                println!(
                    "{}",
                    serde_json::to_string(&report).expect("report serializes")
                );
            } else {
                print!("{}", report.to_table());
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn print_sensitivity(r: &sensitivity::run::SensitivityResult, out: &str, json: bool) {
    if json {
        println!("{}", sensitivity::report::to_json(r, out));
    } else {
        print!("{}", sensitivity::report::to_table(r, out));
    }
}

/// The Ctrl-C flag: the first press stops after the runs in progress, the second aborts.
fn interrupt_flag() -> Arc<AtomicBool> {
    let interrupt = Arc::new(AtomicBool::new(false));
    let flag = interrupt.clone();
    let _ = ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!("\npouch-mc: stopping after the samples in progress (Ctrl-C again to abort)");
    });
    interrupt
}

fn sensitivity(args: SensitivityArgs) -> Result<ExitCode, McError> {
    let out = args.out.unwrap_or_else(|| {
        let stem = args
            .study
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or("study".into());
        PathBuf::from("results").join(format!("{stem}_sensitivity"))
    });
    let interrupt = interrupt_flag();
    let opts = sensitivity::run::SensitivityOptions {
        run: RunOptions {
            samples: args.samples.unwrap_or(0),
            out: out.clone(),
            seed: args.seed,
            threads: args.threads,
            shard: args.shard,
            force: args.force,
            progress: !args.quiet && std::io::stderr().is_terminal(),
            resume: false,
            checkpoint_every: pouch_montecarlo::study::runner::CHUNK,
            note: if args.quiet { |_| {} } else { note },
        },
        bootstrap: args.bootstrap,
    };
    let r = sensitivity::run::run_sensitivity(&args.study, &opts, &interrupt)?;
    if !args.quiet {
        print_sensitivity(&r, &out.display().to_string(), args.json);
    }
    Ok(if r.provenance.run.complete {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(130)
    })
}

fn run(args: RunArgs) -> Result<ExitCode, McError> {
    let study = match args.studies.as_slice() {
        [] => {
            return Err(McError::Usage(
                "no study file given: pouch-mc --samples N STUDY.toml (see --help)".into(),
            ));
        }
        [one] => one.clone(),
        many => {
            let names: Vec<String> = many.iter().map(|p| p.display().to_string()).collect();
            return Err(McError::Usage(format!(
                "one study per run, got {}: {}; run each on its own, with its own --out",
                many.len(),
                names.join(", ")
            )));
        }
    };
    let out = args.out.unwrap_or_else(|| {
        let stem = study
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or("study".into());
        PathBuf::from("results").join(stem)
    });
    // SIGINT, SIGTERM and SIGHUP (what Slurm and Kubernetes send) alike (ctrlc's
    // `termination`): the finished samples are checkpointed and committed, flagged
    // incomplete, and `--resume` continues.
    let interrupt = interrupt_flag();
    let opts = RunOptions {
        samples: args.samples,
        out: out.clone(),
        seed: args.seed,
        threads: args.threads,
        shard: args.shard,
        force: args.force,
        progress: !args.quiet && std::io::stderr().is_terminal(),
        resume: args.resume,
        checkpoint_every: args.checkpoint_every,
        note: if args.quiet { |_| {} } else { note },
    };
    let source = StudySource::read(&study)?;
    if source.study.sweep.is_some() {
        let r = gain_map::run_map(source, &opts, &interrupt)?;
        if !args.quiet {
            warn(&r.provenance.warnings);
        }
        let out = out.display().to_string();
        if args.json {
            println!("{}", gain_map::to_json(&r, &out));
        } else if !args.quiet {
            print!("{}", gain_map::to_table(&r, &out));
        }
        return Ok(if r.provenance.complete {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(130)
        });
    }
    let r = run_study(source, &opts, &interrupt)?;
    if !args.quiet {
        print_result(&r, &out.display().to_string(), args.json);
    }
    Ok(if r.provenance.complete {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(130)
    })
}

fn tune(args: TuneArgs) -> Result<ExitCode, McError> {
    let out = args.out.unwrap_or_else(|| {
        let stem = args
            .study
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or("study".into());
        PathBuf::from("results").join(format!("{stem}_tune"))
    });
    let interrupt = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupt.clone();
        let _ = ctrlc::set_handler(move || {
            if flag.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
            eprintln!(
                "\npouch-mc: stopping the search; validating the best so far (Ctrl-C again to abort)"
            );
        });
    }
    let opts = pouch_montecarlo::tune::TuneOptions {
        samples: args.samples,
        budget: args.budget,
        controller: args.controller,
        out: out.clone(),
        seed: args.seed,
        threads: args.threads,
        force: args.force,
        progress: !args.quiet && std::io::stderr().is_terminal(),
    };
    let r = pouch_montecarlo::tune::run_tune(&args.study, &opts, &interrupt)?;
    let out = out.display().to_string();
    if args.json {
        println!("{}", pouch_montecarlo::tune::report::to_json(&r, &out));
    } else if !args.quiet {
        print!("{}", pouch_montecarlo::tune::report::to_table(&r, &out));
    }
    Ok(if r.provenance.complete {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(130)
    })
}
