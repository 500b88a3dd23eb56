//! `pouch-id`: identification of pouch-motor model parameters from step recordings. Argument
//! parsing and printing; each subcommand's steps are the library's `cmd_*` modules.

use std::io::IsTerminal;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use pouch_identify::command::cli::IdError;
use pouch_identify::command::fit::{FitArgs, fit_command};
use pouch_identify::command::grid::{GridArgs, grid_command};
use pouch_identify::command::simulate::{SimulateArgs, simulate_command};
use pouch_identify::command::validate::{ValidateArgs, validate_command};
use pouch_identify::estimate::validate::validation_table;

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
    Fit(FitArgs),
    /// The article's grid search: the fit's cost and each channel's RMSE over one parameter,
    /// every other one fixed.
    Grid(GridArgs),
    /// A fitted model against held-out recordings: χ²/n and RMSE per channel, a verdict.
    Validate(ValidateArgs),
    /// Write a synthetic step recording made with given parameters.
    Simulate(SimulateArgs),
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
        Command::Fit(args) => {
            let progress = std::io::stderr().is_terminal() && !args.json;
            let r = fit_command(&args, progress)?;
            if args.json {
                println!("{}", r.json());
            } else {
                print!("{}", r.table());
            }
        }
        Command::Grid(args) => {
            let r = grid_command(&args)?;
            if args.json {
                println!("{}", r.json());
            } else {
                print!("{}", r.table());
            }
        }
        Command::Validate(args) => {
            let v = validate_command(&args)?;
            if args.json {
                println!("{}", serde_json::to_string(&v).expect("serializes"));
            } else {
                print!("{}", validation_table(&v));
            }
        }
        Command::Simulate(args) => {
            for w in simulate_command(&args)? {
                eprintln!("pouch-id: warning: {w}");
            }
        }
    }
    Ok(())
}
