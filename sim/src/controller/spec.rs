//! Controller descriptions as written in study files (`[[controller]]`) and the enum that
//! dispatches to the built controller without dynamic calls on the hot path.

use serde::{Deserialize, Serialize};

use super::{Controller, ControllerState, Measurement, Nested, Pid, Simplified, observer_step};
use crate::controller::observer::{Observer, ObserverDiscretization};
use crate::model::flow::InverseOfRatio;
use crate::model::params::Plant;
use crate::model::units::PA_PER_MBAR;
use crate::numeric::lanes::{Lanes, Real};
use crate::run::closed_loop::Actuation;
use crate::run::reference::RefPoint;

/// The three laws of MODEL.md §4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// Nested sliding surface with pressure dynamics, (25).
    Nested,
    /// Simplified sliding surface, (33).
    Simplified,
    /// PID baseline.
    Pid,
}

impl ControllerKind {
    /// The id used in files and on the command line.
    pub fn id(self) -> &'static str {
        match self {
            ControllerKind::Nested => "nested",
            ControllerKind::Simplified => "simplified",
            ControllerKind::Pid => "pid",
        }
    }
}

impl std::fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.id())
    }
}

/// Gains of `nested` (defaults: article Table 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NestedGains {
    /// K1, s⁻¹.
    pub k1: f64,
    /// K2, s⁻¹.
    pub k2: f64,
    /// Observer gain α, s⁻¹.
    pub alpha: f64,
}

impl Default for NestedGains {
    fn default() -> Self {
        Self {
            k1: 320.0,
            k2: 360.0,
            alpha: 10.0,
        }
    }
}

/// Gains of `simplified` (defaults: article Table 2, β = 300 mbar).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimplifiedGains {
    /// K1, s⁻¹.
    pub k1: f64,
    /// Observer gain α, s⁻¹.
    pub alpha: f64,
    /// β: gauge pressure sum P1 + P2, mbar.
    pub beta: f64,
}

impl Default for SimplifiedGains {
    fn default() -> Self {
        Self {
            k1: 180.0,
            alpha: 10.0,
            beta: 300.0,
        }
    }
}

/// Gains of `pid` (defaults: article Table 2, mid pressure 150 mbar).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PidGains {
    /// Kp, bar/mm.
    pub kp: f64,
    /// Ki, bar/(mm s).
    pub ki: f64,
    /// Kd, bar s/mm.
    pub kd: f64,
    /// Mid pressure P_mid, mbar gauge.
    pub p_mid: f64,
}

impl Default for PidGains {
    fn default() -> Self {
        Self {
            kp: 0.1,
            ki: 0.05,
            kd: 0.01,
            p_mid: 150.0,
        }
    }
}

/// One controller as a study describes it: a law and its gains.
///
/// Written as a table with `kind` and that law's gains (those absent take their defaults),
/// read by [`crate::config::tagged_table`] so that errors name their keys.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ControllerSpec {
    /// `kind = "nested"`.
    Nested(NestedGains),
    /// `kind = "simplified"`.
    Simplified(SimplifiedGains),
    /// `kind = "pid"`.
    Pid(PidGains),
}

impl<'de> Deserialize<'de> for ControllerSpec {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        crate::config::tagged_table::deserialize_tagged(
            deserializer,
            "kind",
            "a controller table: `kind` and its gains",
            |kind, gains| {
                let mut spec = ControllerSpec::with_defaults(kind);
                for (key, value) in gains {
                    spec.set_gain(&key, value).map_err(|e| {
                        crate::config::tagged_table::TableError::Other(e.to_string())
                    })?;
                }
                Ok(spec)
            },
        )
    }
}

impl ControllerSpec {
    /// The law `kind` with its default gains (article Table 2).
    pub fn with_defaults(kind: ControllerKind) -> Self {
        match kind {
            ControllerKind::Nested => ControllerSpec::Nested(NestedGains::default()),
            ControllerKind::Simplified => ControllerSpec::Simplified(SimplifiedGains::default()),
            ControllerKind::Pid => ControllerSpec::Pid(PidGains::default()),
        }
    }

    /// The law.
    pub fn kind(&self) -> ControllerKind {
        match self {
            ControllerSpec::Nested(_) => ControllerKind::Nested,
            ControllerSpec::Simplified(_) => ControllerKind::Simplified,
            ControllerSpec::Pid(_) => ControllerKind::Pid,
        }
    }

    /// The gains by their names in files, in file order.
    pub fn gains(&self) -> Vec<(&'static str, f64)> {
        match *self {
            ControllerSpec::Nested(g) => vec![("k1", g.k1), ("k2", g.k2), ("alpha", g.alpha)],
            ControllerSpec::Simplified(g) => {
                vec![("k1", g.k1), ("alpha", g.alpha), ("beta", g.beta)]
            }
            ControllerSpec::Pid(g) => {
                vec![("kp", g.kp), ("ki", g.ki), ("kd", g.kd), ("p_mid", g.p_mid)]
            }
        }
    }

