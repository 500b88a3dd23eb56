//! Run classification beyond `ok` and `diverged` (MODEL.md §7, extended): `oscillating`,
//! `saturated` and `poor_tracking`.
//!
//! **Oscillating** — a *self-sustained* limit cycle after the transient: what the reference and
//! the disturbance do not explain. Over the last `window` seconds of the run (a run with less
//! than a window after `t_on` is never oscillating), the tracking error `e` (mm) and the
//! differential command `u = (P1_cmd − P2_cmd)/2` (mbar) pass two cascaded first-order high-pass
//! filters at `highpass_hz` (`y_k = a (y_{k−1} + x_k − x_{k−1})`, `a = 1/(1 + 2π f_c Δt)`),
//! which remove the reference's slow motion and the drift of the disturbance.
//!
//! When the study forces the loop periodically — a `sine` reference of frequency `f_r`, a `sine`
//! disturbance of frequency `f_d` — the loop's forced response is periodic at those frequencies
//! and their harmonics, and would pass the filters (a 0.5 Hz reference passes at ~50 %). Its
//! part is removed by least squares: the filtered signal `y` is fitted over the window by
//! `Σ_{f, k ≤ harmonics} a_{f,k} cos(2π k f t) + b_{f,k} sin(2π k f t)` (harmonics below the
//! Nyquist frequency), and the residual `r = y − ŷ` is what is judged. (The filters then start
//! `1/highpass_hz` seconds before the window, so that their own start transient, not periodic,
//! has died out.) A limit cycle within about `1/window` Hz of a removed harmonic cannot be told
//! from the forced response.
//!
//! A run oscillates when, in **both halves** of the window (so a decaying transient does not
//! count), the RMS of the (residual) filtered error exceeds `error_rms_mm` or the RMS of the
//! (residual) filtered command exceeds `command_rms_mbar`. The dominant frequency is the rate
//! of sign changes of the signal that triggered (error first), with a hysteresis of a quarter
//! of its running RMS: `f = crossings / (2 · window)`.
//!
//! **Saturated** — a set point sat at a clamp for more than `saturation_share` of the time
//! from `t_on` to the end.
//!
//! **Poor tracking** — the run neither diverges nor oscillates nor saturates, but its RMSE from
//! `t_on` exceeds `tracking_share` times the RMS of the reference over the same samples,
//! `√(mean x_d²)` (the block starts at rest at 0, so a loop that does not act at all scores
//! about 1). A reference that does not move from 0 (`hold` at 0) has nothing to track and no
//! run is called poor for it.
//!
//! Precedence: `diverged` > `oscillating` > `saturated` > `poor_tracking` > `ok`.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// `[classify]`: the thresholds of the classification (defaults in brackets).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClassifySettings {
    /// Length of the final window examined for a limit cycle, s [4, the cubic's last hold].
    pub window: f64,
    /// Corner of the high-pass filters, Hz [0.5].
    pub highpass_hz: f64,
    /// RMS of the filtered error above which the loop oscillates, mm [0.01, one encoder step].
    pub error_rms_mm: f64,
    /// RMS of the filtered differential command above which the loop oscillates, mbar (default 20).
    pub command_rms_mbar: f64,
    /// Share of the time after `t_on` at a clamp above which a run is saturated [0.25].
    pub saturation_share: f64,
    /// Harmonics of a periodic reference or disturbance removed as forced response \[3\].
    pub harmonics: u32,
    /// RMSE, as a share of the reference's RMS, above which a run tracks poorly [0.3].
    pub tracking_share: f64,
}

impl Default for ClassifySettings {
    fn default() -> Self {
        Self {
            window: 4.0,
            highpass_hz: 0.5,
            error_rms_mm: 0.01,
            command_rms_mbar: 20.0,
            saturation_share: 0.25,
            harmonics: 3,
            tracking_share: 0.3,
        }
    }
}

