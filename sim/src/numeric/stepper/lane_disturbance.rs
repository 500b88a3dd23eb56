//! `F_d(t)` of the lanes of a [`super::Lockstep`] (MODEL.md §2 **\[choice\]**, §6), evaluated as
//! [`Disturbance::at`] does, with three memories that change no result:
//!
//! - the last time asked for and its value (a step's end is the next step's start);
//! - for `random`, the knots of the segment last asked for, every lane's in a vector: the
//!   value `k_i (1 − w) + k_{i+1} w` is then two products and a sum for all lanes (the same
//!   operations lane by lane), and the knots are loaded once per segment (0.5 s in the studies,
//!   200 steps);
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

/// The knot segment of every lane that serves `from ≤ t/Δ < to`: `from` its first knot's index
/// (as `f64`), `to` the next index (∞ for the last segment, which also serves beyond it), `k0`
/// and `k1` the lanes' knots at its ends.
#[derive(Debug, Clone, Copy)]
struct Segment<T> {
    from: f64,
    to: f64,
    k0: T,
    k1: T,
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
    /// Each lane's `random` knots when they have the same spacing and count (a study's
    /// samples, or one run): the knot index and weight are then the same for all lanes.
    random: Option<(f64, [&'a [f64]; W])>,
    /// The knot segment of the last `random` value (a step is ~200 times shorter than a
    /// segment: found and loaded once per segment).
    segment: Segment<T>,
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
        let knot_count = |d: &Disturbance| match d {
            Disturbance::Random { knots, .. } => knots.len(),
            _ => 0,
        };
        let random = (spacing(of[0]).is_some()
            && knot_count(of[0]) >= 2
            && of.iter().all(|d| spacing(d) == spacing(of[0]))
            && of.iter().all(|d| knot_count(d) == knot_count(of[0])))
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
            // NaN bounds serve no `t`: the first value finds its segment.
            segment: Segment {
                from: f64::NAN,
                to: f64::NAN,
                k0: T::splat(0.0),
                k1: T::splat(0.0),
            },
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
        } else if let Some((spacing, knots)) = &self.random {
            // `Disturbance::at`'s interpolation, lane by lane the same operations, its index and
            // weight found once for all lanes.
            let u = (t / spacing).max(0.0);
            // Within the segment's range, `⌊u⌋` (clamped to the last segment) is its index.
            if !(u >= self.segment.from && u < self.segment.to) {
                let last = knots[0].len() - 2;
                let i = (u.floor() as usize).min(last);
                self.segment = Segment {
                    from: i as f64,
                    to: if i == last {
                        f64::INFINITY
                    } else {
                        (i + 1) as f64
                    },
                    k0: T::from_fn(|l| knots[l][i]),
                    k1: T::from_fn(|l| knots[l][i + 1]),
                };
            }
            let Segment { from, k0, k1, .. } = self.segment;
            let w = (u - from).min(1.0);
            k0 * T::splat(1.0 - w) + k1 * T::splat(w)
        } else if self.shared {
            T::splat(self.of[0].at(t))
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

    /// Each lane's `random` disturbance, four lanes at once, is `Disturbance::at`'s bit for bit:
    /// with knots of the same count (one segment load for all lanes), with counts that differ
    /// (lane by lane), at times that go back and cross knots.
    fn random_lanes_are_each_lanes_own_values<T: Lanes<4>>() {
        let same: Vec<Disturbance> = (0..4)
            .map(|k| Disturbance::random(0.2, 0.2, 0.5, 22.0, 11 + k))
            .collect();
        let mixed: Vec<Disturbance> = (0..4)
            .map(|k| Disturbance::random(0.2, 0.2, 0.5, 20.0 + k as f64, 11 + k))
            .collect();
        let mut times: Vec<f64> = (0..9000).map(|i| f64::from(i) * 2.5e-3).collect();
        times.extend([0.4999, 0.5, 0.5001, 3.2, 0.1, 21.99, 22.0, 22.7, 30.0, -1.0]);
        let one = vec![same[1].clone(); 4];
        for (of, shared_segment) in [(&same, true), (&mixed, false), (&one, true)] {
            let mut lanes = LaneDisturbance::<T, 4>::new(std::array::from_fn(|i| &of[i]));
            assert_eq!(lanes.random.is_some(), shared_segment);
            let mut alone = LaneDisturbance::<f64, 1>::new([&of[2]]);
            for &t in &times {
                let v = lanes.at(t).to_array();
                for (l, d) in of.iter().enumerate() {
                    assert_eq!(v[l].to_bits(), d.at(t).to_bits(), "lane {l}, t {t}");
                }
                assert_eq!(alone.at(t).to_bits(), of[2].at(t).to_bits(), "alone, t {t}");
            }
        }
    }

    #[test]
    fn random_lanes_are_each_lanes_own_values_on_any_cpu() {
        random_lanes_are_each_lanes_own_values::<crate::numeric::lanes::Portable4>();
    }

    #[test]
    #[cfg_attr(
        not(pouch_batches),
        ignore = "this CPU has no AVX2: the vector lanes cannot run"
    )]
    fn random_vector_lanes_are_each_lanes_own_values() {
        crate::numeric::lanes::require_batches();
        random_lanes_are_each_lanes_own_values::<crate::numeric::lanes::F4>();
    }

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
