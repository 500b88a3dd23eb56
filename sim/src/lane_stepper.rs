//! Four runs' plants integrated in lockstep under held set points ([`crate::lanes`]).
//!
//! A batch takes the steps of [`Stepper::advance`] for held set points and ideal regulators,
//! lane by lane the same: the same chunks, the first-stage rates and stiffness at each chunk's
//! start, the same ETDRK4 stages (each lane with its own λ = −c/M), the same projection onto the
//! stroke after each step. While every running lane needs one step per chunk (almost always:
//! more are needed only next to a stroke end), or while they all need the same number of sub-steps
//! (neighbouring plants at a stroke end, a fit's sub-step floor), the lanes step together;
//! otherwise each lane takes the chunk alone through [`Stepper::held_chunk`]. Either way each
//! lane's state, counters and failures are those of the run alone.

use crate::disturbance::Disturbance;
use crate::integrator::Exponential;
use crate::kernel::PlantKernel;
use crate::lanes::{F4, LANES, Real};
use crate::plant::{P1, P2, V, X};
use crate::stepper::{STATE_LEN, StepFailure, Stepper, held_plant_step};

/// One run of a batch, as the lane stepper sees it.
pub(crate) struct Lane<'a> {
    /// The run's stepper (its kernel, counters and disturbance memory).
    pub stepper: &'a mut Stepper,
    /// The run's state.
    pub y: &'a mut [f64; STATE_LEN],
    /// Set points held over the interval, Pa absolute.
    pub sp: [f64; 2],
    /// The run's disturbance.
    pub disturbance: &'a Disturbance,
    /// Whether the run is still going (finished or failed lanes are carried along unchanged).
    pub active: bool,
}

/// The step count every active lane needs for a chunk of length `chunk` from stiffness `k`,
/// when they agree (as neighbouring plants at a stroke end do, or a fit's sub-step floor).
#[inline(always)]
fn common_substeps(lanes: &[Lane; LANES], chunk: f64, k: &F4) -> Option<usize> {
    let mut counts = (0..LANES)
        .filter(|&i| lanes[i].active)
        .map(|i| lanes[i].stepper.held_substeps(chunk, k.lane(i)));
    // A count too stiff to follow is left to each lane alone, which fails as it would alone.
    counts
        .next()
        .filter(|&n| counts.all(|m| m == n) && !Stepper::too_stiff(chunk, n))
}

/// Writes one together step's result `out` (ending at `t_end`) into the active lanes and
/// finishes their steps as alone ([`Stepper::finish_step`]); a lane that fails is made inactive
/// and its failure recorded.
#[inline(always)]
fn finish_lanes(
    lanes: &mut [Lane; LANES],
    out: &[F4; 4],
    t_end: f64,
    contact_fails: bool,
    failures: &mut [Option<StepFailure>; LANES],
) {
    for (i, lane) in lanes.iter_mut().enumerate() {
        if !lane.active {
            continue;
        }
        for (slot, v) in lane.y.iter_mut().zip(out) {
            *slot = v.lane(i);
        }
        if let Err(f) = lane.stepper.finish_step(lane.y, t_end, contact_fails) {
            failures[i] = Some(f);
            lane.active = false;
        }
    }
}

/// The batch's folded constants.
#[derive(Debug, Clone)]
pub(crate) struct LaneStepper {
    kernel: PlantKernel<F4>,
    lambda: [f64; LANES],
    max_step: f64,
    coefficients: Option<Exponential<F4>>,
    /// Those of the last sub-step length.
    sub_coefficients: Option<Exponential<F4>>,
    shared_disturbance: bool,
    last_disturbance: Option<(f64, F4)>,
}

impl LaneStepper {
    /// A lane stepper for four steppers, or `None` when they cannot step together (parameter
    /// cycling, regulator lag, different longest steps).
    /// Also `None` when the CPU cannot run batches ([`crate::lanes::available`]): nothing of
    /// the lanes is made then.
    pub fn new(steppers: [&Stepper; LANES], disturbances: [&Disturbance; LANES]) -> Option<Self> {
        if !crate::lanes::available() {
            return None;
        }
        let max_step = steppers[0].max_step();
        if steppers
            .iter()
            .any(|s| !s.plain() || s.max_step() != max_step)
        {
            return None;
        }
        Some(Self {
            kernel: PlantKernel::lanes(&steppers.map(|s| *s.kernel())),
            lambda: steppers.map(|s| s.damping_rate()),
            max_step,
            coefficients: None,
            sub_coefficients: None,
            shared_disturbance: disturbances.iter().all(|d| *d == disturbances[0]),
            last_disturbance: None,
        })
    }

