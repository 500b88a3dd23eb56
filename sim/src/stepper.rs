//! Plant integration between two events (MODEL.md §2.4, §5, §6 parameter cycling).
//!
//! The closed-loop state is `y = (x, ẋ, P1, P2, R1, R2, F̂, I)`: the plant, the regulator
//! outputs (integrated only with a regulator lag `τ`: `Ṙi = (Si − Ri)/τ`), and the controller's
//! internal states (integrated here in continuous time, held in digital time).
//!
//! An interval is cut into equal steps no longer than the configured step and short enough for
//! explicit stability: `h ≤ 2/ρ`, with `ρ = √(k/M)` from the plant's mechanical stiffness
//! ([`Plant::mechanical_stiffness`], large near the stroke ends), plus `c/M` when that mode is
//! left explicit, plus `1/τ`. Each step is an exponential RK4 step ([`crate::integrator`]);
//! after it, the position is projected onto the stroke. With parameter cycling, c, M, κ1, κ2 of
//! the plant alternate between `(1 + a)` and `(1 − a)` times their values at every step.

use crate::integrator::{Exponential, Rhs, rk4_step, rk4_step_from};
use crate::kernel::PlantKernel;
use crate::lanes::Real;
use crate::params::Plant;
use crate::plant::{P1, P2, V, X};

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

/// Why an integration stopped early.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepFailure {
    /// The state stopped being finite at time `t`.
    NonFinite {
        /// s.
        t: f64,
    },
    /// The block hit a stroke end at time `t` where contacts count as divergence.
    StrokeContact {
        /// s.
        t: f64,
    },
    /// The state at time `t` was so stiff that the stability rule asked for sub-steps shorter
    /// than [`MIN_SUBSTEP`]: no plant of physical size does (a pouch's pneumatic spring rings
    /// at a few kHz, `ρ` ~ 3e4 1/s, against the 2e6 1/s this bound allows), and following it
    /// would take unbounded time. The run has diverged.
    Stiff {
        /// s.
        t: f64,
    },
}

impl StepFailure {
    /// When it happened, s.
    pub fn time(self) -> f64 {
        match self {
            StepFailure::NonFinite { t }
            | StepFailure::StrokeContact { t }
            | StepFailure::Stiff { t } => t,
        }
    }
}

/// The shortest sub-step the stability rule may ask for, s (`ρ ≤ 2/h = 2e6` 1/s); a state that
/// asks for shorter ones fails ([`StepFailure::Stiff`]) instead of being followed in billions of
/// steps, alone and in a batch the same.
pub const MIN_SUBSTEP: f64 = 1e-6;

/// What drives the plant over an interval.
pub enum Drive<F> {
    /// Set points (Pa absolute) held over the interval; nothing else evolves but the plant and
    /// the regulators.
    Held([f64; 2]),
    /// A controller inside the right-hand side (continuous time).
    Closed {
        /// `(t, side, y) → (set points (Pa abs), (dF̂/dt, dI/dt))`; `side` is the middle of
        /// the current step, for inputs with jumps.
        input: F,
        /// Treat `−c/M` exactly (a law that does not cancel the damping).
        exact_damping: bool,
    },
}

/// The input closure type of drives that have none.
pub type NoInput = fn(f64, f64, &[f64; STATE_LEN]) -> ([f64; 2], [f64; 2]);

impl Drive<NoInput> {
    /// Set points held over an interval.
    pub fn held(sp: [f64; 2]) -> Self {
        Drive::Held(sp)
    }
}

/// Integrates the plant; counts steps and stroke-end contacts.
#[derive(Debug, Clone)]
pub struct Stepper {
    plants: [Plant; 2],
    kernels: [PlantKernel; 2],
    max_step: f64,
    regulator_tau: f64,
    /// Steps taken so far.
    pub steps: u64,
    /// Stroke-end contacts so far (steps after which the position was projected).
    pub contacts: u64,
    cache: [Exponential; 4],
    cache_next: usize,
    last_disturbance: (f64, f64),
    min_substeps: usize,
}