impl ClassifySettings {
    /// Checks every threshold; returns the key and the problem.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        for (key, v) in [
            ("window", self.window),
            ("highpass_hz", self.highpass_hz),
            ("error_rms_mm", self.error_rms_mm),
            ("command_rms_mbar", self.command_rms_mbar),
            ("tracking_share", self.tracking_share),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err((key, format!("must be a finite number > 0, got {v}")));
            }
        }
        if !(0.0..=1.0).contains(&self.saturation_share) {
            return Err((
                "saturation_share",
                format!("must be in [0, 1], got {}", self.saturation_share),
            ));
        }
        if self.harmonics > 50 {
            return Err((
                "harmonics",
                format!("must be at most 50, got {}", self.harmonics),
            ));
        }
        Ok(())
    }

    /// Whether a run with this RMSE, over a reference of this RMS (both mm), tracks poorly.
    pub fn tracks_poorly(&self, rmse_mm: f64, reference_rms_mm: f64) -> bool {
        reference_rms_mm > 0.0 && rmse_mm > self.tracking_share * reference_rms_mm
    }
}

/// Two cascaded first-order high-pass filters.
#[derive(Debug, Clone)]
struct HighPass {
    a: f64,
    prev_in: [f64; 2],
    out: [f64; 2],
    started: bool,
}

impl HighPass {
    fn new(corner_hz: f64, dt: f64) -> Self {
        Self {
            a: 1.0 / (1.0 + 2.0 * std::f64::consts::PI * corner_hz * dt),
            prev_in: [0.0; 2],
            out: [0.0; 2],
            started: false,
        }
    }

    /// Filters `x`.
    #[inline]
    fn push(&mut self, x: f64) -> f64 {
        if !self.started {
            self.prev_in = [x, 0.0];
            self.started = true;
        }
        let y1 = self.a * (self.out[0] + x - self.prev_in[0]);
        let y2 = self.a * (self.out[1] + y1 - self.prev_in[1]);
        self.prev_in = [x, y1];
        self.out = [y1, y2];
        y2
    }
}

/// Sums of squares of a signal per window half, and its sign changes with a hysteresis of a
/// quarter of its running RMS.
#[derive(Debug, Clone, Default)]
struct Judge {
    sum_sq: [f64; 2],
    count: [usize; 2],
    sign: i8,
    crossings: usize,
}

impl Judge {
    #[inline]
    fn push(&mut self, y: f64, half: usize) {
        self.sum_sq[half] += y * y;
        self.count[half] += 1;
        // Hysteresis from the RMS so far: a quarter of it (compared squared).
        let n: usize = self.count.iter().sum();
        let h2 = 0.0625 * (self.sum_sq[0] + self.sum_sq[1]) / n as f64;
        if y * y > h2 {
            let s = if y > 0.0 { 1 } else { -1 };
            if s != self.sign {
                if self.sign != 0 {
                    self.crossings += 1;
                }
                self.sign = s;
            }
        }
    }

    fn rms(&self, half: usize) -> f64 {
        if self.count[half] == 0 {
            0.0
        } else {
            (self.sum_sq[half] / self.count[half] as f64).sqrt()
        }
    }

    fn rms_all(&self) -> f64 {
        let n = self.count[0] + self.count[1];
        if n == 0 {
            0.0
        } else {
            ((self.sum_sq[0] + self.sum_sq[1]) / n as f64).sqrt()
        }
    }
}

/// What the oscillation detector found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Oscillation {
    /// RMS of the high-passed error over the window (less the forced response), mm.
    pub error_rms_mm: f64,
    /// RMS of the high-passed differential command over the window (less the forced response), mbar.
    pub command_rms_mbar: f64,
    /// Dominant frequency of the oscillation, Hz (NaN when the loop does not oscillate).
    pub frequency_hz: f64,
    /// Whether a limit cycle persists through both halves of the window.
    pub persistent: bool,
}

