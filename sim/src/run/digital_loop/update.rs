//! The control update at `t_k = k T_s` (MODEL.md §5) of one run, or of a batch's lanes that
//! share it, in one pass over the lane type: the sensors (quantized position, 14-bit
//! pressures, optional noise), the velocity estimate, the law's set points with the current
//! `F̂`, the clamps and the DAC, and one step of `T_s` of the controller's states; then each
//! lane's set points queued behind the latency and its sample.

use super::DigitalLoop;
use crate::controller::{ControllerState, Measurement};
use crate::model::flow::InverseOfRatio;
use crate::model::plant::{P1, P2, V, X};
use crate::model::units::{m_to_mm, mbar_gauge_to_pa, pa_to_mbar_gauge};
use crate::numeric::lanes::{Lanes, Real};
use crate::random::normals::Normals;
use crate::run::closed_loop::Sample;
use crate::run::digital::{Converter, quantize};
use crate::run::reference::RefPoint;

/// The controller's view of the plant at one update: sensors with noise and quantization.
#[derive(Debug)]
pub(super) struct Sensors {
    pub(super) position_step: f64,
    pub(super) position_noise: f64,
    pub(super) pressure: Converter,
    pub(super) pressure_noise: f64,
    pub(super) p_atm: f64,
    /// The noise's standard normal draws, from the run's seed.
    pub(super) normals: Normals,
    pub(super) exact: bool,
}

impl Sensors {
    #[inline]
    fn noise(&mut self, sigma: f64) -> f64 {
        if sigma > 0.0 {
            sigma * self.normals.draw()
        } else {
            0.0
        }
    }

    /// The noise of one reading, drawn in the order of reading: position (mm), P1, P2 (mbar);
    /// 0 where its σ is 0 (no draw).
    fn draws(&mut self) -> [f64; 3] {
        let x = self.noise(self.position_noise);
        let p1 = self.noise(self.pressure_noise);
        let p2 = self.noise(self.pressure_noise);
        [x, p1, p2]
    }

    /// Measured position (m) and absolute pressures (Pa) of the plant's `x`, `P1`, `P2` with
    /// the noise `noise` ([`Self::draws`]); one run or one per lane.
    #[inline(always)]
    fn read<T: Real>(&self, [x, p1, p2]: [T; 3], noise: [T; 3]) -> [T; 3] {
        let x_mm = m_to_mm(x) + noise[0];
        let x = quantize(x_mm, self.position_step) * T::splat(1e-3);
        [x, self.pressure(p1, noise[1]), self.pressure(p2, noise[2])]
    }

    /// A pressure sensor's reading (Pa absolute) of `p` with noise `noise` (mbar).
    #[inline(always)]
    fn pressure<T: Real>(&self, p: T, noise: T) -> T {
        let p_atm = T::splat(self.p_atm);
        let g = pa_to_mbar_gauge(p, p_atm) + noise;
        mbar_gauge_to_pa(self.pressure.convert(g), p_atm)
    }

    /// Whether a reading draws noise ([`Self::draws`] is 0 otherwise).
    fn noisy(&self) -> bool {
        self.position_noise > 0.0 || self.pressure_noise > 0.0
    }

    /// Whether `other` reads as this one does (a shared [`Self::read`]).
    pub(super) fn reads_as(&self, other: &Sensors) -> bool {
        (self.position_step, self.pressure, self.p_atm, self.exact)
            == (
                other.position_step,
                other.pressure,
                other.p_atm,
                other.exact,
            )
    }
}

/// [`DigitalLoop::update`] of the active lanes of `loops` in one pass (every lane at the same
/// update, sharing it: [`DigitalLoop::shares_update`]): the sensor noise drawn lane by lane
/// from each lane's generator, the measurements, velocity estimates, law, clamps, DAC and
/// controller states computed over the lane type (one run: `f64`), the set points queued and
/// the samples made lane by lane. Each active lane's sample and whether a clamp acted.
#[inline(always)]
pub(super) fn update_lanes<T: Lanes<W> + InverseOfRatio, const W: usize>(
    loops: &mut [&mut DigitalLoop; W],
    active: &[bool; W],
) -> [Option<(Sample, bool)>; W] {
    let lead = (0..W).find(|&i| active[i]).expect("an active lane");
    let m = measure(loops, active, lead);
    let l: &DigitalLoop = loops[lead];
    let t = l.t();
    let r = l.scenario.trajectory.at(t);
    let closed = l.closed();
    let mut flag = T::splat(0.0);
    let mut sp = [
        T::from_fn(|i| loops[i].rest[0]),
        T::from_fn(|i| loops[i].rest[1]),
    ];
    let mut z = [
        T::from_fn(|i| loops[i].z.f_hat),
        T::from_fn(|i| loops[i].z.integral),
    ];
    let mut fd_hat = None;
    if closed {
        let raw = l.ctrl.raw_set_points(&m, &r, z);
        if l.small_signal {
            sp = raw;
        } else {
            (sp, flag) = l.act.output_lanes(raw);
        }
        fd_hat = l.ctrl.estimate(&m, z).map(T::to_array);
        z = l.ctrl.step(&m, &r, z, flag, l.ts, l.observer);
    }
    let u = Update {
        t,
        r,
        closed,
        m,
        z,
        sp,
        flag,
        fd_hat,
    };
    write_back(loops, active, lead, u)
}

