//! The search: multi-start Nelder–Mead (argmin) in the unit cube of the gain ranges.
//!
//! A point `u ∈ [0, 1]^d` stands for the gains `range_i.at(u_i)`: geometric (log-gain space)
//! on a log scale, so a step of the simplex is a factor, not an increment. Nelder–Mead steps
//! outside the cube are clamped onto its faces.
//!
//! 1. **Starts**: the given start (the study's own gains) and `starts` points of a Latin
//!    hypercube of the cube (one in each of `starts` strata per gain, from the seed).
//! 2. **Refinement**: Nelder–Mead (argmin's `NelderMead`, standard coefficients 1, 2, ½, ½)
//!    from each of the best [`REFINEMENTS`] starts, from a simplex of edge [`SIMPLEX_EDGE`]
//!    (a fifth of each range), until the costs of its simplex agree within [`SD_TOLERANCE`]
//!    or it has spent [`REFINEMENT_SHARE`] of the budget left.
//! 3. **Polishing**: Nelder–Mead restarted from the best point so far with a simplex of half
//!    the previous edge (down to [`MIN_EDGE`]), with all the budget left, until a restart
//!    converges without improving the best by more than [`SD_TOLERANCE`] (converged) or
//!    the budget is spent. A restart is the usual remedy for a simplex that collapsed early,
//!    e.g. along the cliff of the chance constraint.
//!
//! The budget counts distinct points simulated; a point met again (a clamped step) is
//! answered from memory without cost. An interrupt stops the search at the next point; every
//! evaluation is kept, so the best so far is never lost.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use argmin::core::{
    CostFunction, Error as ArgminError, Executor, TerminationReason, TerminationStatus,
};
use argmin::solver::neldermead::NelderMead;
use pouch_sim::random::rng::seeded;

/// Nelder–Mead runs from the best starts.
pub const REFINEMENTS: usize = 2;
/// Share of the budget left that each of those may take.
pub const REFINEMENT_SHARE: f64 = 0.25;
/// The smallest simplex edge of a polishing restart.
pub const MIN_EDGE: f64 = 1e-3;
/// Edge of the first simplex, in the unit cube.
pub const SIMPLEX_EDGE: f64 = 0.2;
/// Standard deviation of the simplex's costs at which a refinement has converged.
pub const SD_TOLERANCE: f64 = 1e-7;

/// Where an evaluation came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// The given start (the study's gains).
    Baseline,
    /// A Latin-hypercube start.
    Start,
    /// Refinement `k` (0-based) from the `k`-th best start.
    Refine(usize),
    /// Polishing restart `k` from the best so far.
    Polish(usize),
}

impl Phase {
    /// The name in outputs.
    pub fn name(&self) -> String {
        match self {
            Phase::Baseline => "baseline".into(),
            Phase::Start => "start".into(),
            Phase::Refine(k) => format!("refine{}", k + 1),
            Phase::Polish(k) => format!("polish{}", k + 1),
        }
    }
}

/// One simulated point.
#[derive(Debug, Clone)]
pub struct Evaluation<F> {
    /// The point in the unit cube.
    pub u: Vec<f64>,
    /// Where it came from.
    pub phase: Phase,
    /// Its cost.
    pub cost: f64,
    /// What the evaluator returned besides the cost.
    pub figures: F,
}

/// Why the search ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// Every refinement converged before the budget was spent.
    Converged,
    /// The budget was spent.
    Budget,
    /// Interrupted (Ctrl-C): the best so far is kept.
    Interrupted,
}

impl StopReason {
    /// The name in outputs.
    pub fn as_str(&self) -> &'static str {
        match self {
            StopReason::Converged => "converged",
            StopReason::Budget => "budget",
            StopReason::Interrupted => "interrupted",
        }
    }
}

/// What a search found.
#[derive(Debug, Clone)]
pub struct SearchResult<F> {
    /// Every simulated point, in evaluation order.
    pub evaluations: Vec<Evaluation<F>>,
    /// Index of the cheapest (the first of equals).
    pub best: usize,
    /// Why it stopped.
    pub stop: StopReason,
}

