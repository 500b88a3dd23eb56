//! The digital implementation of MODEL.md §5: sensors, velocity estimate, DAC, latency.
//!
//! At `t_k = k T_s` the controller reads the position quantized to `q_x` (after optional
//! Gaussian noise) and the pressures from a `bits`-bit sensor over `[0, range]` mbar gauge
//! (after optional noise), estimates the velocity by the first difference
//! `(x̃_k − x̃_{k−1})/T_s` (optionally low-passed with time constant `τ_v`:
//! `v̂_k = v̂_{k−1} + T_s/(τ_v + T_s) (d_k − v̂_{k−1})`), computes its set points, clamps them,
//! quantizes them by a `bits`-bit DAC over `[0, range]` mbar gauge and applies them after the
//! latency, held until the next update. Defaults are the article's rig.

use serde::{Deserialize, Serialize};

use crate::controller::observer::ObserverDiscretization;
use crate::numeric::lanes::Real;
use crate::run::closed_loop::MAX_ROWS;

/// Knobs of the digital loop, in the units of study files (s, mm, mbar gauge).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DigitalSettings {
    /// Sampling period T_s, s.
    pub ts: f64,
    /// Encoder step q_x, mm (0: no quantization).
    pub position_step: f64,
    /// Standard deviation of position noise, mm.
    pub position_noise: f64,
    /// Pressure sensor resolution, bits (0: no quantization).
    pub pressure_bits: u32,
    /// Pressure sensor range, mbar gauge.
    pub pressure_range: f64,
    /// Standard deviation of pressure noise, mbar.
    pub pressure_noise: f64,
    /// DAC resolution of the regulator command, bits (0: no quantization).
    pub dac_bits: u32,
    /// Regulator command range, mbar gauge.
    pub dac_range: f64,
    /// Delay from measurement to applied set point, s.
    pub latency: f64,
    /// Time constant of a first-order filter on the velocity estimate, s (0: plain first
    /// difference).
    pub velocity_filter: f64,
    /// How the observer is advanced over a period.
    pub observer: ObserverDiscretization,
    /// First-order lag of the regulators, s (0: ideal).
    pub regulator_tau: f64,
    /// Dead time of the regulators, s (adds to the latency).
    pub regulator_dead_time: f64,
}

impl Default for DigitalSettings {
    fn default() -> Self {
        Self {
            ts: 0.01,
            position_step: 0.01,
            position_noise: 0.0,
            pressure_bits: 14,
            pressure_range: 1034.0,
            pressure_noise: 0.0,
            dac_bits: 12,
            dac_range: 9000.0,
            latency: 0.0,
            velocity_filter: 0.0,
            observer: ObserverDiscretization::Euler,
            regulator_tau: 0.0,
            regulator_dead_time: 0.0,
        }
    }
}

/// Sampling periods from this one up are refused as implausible for the rig, s.
pub const MAX_TS: f64 = 1.0;

/// The knobs of [`DigitalSettings`] by their names in files.
pub const KNOBS: [&str; 12] = [
    "ts",
    "position_step",
    "position_noise",
    "pressure_bits",
    "pressure_range",
    "pressure_noise",
    "dac_bits",
    "dac_range",
    "latency",
    "velocity_filter",
    "regulator_tau",
    "regulator_dead_time",
];

impl DigitalSettings {
    /// Sets the numeric knob `name` (one of [`KNOBS`]); bit counts must be whole numbers.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), String> {
        let bits = |v: f64| {
            if v.fract() == 0.0 && (0.0..=32.0).contains(&v) {
                Ok(v as u32)
            } else {
                Err(format!(
                    "`{name}` must be a whole number of bits in 0..=32, got {v}"
                ))
            }
        };
        match name {
            "ts" => self.ts = value,
            "position_step" => self.position_step = value,
            "position_noise" => self.position_noise = value,
            "pressure_bits" => self.pressure_bits = bits(value)?,
            "pressure_range" => self.pressure_range = value,
            "pressure_noise" => self.pressure_noise = value,
            "dac_bits" => self.dac_bits = bits(value)?,
            "dac_range" => self.dac_range = value,
            "latency" => self.latency = value,
            "velocity_filter" => self.velocity_filter = value,
            "regulator_tau" => self.regulator_tau = value,
            "regulator_dead_time" => self.regulator_dead_time = value,
            _ => {
                return Err(format!(
                    "`{name}` is not a knob of [digital] (knobs: {})",
                    KNOBS.join(", ")
                ));
            }
        }
        Ok(())
    }

    /// An ideal sampler: no quantization, no noise, no latency (only the sampling remains).
    pub fn ideal(ts: f64) -> Self {
        Self {
            ts,
            position_step: 0.0,
            pressure_bits: 0,
            dac_bits: 0,
            ..Self::default()
        }
    }

    /// Checks the knobs that must fit inside a run of `duration` s (`ts`, `latency`), and that
    /// `ts` is a plausible sampling period (below [`MAX_TS`] and a tenth of the run: a longer
    /// one leaves the loop almost open, and is most likely milliseconds written as seconds),
    /// and that the run's control updates are at most [`MAX_ROWS`]; returns the key and the
    /// problem.
    pub fn fits_in(&self, duration: f64) -> Result<(), (&'static str, String)> {
        if self.ts >= MAX_TS || self.ts > 0.1 * duration {
            return Err((
                "ts",
                format!(
                    "= {} s is not a plausible sampling period for this rig (it must be below {MAX_TS} s and a tenth of the {duration} s run); ts is in seconds: the rig's 10 ms is ts = 0.01",
                    self.ts
                ),
            ));
        }
        for (key, value) in [("ts", self.ts), ("latency", self.latency)] {
            if value > duration {
                return Err((
                    key,
                    format!("= {value} s is longer than the run ({duration} s)"),
                ));
            }
        }
        let updates = duration / self.ts;
        if updates > MAX_ROWS {
            return Err((
                "ts",
                format!(
                    "= {} s is {updates:.3e} control updates over the run's {duration} s; at most \
                     {MAX_ROWS:e} (a recorded row each; the rig's 22 s at 10 ms is 2200)",
                    self.ts
                ),
            ));
        }
        Ok(())
    }

    /// Checks every knob; returns the key and the problem.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let finite_nonneg = [
            ("position_step", self.position_step),
            ("position_noise", self.position_noise),
            ("pressure_noise", self.pressure_noise),
            ("latency", self.latency),
            ("velocity_filter", self.velocity_filter),
            ("regulator_tau", self.regulator_tau),
            ("regulator_dead_time", self.regulator_dead_time),
        ];
        if !(self.ts.is_finite() && self.ts > 0.0) {
            return Err((
                "ts",
                format!("must be a finite number > 0, got {}", self.ts),
            ));
        }
        for (key, v) in finite_nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return Err((key, format!("must be a finite number >= 0, got {v}")));
            }
        }
        for (key, v) in [
            ("pressure_range", self.pressure_range),
            ("dac_range", self.dac_range),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err((key, format!("must be a finite number > 0, got {v}")));
            }
        }
        for (key, v) in [
            ("pressure_bits", self.pressure_bits),
            ("dac_bits", self.dac_bits),
        ] {
            if v > 32 {
                return Err((key, format!("must be at most 32, got {v}")));
            }
        }
        Ok(())
    }
}