impl Stepper {
    /// A stepper for `plant`, cycled by `cycling` (0: no cycling), with steps of at most
    /// `max_step` seconds and regulators of time constant `regulator_tau` (0: ideal).
    pub fn new(plant: &Plant, cycling: f64, max_step: f64, regulator_tau: f64) -> Self {
        let scaled = |f: f64| Plant {
            damping: plant.damping * f,
            mass: plant.mass * f,
            kappa1: plant.kappa1 * f,
            kappa2: plant.kappa2 * f,
            ..*plant
        };
        let plants = [scaled(1.0 + cycling), scaled(1.0 - cycling)];
        Self {
            kernels: [PlantKernel::new(&plants[0]), PlantKernel::new(&plants[1])],
            plants,
            max_step,
            regulator_tau,
            steps: 0,
            contacts: 0,
            cache: [Exponential::none(0.0); 4],
            cache_next: 0,
            last_disturbance: (f64::NAN, 0.0),
            min_substeps: 1,
        }
    }

    /// From now on every chunk of at most the longest step is cut into at least `n` steps
    /// (default 1: the stability rule alone decides). A floor above what the stability rule asks
    /// for makes the step count, and with it the result, independent of the state: a run is
    /// then a smooth function of the plant's parameters, as fits need (the count's switches are
    /// jumps).
    pub fn set_min_substeps(&mut self, n: usize) {
        self.min_substeps = n.max(1);
    }

    /// The sub-step floor ([`Self::set_min_substeps`]).
    pub(crate) fn min_substeps(&self) -> usize {
        self.min_substeps
    }

    /// Advances `y` from `t0` to `t1` under `drive` with disturbance `f_d(t)`; a stroke-end
    /// contact is a failure when `contact_fails`.
    pub fn advance<F>(
        &mut self,
        y: &mut [f64; STATE_LEN],
        t0: f64,
        t1: f64,
        drive: &mut Drive<F>,
        contact_fails: bool,
        f_d: &impl Fn(f64) -> f64,
    ) -> Result<(), StepFailure>
    where
        F: FnMut(f64, f64, &[f64; STATE_LEN]) -> ([f64; 2], [f64; 2]),
    {
        let span = t1 - t0;
        if span <= 0.0 {
            return Ok(());
        }
        // Chunks of at most `max_step`; each is cut further for stability from its own start.
        let (chunks, chunk) = self.chunks(t0, t1);
        for c in 0..chunks {
            let start = t0 + c as f64 * chunk;
            if let Drive::Held(sp) = drive
                && self.regulator_tau == 0.0
            {
                let first = self.held_chunk_start(y, start, *sp, f_d);
                self.held_chunk(y, start, chunk, *sp, first, contact_fails, f_d)?;
                continue;
            }
            match drive {
                Drive::Held(sp) => {
                    let sp = *sp;
                    let mut input = |_: f64, _: f64, _: &[f64; STATE_LEN]| (sp, [0.0; 2]);
                    self.closed_chunk(y, start, chunk, &mut input, true, contact_fails, f_d)?;
                }
                Drive::Closed {
                    input,
                    exact_damping,
                } => {
                    let exact = *exact_damping;
                    self.closed_chunk(y, start, chunk, input, exact, contact_fails, f_d)?;
                }
            }
        }
        Ok(())
    }

