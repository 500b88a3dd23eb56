//! Plant integration between two events (MODEL.md §2.4, §5, §6 parameter cycling), for one run
//! or for a batch of runs in lockstep, written once over the lane type ([`crate::numeric::lanes`]).
//!
//! The closed-loop state is `y = (x, ẋ, P1, P2, R1, R2, F̂, I)`: the plant, the regulator
//! outputs (integrated only with a regulator lag `τ`: `Ṙi = (Si − Ri)/τ`), and the controller's
//! internal states (integrated here in continuous time, held in digital time).
//!
//! An interval is cut into equal chunks no longer than the configured step, and each chunk into
//! equal steps short enough for explicit stability: `h ≤ 2/ρ`, with `ρ = √(k/M)` from the
//! plant's mechanical stiffness at the chunk's start ([`Plant::mechanical_stiffness`], large
//! near the stroke ends), plus `c/M` when that mode is left explicit, plus `1/τ`. Each step is
//! an exponential RK4 step ([`crate::numeric::integrator`]); after it, the position is projected onto the
//! stroke. With parameter cycling, c, M, κ1, κ2 of the plant alternate between `(1 + a)` and
//! `(1 − a)` times their values at every step.
//!
//! [`Lockstep`] does this for `W` runs at once with values of a lane type `T` ([`Lanes`]): one
//! run is `Lockstep<f64, 1>` ([`Stepper`]), a batch `Lockstep<F4, 4>`. Lanes that need the same
//! number of steps for a chunk (almost always all of them, one step) take them together; where
//! they differ (next to a stroke end), one pass per count, the other lanes computed but left as
//! they were. Every lane has its own step and contact counters, its own failure, and its own
//! plant for the projection, so each lane's run is the run alone, by construction: there is no
//! second copy of the stepping to keep in agreement. A batch needs the same longest step and
//! regulator lag in every lane and no parameter cycling (the cycled plant alternates with each
//! lane's own step count).

use crate::model::kernel::PlantKernel;
use crate::model::params::Plant;
use crate::model::plant::{P1, P2, V, X};
use crate::numeric::integrator::{Exponential, Rhs, rk4_step_from};
use crate::numeric::lanes::{Lanes, lane_bits};
use crate::run::disturbance::Disturbance;

mod failure;
mod lane_disturbance;
mod plan;
mod rhs;
pub use failure::StepFailure;
use lane_disturbance::LaneDisturbance;
use plan::groups;
pub use plan::substeps;
use rhs::FullRhs;
pub(crate) use rhs::{Held, Input, held_plant_step};

/// Length of the closed-loop state vector.
pub const STATE_LEN: usize = 8;
/// Index of the regulator output of motor 1.
pub const R1: usize = 4;
/// Index of the regulator output of motor 2.
pub const R2: usize = 5;
/// Index of the observer state F̂.
pub const F_HAT: usize = 6;
/// Index of the PID integral.
pub const INTEGRAL: usize = 7;

/// The shortest sub-step the stability rule may ask for, s (`ρ ≤ 2/h = 2e6` 1/s); a state that
/// asks for shorter ones fails ([`StepFailure::Stiff`]) instead of being followed in billions of
/// steps, alone and in a batch the same.
pub const MIN_SUBSTEP: f64 = 1e-6;

/// One lane of a [`Lockstep`]: the run's plant, how it is integrated, its disturbance.
#[derive(Debug, Clone, Copy)]
pub struct LanePlant<'a> {
    /// The true plant.
    pub plant: &'a Plant,
    /// Parameter-cycling amplitude a (0: none).
    pub cycling: f64,
    /// The longest step, s.
    pub max_step: f64,
    /// The regulators' time constant, s (0: ideal).
    pub regulator_tau: f64,
    /// `F_d(t)`.
    pub disturbance: &'a Disturbance,
}

/// Which λ a step treats exactly: the damping mode of the plant of one parity (0, 1), or none
/// ([`NO_MODE`]); a small integer, so that the coefficient cache compares keys in one
/// instruction.
type Mode = u8;
/// λ = 0: classical RK4.
const NO_MODE: Mode = 2;
/// An empty slot of the coefficient cache.
const UNSET: Mode = u8::MAX;