/// Rounds `value` to the nearest multiple of `step` (`step = 0`: unchanged), halves away from
/// zero ([`Real::round_half_away`]); one run (`f64`) or one per lane, the same operations.
#[inline(always)]
pub fn quantize<T: Real>(value: T, step: f64) -> T {
    if step > 0.0 {
        T::splat(step) * (value / T::splat(step)).round_half_away()
    } else {
        value
    }
}

/// A converter of `bits` bits over `[0, range]`: clamps and quantizes (`bits = 0`: ideal).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Converter {
    /// Least significant bit, in the unit of `range`.
    pub lsb: f64,
    /// Full scale.
    pub range: f64,
}

impl Converter {
    /// A `bits`-bit converter over `[0, range]`; lsb = range / 2^bits.
    pub fn new(bits: u32, range: f64) -> Self {
        let lsb = if bits == 0 {
            0.0
        } else {
            range / 2f64.powi(bits as i32)
        };
        Self { lsb, range }
    }

    /// The code's value for `value` (clamped to the range when quantizing, as `f64::clamp`
    /// does); one run (`f64`) or one per lane.
    #[inline(always)]
    pub fn convert<T: Real>(&self, value: T) -> T {
        if self.lsb == 0.0 {
            value
        } else {
            let (lo, hi) = (T::splat(0.0), T::splat(self.range));
            let above = T::select_gt(lo, value, lo, value);
            quantize(T::select_gt(above, hi, hi, above), self.lsb)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn converters_match_the_rig() {
        let sensor = Converter::new(14, 1034.0);
        assert!((sensor.lsb - 0.0631).abs() < 1e-4);
        // A value of the shared recordings is a sensor code.
        let v = sensor.convert(150.013);
        assert!((v - 150.013).abs() < 5e-4, "{v}");
        let dac = Converter::new(12, 9000.0);
        assert!((dac.lsb - 2.197).abs() < 1e-3);
        assert!((dac.convert(150.0) - 68.0 * dac.lsb).abs() < 1e-12);
        assert_eq!(dac.convert(-5.0), 0.0);
        assert_eq!(Converter::new(0, 1.0).convert(0.123_456), 0.123_456);
    }

    #[test]
    fn knobs_are_set_by_name() {
        let mut d = DigitalSettings::default();
        d.set("ts", 0.002).unwrap();
        d.set("dac_bits", 10.0).unwrap();
        d.set("latency", 0.003).unwrap();
        assert_eq!((d.ts, d.dac_bits, d.latency), (0.002, 10, 0.003));
        assert!(d.set("dac_bits", 10.5).is_err());
        assert!(d.set("alpha", 1.0).unwrap_err().contains("knobs: ts"));
        for k in KNOBS {
            let mut d = DigitalSettings::default();
            d.set(k, 3.0).unwrap();
        }
    }

    #[test]
    fn rounding_is_that_of_the_library_bit_for_bit() {
        let mut rng = crate::random::rng::seeded(11);
        let mut values = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -2.5,
            0.499_999_999_999_999_94,
            -0.499_999_999_999_999_94,
            4_503_599_627_370_495.5,
            -4_503_599_627_370_495.5,
            4_503_599_627_370_496.0,
            9.007_199_254_740_993e15,
            1e300,
            f64::MIN_POSITIVE,
            -5e-324,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for _ in 0..100_000 {
            use rand::RngExt;
            let scale = 10f64.powi(rng.random_range(-3..17));
            values.push(rng.random_range(-1.0..1.0) * scale);
            // Halves and their neighbours.
            let half = f64::from(rng.random_range(-10_000..10_000)) + 0.5;
            values.extend([half, half.next_up(), half.next_down()]);
        }
        for v in values {
            assert_eq!(v.round_half_away().to_bits(), v.round().to_bits(), "{v:e}");
        }
        assert!(f64::NAN.round_half_away().is_nan());
    }

    #[test]
    fn quantize_rounds_to_nearest() {
        assert!((quantize(0.01234, 0.01) - 0.01).abs() < 1e-15);
        assert!((quantize(-0.0151, 0.01) + 0.02).abs() < 1e-15);
        assert_eq!(quantize(0.3, 0.0), 0.3);
    }
}