    /// Sets the gain `name` (as in files); errors name the gains this law has.
    pub fn set_gain(&mut self, name: &str, value: f64) -> Result<(), String> {
        let slot = match (self, name) {
            (ControllerSpec::Nested(g), "k1") => &mut g.k1,
            (ControllerSpec::Nested(g), "k2") => &mut g.k2,
            (ControllerSpec::Nested(g), "alpha") => &mut g.alpha,
            (ControllerSpec::Simplified(g), "k1") => &mut g.k1,
            (ControllerSpec::Simplified(g), "alpha") => &mut g.alpha,
            (ControllerSpec::Simplified(g), "beta") => &mut g.beta,
            (ControllerSpec::Pid(g), "kp") => &mut g.kp,
            (ControllerSpec::Pid(g), "ki") => &mut g.ki,
            (ControllerSpec::Pid(g), "kd") => &mut g.kd,
            (ControllerSpec::Pid(g), "p_mid") => &mut g.p_mid,
            (spec, _) => {
                let names: Vec<&str> = spec.gains().iter().map(|(n, _)| *n).collect();
                return Err(format!(
                    "`{name}` is not a gain of `{}` (its gains: {})",
                    spec.kind(),
                    names.join(", ")
                ));
            }
        };
        *slot = value;
        Ok(())
    }

    /// Whether this law has a gain called `name`.
    pub fn has_gain(&self, name: &str) -> bool {
        self.gains().iter().any(|(n, _)| *n == name)
    }

    /// Checks the gains: the sliding-mode gains and α must be positive, PID gains finite and
    /// non-negative. Returns the offending key and why.
    pub fn validate(&self) -> Result<(), (String, String)> {
        for (key, value) in self.gains() {
            let need_positive = matches!(key, "k1" | "k2" | "alpha" | "beta");
            let bad = !value.is_finite() || value < 0.0 || (need_positive && value == 0.0);
            if bad {
                let want = if need_positive { "> 0" } else { ">= 0" };
                return Err((
                    key.to_string(),
                    format!("must be a finite number {want}, got {value}"),
                ));
            }
        }
        Ok(())
    }

    /// The controller, believing `model`.
    pub fn build(&self, model: &Plant) -> AnyController {
        match *self {
            ControllerSpec::Nested(g) => {
                AnyController::Nested(Nested::new(g.k1, g.k2, g.alpha, model))
            }
            ControllerSpec::Simplified(g) => AnyController::Simplified(Simplified::new(
                g.k1,
                g.beta * PA_PER_MBAR,
                g.alpha,
                model,
            )),
            ControllerSpec::Pid(g) => AnyController::Pid(Pid {
                kp: g.kp,
                ki: g.ki,
                kd: g.kd,
                p_mid: model.p_atm + g.p_mid * PA_PER_MBAR,
            }),
        }
    }
}

/// A built controller of any kind (static dispatch).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AnyController {
    /// (25).
    Nested(Nested),
    /// (33).
    Simplified(Simplified),
    /// PID.
    Pid(Pid),
}

macro_rules! dispatch {
    ($self:ident, $c:ident => $e:expr) => {
        match $self {
            AnyController::Nested($c) => $e,
            AnyController::Simplified($c) => $e,
            AnyController::Pid($c) => $e,
        }
    };
}

impl AnyController {
    /// Continuous time's evaluation at one stage from the state `(x, ẋ, P1, P2)`, the
    /// controller's states `(F̂, ∫e)` and the reference `r`: the set points after the clamp of
    /// `act` ([`Actuation::clamp_ideal`]), its flag (1 where a set point is at a limit, else 0),
    /// and the states' rates. One run (`T = f64`) or one per lane, the same operations (and no
    /// closures: a lane's operations must stay inline in vector code).
    #[inline(always)]
    pub(crate) fn stage<T: InverseOfRatio>(
        &self,
        m: &Measurement<T>,
        r: &RefPoint,
        z: [T; 2],
        act: &Actuation,
    ) -> ([T; 2], T, [T; 2]) {
        let zero = T::splat(0.0);
        match self {
            AnyController::Nested(c) => {
                let (raw, rate) = c.stage(m, r, z[0]);
                let (sp, flag) = act.clamp_ideal(raw);
                (sp, flag, [rate, zero])
            }
            AnyController::Simplified(c) => {
                let (raw, rate) = c.stage(m, r, z[0]);
                let (sp, flag) = act.clamp_ideal(raw);
                (sp, flag, [rate, zero])
            }
            AnyController::Pid(c) => {
                let (sp, flag, rate) = c.stage(m, r, z[1], act);
                (sp, flag, [zero, rate])
            }
        }
    }
}

impl AnyController {
    /// The digital update's raw set points (before the clamps and the DAC) at measurement `m`,
    /// reference `r` and states `z = (F̂, ∫e)`: [`Controller::set_points`], for one run or one
    /// per lane, the same operations.
    #[inline(always)]
    pub(crate) fn raw_set_points<T: InverseOfRatio>(
        &self,
        m: &Measurement<T>,
        r: &RefPoint,
        z: [T; 2],
    ) -> [T; 2] {
        match self {
            AnyController::Nested(c) => c.raw_set_points(m, r, z[0]),
            AnyController::Simplified(c) => c.raw_set_points(m, r, z[0]),
            AnyController::Pid(c) => c.raw_set_points(m, r, z[1]),
        }
    }