    /// The lanes' coefficients for steps of `h`, from `slot` (whole chunks and sub-steps each
    /// keep their own: both repeat chunk after chunk).
    #[inline(always)]
    pub(crate) fn coefficients(
        lambda: &[f64; LANES],
        slot: &mut Option<Exponential<F4>>,
        h: f64,
    ) -> Exponential<F4> {
        match *slot {
            Some(c) if c.h == h => c,
            _ => {
                let c = Exponential::lanes(&lambda.map(|l| Exponential::new(l, h)));
                *slot = Some(c);
                c
            }
        }
    }

    /// `F_d` of every lane at `t`: once for all when the lanes share their disturbance, and
    /// remembered for the next call at the same time (a step's end is the next one's start).
    /// The value is the same function of `t` as alone, so memory changes no result.
    #[inline(always)]
    fn disturbances(&mut self, lanes: &[Lane; LANES], t: f64) -> F4 {
        if let Some((tl, v)) = self.last_disturbance
            && tl == t
        {
            return v;
        }
        let v = if self.shared_disturbance {
            F4::splat(lanes[0].disturbance.at(t))
        } else {
            F4::from_fn(|i| lanes[i].disturbance.at(t))
        };
        self.last_disturbance = Some((t, v));
        v
    }

    /// Advances every active lane from `t0` to `t1`; a lane that fails is made inactive and its
    /// failure returned in its slot.
    pub fn advance(
        &mut self,
        lanes: &mut [Lane; LANES],
        t0: f64,
        t1: f64,
        contact_fails: bool,
    ) -> [Option<StepFailure>; LANES] {
        // SAFETY: a lane stepper exists only where the CPU has AVX2 (`Self::new`).
        #[cfg(target_arch = "x86_64")]
        return unsafe { self.advance_avx2(lanes, t0, t1, contact_fails) };
        #[cfg(not(target_arch = "x86_64"))]
        self.advance_lanes(lanes, t0, t1, contact_fails)
    }