/// Integrates `W` plants in lockstep; counts each lane's steps and stroke-end contacts. One run
/// is [`Stepper`]; see the module docs.
#[derive(Debug, Clone)]
pub struct Lockstep<'a, T, const W: usize> {
    /// Each lane's plant at both parities of the cycling.
    plants: [[Plant; 2]; W],
    /// The lanes' kernels at both parities.
    kernels: [PlantKernel<T>; 2],
    /// −c/M of each lane at both parities, 1/s.
    damping_rates: [[f64; W]; 2],
    /// Each lane's lowest and highest admissible positions (the stroke), m.
    stroke: [T; 2],
    /// Whether a lane's parameters are cycled (its two parities differ).
    cycled: bool,
    max_step: f64,
    regulator_tau: f64,
    min_substeps: usize,
    steps: [u64; W],
    contacts: [u64; W],
    cache: [(Mode, Exponential<T>); 4],
    cache_next: usize,
    disturbance: LaneDisturbance<'a, T, W>,
}

/// One run's stepper.
pub type Stepper<'a> = Lockstep<'a, f64, 1>;

impl<'a> Stepper<'a> {
    /// A stepper for `plant`, cycled by `cycling` (0: no cycling), with steps of at most
    /// `max_step` seconds, regulators of time constant `regulator_tau` (0: ideal) and the
    /// disturbance `disturbance`.
    pub fn new(
        plant: &'a Plant,
        cycling: f64,
        max_step: f64,
        regulator_tau: f64,
        disturbance: &'a Disturbance,
    ) -> Self {
        Self::try_new([LanePlant {
            plant,
            cycling,
            max_step,
            regulator_tau,
            disturbance,
        }])
        .expect("one run can always be stepped")
    }

    /// Advances `y` from `t0` to `t1` under set points `sp` (Pa absolute) held over the
    /// interval; a stroke-end contact is a failure when `contact_fails`.
    pub fn hold(
        &mut self,
        y: &mut [f64; STATE_LEN],
        t0: f64,
        t1: f64,
        sp: [f64; 2],
        contact_fails: bool,
    ) -> Result<(), StepFailure> {
        match self.advance_held(&mut [y], &[sp], &mut [true], t0, t1, contact_fails)[0] {
            Some(f) => Err(f),
            None => Ok(()),
        }
    }
}

/// The lanes' states, component `j` of lane `i` in lane `i` of component `j`.
#[inline(always)]
fn gather<T: Lanes<W>, const W: usize, const N: usize>(ys: &[&mut [f64; STATE_LEN]; W]) -> [T; N] {
    // A loop, not `array::from_fn`: that one was kept out of line, outside the AVX2 code.
    let mut y = [T::splat(0.0); N];
    for (j, v) in y.iter_mut().enumerate() {
        *v = T::from_fn(|i| ys[i][j]);
    }
    y
}

/// Writes the plant states `y4` back into the active lanes' states.
#[inline(always)]
fn scatter<T: Lanes<W>, const W: usize>(
    ys: &mut [&mut [f64; STATE_LEN]; W],
    y4: &[T; 4],
    active: &[bool; W],
) {
    let y4 = y4.map(|v| v.to_array());
    for (i, y) in ys.iter_mut().enumerate().filter(|(i, _)| active[*i]) {
        for (j, v) in y4.iter().enumerate() {
            y[j] = v[i];
        }
    }
}

