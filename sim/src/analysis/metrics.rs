//! Tracking metrics and run status, MODEL.md §7.
//!
//! Errors `e = x_d − x` from `t_on` on, sampled at every control update (digital) or every
//! 1 ms (continuous): max |e|, MAE = mean |e|, RMSE = √(mean e²); peak gauge pressures over the
//! same samples; the time during which a set point sits at a clamp; and the RMS of the reference
//! `√(mean x_d²)` over the same samples (the scale of `poor_tracking`). A run is `diverged` when
//! its state stops being finite or the block hits a stroke end after `t_on`; `oscillating`,
//! `saturated` and `poor_tracking` are decided by [`crate::analysis::classify`]; otherwise it is `ok`.

use serde::Serialize;

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunStatus {
    /// The run went to the end.
    Ok,
    /// The state stopped being finite, or a stroke end was hit after `t_on`.
    Diverged,
    /// A limit cycle persisted after the transient ([`crate::analysis::classify`]).
    Oscillating,
    /// A set point sat at a clamp for more than the study's share of the time.
    Saturated,
    /// Neither of the above, but the RMSE exceeds the study's share of the reference's RMS
    /// ([`crate::analysis::classify`]): the loop does not follow the reference.
    PoorTracking,
}

impl RunStatus {
    /// The status as written in outputs.
    pub fn as_str(self) -> &'static str {
        match self {
            RunStatus::Ok => "ok",
            RunStatus::Diverged => "diverged",
            RunStatus::Oscillating => "oscillating",
            RunStatus::Saturated => "saturated",
            RunStatus::PoorTracking => "poor_tracking",
        }
    }

    /// The status written as `text`, if it is one.
    pub fn parse(text: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.as_str() == text)
    }

    /// The status's letter on a heatmap (none for ok).
    pub fn letter(self) -> &'static str {
        match self {
            RunStatus::Ok => "",
            RunStatus::Diverged => "D",
            RunStatus::Oscillating => "O",
            RunStatus::Saturated => "S",
            RunStatus::PoorTracking => "T",
        }
    }

    /// Every status, in order of precedence (ok last).
    pub const ALL: [RunStatus; 5] = [
        RunStatus::Diverged,
        RunStatus::Oscillating,
        RunStatus::Saturated,
        RunStatus::PoorTracking,
        RunStatus::Ok,
    ];

    /// The statuses that are not ok, in order of precedence.
    pub const FAILURES: [RunStatus; 4] = [
        RunStatus::Diverged,
        RunStatus::Oscillating,
        RunStatus::Saturated,
        RunStatus::PoorTracking,
    ];
}

/// The §7 figures of one run (mm, mbar gauge, s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Metrics {
    /// max |e|, mm.
    pub max_error_mm: f64,
    /// mean |e|, mm.
    pub mae_mm: f64,
    /// √(mean e²), mm.
    pub rmse_mm: f64,
    /// Highest gauge pressure of motor 1, mbar.
    pub peak_p1_mbar: f64,
    /// Highest gauge pressure of motor 2, mbar.
    pub peak_p2_mbar: f64,
    /// Time during which a set point was at a clamp, s.
    pub clamp_time_s: f64,
    /// √(mean x_d²) over the same samples, mm.
    pub reference_rms_mm: f64,
    /// Samples that entered the statistics.
    pub samples: usize,
}

/// `m = max(m, v)` for an `m` that is never NaN, as `f64::max` gives it (a NaN `v` leaves `m`),
/// in one comparison: `f64::max` must also handle a NaN `m` (three instructions, not one).
#[inline(always)]
fn raise(m: &mut f64, v: f64) {
    if v > *m {
        *m = v;
    }
}

/// Running sums for [`Metrics`]; keeps no time series.
#[derive(Debug, Clone, Default)]
pub struct MetricsAccumulator {
    n: usize,
    sum_abs: f64,
    sum_sq: f64,
    sum_ref_sq: f64,
    max_abs: f64,
    peak_p1: f64,
    peak_p2: f64,
    clamp_time: f64,
}

impl MetricsAccumulator {
    /// Adds one sample: error `e_mm`, gauge pressures, whether a set point was clamped, and the
    /// sample spacing `dt` (for the clamp time).
    #[inline]
    pub fn push(&mut self, e_mm: f64, p1_mbar: f64, p2_mbar: f64, clamped: bool, dt: f64) {
        self.push_with_reference(e_mm, 0.0, p1_mbar, p2_mbar, clamped, dt);
    }

    /// [`Self::push`] with the reference `xd_mm` at the sample.
    #[inline(always)]
    pub fn push_with_reference(
        &mut self,
        e_mm: f64,
        xd_mm: f64,
        p1_mbar: f64,
        p2_mbar: f64,
        clamped: bool,
        dt: f64,
    ) {
        self.sum_ref_sq += xd_mm * xd_mm;
        if self.n == 0 {
            self.peak_p1 = f64::NEG_INFINITY;
            self.peak_p2 = f64::NEG_INFINITY;
        }
        self.n += 1;
        self.sum_abs += e_mm.abs();
        self.sum_sq += e_mm * e_mm;
        raise(&mut self.max_abs, e_mm.abs());
        raise(&mut self.peak_p1, p1_mbar);
        raise(&mut self.peak_p2, p2_mbar);
        if clamped {
            self.clamp_time += dt;
        }
    }

    /// The figures so far (NaN where no sample was taken).
    pub fn finish(&self) -> Metrics {
        let n = self.n as f64;
        let nan_if_empty = |v: f64| if self.n == 0 { f64::NAN } else { v };
        Metrics {
            max_error_mm: nan_if_empty(self.max_abs),
            mae_mm: nan_if_empty(self.sum_abs / n),
            rmse_mm: nan_if_empty((self.sum_sq / n).sqrt()),
            peak_p1_mbar: nan_if_empty(self.peak_p1),
            peak_p2_mbar: nan_if_empty(self.peak_p2),
            clamp_time_s: self.clamp_time,
            reference_rms_mm: nan_if_empty((self.sum_ref_sq / n).sqrt()),
            samples: self.n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `raise` is `f64::max` for every `m` that is not NaN, NaN and infinite `v` included.
    #[test]
    fn raise_is_max_where_the_running_value_is_not_nan() {
        let values = [
            f64::NEG_INFINITY,
            -2.5,
            -0.0,
            0.0,
            1e-300,
            3.0,
            f64::INFINITY,
            f64::NAN,
        ];
        for m in values.iter().copied().filter(|m| !m.is_nan()) {
            for v in values {
                let mut r = m;
                raise(&mut r, v);
                assert_eq!(r, m.max(v), "max({m}, {v})");
            }
        }
    }

    #[test]
    fn hand_computed_statistics() {
        let mut acc = MetricsAccumulator::default();
        for (e, p1, clamped) in [(1.0, 10.0, false), (-2.0, 30.0, true), (2.0, 20.0, false)] {
            acc.push(e, p1, 400.0 - p1, clamped, 0.01);
        }
        let m = acc.finish();
        assert_eq!(m.max_error_mm, 2.0);
        assert!((m.mae_mm - 5.0 / 3.0).abs() < 1e-15);
        assert!((m.rmse_mm - 3.0f64.sqrt()).abs() < 1e-15);
        assert_eq!(m.peak_p1_mbar, 30.0);
        assert_eq!(m.peak_p2_mbar, 390.0);
        assert!((m.clamp_time_s - 0.01).abs() < 1e-15);
        assert_eq!(m.samples, 3);
        assert!(MetricsAccumulator::default().finish().rmse_mm.is_nan());
    }
}