    /// One chunk with an input inside the right-hand side (or regulator lags): as many equal
    /// steps as the stability rule asks for at its start.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn closed_chunk<F>(
        &mut self,
        y: &mut [f64; STATE_LEN],
        start: f64,
        chunk: f64,
        input: &mut F,
        exact_damping: bool,
        contact_fails: bool,
        f_d: &impl Fn(f64) -> f64,
    ) -> Result<(), StepFailure>
    where
        F: FnMut(f64, f64, &[f64; STATE_LEN]) -> ([f64; 2], [f64; 2]),
    {
        let n = self.stability_substeps(y, chunk, exact_damping);
        Self::check_substeps(chunk, n, start)?;
        let h = chunk / n as f64;
        for i in 0..n {
            let t = start + i as f64 * h;
            self.full_step(y, t, h, exact_damping, input, f_d);
            self.finish_step(y, t + h, contact_fails)?;
        }
        Ok(())
    }

    /// Chunks of at most the longest step that cut `[t0, t1]` into equal parts: their number
    /// and length.
    #[inline]
    pub(crate) fn chunks(&self, t0: f64, t1: f64) -> (usize, f64) {
        let span = t1 - t0;
        // `t1 − t0` of a nominal `max_step` interval is off by rounding of the times: up to
        // ~4e-15 s at t ≈ 20 s, 3.5e-12 relative to 1 ms. A tolerance of 1e-12 turned a quarter
        // of such intervals into two chunks (28 000 steps where 22 000 were due, measured).
        let chunks = (span / self.max_step * (1.0 - 1e-9)).ceil().max(1.0) as usize;
        (chunks, span / chunks as f64)
    }

    /// Whether [`Self::held_chunk`] applies: no regulator lag and no parameter cycling (the
    /// conditions under which runs can also be batched, [`crate::lane_stepper`]).
    pub(crate) fn plain(&self) -> bool {
        self.regulator_tau == 0.0 && self.plants[0] == self.plants[1]
    }

    /// The kernel of the plant (without cycling, both parities are the same).
    pub(crate) fn kernel(&self) -> &PlantKernel {
        &self.kernels[0]
    }

    /// −c/M of the plant, 1/s, as the held steps compute it.
    pub(crate) fn damping_rate(&self) -> f64 {
        -self.plants[0].damping / self.plants[0].mass
    }

    /// The longest step, s.
    pub(crate) fn max_step(&self) -> f64 {
        self.max_step
    }

    /// First-stage rates and mechanical stiffness at the start of a held chunk.
    #[inline]
    fn held_chunk_start(
        &mut self,
        y: &[f64; STATE_LEN],
        start: f64,
        sp: [f64; 2],
        f_d: &impl Fn(f64) -> f64,
    ) -> ([f64; 4], f64) {
        let parity = (self.steps & 1) as usize;
        let fd = self.disturbance(start, f_d);
        self.kernels[parity].rates_and_stiffness(&[y[X], y[V], y[P1], y[P2]], sp, fd)
    }

    /// One chunk under held set points and ideal regulators, in as many equal steps as the
    /// stiffness at its start asks for; `first` = (rates, stiffness) at the start.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub(crate) fn held_chunk(
        &mut self,
        y: &mut [f64; STATE_LEN],
        start: f64,
        chunk: f64,
        sp: [f64; 2],
        first: ([f64; 4], f64),
        contact_fails: bool,
        f_d: &impl Fn(f64) -> f64,
    ) -> Result<(), StepFailure> {
        let n = self.held_substeps(chunk, first.1);
        Self::check_substeps(chunk, n, start)?;
        let h = chunk / n as f64;
        let mut rates = Some(first.0);
        for i in 0..n {
            let t = start + i as f64 * h;
            self.held_step(y, t, h, sp, f_d, rates.take());
            self.finish_step(y, t + h, contact_fails)?;
        }
        Ok(())
    }

    /// Refuses `n` sub-steps of a chunk of length `chunk` that starts at `t` when they would be
    /// shorter than [`MIN_SUBSTEP`].
    #[inline]
    pub(crate) fn check_substeps(chunk: f64, n: usize, t: f64) -> Result<(), StepFailure> {
        if Self::too_stiff(chunk, n) {
            return Err(StepFailure::Stiff { t });
        }
        Ok(())
    }

    /// Whether `n` sub-steps of `chunk` are shorter than [`MIN_SUBSTEP`].
    #[inline]
    pub(crate) fn too_stiff(chunk: f64, n: usize) -> bool {
        n > 1 && chunk / (n as f64) < MIN_SUBSTEP
    }

    /// Steps of a held chunk of length `chunk` that start at stiffness `k` (N/m).
    #[inline]
    pub(crate) fn held_substeps(&self, chunk: f64, k: f64) -> usize {
        let parity = (self.steps & 1) as usize;
        self.substeps_for(chunk, (k * self.kernels[parity].inv_mass()).sqrt())
    }

    /// `F_d` at `t`, remembering the last value (a step's end is the next one's start).
    #[inline]
    fn disturbance(&mut self, t: f64, f_d: &impl Fn(f64) -> f64) -> f64 {
        if self.last_disturbance.0 == t {
            return self.last_disturbance.1;
        }
        let v = f_d(t);
        self.last_disturbance = (t, v);
        v
    }

    /// One step of the plant alone under held set points and ideal regulators.
    #[inline]
    fn held_step(
        &mut self,
        y: &mut [f64; STATE_LEN],
        t: f64,
        h: f64,
        sp: [f64; 2],
        f_d: &impl Fn(f64) -> f64,
        first: Option<[f64; 4]>,
    ) {
        let parity = (self.steps & 1) as usize;
        let coef = self.coefficients(-self.plants[parity].damping / self.plants[parity].mass, h);
        let fd = [
            self.disturbance(t, f_d),
            f_d(t + 0.5 * h),
            self.disturbance(t + h, f_d),
        ];
        let kernel = &self.kernels[parity];
        let y0 = [y[X], y[V], y[P1], y[P2]];
        let first = first.unwrap_or_else(|| kernel.rates(&y0, sp, fd[0]));
        let s = held_plant_step(kernel, &y0, sp, fd, t, first, &coef);
        y[..4].copy_from_slice(&s);
    }

    /// One step of the whole state: regulators with a lag, or a controller in the loop.
    #[inline]
    fn full_step<F>(
        &mut self,
        y: &mut [f64; STATE_LEN],
        t: f64,
        h: f64,
        exact_damping: bool,
        input: &mut F,
        f_d: &impl Fn(f64) -> f64,
    ) where
        F: FnMut(f64, f64, &[f64; STATE_LEN]) -> ([f64; 2], [f64; 2]),
    {
        let parity = (self.steps & 1) as usize;
        let plant = &self.plants[parity];
        let lambda = if exact_damping {
            -plant.damping / plant.mass
        } else {
            0.0
        };
        let coef = self.coefficients(lambda, h);
        let mut rhs = ClosedRhs {
            kernel: &self.kernels[parity],
            tau: self.regulator_tau,
            side: t + 0.5 * h,
            input,
            f_d,
        };
        *y = rk4_step::<f64, STATE_LEN, V>(&mut rhs, t, y, &coef);
    }

    /// Counts the step, checks finiteness and projects onto the stroke.
    #[inline]
    pub(crate) fn finish_step(
        &mut self,
        y: &mut [f64; STATE_LEN],
        t: f64,
        contact_fails: bool,
    ) -> Result<(), StepFailure> {
        let plant = &self.plants[(self.steps & 1) as usize];
        self.steps += 1;
        if !y.iter().all(|v| v.is_finite()) {
            return Err(StepFailure::NonFinite { t });
        }
        let mut plant_state = [y[X], y[V], y[P1], y[P2]];
        if plant.project_onto_stroke(&mut plant_state) {
            self.contacts += 1;
            y[X] = plant_state[0];
            y[V] = plant_state[1];
            if contact_fails {
                return Err(StepFailure::StrokeContact { t });
            }
        }
        Ok(())
    }

    /// ETDRK4 coefficients for (λ, h), from a small cache (they repeat step after step).
    fn coefficients(&mut self, lambda: f64, h: f64) -> Exponential {
        for c in &self.cache {
            if c.lambda == lambda && c.h == h {
                return *c;
            }
        }
        let c = Exponential::new(lambda, h);
        self.cache[self.cache_next] = c;
        self.cache_next = (self.cache_next + 1) % self.cache.len();
        c
    }

    /// Number of equal steps that keep `span` seconds from state `y` explicitly stable.
    pub(crate) fn stability_substeps(
        &self,
        y: &[f64; STATE_LEN],
        span: f64,
        exact_damping: bool,
    ) -> usize {
        // The kernel's stiffness and `√(k/M) + c/M` in the operations `continuous_lanes` uses
        // for four plants at once, so that both take the same steps.
        let kernel = &self.kernels[0];
        let mut rho = (kernel.stiffness(&[y[X], y[V], y[P1], y[P2]]) * kernel.inv_mass()).sqrt();
        if !exact_damping {
            rho += -self.damping_rate();
        }
        if self.regulator_tau > 0.0 {
            rho += 1.0 / self.regulator_tau;
        }
        self.substeps_for(span, rho)
    }

    /// Steps over `span` for the stability bound `ρ` (1/s), at least the floor.
    #[inline]
    pub(crate) fn substeps_for(&self, span: f64, rho: f64) -> usize {
        Self::substeps(span, rho).max(self.min_substeps)
    }

    /// Equal steps over `span` for an explicit step bound `h ≤ 2/ρ`.
    #[inline]
    pub fn substeps(span: f64, rho: f64) -> usize {
        let x = span * rho / 2.0;
        // The usual case without a call to `ceil` (a library call on baseline x86-64).
        if x <= 1.0 || x.is_nan() {
            return 1;
        }
        let n = x.ceil();
        if n.is_finite() { n as usize } else { 1 }
    }
}