impl<'a, T: Lanes<W>, const W: usize> Lockstep<'a, T, W> {
    /// A stepper for the `W` lanes, or `None` when they cannot step together: different
    /// longest steps or regulator lags, parameter cycling in a batch, or a lane type the CPU
    /// cannot run ([`Lanes::supported`]: nothing of it is made then).
    pub fn try_new(lanes: [LanePlant<'a>; W]) -> Option<Self> {
        let l0 = lanes[0];
        let alike = lanes.iter().all(|l| {
            l.max_step == l0.max_step
                && l.regulator_tau == l0.regulator_tau
                && (W == 1 || l.cycling == 0.0)
        });
        if !alike || !T::supported() {
            return None;
        }
        let plants = lanes.map(|l| {
            let scaled = |f: f64| Plant {
                damping: l.plant.damping * f,
                mass: l.plant.mass * f,
                kappa1: l.plant.kappa1 * f,
                kappa2: l.plant.kappa2 * f,
                ..*l.plant
            };
            [scaled(1.0 + l.cycling), scaled(1.0 - l.cycling)]
        });
        let kernel =
            |parity: usize| PlantKernel::of_lanes(&plants.map(|p| PlantKernel::new(&p[parity])));
        let rate = |parity: usize| plants.map(|p| -p[parity].damping / p[parity].mass);
        let of = lanes.map(|l| l.disturbance);
        let stroke = [
            T::from_fn(|i| plants[i][0].x_min()),
            T::from_fn(|i| plants[i][0].x_max()),
        ];
        Some(Self {
            stroke,
            cycled: lanes.iter().any(|l| l.cycling != 0.0),
            kernels: [kernel(0), kernel(1)],
            damping_rates: [rate(0), rate(1)],
            plants,
            max_step: l0.max_step,
            regulator_tau: l0.regulator_tau,
            min_substeps: 1,
            steps: [0; W],
            contacts: [0; W],
            cache: [(UNSET, Exponential::of_lanes(&[Exponential::none(0.0); W])); 4],
            cache_next: 0,
            disturbance: LaneDisturbance::new(of),
        })
    }

    /// Steps lane `lane` has taken so far.
    pub fn steps(&self, lane: usize) -> u64 {
        self.steps[lane]
    }

    /// Lane `lane`'s (steps, stroke-end contacts) so far.
    pub(crate) fn counters(&self, lane: usize) -> (u64, u64) {
        (self.steps[lane], self.contacts[lane])
    }

    /// Stroke-end contacts of lane `lane` so far (steps after which the position was
    /// projected).
    pub fn contacts(&self, lane: usize) -> u64 {
        self.contacts[lane]
    }

    /// From now on every chunk of at most the longest step is cut into at least `n` steps
    /// (default 1: the stability rule alone decides). A floor above what the stability rule asks
    /// for makes the step count, and with it the result, independent of the state: a run is
    /// then a smooth function of the plant's parameters, as fits need (the count's switches are
    /// jumps).
    pub fn set_min_substeps(&mut self, n: usize) {
        self.min_substeps = n.max(1);
    }

    /// The parity of the cycling (without cycling, both parities are the same plant; with it
    /// there is one lane).
    #[inline(always)]
    fn parity(&self) -> usize {
        (self.steps[0] & 1) as usize
    }

    /// Advances every active lane from `t0` to `t1` under its set points `sp` (Pa absolute),
    /// held over the interval; a lane that fails is made inactive and its failure returned in
    /// its slot. A stroke-end contact is a failure when `contact_fails`.
    pub(crate) fn advance_held(
        &mut self,
        ys: &mut [&mut [f64; STATE_LEN]; W],
        sp: &[[f64; 2]; W],
        active: &mut [bool; W],
        t0: f64,
        t1: f64,
        contact_fails: bool,
    ) -> [Option<StepFailure>; W] {
        T::vectorized(
            #[inline(always)]
            || self.advance_held_vectorized(ys, sp, active, t0, t1, contact_fails),
        )
    }

    /// [`Self::advance_held`] for code already compiled for the lanes' instructions (inside
    /// [`Lanes::vectorized`]), into which it inlines.
    #[inline(always)]
    pub(crate) fn advance_held_vectorized(
        &mut self,
        ys: &mut [&mut [f64; STATE_LEN]; W],
        sp: &[[f64; 2]; W],
        active: &mut [bool; W],
        t0: f64,
        t1: f64,
        contact_fails: bool,
    ) -> [Option<StepFailure>; W] {
        let sp = [T::from_fn(|i| sp[i][0]), T::from_fn(|i| sp[i][1])];
        if self.regulator_tau > 0.0 {
            // The regulators' outputs are states: the whole state's steps.
            let mut held = Held(sp);
            // Out of line: inlined, this rarer path cost the held steps' loop 2–5 % (measured).
            return self.advance_with(ys, active, t0, t1, &mut held, true, contact_fails, None);
        }
        self.held_interval(ys, sp, active, t0, t1, contact_fails)
    }

    /// [`Self::advance_held`] without a regulator lag: the plant's four states alone.
    ///
    /// The lanes' plant states stay in `y4` from step to step and chunk to chunk, and are
    /// written back to `ys` only where a lane needs its own handling (a failure, a stroke-end
    /// contact, sub-step counts that differ between lanes) and at the end: a step after which
    /// every running lane is finite and inside the stroke is what [`Self::finish`] would make
    /// of it (its count), without the lane-by-lane bookkeeping.
    #[inline(always)]
    fn held_interval(
        &mut self,
        ys: &mut [&mut [f64; STATE_LEN]; W],
        sp: [T; 2],
        active: &mut [bool; W],
        t0: f64,
        t1: f64,
        contact_fails: bool,
    ) -> [Option<StepFailure>; W] {
        let mut failures = [None; W];
        if t1 - t0 <= 0.0 {
            return failures;
        }
        let (chunks, chunk) = self.chunks(t0, t1);
        // The held components (regulators, controller states) do not change here.
        let held_finite = lane_bits(&ys.each_ref().map(|y| y[4..].iter().all(|v| v.is_finite())));
        let mut y4: [T; 4] = gather(ys);
        // Whether `y4` holds steps of the active lanes not yet written to `ys`.
        let mut unwritten = false;
        // Every chunk has the same length, so the same steps where the lanes agree (unless the
        // parity alternates): their coefficients once.
        let mut cached = None;
        for c in 0..chunks {
            if !active.iter().any(|&a| a) {
                break;
            }
            let start = t0 + c as f64 * chunk;
            let parity = self.parity();
            let fd0 = self.disturbance.at(start);
            let kernel = &self.kernels[parity];
            let (first, k) = kernel.rates_and_stiffness(&y4, sp, fd0);
            let rho = (k * kernel.inv_mass()).sqrt();
            if let Some(n) = self.uniform_count(active, chunk, start, rho) {
                // Every active lane takes the same `n` steps (almost always).
                let h = chunk / n as f64;
                let mut rates = Some(first);
                for s in 0..n {
                    let t = start + s as f64 * h;
                    // By reference: a batch's coefficients are seven vectors.
                    let coef = match &cached {
                        Some(c) if !self.cycled => c,
                        _ => &*cached.insert(self.coefficients(self.parity() as Mode, h)),
                    };
                    let out = self.held_step(&y4, sp, t, coef, rates.take());
                    let running = lane_bits(active);
                    if self.fine_bits(&out, held_finite) & running == running {
                        for (steps, _) in self.steps.iter_mut().zip(*active).filter(|s| s.1) {
                            *steps += 1;
                        }
                        y4 = out;
                        unwritten = true;
                        continue;
                    }
                    let members = *active;
                    let running = self.finish(
                        ys,
                        &out,
                        members,
                        active,
                        &mut failures,
                        (t + h, held_finite),
                        contact_fails,
                    );
                    unwritten = false;
                    if !running {
                        // Every member failed: the rest of the steps would change nothing.
                        break;
                    }
                    // The projection onto the stroke may have changed a lane's state.
                    y4 = gather(ys);
                }
                continue;
            }
            if unwritten {
                scatter(ys, &y4, active);
                unwritten = false;
            }
            let chunk_at = (start, chunk, rho, first);
            self.held_groups(
                ys,
                sp,
                active,
                &mut failures,
                chunk_at,
                held_finite,
                contact_fails,
            );
            y4 = gather(ys);
        }
        if unwritten {
            scatter(ys, &y4, active);
        }
        failures
    }

    /// One held step of every lane from `(t, y4)` of length `coef.h` under set points `sp`;
    /// `first`: the lanes' rates at `(t, y4)`, if already evaluated.
    #[inline(always)]
    fn held_step(
        &mut self,
        y4: &[T; 4],
        sp: [T; 2],
        t: f64,
        coef: &Exponential<T>,
        first: Option<[T; 4]>,
    ) -> [T; 4] {
        let h = coef.h;
        let fd = [
            self.disturbance.at(t),
            self.disturbance.at(t + 0.5 * h),
            self.disturbance.at(t + h),
        ];
        let kernel = &self.kernels[self.parity()];
        let first = first.unwrap_or_else(|| kernel.rates(y4, sp, fd[0]));
        held_plant_step(kernel, y4, sp, fd, t, first, coef)
    }

    /// The chunk of length `chunk` from `start` where the active lanes need different step
    /// counts (next to a stroke end; `rho`: their stability bounds, `first`: their rates at
    /// the start): one pass per count, each lane's steps finished alone ([`Self::finish`]),
    /// from and into `ys`. `held`: the lanes whose held components are finite.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn held_groups(
        &mut self,
        ys: &mut [&mut [f64; STATE_LEN]; W],
        sp: [T; 2],
        active: &mut [bool; W],
        failures: &mut [Option<StepFailure>; W],
        (start, chunk, rho, first): (f64, f64, T, [T; 4]),
        held: u32,
        contact_fails: bool,
    ) {
        let counts = self.counts(active, failures, chunk, start, &rho.to_array());
        let (groups, len) = groups(&counts);
        for &(n, members) in &groups[..len] {
            let h = chunk / n as f64;
            let mut y4: [T; 4] = gather(ys);
            let mut rates = Some(first);
            for s in 0..n {
                let t = start + s as f64 * h;
                let coef = self.coefficients(self.parity() as Mode, h);
                let out = self.held_step(&y4, sp, t, &coef, rates.take());
                let end = (t + h, held);
                if !self.finish(ys, &out, members, active, failures, end, contact_fails) {
                    break;
                }
                if s + 1 < n {
                    y4 = gather(ys);
                }
            }
        }
    }

