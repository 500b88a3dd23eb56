//! Levenberg–Marquardt with box bounds, written as an argmin [`Solver`].
//!
//! For residuals `r(θ)` with Jacobian `J`, each iteration solves
//! `(JᵀJ + λ diag(JᵀJ)) δ = −Jᵀ r` (Marquardt's scaling) over the free parameters that can
//! move (one on a bound whose descent direction leaves the box is held for the step: the active
//! set of a projected method), shortens `δ` to at most [`MAX_STEP`] in log space, projects
//! `θ + δ` onto the box, and accepts the step if the cost `½|r|²` falls, else rejects it.
//! λ follows the gain ratio `ρ` = actual / predicted decrease: `λ/10` when `ρ > 0.75`, `2λ` when
//! `ρ < 0.25`; a rejection multiplies λ by 2, 4, 8, … for rejections in a row (Nielsen).
//! A trial point whose simulation fails is rejected like a worse one. It stops, before
//! simulating the trial, when the decrease that the linear model predicts for the step,
//! `−gᵀδ − ½ δᵀJᵀJδ` with `g = Jᵀr`, is below `tol · (1 + cost)` (nothing left to gain: the
//! usual LM test, which also ends a run of rejected steps after convergence) and, when λ > 1
//! (a short, damped step predicts little wherever it starts), the undamped Gauss–Newton step's
//! predicted decrease is below it too. It also stops, and says why ([`StopReason`]), when the
//! step is below 1e-10 or λ grows past 1e12 without that test being met (a stall, not a
//! minimum), or at the iteration limit. Only the free parameters' Jacobian columns are
//! computed, by forward differences, and at the trial point itself, in the trial's batch of
//! simulations ([`FitProblem::residuals_with_jacobian`]): an accepted trial comes with its
//! Jacobian, and with three free parameters trial and Jacobian are one four-lane batch.

use argmin::core::{
    Error, Executor, IterState, KV, Problem, Solver, State, TerminationReason, TerminationStatus,
};
use nalgebra::{DMatrix, DVector};

use crate::estimate::problem::{FitProblem, SimFailure};

/// Residuals and their forward-difference Jacobian: what the solver needs of a problem
/// ([`FitProblem`], or a known-answer problem in the tests).
pub trait LeastSquares {
    /// The residuals at `theta`.
    fn residuals(&self, theta: &[f64]) -> Result<Vec<f64>, SimFailure>;
    /// The residuals at `theta` and, when it can be evaluated, the Jacobian's `columns` there
    /// (by default one after the other; [`FitProblem`] simulates them in one batch).
    fn residuals_with_jacobian(
        &self,
        theta: &[f64],
        columns: &[usize],
    ) -> Result<(Vec<f64>, Option<DMatrix<f64>>), SimFailure> {
        let r = self.residuals(theta)?;
        let j = self.jacobian_forward(theta, &r, columns).ok();
        Ok((r, j))
    }
    /// The Jacobian's `columns` at `theta`, where the residuals are `r0`.
    fn jacobian_forward(
        &self,
        theta: &[f64],
        r0: &[f64],
        columns: &[usize],
    ) -> Result<DMatrix<f64>, SimFailure>;
}

impl LeastSquares for FitProblem {
    fn residuals(&self, theta: &[f64]) -> Result<Vec<f64>, SimFailure> {
        FitProblem::residuals(self, theta)
    }
    fn residuals_with_jacobian(
        &self,
        theta: &[f64],
        columns: &[usize],
    ) -> Result<(Vec<f64>, Option<DMatrix<f64>>), SimFailure> {
        FitProblem::residuals_with_jacobian(self, theta, columns)
    }
    fn jacobian_forward(
        &self,
        theta: &[f64],
        r0: &[f64],
        columns: &[usize],
    ) -> Result<DMatrix<f64>, SimFailure> {
        FitProblem::jacobian_forward(self, theta, r0, columns)
    }
}

/// Why a run of the solver stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The linear model predicts nothing left to gain (the convergence test), or nothing can
    /// move.
    Converged,
    /// λ grew past 1e12: every step was rejected, the model and the cost disagree.
    LambdaLimit,
    /// The step fell below 1e-10 in log space without the convergence test being met.
    StepLimit,
    /// The iteration limit was reached first.
    IterationLimit,
}