/// The whole state's rates with a controller (or regulator lags) in the loop; `side` is the
/// middle of the step, for inputs with jumps.
struct ClosedRhs<'a, F, D> {
    kernel: &'a PlantKernel,
    tau: f64,
    side: f64,
    input: &'a mut F,
    f_d: &'a D,
}

impl<F, D> Rhs<f64, STATE_LEN> for ClosedRhs<'_, F, D>
where
    F: FnMut(f64, f64, &[f64; STATE_LEN]) -> ([f64; 2], [f64; 2]),
    D: Fn(f64) -> f64,
{
    #[inline(always)]
    fn rates(&mut self, tt: f64, s: &[f64; STATE_LEN]) -> [f64; STATE_LEN] {
        let (sp, dz) = (self.input)(tt, self.side, s);
        let lag = self.tau > 0.0;
        let p_up = if lag { [s[R1], s[R2]] } else { sp };
        let d = self
            .kernel
            .rates(&[s[X], s[V], s[P1], s[P2]], p_up, (self.f_d)(tt));
        let (dr1, dr2) = if lag {
            ((sp[0] - s[R1]) / self.tau, (sp[1] - s[R2]) / self.tau)
        } else {
            (0.0, 0.0)
        };
        [d[0], d[1], d[2], d[3], dr1, dr2, dz[0], dz[1]]
    }
}