/// The search's knobs.
#[derive(Debug, Clone, Copy)]
pub struct SearchSettings {
    /// Distinct points to simulate at most.
    pub budget: usize,
    /// Latin-hypercube starts.
    pub starts: usize,
    /// Seed of the hypercube.
    pub seed: u64,
}

/// `n` points of a Latin hypercube of `[0, 1]^dim` ([`pouch_sim::random::sampling`]) from `seed`.
pub fn latin_hypercube(n: usize, dim: usize, seed: u64) -> Vec<Vec<f64>> {
    pouch_sim::random::sampling::latin_hypercube(n, dim, &mut seeded(seed))
}

struct Log<F> {
    evaluations: Vec<Evaluation<F>>,
    phase: Phase,
    /// Points this refinement may still simulate.
    allowance: usize,
    /// Calls left of argmin's `init` of the current refinement, which cannot take an error.
    init_left: usize,
    stopped: Option<StopReason>,
}

struct Problem<'a, F> {
    log: &'a Mutex<Log<F>>,
    eval: &'a (dyn Fn(&[f64]) -> (f64, F) + Sync),
    interrupt: &'a AtomicBool,
}

impl<F> Problem<'_, F> {
    /// The cost of `u` (clamped to the cube): remembered, or simulated while the allowance
    /// lasts; an error (which ends the argmin run) once it is spent or on an interrupt.
    fn evaluate(&self, u: &[f64]) -> Result<f64, ArgminError> {
        let u: Vec<f64> = u.iter().map(|v| v.clamp(0.0, 1.0)).collect();
        {
            let mut log = self.log.lock().expect("not poisoned");
            let in_init = log.init_left > 0;
            log.init_left = log.init_left.saturating_sub(1);
            if let Some(e) = log.evaluations.iter().find(|e| e.u == u) {
                return Ok(e.cost);
            }
            let refusal = if self.interrupt.load(Ordering::Relaxed) {
                log.stopped = Some(StopReason::Interrupted);
                Some("interrupted")
            } else if log.allowance == 0 {
                Some("budget spent")
            } else {
                None
            };
            if let Some(why) = refusal {
                // argmin's Nelder–Mead unwraps the costs of its first simplex: there, a point
                // not simulated is the worst, and the run ends at its next point.
                return if in_init {
                    Ok(f64::MAX)
                } else {
                    Err(ArgminError::msg(why))
                };
            }
            log.allowance -= 1;
        }
        let (cost, figures) = (self.eval)(&u);
        let mut log = self.log.lock().expect("not poisoned");
        let phase = log.phase;
        log.evaluations.push(Evaluation {
            u,
            phase,
            cost,
            figures,
        });
        Ok(cost)
    }
}

impl<F> CostFunction for Problem<'_, F> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, u: &Self::Param) -> Result<f64, ArgminError> {
        self.evaluate(u)
    }
}

/// Searches `[0, 1]^dim` for the least cost of `eval` from `start` and a Latin hypercube;
/// `eval` returns the cost of a point and its figures.
pub fn search<F>(
    dim: usize,
    start: Option<Vec<f64>>,
    settings: SearchSettings,
    interrupt: &AtomicBool,
    eval: &(dyn Fn(&[f64]) -> (f64, F) + Sync),
) -> SearchResult<F> {
    let log = Mutex::new(Log {
        evaluations: Vec::new(),
        phase: Phase::Baseline,
        allowance: settings.budget,
        init_left: 0,
        stopped: None,
    });
    let problem = Problem {
        log: &log,
        eval,
        interrupt,
    };
    if let Some(s) = &start {
        let _ = problem.evaluate(s);
    }
    problem.log().phase = Phase::Start;
    for p in latin_hypercube(settings.starts, dim, settings.seed) {
        let _ = problem.evaluate(&p);
    }
    let converged = problem.refine_and_polish(dim, &settings);
    log.into_inner().expect("not poisoned").result(converged)
}