    /// [`Self::advance`] compiled for AVX2: four lanes per vector instruction instead of two.
    /// The same IEEE operations (no fused multiply-adds), so the same bits.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn advance_avx2(
        &mut self,
        lanes: &mut [Lane; LANES],
        t0: f64,
        t1: f64,
        contact_fails: bool,
    ) -> [Option<StepFailure>; LANES] {
        self.advance_lanes(lanes, t0, t1, contact_fails)
    }

    #[inline(always)]
    fn advance_lanes(
        &mut self,
        lanes: &mut [Lane; LANES],
        t0: f64,
        t1: f64,
        contact_fails: bool,
    ) -> [Option<StepFailure>; LANES] {
        let mut failures = [None; LANES];
        if t1 - t0 <= 0.0 {
            return failures;
        }
        debug_assert!(lanes.iter().all(|l| l.stepper.max_step() == self.max_step));
        let (chunks, chunk) = lanes[0].stepper.chunks(t0, t1);
        let sp = [
            F4::from_fn(|i| lanes[i].sp[0]),
            F4::from_fn(|i| lanes[i].sp[1]),
        ];
        for c in 0..chunks {
            if !lanes.iter().any(|l| l.active) {
                break;
            }
            let start = t0 + c as f64 * chunk;
            let y4 = [X, V, P1, P2].map(|j| F4::from_fn(|i| lanes[i].y[j]));
            let fd0 = self.disturbances(lanes, start);
            let (first, k) = self.kernel.rates_and_stiffness(&y4, sp, fd0);
            let together = self.one_step_each(lanes, chunk, k);
            if together {
                let h = chunk;
                let coef = Self::coefficients(&self.lambda, &mut self.coefficients, h);
                let t_end = start + h;
                let fd = [
                    fd0,
                    self.disturbances(lanes, start + 0.5 * h),
                    self.disturbances(lanes, t_end),
                ];
                let out = held_plant_step(&self.kernel, &y4, sp, fd, start, first, &coef);
                finish_lanes(lanes, &out, t_end, contact_fails, &mut failures);
            } else if let Some(n) = common_substeps(lanes, chunk, &k) {
                // SAFETY: on x86-64 this is compiled for AVX2, which a lane stepper's CPU has
                // (`Self::new`).
                #[allow(unused_unsafe)]
                unsafe {
                    self.substeps_together(
                        lanes,
                        y4,
                        sp,
                        first,
                        start,
                        chunk / n as f64,
                        n,
                        contact_fails,
                        &mut failures,
                    )
                };
            } else {
                for (i, lane) in lanes.iter_mut().enumerate() {
                    if !lane.active {
                        continue;
                    }
                    let rates = first.map(|r| r.lane(i));
                    let d = lane.disturbance;
                    let result = lane.stepper.held_chunk(
                        lane.y,
                        start,
                        chunk,
                        lane.sp,
                        (rates, k.lane(i)),
                        contact_fails,
                        &|t| d.at(t),
                    );
                    if let Err(f) = result {
                        failures[i] = Some(f);
                        lane.active = false;
                    }
                }
            }
        }
        failures
    }

    /// Whether every active lane takes a chunk of length `chunk` from stiffness `k` in one step
    /// ([`Stepper::held_substeps`] is 1): `⌈chunk √(k/M) / 2⌉ ≤ 1` and no sub-step floor, the
    /// square roots in one vector instruction.
    #[inline(always)]
    fn one_step_each(&self, lanes: &[Lane; LANES], chunk: f64, k: F4) -> bool {
        // (chunk ρ)/2 = ρ (chunk/2) exactly: halving is exact.
        let x = ((k * self.kernel.inv_mass()).sqrt() * F4::splat(0.5 * chunk)).to_array();
        (0..LANES).all(|i| {
            !lanes[i].active
                || ((x[i] <= 1.0 || x[i].is_nan()) && lanes[i].stepper.min_substeps() == 1)
        })
    }

    /// `n > 1` equal steps of length `h` of every active lane together, from `y4` at `start`
    /// with `first` = the rates there: the steps [`Stepper::held_chunk`] takes alone, in the same
    /// order and with the same times. Kept out of line (the one-step path stays as it was) and
    /// so compiled for AVX2 itself: `F4`'s intrinsics are inlined only into AVX2 code, and
    /// elsewhere each would be a call (measured: a fit, whose sub-step floor takes this path,
    /// ran ten times slower).
    #[allow(clippy::too_many_arguments)]
    #[inline(never)]
    #[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
    fn substeps_together(
        &mut self,
        lanes: &mut [Lane; LANES],
        mut y4: [F4; 4],
        sp: [F4; 2],
        first: [F4; 4],
        start: f64,
        h: f64,
        n: usize,
        contact_fails: bool,
        failures: &mut [Option<StepFailure>; LANES],
    ) {
        let coef = Self::coefficients(&self.lambda, &mut self.sub_coefficients, h);
        let mut rates = Some(first);
        for s in 0..n {
            let t = start + s as f64 * h;
            let t_end = t + h;
            let fd = [
                self.disturbances(lanes, t),
                self.disturbances(lanes, t + 0.5 * h),
                self.disturbances(lanes, t_end),
            ];
            let first = rates
                .take()
                .unwrap_or_else(|| self.kernel.rates(&y4, sp, fd[0]));
            let out = held_plant_step(&self.kernel, &y4, sp, fd, t, first, &coef);
            finish_lanes(lanes, &out, t_end, contact_fails, failures);
            if !lanes.iter().any(|l| l.active) {
                // Every lane failed: the rest of the sub-steps would change nothing.
                break;
            }
            // The projection onto the stroke may have changed a lane's state.
            y4 = [X, V, P1, P2].map(|j| F4::from_fn(|i| lanes[i].y[j]));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Plant;
    use crate::units::mbar_gauge_to_pa;

    /// Four plants from rest under a step, through `advance` (AVX2 where the CPU has it) or the
    /// portable two-wide code; returns the states.
    fn run(portable: bool) -> [[f64; STATE_LEN]; LANES] {
        let base = Plant::default();
        let pa = |m| mbar_gauge_to_pa(m, base.p_atm);
        let plants: [Plant; LANES] = std::array::from_fn(|i| Plant {
            mass: base.mass * (1.0 + 0.05 * i as f64),
            ..base
        });
        let mut steppers = plants.map(|p| Stepper::new(&p, 0.0, 1e-3, 0.0));
        let d = Disturbance::PaperLog;
        let mut lane_stepper =
            LaneStepper::new(std::array::from_fn(|i| &steppers[i]), [&d; LANES]).unwrap();
        let mut y = [0.0; STATE_LEN];
        (y[P1], y[P2]) = (pa(150.0), pa(150.0));
        let mut ys = [y; LANES];
        for k in 0..100 {
            let (t0, t1) = (k as f64 * 0.01, (k + 1) as f64 * 0.01);
            let mut st = steppers.iter_mut();
            let mut yi = ys.iter_mut();
            let mut lanes: [Lane; LANES] = std::array::from_fn(|_| Lane {
                stepper: st.next().unwrap(),
                y: yi.next().unwrap(),
                sp: [pa(30.0), pa(350.0)],
                disturbance: &d,
                active: true,
            });
            let failures = if portable {
                lane_stepper.advance_lanes(&mut lanes, t0, t1, false)
            } else {
                lane_stepper.advance(&mut lanes, t0, t1, false)
            };
            assert!(failures.iter().all(Option::is_none));
        }
        ys
    }

    #[test]
    fn vector_width_changes_no_bit() {
        let (wide, portable) = (run(false), run(true));
        assert_eq!(format!("{wide:?}"), format!("{portable:?}"));
        // The block moved toward motor 2 by millimetres (the step did something).
        assert!(wide.iter().all(|y| y[X] > 1e-3), "{:?}", wide[0]);
    }
}