/// Streams the samples of the final window of a run into an [`Oscillation`] verdict.
#[derive(Debug, Clone)]
pub struct OscillationDetector {
    settings: ClassifySettings,
    start: f64,
    middle: f64,
    too_short: bool,
    error: HighPass,
    command: HighPass,
    /// Frequencies of the forced response to remove (harmonics included), Hz.
    forced_hz: Vec<f64>,
    /// Filters run from here (before `start` when there is a forced response to remove).
    warm_up: f64,
    /// The window's filtered samples `(t, e, u)`, kept only to remove a forced response.
    kept: Vec<[f64; 3]>,
    judged: [Judge; 2],
}

impl OscillationDetector {
    /// A detector for a run that ends at `t_end`, sampled every `dt` seconds, whose samples
    /// start at `t_first`. A run with less than a whole window after `t_first` cannot tell a
    /// limit cycle from its start transient, and is never called oscillating.
    pub fn new(settings: ClassifySettings, t_first: f64, t_end: f64, dt: f64) -> Self {
        let start = t_end - settings.window;
        Self {
            settings,
            start,
            middle: 0.5 * (start + t_end),
            too_short: start < t_first - 1e-9,
            error: HighPass::new(settings.highpass_hz, dt),
            command: HighPass::new(settings.highpass_hz, dt),
            forced_hz: Vec::new(),
            warm_up: start,
            kept: Vec::new(),
            judged: Default::default(),
        }
    }

    /// The same, told the frequencies (Hz) at which the study forces the loop (a sine
    /// reference, a sine disturbance): their first `harmonics` multiples below the Nyquist
    /// frequency `1/(2 dt)` are removed as forced response.
    pub fn with_forcing(mut self, forcing_hz: &[f64], dt: f64) -> Self {
        let nyquist = 0.5 / dt;
        for &f in forcing_hz.iter().filter(|f| f.is_finite() && **f > 0.0) {
            for k in 1..=self.settings.harmonics {
                let h = f * f64::from(k);
                if h < nyquist * (1.0 - 1e-9) && !self.forced_hz.contains(&h) {
                    self.forced_hz.push(h);
                }
            }
        }
        if !self.forced_hz.is_empty() {
            self.warm_up = self.start - 1.0 / self.settings.highpass_hz;
            self.kept.reserve((self.settings.window / dt) as usize + 2);
        }
        self
    }

    /// Adds the sample at `t`: error (mm) and differential command (mbar).
    #[inline(always)]
    pub fn push(&mut self, t: f64, e_mm: f64, u_mbar: f64) {
        if t < self.warm_up - 1e-9 {
            return;
        }
        let (e, u) = (self.error.push(e_mm), self.command.push(u_mbar));
        if t < self.start - 1e-9 {
            return;
        }
        if self.forced_hz.is_empty() {
            let half = usize::from(t >= self.middle - 1e-9);
            self.judged[0].push(e, half);
            self.judged[1].push(u, half);
        } else {
            self.kept.push([t, e, u]);
        }
    }

    /// The verdict over the samples seen.
    pub fn finish(&self) -> Oscillation {
        let judged = if self.forced_hz.is_empty() {
            self.judged.clone()
        } else {
            self.judge_residuals()
        };
        let s = &self.settings;
        let [error, command] = &judged;
        let error_osc = !self.too_short && (0..2).all(|h| error.rms(h) > s.error_rms_mm);
        let command_osc = !self.too_short && (0..2).all(|h| command.rms(h) > s.command_rms_mbar);
        let span = 2.0 * (self.middle - self.start);
        let frequency_hz = if error_osc {
            error.crossings as f64 / (2.0 * span)
        } else if command_osc {
            command.crossings as f64 / (2.0 * span)
        } else {
            f64::NAN
        };
        Oscillation {
            error_rms_mm: error.rms_all(),
            command_rms_mbar: command.rms_all(),
            frequency_hz,
            persistent: error_osc || command_osc,
        }
    }

