//! Concurrent local fits whose simulations share four-lane batches.
//!
//! Each Levenberg–Marquardt iteration with `n` free parameters simulates `n + 1` points: the
//! trial and its forward-difference Jacobian ([`FitProblem::residuals_with_jacobian`]). The
//! simulator runs four plants per batch in lockstep, so with the four parameters of the usual
//! fit the five points take two batches, the second one plant in four lanes. The global stage's
//! starts are independent runs: run together, each round of them pools the points of every run
//! still going (`r` runs each asking for `p` points: `⌈rp/4⌉` batches instead of `r⌈p/4⌉`) and
//! simulates the batches in parallel (rayon).
//!
//! Pooling changes no result: a plant's simulation is the same bit for bit in any lane of any
//! batch ([`pouch_sim::run::open_loop::simulate_open_loop_batch`], tested there), so each run takes
//! the same steps as alone, whatever the other runs do and however the threads interleave.
//!
//! A trial point's Jacobian is needed only if the trial is accepted. Pooled, the trial alone is
//! simulated first and its Jacobian (`n` points) in the run's next round, once the trial is
//! accepted: a rejected trial costs one simulation instead of `n + 1` (on the shared recordings
//! a quarter of the global stage's trials are rejected, often several in a row while λ grows).
//! Lanes a round leaves free (its last batch's, and whole batches while there are fewer
//! batches than the threads take at once — a batch is one task per recording — e.g. when one
//! run is left) take the trials' Jacobian points ahead of
//! need ([`speculate`]), in the order of the runs; an accepted trial's next round asks only for
//! the rest. The values are the same whenever they are simulated, so no run's steps change,
//! only the simulations they cost.
//!
//! Each run has its own thread ([`run_together`]); a round is simulated by the run whose
//! request completes it (every live run is then waiting), and a run that ends leaves the pool.

use std::collections::HashMap;
use std::sync::{Condvar, Mutex, MutexGuard};

use nalgebra::DMatrix;
use rayon::prelude::*;

use crate::estimate::lm::LeastSquares;
use crate::estimate::problem::{FitProblem, SimFailure, forward_points};
use pouch_sim::numeric::lanes::LANES;

/// Residuals of one point, or why it could not be simulated.
type Residuals = Result<Vec<f64>, SimFailure>;

/// A trial's Jacobian points simulated ahead of need: the trial, the free columns asked for,
/// and the points done, in column order.
struct Ahead {
    theta: Vec<f64>,
    columns: Vec<usize>,
    done: Vec<Residuals>,
}

/// The points of the runs still going, pooled round by round.
struct Pool<'a> {
    problem: &'a FitProblem,
    /// The batches a round can run at once ([`speculate`]): the rayon pool's threads over
    /// the recordings, each batch being one task per recording.
    batches_at_once: usize,
    round: Mutex<Round>,
    answered: Condvar,
}

/// One run's request in a round: the points it needs, and points it may need next (a trial's
/// Jacobian), of which the round simulates as many as fit in lanes it leaves free
/// ([`speculate`]).
struct Request {
    /// The run's number: the order in which free lanes are handed out.
    run: usize,
    ticket: usize,
    points: Vec<Vec<f64>>,
    optional: Vec<Vec<f64>>,
}

/// The residuals at a request's points, and at the first of its optional points (as many as
/// were simulated).
type Answer = (Vec<Residuals>, Vec<Residuals>);

#[derive(Default)]
struct Round {
    /// Runs that have not ended.
    live: usize,
    /// This round's requests.
    pending: Vec<Request>,
    /// The last rounds' answers not yet collected, by ticket.
    answers: HashMap<usize, Answer>,
    next_ticket: usize,
    /// A round's simulation panicked: its answers will never come.
    broken: bool,
}