impl<F> Problem<'_, F> {
    fn log(&self) -> std::sync::MutexGuard<'_, Log<F>> {
        self.log.lock().expect("not poisoned")
    }

    /// Refines from the best starts, cheapest first, then polishes from the best so far with
    /// a simplex halved at each restart; whether the last polish converged without improving.
    fn refine_and_polish(&self, dim: usize, settings: &SearchSettings) -> bool {
        let mut order: Vec<(f64, Vec<f64>)> = self
            .log()
            .evaluations
            .iter()
            .map(|e| (e.cost, e.u.clone()))
            .collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (k, (_, from)) in order.iter().take(REFINEMENTS).enumerate() {
            let phase = Phase::Refine(k);
            if self
                .local(dim, settings, from, SIMPLEX_EDGE, REFINEMENT_SHARE, phase)
                .is_none()
            {
                // What is left may still let the polish run (it takes all of it, not a share).
                break;
            }
        }
        let mut edge = SIMPLEX_EDGE / 2.0;
        for k in 0.. {
            let Some((cost, from)) = self.best_so_far() else {
                return false;
            };
            match self.local(dim, settings, &from, edge, 1.0, Phase::Polish(k)) {
                None => return false,
                Some(done) => {
                    let (after, _) = self.best_so_far().expect("evaluated");
                    if done && cost - after <= SD_TOLERANCE {
                        return true;
                    }
                }
            }
            edge = (edge / 2.0).max(MIN_EDGE);
        }
        unreachable!("the loop returns")
    }

    /// One Nelder–Mead run from a simplex of `edge` at `from`, allowed `share` of the budget
    /// left: none when nothing is left (or the search stopped), else whether it converged.
    fn local(
        &self,
        dim: usize,
        settings: &SearchSettings,
        from: &[f64],
        edge: f64,
        share: f64,
        phase: Phase,
    ) -> Option<bool> {
        {
            let mut log = self.log();
            let left = settings.budget - log.evaluations.len().min(settings.budget);
            log.allowance = (left as f64 * share).floor() as usize;
            if log.stopped.is_some() || log.allowance == 0 {
                return None;
            }
            log.init_left = dim + 1;
            log.phase = phase;
        }
        let solver = NelderMead::new(simplex_at(from, edge))
            .with_sd_tolerance(SD_TOLERANCE)
            .expect("a valid tolerance");
        let problem = Problem {
            log: self.log,
            eval: self.eval,
            interrupt: self.interrupt,
        };
        let run = Executor::new(problem, solver)
            .configure(|s| s.max_iters(50 * settings.budget as u64 + 100))
            .run();
        Some(matches!(
            run.as_ref().map(|r| r.state().termination_status.clone()),
            Ok(TerminationStatus::Terminated(
                TerminationReason::SolverConverged
            ))
        ))
    }

    /// The least cost evaluated so far and its point.
    fn best_so_far(&self) -> Option<(f64, Vec<f64>)> {
        self.log()
            .evaluations
            .iter()
            .min_by(|a, b| a.cost.total_cmp(&b.cost))
            .map(|e| (e.cost, e.u.clone()))
    }
}

impl<F> Log<F> {
    /// The search's result: every evaluation, the best, and why it stopped.
    fn result(self, converged: bool) -> SearchResult<F> {
        let best = (0..self.evaluations.len())
            .min_by(|&a, &b| {
                self.evaluations[a]
                    .cost
                    .total_cmp(&self.evaluations[b].cost)
            })
            .unwrap_or(0);
        let stop = match self.stopped {
            Some(s) => s,
            None if converged => StopReason::Converged,
            None => StopReason::Budget,
        };
        SearchResult {
            evaluations: self.evaluations,
            best,
            stop,
        }
    }
}