/// What one pass of [`update_lanes`] computed, over the lane type.
struct Update<T, const W: usize> {
    t: f64,
    r: RefPoint,
    /// Whether the loop was closed (after the enable time): the controller's states moved.
    closed: bool,
    m: Measurement<T>,
    /// The controller's states `F̂` and integral, one step of `T_s` on.
    z: [T; 2],
    /// The set points after the clamps and the DAC (Pa absolute).
    sp: [T; 2],
    /// 1 where a clamp acted, else 0.
    flag: T,
    fd_hat: Option<[f64; W]>,
}

/// The sensors' readings of the active lanes (noise drawn lane by lane from each lane's
/// generator, in a run alone's order) and the velocity estimate, MODEL.md §5: the first
/// difference `(x̃_k − x̃_{k−1})/T_s`, low-passed by the filter's factor (1: none).
#[inline(always)]
fn measure<T: Lanes<W>, const W: usize>(
    loops: &mut [&mut DigitalLoop; W],
    active: &[bool; W],
    lead: usize,
) -> Measurement<T> {
    let exact = loops[lead].sensors.exact;
    let mut noise = [[0.0; 3]; W];
    if !exact {
        for ((n, lp), _) in noise
            .iter_mut()
            .zip(loops.iter_mut())
            .zip(active)
            .filter(|(_, a)| **a)
        {
            if lp.sensors.noisy() {
                *n = lp.sensors.draws();
            }
        }
    }
    let l: &DigitalLoop = loops[lead];
    let lane = |j: usize| T::from_fn(|i| loops[i].y[j]);
    let y = [lane(X), lane(P1), lane(P2)];
    let [x, p1, p2] = if exact {
        y
    } else {
        let n = |c: usize| T::from_fn(|i| noise[i][c]);
        l.sensors.read(y, [n(0), n(1), n(2)])
    };
    let mut xdot = T::from_fn(|i| loops[i].v_hat);
    if l.x_prev.is_some() {
        let xp = T::from_fn(|i| loops[i].x_prev.unwrap_or(0.0));
        xdot = xdot + T::splat(l.filter) * ((x - xp) / T::splat(l.ts) - xdot);
    }
    Measurement { x, xdot, p1, p2 }
}

/// Each active lane's share of an update: its estimator's memory and controller states, its
/// set points applied (no latency, nothing pending) or queued, and its sample and whether a
/// clamp acted.
#[inline(always)]
fn write_back<T: Lanes<W>, const W: usize>(
    loops: &mut [&mut DigitalLoop; W],
    active: &[bool; W],
    lead: usize,
    u: Update<T, W>,
) -> [Option<(Sample, bool)>; W] {
    let Update {
        t,
        r,
        closed,
        m,
        z,
        sp,
        flag,
        fd_hat,
    } = u;
    let delay = loops[lead].delay;
    let t_apply = t + delay;
    let no_delay = delay == 0.0;
    let clamped = T::gt_bits(flag, T::splat(0.5));
    let (x, xdot, z, sp) = (
        m.x.to_array(),
        m.xdot.to_array(),
        z.map(T::to_array),
        sp.map(T::to_array),
    );
    let mut out = [None; W];
    for (i, lp) in loops.iter_mut().enumerate().filter(|(i, _)| active[*i]) {
        lp.x_prev = Some(x[i]);
        lp.v_hat = xdot[i];
        if closed {
            lp.z = ControllerState {
                f_hat: z[0][i],
                integral: z[1][i],
            };
        }
        let set_points = [sp[0][i], sp[1][i]];
        if no_delay && lp.pending.is_empty() {
            // What `apply_pending` would do at the interval's start, `t_now = t`.
            lp.applied = set_points;
        } else {
            lp.pending.push_back((t_apply, set_points));
        }
        let sample = Sample {
            t,
            x: lp.y[X],
            xdot: lp.y[V],
            xd: r.x,
            p1: lp.y[P1],
            p2: lp.y[P2],
            p1_cmd: set_points[0],
            p2_cmd: set_points[1],
            fd_hat: fd_hat.map(|f| f[i]),
        };
        out[i] = Some((sample, clamped >> i & 1 == 1));
    }
    out
}