impl<'a> Pool<'a> {
    /// The residuals at `points`, simulated with the other live runs' points of this round, and
    /// at as many of `optional` as the round has free lanes for ([`speculate`]); `run` is the
    /// asking run's number.
    fn evaluate(&self, run: usize, points: Vec<Vec<f64>>, optional: Vec<Vec<f64>>) -> Answer {
        let mut round = self.round.lock().expect("not poisoned");
        let ticket = round.next_ticket;
        round.next_ticket += 1;
        round.pending.push(Request {
            run,
            ticket,
            points,
            optional,
        });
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

    /// Simulates every pending request, four plants a batch, the batches in parallel (with the
    /// optional points [`speculate`] takes), and hands out the answers.
    fn simulate_round<'g>(&'g self, mut round: MutexGuard<'g, Round>) -> MutexGuard<'g, Round> {
        let mut requests = std::mem::take(&mut round.pending);
        drop(round);
        // The runs' order, not their threads' timing, decides who gets free lanes.
        requests.sort_by_key(|r| r.run);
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
        let mandatory = requests.iter().map(|r| r.points.len()).sum();
        let optional: Vec<usize> = requests.iter().map(|r| r.optional.len()).collect();
        let taken = speculate(mandatory, &optional, self.batches_at_once);
        let points: Vec<&Vec<f64>> = requests
            .iter()
            .zip(&taken)
            .flat_map(|(r, &t)| r.points.iter().chain(&r.optional[..t]))
            .collect();
        let mut residuals = points
            .par_chunks(LANES)
            .flat_map_iter(|batch| {
                let batch: Vec<Vec<f64>> = batch.iter().map(|p| p.to_vec()).collect();
                self.problem.residuals_many(&batch)
            })
            .collect::<Vec<Residuals>>()
            .into_iter();
        drop(alarm);
        let mut round = self.round.lock().expect("not poisoned");
        for (r, t) in requests.iter().zip(taken) {
            let needed: Vec<Residuals> = residuals.by_ref().take(r.points.len()).collect();
            let optional = residuals.by_ref().take(t).collect();
            round.answers.insert(r.ticket, (needed, optional));
        }
        self.answered.notify_all();
        round
    }
}

/// One run's view of the pool: the [`LeastSquares`] problem it minimises. Dropping it (the run
/// ended, or panicked) leaves the pool.
pub struct Member<'p, 'a> {
    pool: &'p Pool<'a>,
    /// The run's number in the pool.
    run: usize,
    /// The last trial's Jacobian points simulated ahead of need, if it has any left to do.
    ahead: Mutex<Option<Ahead>>,
}

impl Drop for Member<'_, '_> {
    fn drop(&mut self) {
        self.pool.leave();
    }
}

impl LeastSquares for Member<'_, '_> {
    fn residuals(&self, theta: &[f64]) -> Result<Vec<f64>, SimFailure> {
        let (mut r, _) = self
            .pool
            .evaluate(self.run, vec![theta.to_vec()], Vec::new());
        r.pop().expect("one answer per point")
    }

    /// The trial's residuals, and its Jacobian if the round had free lanes for all of its
    /// points; else the points it had lanes for are kept, and the solver asks for the rest
    /// ([`LeastSquares::jacobian_forward`]) once it accepts the trial.
    fn residuals_with_jacobian(
        &self,
        theta: &[f64],
        columns: &[usize],
    ) -> Result<(Vec<f64>, Option<DMatrix<f64>>), SimFailure> {
        let optional = forward_points(theta, columns).collect();
        let (trial, shifted) = self.pool.evaluate(self.run, vec![theta.to_vec()], optional);
        if shifted.len() == columns.len() {
            *self.ahead.lock().expect("not poisoned") = None;
            let results = trial.into_iter().chain(shifted).collect();
            return self
                .pool
                .problem
                .trial_with_jacobian(theta.len(), columns, results);
        }
        *self.ahead.lock().expect("not poisoned") = Some(Ahead {
            theta: theta.to_vec(),
            columns: columns.to_vec(),
            done: shifted,
        });
        let r0 = trial.into_iter().next().expect("the trial point")?;
        Ok((r0, None))
    }

