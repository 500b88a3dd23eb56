//! Levenberg–Marquardt with box bounds, written as an argmin [`Solver`].
//!
//! For residuals `r(θ)` with Jacobian `J`, each iteration solves
//! `(JᵀJ + λ diag(JᵀJ)) δ = −Jᵀ r` (Marquardt's scaling), projects `θ + δ` onto the box, and
//! accepts the step if the cost `½|r|²` falls (then `λ ← λ/3`), else rejects it (`λ ← 2λ`).
//! A trial point whose simulation fails is rejected like a worse one. It stops when the
//! decrease that the linear model predicts for the next step, `−gᵀδ − ½ δᵀJᵀJδ` with
//! `g = Jᵀr`, is below `tol · (1 + cost)` (nothing left to gain: the usual LM test, which also
//! ends the run of rejected steps after convergence), when the step is below 1e-10, or when λ
//! grows past 1e12. Only the free parameters' Jacobian columns are computed, by forward
//! differences.

use argmin::core::{
    Error, IterState, KV, Problem, Solver, State, TerminationReason, TerminationStatus,
};
use nalgebra::{DMatrix, DVector};

use crate::problem::FitProblem;

/// State of the solver in argmin's terms (parameters are the log values).
pub type LmState = IterState<Vec<f64>, (), (), (), (), f64>;

/// The solver.
#[derive(Debug, Clone)]
pub struct LevenbergMarquardt {
    lambda: f64,
    lower: Vec<f64>,
    upper: Vec<f64>,
    /// Indices of the parameters held fixed (for profiles).
    fixed: Vec<usize>,
    residuals: Vec<f64>,
    jacobian: Option<DMatrix<f64>>,
    last_predicted: f64,
    last_cost: f64,
    last_step: f64,
    /// Tolerance on the predicted decrease, relative to `1 + cost`.
    pub tol: f64,
}

impl LevenbergMarquardt {
    /// A solver for log-box `[lower, upper]` with parameters `fixed` held.
    pub fn new(lower: Vec<f64>, upper: Vec<f64>, fixed: Vec<usize>) -> Self {
        Self {
            lambda: 1e-3,
            lower,
            upper,
            fixed,
            residuals: Vec::new(),
            jacobian: None,
            last_predicted: f64::INFINITY,
            last_cost: f64::INFINITY,
            last_step: f64::INFINITY,
            tol: 1e-9,
        }
    }

    fn project(&self, theta: &mut [f64]) {
        for (k, t) in theta.iter_mut().enumerate() {
            *t = t.clamp(self.lower[k], self.upper[k]);
        }
    }
}

fn cost_of(r: &[f64]) -> f64 {
    0.5 * r.iter().map(|v| v * v).sum::<f64>()
}

fn err(e: crate::problem::SimFailure) -> Error {
    Error::msg(e.0)
}

impl Solver<FitProblem, LmState> for LevenbergMarquardt {
    fn name(&self) -> &str {
        "Levenberg–Marquardt (box, log space)"
    }

    fn init(
        &mut self,
        problem: &mut Problem<FitProblem>,
        state: LmState,
    ) -> Result<(LmState, Option<KV>), Error> {
        let mut theta = state
            .get_param()
            .cloned()
            .ok_or_else(|| Error::msg("no starting point"))?;
        self.project(&mut theta);
        let r = problem.problem("residuals", |p| p.residuals(&theta).map_err(err))?;
        let c = cost_of(&r);
        self.residuals = r;
        Ok((state.param(theta).cost(c), None))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<FitProblem>,
        state: LmState,
    ) -> Result<(LmState, Option<KV>), Error> {
        let theta = state.get_param().cloned().expect("set in init");
        let cost = state.get_cost();
        let n = theta.len();
        let free: Vec<usize> = (0..n).filter(|k| !self.fixed.contains(k)).collect();
        let j = match self.jacobian.take() {
            Some(j) => j,
            None => problem.problem("jacobian", |p| {
                p.jacobian_forward(&theta, &self.residuals, &free)
                    .map_err(err)
            })?,
        };
        let jf = DMatrix::from_fn(j.nrows(), free.len(), |i, c| j[(i, free[c])]);
        let r = DVector::from_column_slice(&self.residuals);
        let jtj = jf.transpose() * &jf;
        let g = jf.transpose() * &r;
        let mut a = jtj.clone();
        for d in 0..free.len() {
            a[(d, d)] += self.lambda * jtj[(d, d)].max(1e-12);
        }
        let delta = a
            .lu()
            .solve(&(-&g))
            .unwrap_or_else(|| DVector::zeros(free.len()));
        self.last_predicted = -(g.dot(&delta) + 0.5 * delta.dot(&(&jtj * &delta)));
        self.last_cost = cost;
        let mut trial = theta.clone();
        for (c, &k) in free.iter().enumerate() {
            trial[k] += delta[c];
        }
        self.project(&mut trial);
        let step = trial
            .iter()
            .zip(&theta)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let tried = problem.problem("residuals", |p| Ok(p.residuals(&trial)))?;
        match tried {
            Ok(rt) if cost_of(&rt) < cost => {
                let c = cost_of(&rt);
                self.last_step = step;
                self.residuals = rt;
                self.lambda = (self.lambda / 3.0).max(1e-12);
                Ok((state.param(trial).cost(c), None))
            }
            _ => {
                self.jacobian = Some(j);
                self.lambda *= 2.0;
                self.last_step = step;
                Ok((state.param(theta).cost(cost), None))
            }
        }
    }

    fn terminate(&mut self, _state: &LmState) -> TerminationStatus {
        if self.lambda > 1e12
            || self.last_predicted < self.tol * (1.0 + self.last_cost)
            || self.last_step < 1e-10
        {
            TerminationStatus::Terminated(TerminationReason::SolverConverged)
        } else {
            TerminationStatus::NotTerminated
        }
    }
}