    /// [`Self::advance_with_vectorized`] out of line on purpose, for the regulator-lag path of
    /// [`Self::advance_held_vectorized`] (see there); it enters [`Lanes::vectorized`] itself.
    #[allow(clippy::too_many_arguments)]
    #[inline(never)]
    fn advance_with<I: Input<T>>(
        &mut self,
        ys: &mut [&mut [f64; STATE_LEN]; W],
        active: &mut [bool; W],
        t0: f64,
        t1: f64,
        input: &mut I,
        exact_damping: bool,
        contact_fails: bool,
        known: Option<(f64, [T; STATE_LEN])>,
    ) -> [Option<StepFailure>; W] {
        T::vectorized(
            #[inline(always)]
            || {
                self.advance_with_vectorized(
                    ys,
                    active,
                    t0,
                    t1,
                    input,
                    exact_damping,
                    contact_fails,
                    known,
                )
            },
        )
    }

    /// Advances every active lane from `t0` to `t1` with `input` inside the right-hand side
    /// (a controller in continuous time, or held set points through regulator lags), the whole
    /// state; `exact_damping` treats `−c/M` exactly (a law that does not cancel the damping).
    /// `known` is the lanes' rates at `(t0, y)` on the side it names, if already evaluated.
    /// For code already compiled for the lanes' instructions (inside [`Lanes::vectorized`]),
    /// into which it inlines.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn advance_with_vectorized<I: Input<T>>(
        &mut self,
        ys: &mut [&mut [f64; STATE_LEN]; W],
        active: &mut [bool; W],
        t0: f64,
        t1: f64,
        input: &mut I,
        exact_damping: bool,
        contact_fails: bool,
        known: Option<(f64, [T; STATE_LEN])>,
    ) -> [Option<StepFailure>; W] {
        let mut failures = [None; W];
        if t1 - t0 <= 0.0 {
            return failures;
        }
        let (chunks, chunk) = self.chunks(t0, t1);
        for c in 0..chunks {
            if !active.iter().any(|&a| a) {
                break;
            }
            let start = t0 + c as f64 * chunk;
            let rho = self.stability_rho(ys, exact_damping);
            let (groups, len) = self.plan(active, &mut failures, chunk, start, rho);
            for &(n, members) in &groups[..len] {
                let h = chunk / n as f64;
                for s in 0..n {
                    let t = start + s as f64 * h;
                    let y: [T; STATE_LEN] = gather(ys);
                    let side = t + 0.5 * h;
                    let parity = self.parity();
                    let mode = if exact_damping {
                        parity as Mode
                    } else {
                        NO_MODE
                    };
                    let coef = self.coefficients(mode, h);
                    let mut rhs = FullRhs {
                        kernel: &self.kernels[parity],
                        tau: self.regulator_tau,
                        side,
                        input: &mut *input,
                        disturbance: &mut self.disturbance,
                    };
                    let first = match known {
                        Some((known_side, rates)) if c == 0 && s == 0 && known_side == side => {
                            rates
                        }
                        _ => rhs.rates(t, &y),
                    };
                    let out = rk4_step_from::<T, STATE_LEN, V>(&mut rhs, t, &y, first, &coef);
                    let running = self.finish(
                        ys,
                        &out,
                        members,
                        active,
                        &mut failures,
                        (t + h, u32::MAX),
                        contact_fails,
                    );
                    if !running {
                        break;
                    }
                }
            }
        }
        failures
    }

    /// `input`'s set points and clamp flag at `(t, y)` for a step whose middle is `side`, and
    /// the lanes' rates there (what [`Self::advance_with_vectorized`] takes as `known`).
    #[inline(always)]
    pub(crate) fn evaluate<I: Input<T>>(
        &mut self,
        ys: &[&mut [f64; STATE_LEN]; W],
        input: &mut I,
        t: f64,
        side: f64,
    ) -> ([T; 2], T, [T; STATE_LEN]) {
        let y: [T; STATE_LEN] = gather(ys);
        let parity = self.parity();
        FullRhs {
            kernel: &self.kernels[parity],
            tau: self.regulator_tau,
            side,
            input,
            disturbance: &mut self.disturbance,
        }
        .evaluate(t, &y)
    }

    /// The lanes whose step result `out` (the first `N` components) is finite and inside the
    /// stroke, and whose other components are finite (the lanes of `held`), as bits: those
    /// whose step [`Self::finish_step`] would only count.
    #[inline(always)]
    fn fine_bits<const N: usize>(&self, out: &[T; N], held: u32) -> u32 {
        out.iter().fold(held, |m, v| m & v.finite_bits())
            & T::ge_bits(out[X], self.stroke[0])
            & T::ge_bits(self.stroke[1], out[X])
    }

    /// Writes a step's result `out` (its first `N` components) into the active `members` and
    /// finishes their steps ([`Self::finish_step`]; only counted where [`Self::fine_bits`]
    /// says so); a lane that fails leaves the lanes. `(t_end, held)`: the step's end and the
    /// lanes whose components from `N` on are finite. Returns whether a member is still
    /// running.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn finish<const N: usize>(
        &mut self,
        ys: &mut [&mut [f64; STATE_LEN]; W],
        out: &[T; N],
        members: [bool; W],
        active: &mut [bool; W],
        failures: &mut [Option<StepFailure>; W],
        (t_end, held): (f64, u32),
        contact_fails: bool,
    ) -> bool {
        let fine = self.fine_bits(out, held);
        let out = out.map(|v| v.to_array());
        let mut running = false;
        for i in 0..W {
            if !(members[i] && active[i]) {
                continue;
            }
            for (j, v) in out.iter().enumerate() {
                ys[i][j] = v[i];
            }
            if fine >> i & 1 == 1 {
                self.steps[i] += 1;
                running = true;
                continue;
            }
            match self.finish_step(i, ys[i], t_end, contact_fails) {
                Ok(()) => running = true,
                Err(f) => {
                    failures[i] = Some(f);
                    active[i] = false;
                }
            }
        }
        running
    }

    /// Counts lane `i`'s step, checks finiteness and projects onto the stroke.
    #[inline]
    fn finish_step(
        &mut self,
        i: usize,
        y: &mut [f64; STATE_LEN],
        t: f64,
        contact_fails: bool,
    ) -> Result<(), StepFailure> {
        let plant = &self.plants[i][(self.steps[i] & 1) as usize];
        self.steps[i] += 1;
        if !y.iter().all(|v| v.is_finite()) {
            return Err(StepFailure::NonFinite { t });
        }
        let mut plant_state = [y[X], y[V], y[P1], y[P2]];
        if plant.project_onto_stroke(&mut plant_state) {
            self.contacts[i] += 1;
            y[X] = plant_state[0];
            y[V] = plant_state[1];
            if contact_fails {
                return Err(StepFailure::StrokeContact { t });
            }
        }
        Ok(())
    }

    /// The lanes' ETDRK4 coefficients for steps of `h` with `mode` treated exactly, from a small
    /// cache (they repeat step after step).
    #[inline(always)]
    fn coefficients(&mut self, mode: Mode, h: f64) -> Exponential<T> {
        for (m, c) in &self.cache {
            if *m == mode && c.h == h {
                return *c;
            }
        }
        let lambda = |i: usize| match mode {
            0 | 1 => self.damping_rates[mode as usize][i],
            _ => 0.0,
        };
        let lanes: [Exponential; W] = std::array::from_fn(|i| Exponential::new(lambda(i), h));
        let c = Exponential::of_lanes(&lanes);
        self.cache[self.cache_next] = (mode, c);
        self.cache_next = (self.cache_next + 1) % self.cache.len();
        c
    }
}