    /// The Jacobian's points not simulated ahead of need with the trial at `theta`, and the
    /// Jacobian from all of them.
    fn jacobian_forward(
        &self,
        theta: &[f64],
        r0: &[f64],
        columns: &[usize],
    ) -> Result<DMatrix<f64>, SimFailure> {
        let mut done = match self.ahead.lock().expect("not poisoned").take() {
            Some(a)
                if a.theta == theta && a.columns == columns && a.done.len() <= columns.len() =>
            {
                a.done
            }
            _ => Vec::new(),
        };
        let missing = forward_points(theta, columns).skip(done.len()).collect();
        let (rest, _) = self.pool.evaluate(self.run, missing, Vec::new());
        done.extend(rest);
        self.pool
            .problem
            .forward_columns(theta.len(), r0, columns, done)
    }
}

/// How many of each request's optional points a round simulates: the lanes its `mandatory`
/// points leave free in their batches, or in `at_once` batches if they need fewer (a round of
/// fewer batches than the cores take at once leaves cores idle: optional points there cost no
/// time), handed out in order. `optional` holds each request's count.
fn speculate(mandatory: usize, optional: &[usize], at_once: usize) -> Vec<usize> {
    let room = mandatory.div_ceil(LANES).max(at_once) * LANES;
    let mut free = room - mandatory;
    optional
        .iter()
        .map(|&n| {
            let take = n.min(free);
            free -= take;
            take
        })
        .collect()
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
        // A batch is one task per recording (`FitProblem::simulate_many`).
        batches_at_once: rayon::current_num_threads()
            .div_ceil(problem.recordings.len().max(1))
            .max(1),
        round: Mutex::new(Round {
            live: starts.len(),
            ..Round::default()
        }),
        answered: Condvar::new(),
    };
    std::thread::scope(|scope| {
        let handles: Vec<_> = starts
            .into_iter()
            .enumerate()
            .map(|(k, start)| {
                let pool = &pool;
                let member = Member {
                    pool,
                    run: k,
                    ahead: Mutex::new(None),
                };
                scope.spawn(move || run(member, start))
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
    use crate::estimate::fit::{FIT_TOL, START_MAX_ITERS, lhs_starts};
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

    /// The fit of the shared recordings (`datasets/reference`) and its log box.
    fn reference() -> (FitProblem, [Vec<f64>; 2]) {
        let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../datasets/reference");
        let opts = FitOptions::new(vec![data.join("step_up.csv"), data.join("step_down.csv")]);
        let problem = build_problem(&opts).expect("the reference problem");
        let ln = |v: &[f64]| v.iter().map(|v| v.ln()).collect();
        let bounds = [ln(&problem.spec.lower), ln(&problem.spec.upper)];
        (problem, bounds)
    }

    /// Starts run together, cut at different iteration limits (so that runs leave the pool at
    /// different rounds), more of them than run at once (two waves), reach what each reaches
    /// alone, bit for bit.
    #[test]
    fn pooled_starts_equal_starts_alone() {
        let (problem, bounds) = reference();
        let starts = lhs_starts(&problem, MAX_RUNS + 2, 7);
        let iters: Vec<u64> = (0..starts.len() as u64).map(|k| 1 + 2 * (k % 4)).collect();
        let numbered: Vec<(usize, Vec<f64>)> = starts.iter().cloned().enumerate().collect();
        let together = run_together(&problem, numbered, |p, (k, s)| fit(p, s, &bounds, iters[k]));
        for (k, (start, pooled)) in starts.into_iter().zip(together).enumerate() {
            let alone = fit(problem.clone(), start, &bounds, iters[k]);
            assert_eq!(pooled.iterations, alone.iterations);
            assert_eq!(pooled, alone);
        }
    }

    /// The global stage's nine starts run to convergence (rejected trials among their steps,
    /// several in a row), started from a rayon pool of two threads (which sets how many
    /// batches a round takes at once, and so the lanes free for points ahead of need):
    /// together they reach what each reaches alone, bit for bit, in fewer simulations (a
    /// rejected trial's Jacobian is not simulated unless lanes are free; the runs' count is
    /// what tests that) and fewer four-lane batches (which pooling alone would give).
    #[test]
    fn pooled_starts_skip_the_jacobians_of_rejected_trials() {
        let (problem, bounds) = reference();
        let starts = lhs_starts(&problem, 9, 1);
        let two = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let before = problem.count.read();
        let together = two.install(|| {
            run_together(&problem, starts.clone(), |p, s| {
                fit(p, s, &bounds, START_MAX_ITERS)
            })
        });
        let between = problem.count.read();
        for (start, pooled) in starts.into_iter().zip(together) {
            let alone = fit(problem.clone(), start, &bounds, START_MAX_ITERS);
            assert_eq!(pooled, alone);
        }
        let (pooled, alone) = (between - before, problem.count.read() - between);
        eprintln!("pooled {pooled:?}, alone {alone:?}");
        assert!(pooled.runs < alone.runs, "{pooled:?} against {alone:?}");
        assert!(
            pooled.batches < alone.batches,
            "{pooled:?} against {alone:?}"
        );
    }

    /// Free lanes go to optional points in the runs' order: those of the last batch, and whole
    /// batches while the mandatory points need fewer batches than the cores take at once.
    #[test]
    fn free_lanes_take_optional_points_in_order() {
        // 9 mandatory points: three batches, three lanes free; two at once add nothing.
        assert_eq!(speculate(9, &[4, 4, 0], 2), [3, 0, 0]);
        // One trial, two batches at once (two cores, one recording): its four Jacobian points
        // fill the second batch's lanes.
        assert_eq!(speculate(1, &[4], 2), [4]);
        // One at once (one core, or two cores and two recordings: a batch is a task per
        // recording): only the first batch's three free lanes.
        assert_eq!(speculate(1, &[4], 1), [3]);
        // Full batches: nothing ahead of need.
        assert_eq!(speculate(16, &[4, 4, 4], 2), [0, 0, 0]);
        assert_eq!(speculate(2, &[4, 4], 2), [4, 2]);
    }
}
