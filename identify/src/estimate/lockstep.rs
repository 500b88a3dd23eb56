//! Concurrent local fits whose simulations share four-lane batches.
//!
//! Each Levenberg–Marquardt iteration with `n` free parameters simulates `n + 1` points: the
//! trial and its forward-difference Jacobian ([`FitProblem::residuals_with_jacobian`]). The
//! simulator runs four plants per batch in lockstep, so with the four parameters of the usual
//! fit the five points take two batches, the second one plant in four lanes. The global stage's
//! starts are independent runs: run together, each round of them pools the points of every run
//! still going (`r` runs: `5r` points in `⌈5r/4⌉` batches instead of `2r`) and simulates the
//! batches in parallel (rayon).
//!
//! Pooling changes no result: a plant's simulation is the same bit for bit in any lane of any
//! batch ([`pouch_sim::run::open_loop::simulate_open_loop_batch`], tested there), so each run takes
//! the same steps as alone, whatever the other runs do and however the threads interleave.
//!
//! Each run has its own thread ([`run_together`]); a round is simulated by the run whose
//! request completes it (every live run is then waiting), and a run that ends leaves the pool.

use std::collections::HashMap;
use std::sync::{Condvar, Mutex, MutexGuard};

use nalgebra::DMatrix;
use rayon::prelude::*;

use crate::estimate::lm::LeastSquares;
use crate::estimate::problem::{FitProblem, SimFailure, forward_points, trial_points};

/// Residuals of one point, or why it could not be simulated.
type Residuals = Result<Vec<f64>, SimFailure>;

/// The points of the runs still going, pooled round by round.
struct Pool<'a> {
    problem: &'a FitProblem,
    round: Mutex<Round>,
    answered: Condvar,
}

#[derive(Default)]
struct Round {
    /// Runs that have not ended.
    live: usize,
    /// This round's requests: ticket and points.
    pending: Vec<(usize, Vec<Vec<f64>>)>,
    /// The last rounds' answers not yet collected, by ticket.
    answers: HashMap<usize, Vec<Residuals>>,
    next_ticket: usize,
    /// A round's simulation panicked: its answers will never come.
    broken: bool,
}

impl<'a> Pool<'a> {
    /// The residuals at `points`, simulated with the other live runs' points of this round.
    fn evaluate(&self, points: Vec<Vec<f64>>) -> Vec<Residuals> {
        let mut round = self.round.lock().expect("not poisoned");
        let ticket = round.next_ticket;
        round.next_ticket += 1;
        round.pending.push((ticket, points));
        loop {
            if let Some(answer) = round.answers.remove(&ticket) {
                return answer;
            }
            assert!(!round.broken, "a pooled simulation panicked");
            round = if round.pending.len() >= round.live {
                self.simulate_round(round)
            } else {
                self.answered.wait(round).expect("not poisoned")
            };
        }
    }

    /// A run has ended: the others no longer wait for it.
    fn leave(&self) {
        let mut round = self.round.lock().expect("not poisoned");
        round.live -= 1;
        if !round.pending.is_empty() && round.pending.len() >= round.live {
            drop(self.simulate_round(round));
        }
    }

    /// Simulates every pending request, four plants a batch, the batches in parallel, and
    /// hands out the answers.
    fn simulate_round<'g>(&'g self, mut round: MutexGuard<'g, Round>) -> MutexGuard<'g, Round> {
        let requests = std::mem::take(&mut round.pending);
        drop(round);
        // Should the simulation panic, the runs waiting for it must not wait forever.
        struct Alarm<'p, 'a>(&'p Pool<'a>);
        impl Drop for Alarm<'_, '_> {
            fn drop(&mut self) {
                if std::thread::panicking()
                    && let Ok(mut round) = self.0.round.lock()
                {
                    round.broken = true;
                    self.0.answered.notify_all();
                }
            }
        }
        let alarm = Alarm(self);
        let points: Vec<&Vec<f64>> = requests.iter().flat_map(|(_, p)| p).collect();
        let mut residuals = points
            .par_chunks(4)
            .flat_map_iter(|batch| {
                let batch: Vec<Vec<f64>> = batch.iter().map(|p| p.to_vec()).collect();
                self.problem.residuals_many(&batch)
            })
            .collect::<Vec<Residuals>>()
            .into_iter();
        drop(alarm);
        let mut round = self.round.lock().expect("not poisoned");
        for (ticket, p) in &requests {
            let answer: Vec<Residuals> = residuals.by_ref().take(p.len()).collect();
            round.answers.insert(*ticket, answer);
        }
        self.answered.notify_all();
        round
    }
}