    /// The observer and the model it believes, for the laws that have one.
    fn observer(&self) -> Option<(&Observer, &Plant)> {
        match self {
            AnyController::Nested(c) => Some(c.observer()),
            AnyController::Simplified(c) => Some(c.observer()),
            AnyController::Pid(_) => None,
        }
    }

    /// [`Controller::disturbance_estimate`] for one run or one per lane.
    #[inline(always)]
    pub(crate) fn estimate<T: Real>(&self, m: &Measurement<T>, z: [T; 2]) -> Option<T> {
        self.observer()
            .map(|(observer, model)| observer.estimate(model, z[0], m.xdot))
    }

    /// [`Controller::advance`] for one run or one per lane: the states `z` one sampling period
    /// `dt` later; `flag` is 1 where a clamp acted, else 0.
    #[inline(always)]
    pub(crate) fn step<T: Lanes<W>, const W: usize>(
        &self,
        m: &Measurement<T>,
        r: &RefPoint,
        z: [T; 2],
        flag: T,
        dt: f64,
        scheme: ObserverDiscretization,
    ) -> [T; 2] {
        /// An observer-based law's states: `F̂` advanced, no integral.
        #[inline(always)]
        fn observed<T: Lanes<W>, const W: usize>(
            (observer, model): (&Observer, &Plant),
            m: &Measurement<T>,
            f_hat: T,
            dt: f64,
            scheme: ObserverDiscretization,
        ) -> [T; 2] {
            [
                observer_step(observer, model, m, f_hat, dt, scheme),
                T::splat(0.0),
            ]
        }
        match self {
            AnyController::Nested(c) => observed(c.observer(), m, z[0], dt, scheme),
            AnyController::Simplified(c) => observed(c.observer(), m, z[0], dt, scheme),
            AnyController::Pid(c) => c.step(m, r, z, flag, dt),
        }
    }
}

impl Controller for AnyController {
    fn kind(&self) -> ControllerKind {
        dispatch!(self, c => c.kind())
    }

    #[inline]
    fn set_points(&self, m: &Measurement, r: &RefPoint, s: &ControllerState) -> [f64; 2] {
        dispatch!(self, c => c.set_points(m, r, s))
    }

    #[inline]
    fn state_rate(
        &self,
        m: &Measurement,
        r: &RefPoint,
        s: &ControllerState,
        clamped: bool,
    ) -> ControllerState {
        dispatch!(self, c => c.state_rate(m, r, s, clamped))
    }

    #[inline]
    fn advance(
        &self,
        m: &Measurement,
        r: &RefPoint,
        s: &ControllerState,
        clamped: bool,
        dt: f64,
        scheme: ObserverDiscretization,
    ) -> ControllerState {
        dispatch!(self, c => c.advance(m, r, s, clamped, dt, scheme))
    }

    fn disturbance_estimate(&self, m: &Measurement, s: &ControllerState) -> Option<f64> {
        dispatch!(self, c => c.disturbance_estimate(m, s))
    }

    fn cancels_damping(&self) -> bool {
        dispatch!(self, c => c.cancels_damping())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_with_defaults_and_reject_unknown_keys() {
        let s: ControllerSpec = toml::from_str("kind = \"nested\"\nk1 = 100.0").unwrap();
        assert_eq!(
            s,
            ControllerSpec::Nested(NestedGains {
                k1: 100.0,
                ..Default::default()
            })
        );
        let err = toml::from_str::<ControllerSpec>("kind = \"nested\"\nkp = 1.0").unwrap_err();
        assert!(err.to_string().contains("kp"), "{err}");
        let err = toml::from_str::<ControllerSpec>("kind = \"lqr\"").unwrap_err();
        assert!(err.to_string().contains("lqr"), "{err}");
    }

    #[test]
    fn gains_are_set_by_name() {
        let mut s = ControllerSpec::Pid(PidGains::default());
        s.set_gain("kd", 0.02).unwrap();
        assert_eq!(s.gains()[2], ("kd", 0.02));
        let err = s.set_gain("alpha", 1.0).unwrap_err();
        assert!(err.contains("kp, ki, kd, p_mid"), "{err}");
        for spec in [
            ControllerSpec::Nested(NestedGains::default()),
            ControllerSpec::Simplified(SimplifiedGains::default()),
            ControllerSpec::Pid(PidGains::default()),
        ] {
            for (name, _) in spec.gains() {
                let mut c = spec;
                c.set_gain(name, 7.5).unwrap();
                assert!(c.gains().contains(&(name, 7.5)), "{name}");
                assert!(c.has_gain(name));
            }
        }
    }

    #[test]
    fn validation_names_the_gain() {
        let s = ControllerSpec::Nested(NestedGains {
            alpha: 0.0,
            ..Default::default()
        });
        assert_eq!(s.validate().unwrap_err().0, "alpha");
        let s = ControllerSpec::Pid(PidGains {
            ki: 0.0,
            ..Default::default()
        });
        assert!(s.validate().is_ok());
    }
}
