//! `pouch-mc`: closed-loop runs of study files.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use pouch_montecarlo::report::TraceReport;
use pouch_montecarlo::{McError, output, trace};
use pouch_sim::study::Study;

#[derive(Parser)]
#[command(
    name = "pouch-mc",
    version,
    about = "Closed-loop runs of pouch-motor study files"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a study's nominal scenario for one controller and write its time series.
    Trace {
        /// The study file (TOML).
        study: PathBuf,
        /// Which controller: a kind (nested, simplified, pid) or a 1-based position in the file.
        #[arg(long)]
        controller: String,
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pouch-mc: error: {e}");
            ExitCode::from(e.exit_code() as u8)
        }
    }
}

fn run(cli: Cli) -> Result<(), McError> {
    match cli.command {
        Command::Trace {
            study,
            controller,
            out,
            json,
            force,
        } => {
            let study_file = Study::from_path(&study)?;
            let index = study_file.find_controller(&controller)?;
            output::check_writable(&out, force)?;
            let scenario = study_file.scenario(index);
            let (outcome, samples) = trace::run(&scenario);
            trace::write_csv(&out, &samples, scenario.plant.p_atm, force)?;
            let report = TraceReport::new(
                &study.display().to_string(),
                &scenario,
                &study_file.theory,
                &outcome,
                &out.display().to_string(),
                samples.len(),
            );
            if json {
                println!(
                    "{}",
                    serde_json::to_string(&report).expect("report serializes")
                );
            } else {
                print!("{}", report.to_table());
            }
            Ok(())
        }
    }
}