/// One ETDRK4 step of the plant alone under held set points `sp` from `(t, y)`, of length
/// `coef.h`, with `F_d` at the step's start, middle and end in `fd` and `first` = the rates at
/// `(t, y)`: one plant (`T = f64`, [`Stepper`]) or one per lane (`T = F4`,
/// [`crate::lane_stepper`]), the same operations either way.
#[inline(always)]
pub(crate) fn held_plant_step<T: Real>(
    kernel: &PlantKernel<T>,
    y: &[T; 4],
    sp: [T; 2],
    fd: [T; 3],
    t: f64,
    first: [T; 4],
    coef: &Exponential<T>,
) -> [T; 4] {
    let mut rhs = HeldRhs {
        kernel,
        sp,
        fd,
        t,
        t_half: t + 0.5 * coef.h,
    };
    rk4_step_from::<T, 4, V>(&mut rhs, t, y, first, coef)
}

/// The plant's rates under held set points over one step from `t`, with `F_d` at the step's
/// start, middle and end.
struct HeldRhs<'a, T> {
    kernel: &'a PlantKernel<T>,
    sp: [T; 2],
    fd: [T; 3],
    t: f64,
    t_half: f64,
}

impl<T: Real> Rhs<T, 4> for HeldRhs<'_, T> {
    #[inline(always)]
    fn rates(&mut self, tt: f64, s: &[T; 4]) -> [T; 4] {
        let d = if tt == self.t {
            self.fd[0]
        } else if tt == self.t_half {
            self.fd[1]
        } else {
            self.fd[2]
        };
        self.kernel.rates(s, self.sp, d)
    }
}