impl StopReason {
    /// In words.
    pub fn words(self) -> &'static str {
        match self {
            StopReason::Converged => "converged",
            StopReason::LambdaLimit => "stopped: λ limit (every step rejected)",
            StopReason::StepLimit => "stopped: step limit (steps below 1e-10)",
            StopReason::IterationLimit => "stopped: iteration limit",
        }
    }
}

/// The outcome of one run of the solver.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalFit {
    /// The best point (log values).
    pub theta: Vec<f64>,
    /// Its cost `½|r|²`.
    pub cost: f64,
    /// Why the run stopped.
    pub stop: StopReason,
    /// Iterations taken.
    pub iterations: u64,
}

/// Runs the solver on `problem` from `theta0` in the box `[lower, upper]` (log values) with
/// `fixed` held, to tolerance `tol`, for at most `max_iters` iterations.
#[allow(clippy::too_many_arguments)]
pub fn minimize<P: LeastSquares>(
    problem: P,
    theta0: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    fixed: Vec<usize>,
    tol: f64,
    max_iters: u64,
) -> Result<LocalFit, SimFailure> {
    let mut solver = LevenbergMarquardt::new(lower, upper, fixed);
    solver.tol = tol;
    let res = Executor::new(problem, solver)
        .configure(|s| s.param(theta0).max_iters(max_iters))
        .ctrlc(false)
        .run()
        .map_err(|e| SimFailure(e.to_string()))?;
    let state = res.state();
    let theta = state
        .get_best_param()
        .cloned()
        .or_else(|| state.get_param().cloned())
        .expect("has a parameter");
    Ok(LocalFit {
        theta,
        cost: state.get_best_cost(),
        stop: res.solver().stop_reason(),
        iterations: state.get_iter(),
    })
}

/// λ beyond which the solver gives up.
pub const LAMBDA_LIMIT: f64 = 1e12;

/// Step (log space) below which the solver gives up.
pub const STEP_LIMIT: f64 = 1e-10;

/// Longest step in log space (a factor e² on any parameter): far from the optimum the linear
/// model's steps are much longer than it can be trusted for.
pub const MAX_STEP: f64 = 2.0;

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
    converged: bool,
    /// Factor of the next increase of λ (doubles with every rejection in a row).
    growth: f64,
    /// Tolerance on the predicted decrease, relative to `1 + cost`.
    pub tol: f64,
}

