//! `F_d(t)` of the lanes of a [`super::Lockstep`] (MODEL.md §2 **\[choice\]**, §6), evaluated as
//! [`Disturbance::at`] does, with two memories that change no result:
//!
//! - the last time asked for and its value (a step's end is the next step's start);
//! - for the article's `paper_log`, `−0.2 ln(0.1 (1 + t))`, whose logarithm is most of a digital
//!   step's cost but its right-hand sides (measured: 10 % of a run's instructions), the values
//!   of the previous run on this thread, in the order they were asked for: runs of a study
//!   step on the same time grid, so run after run asks for the same times, and a time whose
//!   bits equal the recorded one's has the recorded value (the same function of the same
//!   `f64`). Where the grids part (a run that sub-steps elsewhere), the times that do not
//!   match are computed, and the replay picks up again at the next time that matches within
//!   a few entries.

use std::cell::RefCell;

use crate::numeric::lanes::Lanes;
use crate::run::disturbance::Disturbance;

/// The longest replay kept per thread, entries (16 bytes each: 1 MiB, twice: the replay and
/// the record), more than the calls of a 22 s run (17 600 digital, 44 000 continuous); a
/// longer run records its first so many.
const MAX_RECORDED: usize = 1 << 16;

/// How far ahead of its position the replay looks for a time that does not match.
const LOOKAHEAD: usize = 8;

/// (bits of `t`, `F_d(t)`) in the order asked.
type Values = Vec<(u64, f64)>;

thread_local! {
    /// The `paper_log` values of the last run on this thread that asked for them, and a spare
    /// buffer for the next record.
    static LAST_RUN: RefCell<(Values, Values)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

/// `F_d` of every lane at a time: once for all when the lanes share their disturbance.
#[derive(Debug, Clone)]
pub(super) struct LaneDisturbance<'a, T, const W: usize> {
    of: [&'a Disturbance; W],
    shared: bool,
    /// The last time asked for (NaN: none yet) and the value there.
    last: (f64, T),
    /// Whether the lanes share `paper_log` (the replay's case).
    replayed: bool,
    /// Each lane's `random` knots when every lane has its own with the same spacing (a
    /// study's samples): the knot index and weight are then the same for all lanes.
    random: Option<(f64, [&'a [f64]; W])>,
    /// The previous run's values, and the position in them of the next time expected.
    replay: Values,
    position: usize,
    /// This run's values, for the next run.
    record: Values,
}

impl<'a, T: Lanes<W>, const W: usize> LaneDisturbance<'a, T, W> {
    /// The disturbances of the lanes, one per lane.
    pub(super) fn new(of: [&'a Disturbance; W]) -> Self {
        let shared = of.iter().all(|d| *d == of[0]);
        let replayed = shared && *of[0] == Disturbance::PaperLog;
        let (replay, mut record) = if replayed {
            LAST_RUN.take()
        } else {
            (Vec::new(), Vec::new())
        };
        record.clear();
        if replayed {
            record.reserve(replay.len().min(MAX_RECORDED));
        }
        let spacing = |d: &Disturbance| match d {
            Disturbance::Random { spacing, .. } => Some(spacing.to_bits()),
            _ => None,
        };
        let random = (!shared
            && spacing(of[0]).is_some()
            && of.iter().all(|d| spacing(d) == spacing(of[0])))
        .then(|| {
            let knots = of.map(|d| match d {
                Disturbance::Random { knots, .. } => knots.as_slice(),
                _ => unreachable!("checked"),
            });
            (f64::from_bits(spacing(of[0]).expect("checked")), knots)
        });
        Self {
            of,
            shared,
            last: (f64::NAN, T::splat(0.0)),
            replayed,
            random,
            replay,
            position: 0,
            record,
        }
    }

    /// `F_d` of each lane at `t`.
    #[inline(always)]
    pub(super) fn at(&mut self, t: f64) -> T {
        if self.last.0 == t {
            return self.last.1;
        }
        let v = if self.replayed {
            T::splat(self.replayed_at(t))
        } else if self.shared {
            T::splat(self.of[0].at(t))
        } else if let Some((spacing, knots)) = &self.random {
            // `Disturbance::at`'s interpolation, its index found once for all lanes.
            let u = (t / spacing).max(0.0);
            let knot = u.floor() as usize;
            T::from_fn(|l| {
                let k = knots[l];
                let i = knot.min(k.len() - 2);
                let w = (u - i as f64).min(1.0);
                k[i] * (1.0 - w) + k[i + 1] * w
            })
        } else {
            T::from_fn(|i| self.of[i].at(t))
        };
        self.last = (t, v);
        v
    }

    /// The shared `paper_log` at `t`, from the previous run where it asked for the same time.
    #[inline(always)]
    fn replayed_at(&mut self, t: f64) -> f64 {
        let bits = t.to_bits();
        let v = match self.replay.get(self.position) {
            Some(&(b, v)) if b == bits => {
                self.position += 1;
                v
            }
            _ => self.find(t),
        };
        if self.record.len() < MAX_RECORDED {
            self.record.push((bits, v));
        }
        v
    }

    /// `t` a little ahead in the replay (the previous run took steps this one skips), or
    /// computed.
    #[inline(never)]
    fn find(&mut self, t: f64) -> f64 {
        let bits = t.to_bits();
        let mut ahead = self.replay.iter().skip(self.position).take(LOOKAHEAD);
        match ahead.position(|&(b, _)| b == bits) {
            Some(k) => {
                self.position += k + 1;
                self.replay[self.position - 1].1
            }
            None => self.of[0].at(t),
        }
    }
}

impl<T, const W: usize> Drop for LaneDisturbance<'_, T, W> {
    fn drop(&mut self) {
        if self.replayed && !self.record.is_empty() {
            let record = std::mem::take(&mut self.record);
            let spare = std::mem::take(&mut self.replay);
            LAST_RUN.set((record, spare));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Run after run on one thread, with grids that part and meet again: every value is
    /// `Disturbance::at`'s, bit for bit, and the replay serves the times that repeat.
    #[test]
    fn replayed_values_are_those_computed_anew() {
        let d = Disturbance::PaperLog;
        let grid = |k: usize| -> Vec<f64> {
            let mut t: Vec<f64> = (0..5000).map(|i| f64::from(i) * 1.25e-3).collect();
            match k % 4 {
                // Extra times (sub-steps the previous run did not take).
                1 => t
                    .splice(100..100, [0.12501, 0.12502, 0.12503])
                    .for_each(drop),
                // Times skipped (sub-steps the previous run took).
                2 => t.drain(200..203).for_each(drop),
                // A different grid from some time on.
                3 => t[4000..].iter_mut().for_each(|v| *v += 1e-4),
                _ => {}
            }
            t
        };
        let mut served = 0;
        for k in 0..8 {
            let mut lanes = LaneDisturbance::<f64, 1>::new([&d]);
            for t in grid(k) {
                let before = lanes.position;
                assert_eq!(lanes.at(t).to_bits(), d.at(t).to_bits(), "run {k}, t {t}");
                served += lanes.position - before;
            }
        }
        // All but the first run's times, and those that parted, came from the replay.
        assert!(served > 6 * 4900, "{served}");
        // Other disturbances are computed as they are.
        let c = Disturbance::Constant(0.3);
        let mut lanes = LaneDisturbance::<f64, 1>::new([&c]);
        assert!(!lanes.replayed);
        assert_eq!(lanes.at(1.0), 0.3);
    }
}
