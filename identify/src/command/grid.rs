//! `pouch-id grid`: the article's one-parameter grid search as a command — its flags
//! ([`GridArgs`]), the grid's runs and files ([`crate::estimate::grid`]) and what is printed.

use std::path::PathBuf;

use crate::command::cli::{FitOptions, IdError, build_problem, check_parameter_name};
use crate::estimate::grid::{self, GridPoint};

/// The flags of `pouch-id grid`.
#[derive(clap::Args, Debug, Clone)]
pub struct GridArgs {
    /// Recordings (CSV).
    #[arg(required = true)]
    pub data: Vec<PathBuf>,
    /// The parameter (MODEL.md name).
    #[arg(long)]
    pub param: String,
    /// First value.
    #[arg(long)]
    pub from: f64,
    /// Last value (included).
    #[arg(long)]
    pub to: f64,
    /// Spacing.
    #[arg(long)]
    pub step: f64,
    /// Values of every other parameter (TOML; MODEL.md defaults otherwise).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Use the position channel only.
    #[arg(long)]
    pub position_only: bool,
    /// Output folder for grid.parquet and the plot (default results/grid_<param>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Replace existing outputs.
    #[arg(long)]
    pub force: bool,
}

/// What `pouch-id grid` found.
#[derive(Debug)]
pub struct GridRun {
    /// The parameter.
    pub param: String,
    /// The output folder.
    pub out: PathBuf,
    /// Cost and RMSE at each grid value.
    pub points: Vec<GridPoint>,
    /// Residuals of the problem.
    pub residuals: usize,
}

/// Runs `pouch-id grid`: checks the parameter and the grid, reads the recordings, evaluates
/// every grid value and writes `grid.parquet` and the plot into the output folder.
pub fn grid_command(args: &GridArgs) -> Result<GridRun, IdError> {
    let param = &args.param;
    check_parameter_name("--param", param)?;
    let values = grid::grid_values(args.from, args.to, args.step)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("results").join(format!("grid_{param}")));
    let opts = FitOptions {
        data: args.data.clone(),
        params: args.params.clone(),
        fit: vec![param.clone()],
        position_only: args.position_only,
        directional: false,
        starts: 0,
        seed: 0,
    };
    let problem = build_problem(&opts)?;
    let points = grid::run_grid(&problem, &values);
    let recordings: Vec<String> = problem.recordings.iter().map(|r| r.path.clone()).collect();
    grid::write_grid(&out, param, &points, problem.len(), &recordings, args.force)?;
    Ok(GridRun {
        param: param.clone(),
        out,
        points,
        residuals: problem.len(),
    })
}

impl GridRun {
    /// One JSON object: the best value, the warnings and every point.
    pub fn json(&self) -> String {
        serde_json::json!({
            "param": self.param,
            "out": self.out.display().to_string(),
            "best": grid::best(&self.points).map(|b| b.value),
            "warnings": grid::warnings(&self.param, &self.points, self.residuals),
            "points": self.points,
        })
        .to_string()
    }

    /// The table for people, then the output folder.
    pub fn table(&self) -> String {
        format!(
            "{}→ {}\n",
            grid::grid_table(&self.param, &self.points, self.residuals),
            self.out.display()
        )
    }
}