impl LevenbergMarquardt {
    /// Why the solver stopped, after a run ([`StopReason::IterationLimit`] if none of its own
    /// tests ended it).
    pub fn stop_reason(&self) -> StopReason {
        if self.converged {
            StopReason::Converged
        } else if self.lambda > LAMBDA_LIMIT {
            StopReason::LambdaLimit
        } else if self.last_step < STEP_LIMIT {
            StopReason::StepLimit
        } else {
            StopReason::IterationLimit
        }
    }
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
            converged: false,
            growth: 2.0,
            tol: 1e-9,
        }
    }

    /// The free parameters that move this step: a parameter on a bound whose descent
    /// direction (the gradient `Jᵀr` at `k`) leaves the box stays there (the active set of a
    /// projected method), and the others' step is then the box's own.
    fn moving(
        &self,
        j: &DMatrix<f64>,
        r: &DVector<f64>,
        theta: &[f64],
        free: &[usize],
    ) -> Vec<usize> {
        free.iter()
            .copied()
            .filter(|&k| {
                let g_k = j.column(k).dot(r);
                let at_lower = theta[k] <= self.lower[k] && g_k > 0.0;
                let at_upper = theta[k] >= self.upper[k] && g_k < 0.0;
                !(at_lower || at_upper)
            })
            .collect()
    }

    /// The damped Gauss–Newton step `(JᵀJ + λ diag JᵀJ) δ = −Jᵀr` (diagonal floored at
    /// 1e-12), its longest component capped at [`MAX_STEP`]; zero if the system is singular.
    fn damped_step(&self, jtj: &DMatrix<f64>, g: &DVector<f64>) -> DVector<f64> {
        let mut a = jtj.clone();
        for d in 0..g.len() {
            a[(d, d)] += self.lambda * jtj[(d, d)].max(1e-12);
        }
        let mut delta = a
            .lu()
            .solve(&(-g))
            .unwrap_or_else(|| DVector::zeros(g.len()));
        let longest = delta.amax();
        if longest > MAX_STEP {
            delta *= MAX_STEP / longest;
        }
        delta
    }

    /// Whether the fit is converged: the predicted decrease of the damped step is below
    /// `threshold`, and — since a large λ shrinks the step, and with it the predicted decrease,
    /// wherever the solver stands — so is the undamped (Gauss–Newton) step's when λ > 1.
    fn nothing_left(&self, jtj: &DMatrix<f64>, g: &DVector<f64>, threshold: f64) -> bool {
        self.last_predicted < threshold
            && (self.lambda <= 1.0 || {
                let mut a0 = jtj.clone();
                for d in 0..g.len() {
                    a0[(d, d)] += 1e-12 * jtj[(d, d)].max(1e-12);
                }
                a0.lu()
                    .solve(&(-g))
                    .is_none_or(|d0| predicted_decrease(jtj, g, &d0) < threshold)
            })
    }

    /// Takes a trial point that lowered the cost from `cost` to `c` (its residuals `rt` and
    /// Jacobian `jt`): λ falls tenfold when the gain ratio exceeds 0.75, doubles below 0.25.
    fn accept(&mut self, cost: f64, c: f64, rt: Vec<f64>, jt: Option<DMatrix<f64>>) {
        let gain = (cost - c) / self.last_predicted;
        self.residuals = rt;
        self.jacobian = jt;
        if gain > 0.75 {
            self.lambda = (self.lambda / 10.0).max(1e-12);
        } else if gain < 0.25 {
            self.lambda *= 2.0;
        }
        self.growth = 2.0;
    }

    /// Refuses a trial point that did not lower the cost (or could not be simulated): the
    /// point stays, with its Jacobian `j`, and λ grows by a factor that doubles each time.
    fn reject(&mut self, j: DMatrix<f64>) {
        self.jacobian = Some(j);
        self.lambda *= self.growth;
        self.growth *= 2.0;
    }

    /// Indices of the free parameters.
    fn free(&self, n: usize) -> Vec<usize> {
        (0..n).filter(|k| !self.fixed.contains(k)).collect()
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

/// The decrease of the cost `½|r|²` that the linear model predicts for step `delta`:
/// `−(gᵀδ + ½ δᵀ JᵀJ δ)`.
fn predicted_decrease(jtj: &DMatrix<f64>, g: &DVector<f64>, delta: &DVector<f64>) -> f64 {
    -(g.dot(delta) + 0.5 * delta.dot(&(jtj * delta)))
}

fn err(e: SimFailure) -> Error {
    Error::msg(e.0)
}

impl<P: LeastSquares> Solver<P, LmState> for LevenbergMarquardt {
    fn name(&self) -> &str {
        "Levenberg–Marquardt (box, log space)"
    }

    fn init(
        &mut self,
        problem: &mut Problem<P>,
        state: LmState,
    ) -> Result<(LmState, Option<KV>), Error> {
        let mut theta = state
            .get_param()
            .cloned()
            .ok_or_else(|| Error::msg("no starting point"))?;
        self.project(&mut theta);
        let free = self.free(theta.len());
        let (r, j) = problem.problem("residuals", |p| {
            p.residuals_with_jacobian(&theta, &free).map_err(err)
        })?;
        let c = cost_of(&r);
        self.residuals = r;
        self.jacobian = j;
        Ok((state.param(theta).cost(c), None))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<P>,
        state: LmState,
    ) -> Result<(LmState, Option<KV>), Error> {
        let theta = state.get_param().cloned().expect("set in init");
        let cost = state.get_cost();
        let n = theta.len();
        let free = self.free(n);
        let j = match self.jacobian.take() {
            Some(j) => j,
            None => problem.problem("jacobian", |p| {
                p.jacobian_forward(&theta, &self.residuals, &free)
                    .map_err(err)
            })?,
        };
        let r = DVector::from_column_slice(&self.residuals);
        let moving = self.moving(&j, &r, &theta, &free);
        if moving.is_empty() {
            // Nothing can move (every parameter held or pressed against its bound, as in the
            // profile of a one-parameter fit): the point is the answer.
            self.last_predicted = 0.0;
            self.last_cost = cost;
            self.converged = true;
            self.jacobian = Some(j);
            return Ok((state.param(theta).cost(cost), None));
        }
        let jf = DMatrix::from_fn(j.nrows(), moving.len(), |i, c| j[(i, moving[c])]);
        let jtj = jf.transpose() * &jf;
        let g = jf.transpose() * &r;
        let delta = self.damped_step(&jtj, &g);
        self.last_predicted = predicted_decrease(&jtj, &g, &delta);
        self.last_cost = cost;
        let threshold = self.tol * (1.0 + cost);
        if self.nothing_left(&jtj, &g, threshold) {
            self.converged = true;
            self.jacobian = Some(j);
            return Ok((state.param(theta).cost(cost), None));
        }
        let mut trial = theta.clone();
        for (c, &k) in moving.iter().enumerate() {
            trial[k] += delta[c];
        }
        self.project(&mut trial);
        let step = trial
            .iter()
            .zip(&theta)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        self.last_step = step;
        let tried =
            problem.problem(
                "residuals",
                |p| Ok(p.residuals_with_jacobian(&trial, &free)),
            )?;
        match tried {
            Ok((rt, jt)) if cost_of(&rt) < cost => {
                let c = cost_of(&rt);
                self.accept(cost, c, rt, jt);
                Ok((state.param(trial).cost(c), None))
            }
            _ => {
                self.reject(j);
                Ok((state.param(theta).cost(cost), None))
            }
        }
    }

    fn terminate(&mut self, _state: &LmState) -> TerminationStatus {
        match self.stop_reason() {
            StopReason::Converged => {
                TerminationStatus::Terminated(TerminationReason::SolverConverged)
            }
            StopReason::IterationLimit => TerminationStatus::NotTerminated,
            other => TerminationStatus::Terminated(TerminationReason::SolverExit(
                other.words().to_string(),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// [`minimize`] in the box `[−5, 5]` of every coordinate, nothing fixed.
    fn solve(p: impl LeastSquares, start: Vec<f64>, tol: f64, iters: u64) -> LocalFit {
        let n = start.len();
        minimize(p, start, vec![-5.0; n], vec![5.0; n], vec![], tol, iters).unwrap()
    }

    /// Residuals `f(θ)` with a forward-difference Jacobian, for known-answer problems.
    struct Closure<F>(F);

    impl<F: Fn(&[f64]) -> Vec<f64>> LeastSquares for Closure<F> {
        fn residuals(&self, theta: &[f64]) -> Result<Vec<f64>, SimFailure> {
            Ok((self.0)(theta))
        }
        fn jacobian_forward(
            &self,
            theta: &[f64],
            r0: &[f64],
            columns: &[usize],
        ) -> Result<DMatrix<f64>, SimFailure> {
            let mut j = DMatrix::zeros(r0.len(), theta.len());
            for &k in columns {
                let mut t = theta.to_vec();
                let h = 1e-7;
                t[k] += h;
                let r = (self.0)(&t);
                for i in 0..r0.len() {
                    j[(i, k)] = (r[i] - r0[i]) / h;
                }
            }
            Ok(j)
        }
    }

    /// `y = A e^{−k t}` sampled exactly with a known perturbation: the optimum of the log
    /// model `ln y = ln A − k t` is ordinary least squares, which the log-parametrised
    /// nonlinear fit of `y` itself must reproduce where the perturbation is zero, and the
    /// residual-free optimum where it is exact.
    #[test]
    fn exponential_decay_reaches_the_analytic_optimum() {
        let t: Vec<f64> = (0..40).map(|i| i as f64 * 0.1).collect();
        let (a, k) = (3.0_f64, 0.7_f64);
        // Exact data: the optimum is (A, k) itself with zero cost.
        let exact: Vec<f64> = t.iter().map(|&ti| a * (-k * ti).exp()).collect();
        let p = Closure(|th: &[f64]| {
            let (aa, kk) = (th[0].exp(), th[1].exp());
            t.iter()
                .zip(&exact)
                .map(|(&ti, y)| aa * (-kk * ti).exp() - y)
                .collect()
        });
        let fit = solve(p, vec![0.0, 0.0], 1e-14, 200);
        assert_eq!(fit.stop, StopReason::Converged);
        assert!(
            (fit.theta[0].exp() - a).abs() < 1e-6 && (fit.theta[1].exp() - k).abs() < 1e-6,
            "{fit:?}"
        );
        // Noisy data, residuals in log y: the model is linear in (ln A, k) and the optimum is
        // the closed-form least-squares line; fit k in log space too.
        let noisy: Vec<f64> = exact
            .iter()
            .enumerate()
            .map(|(i, y)| y * (0.05 * ((i * 7919 % 13) as f64 - 6.0) / 6.0).exp())
            .collect();
        let ly: Vec<f64> = noisy.iter().map(|y| y.ln()).collect();
        let n = t.len() as f64;
        let (mt, my) = (t.iter().sum::<f64>() / n, ly.iter().sum::<f64>() / n);
        let sxy: f64 = t.iter().zip(&ly).map(|(a, b)| (a - mt) * (b - my)).sum();
        let sxx: f64 = t.iter().map(|a| (a - mt) * (a - mt)).sum();
        let slope = sxy / sxx;
        let (ln_a, k_hat) = (my - slope * mt, -slope);
        let p = Closure(|th: &[f64]| {
            let kk = th[1].exp();
            t.iter()
                .zip(&ly)
                .map(|(&ti, y)| th[0] - kk * ti - y)
                .collect()
        });
        let fit = solve(p, vec![0.0, 0.0], 1e-14, 200);
        assert_eq!(fit.stop, StopReason::Converged);
        assert!(
            (fit.theta[0] - ln_a).abs() < 1e-6,
            "{} vs {ln_a}",
            fit.theta[0]
        );
        assert!(
            (fit.theta[1].exp() - k_hat).abs() < 1e-6 * k_hat,
            "{} vs {k_hat}",
            fit.theta[1].exp()
        );
    }

    /// Rosenbrock's valley `r = (1 − x, 10 (y − x²))`, a narrow curved ridge with the optimum
    /// at (1, 1): LM follows it from (−1.2, 1) and says it converged; capped at 3 iterations
    /// it says it hit the limit instead of calling that a result.
    #[test]
    fn rosenbrock_ridge_converges_and_a_capped_run_says_so() {
        let rosen = || Closure(|th: &[f64]| vec![1.0 - th[0], 10.0 * (th[1] - th[0] * th[0])]);
        let fit = solve(rosen(), vec![-1.2, 1.0], 1e-16, 500);
        assert_eq!(fit.stop, StopReason::Converged, "{fit:?}");
        assert!(
            (fit.theta[0] - 1.0).abs() < 1e-5 && (fit.theta[1] - 1.0).abs() < 1e-5,
            "{fit:?}"
        );
        let capped = solve(rosen(), vec![-1.2, 1.0], 1e-16, 3);
        assert_eq!(capped.stop, StopReason::IterationLimit);
        assert!(capped.cost > 1e-6);
    }

    /// A cost the linear model cannot predict (a residual with a kink the Jacobian misreads):
    /// every trial is rejected, λ runs away, and that is reported as the λ limit, not as
    /// convergence.
    #[test]
    fn a_runaway_lambda_is_not_called_converged() {
        // The residual is |x| + 1 seen through a Jacobian that claims the opposite slope.
        struct Lying;
        impl LeastSquares for Lying {
            fn residuals(&self, theta: &[f64]) -> Result<Vec<f64>, SimFailure> {
                Ok(vec![theta[0].abs() + 1.0])
            }
            fn jacobian_forward(
                &self,
                theta: &[f64],
                _r0: &[f64],
                _columns: &[usize],
            ) -> Result<DMatrix<f64>, SimFailure> {
                Ok(DMatrix::from_element(1, 1, -theta[0].signum() - 0.5))
            }
        }
        let fit = solve(Lying, vec![1.0], 1e-12, 1000);
        assert!(
            matches!(fit.stop, StopReason::LambdaLimit | StopReason::StepLimit),
            "{fit:?}"
        );
        assert_ne!(fit.stop, StopReason::Converged);
    }
}