/// One run's view of the pool: the [`LeastSquares`] problem it minimises. Dropping it (the run
/// ended, or panicked) leaves the pool.
pub struct Member<'p, 'a> {
    pool: &'p Pool<'a>,
}

impl Drop for Member<'_, '_> {
    fn drop(&mut self) {
        self.pool.leave();
    }
}

impl LeastSquares for Member<'_, '_> {
    fn residuals(&self, theta: &[f64]) -> Result<Vec<f64>, SimFailure> {
        self.pool
            .evaluate(vec![theta.to_vec()])
            .pop()
            .expect("one answer per point")
    }

    fn residuals_with_jacobian(
        &self,
        theta: &[f64],
        columns: &[usize],
    ) -> Result<(Vec<f64>, Option<DMatrix<f64>>), SimFailure> {
        let results = self.pool.evaluate(trial_points(theta, columns));
        self.pool
            .problem
            .trial_with_jacobian(theta.len(), columns, results)
    }

    fn jacobian_forward(
        &self,
        theta: &[f64],
        r0: &[f64],
        columns: &[usize],
    ) -> Result<DMatrix<f64>, SimFailure> {
        let results = self.pool.evaluate(forward_points(theta, columns).collect());
        self.pool
            .problem
            .forward_columns(theta.len(), r0, columns, results)
    }
}

/// Most runs (threads) at once: more starts run in waves of this many.
pub const MAX_RUNS: usize = 16;

/// Runs `run` once per start, each in its own thread (at most [`MAX_RUNS`] at once), with a
/// [`LeastSquares`] problem that pools the runs' simulations ([`Member`]); the results in the
/// order of `starts`. `run` gets the problem and its start and must minimise that problem and
/// drop it when done (any other use of it would stall the pool).
pub fn run_together<S: Send, T: Send>(
    problem: &FitProblem,
    starts: Vec<S>,
    run: impl Fn(Member<'_, '_>, S) -> T + Sync,
) -> Vec<T> {
    let mut starts = starts.into_iter().peekable();
    let mut out = Vec::new();
    while starts.peek().is_some() {
        let wave: Vec<S> = starts.by_ref().take(MAX_RUNS).collect();
        out.extend(run_wave(problem, wave, &run));
    }
    out
}

/// [`run_together`] for one wave of starts, all at once.
fn run_wave<S: Send, T: Send>(
    problem: &FitProblem,
    starts: Vec<S>,
    run: &(impl Fn(Member<'_, '_>, S) -> T + Sync),
) -> Vec<T> {
    let pool = Pool {
        problem,
        round: Mutex::new(Round {
            live: starts.len(),
            ..Round::default()
        }),
        answered: Condvar::new(),
    };
    std::thread::scope(|scope| {
        let handles: Vec<_> = starts
            .into_iter()
            .map(|start| {
                let pool = &pool;
                scope.spawn(move || run(Member { pool }, start))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::command::cli::{FitOptions, build_problem};
    use crate::estimate::fit::FIT_TOL;
    use crate::estimate::lm::{LocalFit, minimize};

    /// `problem` minimised from `start` for at most `iters` iterations.
    fn fit(
        problem: impl LeastSquares,
        start: Vec<f64>,
        bounds: &[Vec<f64>; 2],
        iters: u64,
    ) -> LocalFit {
        let [lower, upper] = bounds.clone();
        minimize(problem, start, lower, upper, vec![], FIT_TOL, iters).unwrap()
    }

    /// Starts run together, cut at different iteration limits (so that runs leave the pool at
    /// different rounds), more of them than run at once (two waves), reach what each reaches
    /// alone, bit for bit.
    #[test]
    fn pooled_starts_equal_starts_alone() {
        let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../datasets/reference");
        let opts = FitOptions::new(vec![data.join("step_up.csv"), data.join("step_down.csv")]);
        let problem = build_problem(&opts).expect("the reference problem");
        let ln = |v: &[f64]| v.iter().map(|v| v.ln()).collect();
        let bounds = [ln(&problem.spec.lower), ln(&problem.spec.upper)];
        let starts = crate::estimate::fit::lhs_starts(&problem, MAX_RUNS + 2, 7);
        let iters: Vec<u64> = (0..starts.len() as u64).map(|k| 1 + 2 * (k % 4)).collect();
        let numbered: Vec<(usize, Vec<f64>)> = starts.iter().cloned().enumerate().collect();
        let together = run_together(&problem, numbered, |p, (k, s)| fit(p, s, &bounds, iters[k]));
        for (k, (start, pooled)) in starts.into_iter().zip(together).enumerate() {
            let alone = fit(problem.clone(), start, &bounds, iters[k]);
            assert_eq!(pooled.iterations, alone.iterations);
            assert_eq!(pooled, alone);
        }
    }
}