    /// The kept samples less their least-squares fit by the forced harmonics, judged.
    fn judge_residuals(&self) -> [Judge; 2] {
        let n = self.kept.len();
        let m = 2 * self.forced_hz.len();
        let mut judged: [Judge; 2] = Default::default();
        if n == 0 {
            return judged;
        }
        let two_pi = 2.0 * std::f64::consts::PI;
        let basis = DMatrix::from_fn(n, m, |i, j| {
            let phase = two_pi * self.forced_hz[j / 2] * (self.kept[i][0] - self.start);
            if j % 2 == 0 { phase.cos() } else { phase.sin() }
        });
        // Least squares by SVD: harmonics closer than 1/window are nearly collinear.
        let svd = basis.clone().svd(true, true);
        let tolerance = 1e-9 * svd.singular_values.max().max(f64::MIN_POSITIVE);
        for (signal, judge) in judged.iter_mut().enumerate() {
            let y = DVector::from_fn(n, |i, _| self.kept[i][1 + signal]);
            let residual = match svd.solve(&y, tolerance) {
                Ok(c) => &y - &basis * c,
                Err(_) => y,
            };
            for (i, r) in residual.iter().enumerate() {
                let half = usize::from(self.kept[i][0] >= self.middle - 1e-9);
                judge.push(*r, half);
            }
        }
        judged
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// The verdict on `f(t) = (e, u)` sampled every `dt` over 22 s, samples from 0.
    fn run(f: impl Fn(f64) -> (f64, f64), dt: f64) -> Oscillation {
        run_forced(f, &[], dt)
    }

    /// The same, told the forcing frequencies.
    fn run_forced(f: impl Fn(f64) -> (f64, f64), forcing: &[f64], dt: f64) -> Oscillation {
        let mut d = OscillationDetector::new(ClassifySettings::default(), 0.0, 22.0, dt)
            .with_forcing(forcing, dt);
        let n = (22.0 / dt).round() as usize;
        for k in 0..=n {
            let t = k as f64 * dt;
            let (e, u) = f(t);
            d.push(t, e, u);
        }
        d.finish()
    }

    #[test]
    fn a_sustained_sine_is_found_with_its_amplitude_and_frequency() {
        // 0.05 mm amplitude at 7 Hz: RMS 0.0354 mm (the high-pass passes 7 Hz at 99.5 %).
        let o = run(|t| (0.05 * (2.0 * PI * 7.0 * t).sin(), 0.0), 0.01);
        assert!(o.persistent);
        assert!(
            (o.error_rms_mm - 0.05 / 2f64.sqrt()).abs() < 0.002,
            "{}",
            o.error_rms_mm
        );
        assert!((o.frequency_hz - 7.0).abs() < 0.2, "{}", o.frequency_hz);
    }

    #[test]
    fn slow_motion_and_decaying_transients_are_not_oscillations() {
        // A 0.05 Hz sine of 1 mm (tracking of a slow reference) passes the filters at ~1 %.
        let o = run(|t| (0.5 * (2.0 * PI * 0.05 * t).sin(), 0.0), 0.01);
        assert!(!o.persistent, "{o:?}");
        assert!(o.frequency_hz.is_nan());
        // A 5 Hz ringing that decays with a 0.5 s time constant from the window's start.
        let o = run(
            |t| {
                let s = (t - 18.0).max(0.0);
                (0.2 * (-s / 0.5).exp() * (2.0 * PI * 5.0 * s).sin(), 0.0)
            },
            0.01,
        );
        assert!(!o.persistent, "{o:?}");
    }

    #[test]
    fn command_chatter_counts_at_the_nyquist_frequency() {
        // Set points alternating between two values every sample: 50 Hz at 100 Hz sampling.
        let o = run(
            |t| {
                let k = (t / 0.01).round() as i64;
                (0.0, if k % 2 == 0 { 100.0 } else { -100.0 })
            },
            0.01,
        );
        assert!(o.persistent);
        assert!((o.frequency_hz - 50.0).abs() < 1.0, "{}", o.frequency_hz);
        assert!(o.command_rms_mbar > 90.0);
    }

    #[test]
    fn runs_shorter_than_the_window_after_t_on_are_not_judged() {
        let mut d = OscillationDetector::new(ClassifySettings::default(), 19.0, 22.0, 0.01);
        for k in 1900..=2200 {
            let t = k as f64 * 0.01;
            d.push(t, 0.1 * (2.0 * PI * 7.0 * t).sin(), 0.0);
        }
        assert!(!d.finish().persistent);
    }

    #[test]
    fn a_forced_response_at_the_reference_harmonics_is_not_an_oscillation() {
        // Tracking lag of a 0.5 Hz reference: 0.1 mm at 0.5 Hz plus 0.03 mm at 1.5 Hz, command
        // 300 mbar at 0.5 Hz and 40 mbar at 1 Hz. Without the forcing known, it "oscillates".
        let forced = |t: f64| {
            let w = 2.0 * PI * 0.5 * (t - 4.0);
            (
                0.1 * (w + 0.3).sin() + 0.03 * (3.0 * w).cos(),
                300.0 * w.cos() + 40.0 * (2.0 * w + 1.0).sin(),
            )
        };
        let blind = run_forced(forced, &[], 0.01);
        assert!(blind.persistent, "{blind:?}");
        let o = run_forced(forced, &[0.5], 0.01);
        assert!(!o.persistent, "{o:?}");
        assert!(o.error_rms_mm < 1e-3, "{o:?}");
        assert!(o.command_rms_mbar < 1.0, "{o:?}");
        // The same with a 16 Hz limit cycle of 0.03 mm on top: found, at its frequency and size.
        let o = run_forced(
            |t| {
                let (e, u) = forced(t);
                (e + 0.03 * (2.0 * PI * 16.0 * t).sin(), u)
            },
            &[0.5],
            0.01,
        );
        assert!(o.persistent, "{o:?}");
        assert!((o.frequency_hz - 16.0).abs() < 0.5, "{o:?}");
        assert!((o.error_rms_mm - 0.03 / 2f64.sqrt()).abs() < 0.002, "{o:?}");
    }

    #[test]
    fn a_forcing_frequency_that_does_not_fill_the_window_still_works() {
        // 0.3 Hz: 1.2 periods in the window (the harmonics are not orthogonal over it), and a
        // sine disturbance at 2 Hz beside it; a 7 Hz cycle of 0.02 mm is still found.
        let forced = |t: f64| {
            let w = 2.0 * PI * 0.3 * t;
            (
                0.2 * w.sin() + 0.05 * (2.0 * PI * 2.0 * t).cos() + 0.02 * (2.0 * w).sin(),
                0.0,
            )
        };
        let o = run_forced(forced, &[0.3, 2.0], 0.001);
        assert!(!o.persistent, "{o:?}");
        let o = run_forced(
            |t| (forced(t).0 + 0.02 * (2.0 * PI * 7.0 * t).sin(), 0.0),
            &[0.3, 2.0],
            0.001,
        );
        assert!(o.persistent, "{o:?}");
        assert!((o.frequency_hz - 7.0).abs() < 0.3, "{o:?}");
    }

    #[test]
    fn poor_tracking_is_rmse_over_a_share_of_the_reference() {
        let s = ClassifySettings::default();
        assert!(s.tracks_poorly(0.31, 1.0));
        assert!(!s.tracks_poorly(0.29, 1.0));
        assert!(!s.tracks_poorly(5.0, 0.0), "nothing to track");
    }

    #[test]
    fn thresholds_are_checked() {
        let bad = ClassifySettings {
            saturation_share: 1.5,
            ..Default::default()
        };
        assert_eq!(bad.validate().unwrap_err().0, "saturation_share");
        let bad = ClassifySettings {
            window: 0.0,
            ..Default::default()
        };
        assert_eq!(bad.validate().unwrap_err().0, "window");
    }
}