/// The first simplex at `u`: `u` and `u ± edge` along each axis (towards the cube's inside).
fn simplex_at(u: &[f64], edge: f64) -> Vec<Vec<f64>> {
    let mut simplex = vec![u.to_vec()];
    for i in 0..u.len() {
        let mut p = u.to_vec();
        p[i] = if u[i] + edge <= 1.0 {
            u[i] + edge
        } else {
            u[i] - edge
        };
        simplex.push(p);
    }
    simplex
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth objective in log-gain space with a chance-constraint-like cliff: the
    /// unconstrained optimum (k1, α) = (300, 30) of `(ln k1/300)² + 2 (ln α/30)²` over
    /// `k1 ∈ [20, 2000]`, `α ∈ [1, 400]` (log scale), and, with the constraint `k1 ≤ 150`
    /// (infeasible points cost 1e6 and more), the constrained optimum (150, 30).
    fn problem(limit: Option<f64>) -> impl Fn(&[f64]) -> (f64, (f64, f64)) + Sync {
        move |u: &[f64]| {
            let k1 = (20f64.ln() + u[0] * 100f64.ln()).exp();
            let alpha = (400f64.ln() * u[1]).exp();
            let j = (k1 / 300.0).ln().powi(2) + 2.0 * (alpha / 30.0).ln().powi(2);
            let cost = match limit {
                Some(l) if k1 > l => 1e6 * (1.0 + (k1 / l).ln()),
                _ => j,
            };
            (cost, (k1, alpha))
        }
    }

    #[test]
    fn finds_the_optimum_of_a_smooth_objective_and_of_a_constrained_one() {
        let never = AtomicBool::new(false);
        let settings = SearchSettings {
            budget: 80,
            starts: 6,
            seed: 7,
        };
        let start = Some(vec![0.5, 0.5]);
        let r = search(2, start.clone(), settings, &never, &problem(None));
        let (k1, alpha) = r.evaluations[r.best].figures;
        assert!((k1 / 300.0 - 1.0).abs() < 0.01, "k1 = {k1}");
        assert!((alpha / 30.0 - 1.0).abs() < 0.01, "alpha = {alpha}");
        assert!(r.evaluations.len() <= 80);
        let r = search(2, start, settings, &never, &problem(Some(150.0)));
        let (k1, alpha) = r.evaluations[r.best].figures;
        assert!(k1 <= 150.0 && k1 > 150.0 * 0.99, "k1 = {k1}");
        assert!((alpha / 30.0 - 1.0).abs() < 0.03, "alpha = {alpha}");
    }

    #[test]
    fn the_budget_and_an_interrupt_stop_it_and_keep_the_best() {
        let never = AtomicBool::new(false);
        let few = SearchSettings {
            budget: 5,
            starts: 6,
            seed: 7,
        };
        let r = search(2, Some(vec![0.5, 0.5]), few, &never, &problem(None));
        assert_eq!(r.evaluations.len(), 5);
        assert_eq!(r.stop, StopReason::Budget);
        let cheapest = r
            .evaluations
            .iter()
            .map(|e| e.cost)
            .fold(f64::MAX, f64::min);
        assert_eq!(r.evaluations[r.best].cost, cheapest);
        // Interrupted after the third point: three kept, the best among them.
        let flag = AtomicBool::new(false);
        let count = std::sync::atomic::AtomicUsize::new(0);
        let f = problem(None);
        let eval = |u: &[f64]| {
            if count.fetch_add(1, Ordering::SeqCst) == 2 {
                flag.store(true, Ordering::SeqCst);
            }
            f(u)
        };
        let settings = SearchSettings {
            budget: 80,
            starts: 6,
            seed: 7,
        };
        let r = search(2, Some(vec![0.5, 0.5]), settings, &flag, &eval);
        assert_eq!(r.stop, StopReason::Interrupted);
        assert_eq!(r.evaluations.len(), 3);
    }

    #[test]
    fn the_hypercube_has_one_point_per_stratum() {
        let pts = latin_hypercube(8, 3, 1);
        for d in 0..3 {
            let mut strata: Vec<usize> = pts.iter().map(|p| (p[d] * 8.0) as usize).collect();
            strata.sort();
            assert_eq!(strata, (0..8).collect::<Vec<_>>());
        }
        assert_eq!(pts, latin_hypercube(8, 3, 1));
    }
}
