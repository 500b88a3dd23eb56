//! `pouch-id`: identification of model parameters from step recordings.
//!
//! Not built yet: `pouch-id fit`, `simulate` and `grid` come with the identification issue.
//! Until then this binary says so and exits with status 2.

use std::process::ExitCode;

fn main() -> ExitCode {
    eprintln!(
        "pouch-id {}: identification (fit, simulate, grid) is not implemented yet; \
         the simulation core is available through `pouch-mc trace`",
        env!("CARGO_PKG_VERSION")
    );
    ExitCode::from(2)
}
