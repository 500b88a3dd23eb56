//! Plant parameters (MODEL.md §1): the file-facing [`PlantParams`] and the resolved [`Plant`].
//!
//! Derived quantities:
//! - `k_V = (2/3) n_L L0² (D/2 + d/3)` and `κ1 = κ2 = k_V √(6 / (n_L L0))` (Taylor form of (6));
//! - sonic conductance (18): `C = 0.029 D_c² / √(L_c / D_c^1.25 + 510)` dm³/(s bar) with D_c,
//!   L_c in mm, times 1e-8 for m³/(s Pa);
//! - `x0 = x_M / 2` unless given.

use serde::{Deserialize, Serialize};

use crate::error::ParamError;
use crate::flow::FlowLaw;

/// The §1 parameters as they appear in files (`[plant]`, `[model]`, `fit.toml`).
///
/// Units are SI except the supply-line sizes, which (18) takes in mm. Optional fields are
/// derived when absent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantParams {
    /// Block mass M, kg.
    pub mass: f64,
    /// Viscous damping c, N s/m.
    pub damping: f64,
    /// Length of one pouch L0, m.
    pub pouch_length: f64,
    /// Pouch geometry d (Fig. 1b), m.
    pub pouch_d: f64,
    /// Pouch geometry D (Fig. 1b), m.
    #[serde(rename = "pouch_D")]
    pub pouch_big_d: f64,
    /// Pouches in series per motor n_L.
    pub pouches: u32,
    /// Full travel x_M, m.
    pub stroke: f64,
    /// Mid position x0, m; `x_M / 2` when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub x0: Option<f64>,
    /// Dead volume V0 of each motor, m³.
    pub dead_volume: f64,
    /// Inflation correction factor ν.
    pub nu: f64,
    /// Sonic conductance of supply line 1, m³/(s Pa); from (18) when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub conductance1: Option<f64>,
    /// Sonic conductance of supply line 2, m³/(s Pa); from (18) when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub conductance2: Option<f64>,
    /// Sonic conductance of line 1 for outflow (pouch emptying), m³/(s Pa); `conductance1`
    /// when absent (direction-independent lines, MODEL.md §2.1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub conductance1_out: Option<f64>,
    /// Sonic conductance of line 2 for outflow, m³/(s Pa); `conductance2` when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub conductance2_out: Option<f64>,
    /// Supply-line inner diameter D_c, mm (for (18)).
    pub line_diameter: f64,
    /// Length of supply line 1, mm (for (18)).
    pub line_length1: f64,
    /// Length of supply line 2, mm (for (18)).
    pub line_length2: f64,
    /// Critical pressure ratio b (ISO 6358).
    pub critical_ratio: f64,
    /// Laminar ratio b_lam (MODEL.md §2.1): above this pressure ratio the flow is linear in
    /// the pressure difference; `b < b_lam ≤ 1`, 1 for the article's pure (17).
    pub laminar_ratio: f64,
    /// ANR reference density ρ0, kg/m³ (ISO 8778); mass flow = ρ0 Q.
    pub rho_anr: f64,
    /// Gas temperature T0, K.
    pub temperature: f64,
    /// Atmospheric pressure, Pa.
    pub p_atm: f64,
    /// Ratio of specific heats γ.
    pub gamma: f64,
    /// Specific gas constant R_s, J/(kg K).
    pub gas_constant: f64,
    /// κ1, m^2.5; derived when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kappa1: Option<f64>,
    /// κ2, m^2.5; derived when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kappa2: Option<f64>,
}

impl Default for PlantParams {
    fn default() -> Self {
        Self {
            mass: 0.060,
            damping: 100.0,
            pouch_length: 0.0135,
            pouch_d: 0.014,
            pouch_big_d: 0.009,
            pouches: 4,
            stroke: 0.011,
            x0: None,
            dead_volume: 3e-10,
            nu: 3.5,
            conductance1: None,
            conductance2: None,
            conductance1_out: None,
            conductance2_out: None,
            line_diameter: 2.0,
            line_length1: 100.0,
            line_length2: 150.0,
            critical_ratio: 0.528,
            laminar_ratio: 0.999,
            rho_anr: 1.185,
            temperature: 298.0,
            p_atm: 101_325.0,
            gamma: 1.4,
            gas_constant: 287.0,
            kappa1: None,
            kappa2: None,
        }
    }
}

/// Sonic conductance of a supply line by (18), in m³/(s Pa); `diameter_mm`, `length_mm` in mm.
pub fn line_conductance(diameter_mm: f64, length_mm: f64) -> f64 {
    let dm3_per_s_bar =
        0.029 * diameter_mm * diameter_mm / (length_mm / diameter_mm.powf(1.25) + 510.0).sqrt();
    dm3_per_s_bar * 1e-8
}

/// The volume coefficient κ = k_V √(6/(n_L L0)) of MODEL.md §1, in m^2.5.
pub fn volume_coefficient(pouches: u32, length: f64, d: f64, big_d: f64) -> f64 {
    let n = f64::from(pouches);
    let k_v = (2.0 / 3.0) * n * length * length * (big_d / 2.0 + d / 3.0);
    k_v * (6.0 / (n * length)).sqrt()
}

impl PlantParams {
    /// The names of the parameters in files, for messages and for samplers.
    pub const NAMES: [&'static str; 26] = [
        "mass",
        "damping",
        "pouch_length",
        "pouch_d",
        "pouch_D",
        "pouches",
        "stroke",
        "x0",
        "dead_volume",
        "nu",
        "conductance1",
        "conductance2",
        "conductance1_out",
        "conductance2_out",
        "line_diameter",
        "line_length1",
        "line_length2",
        "critical_ratio",
        "laminar_ratio",
        "rho_anr",
        "temperature",
        "p_atm",
        "gamma",
        "gas_constant",
        "kappa1",
        "kappa2",
    ];

    /// The value of the parameter named `name`: as written, or as derived when absent
    /// (κ, conductances, x0); `None` for an unknown name or parameters that do not resolve.
    pub fn value(&self, name: &str) -> Option<f64> {
        let plant = self.resolve().ok()?;
        Some(match name {
            "mass" => self.mass,
            "damping" => self.damping,
            "pouch_length" => self.pouch_length,
            "pouch_d" => self.pouch_d,
            "pouch_D" => self.pouch_big_d,
            "pouches" => f64::from(self.pouches),
            "stroke" => self.stroke,
            "x0" => plant.x0,
            "dead_volume" => self.dead_volume,
            "nu" => self.nu,
            "conductance1" => plant.conductance1,
            "conductance2" => plant.conductance2,
            "conductance1_out" => plant.conductance1_out,
            "conductance2_out" => plant.conductance2_out,
            "line_diameter" => self.line_diameter,
            "line_length1" => self.line_length1,
            "line_length2" => self.line_length2,
            "critical_ratio" => self.critical_ratio,
            "laminar_ratio" => self.laminar_ratio,
            "rho_anr" => self.rho_anr,
            "temperature" => self.temperature,
            "p_atm" => self.p_atm,
            "gamma" => self.gamma,
            "gas_constant" => self.gas_constant,
            "kappa1" => plant.kappa1,
            "kappa2" => plant.kappa2,
            _ => return None,
        })
    }

    /// Sets the parameter named `name` (its name in files) to `value`.
    ///
    /// `pouches` is a count and takes only whole positive values.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), ParamError> {
        match name {
            "mass" => self.mass = value,
            "damping" => self.damping = value,
            "pouch_length" => self.pouch_length = value,
            "pouch_d" => self.pouch_d = value,
            "pouch_D" => self.pouch_big_d = value,
            "pouches" => {
                if !(value >= 1.0 && value.fract() == 0.0 && value <= f64::from(u32::MAX)) {
                    return Err(ParamError::OutOfRange {
                        key: "pouches",
                        value,
                        expected: "a whole number ≥ 1".into(),
                    });
                }
                self.pouches = value as u32;
            }
            "stroke" => self.stroke = value,
            "x0" => self.x0 = Some(value),
            "dead_volume" => self.dead_volume = value,
            "nu" => self.nu = value,
            "conductance1" => self.conductance1 = Some(value),
            "conductance2" => self.conductance2 = Some(value),
            "conductance1_out" => self.conductance1_out = Some(value),
            "conductance2_out" => self.conductance2_out = Some(value),
            "line_diameter" => self.line_diameter = value,
            "line_length1" => self.line_length1 = value,
            "line_length2" => self.line_length2 = value,
            "critical_ratio" => self.critical_ratio = value,
            "laminar_ratio" => self.laminar_ratio = value,
            "rho_anr" => self.rho_anr = value,
            "temperature" => self.temperature = value,
            "p_atm" => self.p_atm = value,
            "gamma" => self.gamma = value,
            "gas_constant" => self.gas_constant = value,
            "kappa1" => self.kappa1 = Some(value),
            "kappa2" => self.kappa2 = Some(value),
            _ => {
                return Err(ParamError::OutOfRange {
                    key: "name",
                    value,
                    expected: format!("one of {}", Self::NAMES.join(", ")),
                });
            }
        }
        Ok(())
    }

    /// Checks every value and derives κ, C and x0: the parameters the physics uses.
    pub fn resolve(&self) -> Result<Plant, ParamError> {
        self.check_given()?;
        self.derive()
    }

    /// Checks the values given directly: positive quantities, the flow law's ratios
    /// `0 < b < laminar_ratio ≤ 1` and `γ > 1`.
    fn check_given(&self) -> Result<(), ParamError> {
        positive("mass", self.mass)?;
        positive("damping", self.damping)?;
        positive("pouch_length", self.pouch_length)?;
        positive("pouch_d", self.pouch_d)?;
        positive("pouch_D", self.pouch_big_d)?;
        positive("pouches", f64::from(self.pouches))?;
        positive("stroke", self.stroke)?;
        positive("dead_volume", self.dead_volume)?;
        positive("nu", self.nu)?;
        positive("line_diameter", self.line_diameter)?;
        positive("line_length1", self.line_length1)?;
        positive("line_length2", self.line_length2)?;
        positive("rho_anr", self.rho_anr)?;
        positive("temperature", self.temperature)?;
        positive("p_atm", self.p_atm)?;
        positive("gas_constant", self.gas_constant)?;
        if !(self.critical_ratio > 0.0 && self.critical_ratio < 1.0) {
            return Err(ParamError::OutOfRange {
                key: "critical_ratio",
                value: self.critical_ratio,
                expected: "0 < b < 1".into(),
            });
        }
        if !(self.laminar_ratio > self.critical_ratio && self.laminar_ratio <= 1.0) {
            return Err(ParamError::OutOfRange {
                key: "laminar_ratio",
                value: self.laminar_ratio,
                expected: format!(
                    "critical_ratio = {} < laminar_ratio ≤ 1 (1: no laminar branch)",
                    self.critical_ratio
                ),
            });
        }
        if !(self.gamma > 1.0 && self.gamma.is_finite()) {
            return Err(ParamError::OutOfRange {
                key: "gamma",
                value: self.gamma,
                expected: "γ > 1".into(),
            });
        }
        Ok(())
    }

    /// Derives x0 (checked inside the stroke), κ1, κ2 (MODEL.md §1, from the pouch geometry
    /// unless given) and the line conductances (unless given), each checked positive.
    fn derive(&self) -> Result<Plant, ParamError> {
        let x0 = self.x0.unwrap_or(self.stroke / 2.0);
        if !(x0 > 0.0 && x0 < self.stroke) {
            return Err(ParamError::OutOfRange {
                key: "x0",
                value: x0,
                expected: format!("0 < x0 < stroke = {}", self.stroke),
            });
        }
        let kappa = volume_coefficient(
            self.pouches,
            self.pouch_length,
            self.pouch_d,
            self.pouch_big_d,
        );
        let kappa1 = positive("kappa1", self.kappa1.unwrap_or(kappa))?;
        let kappa2 = positive("kappa2", self.kappa2.unwrap_or(kappa))?;
        let conductance1 = positive(
            "conductance1",
            self.conductance1
                .unwrap_or_else(|| line_conductance(self.line_diameter, self.line_length1)),
        )?;
        let conductance2 = positive(
            "conductance2",
            self.conductance2
                .unwrap_or_else(|| line_conductance(self.line_diameter, self.line_length2)),
        )?;
        let conductance1_out = positive(
            "conductance1_out",
            self.conductance1_out.unwrap_or(conductance1),
        )?;
        let conductance2_out = positive(
            "conductance2_out",
            self.conductance2_out.unwrap_or(conductance2),
        )?;
        Ok(Plant {
            mass: self.mass,
            damping: self.damping,
            nu: self.nu,
            kappa1,
            kappa2,
            dead_volume: self.dead_volume,
            stroke: self.stroke,
            x0,
            conductance1,
            conductance2,
            conductance1_out,
            conductance2_out,
            critical_ratio: self.critical_ratio,
            laminar_ratio: self.laminar_ratio,
            rho_anr: self.rho_anr,
            temperature: self.temperature,
            p_atm: self.p_atm,
            gamma: self.gamma,
            gas_constant: self.gas_constant,
        })
    }
}

/// `value` if it is finite and positive, else the error naming `key`.
fn positive(key: &'static str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ParamError::NotPositive { key, value })
    }
}

/// Resolved plant parameters in SI, everything derived: what [`crate::plant`] computes with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant {
    /// M, kg.
    pub mass: f64,
    /// c, N s/m.
    pub damping: f64,
    /// ν.
    pub nu: f64,
    /// κ1, m^2.5.
    pub kappa1: f64,
    /// κ2, m^2.5.
    pub kappa2: f64,
    /// V0, m³.
    pub dead_volume: f64,
    /// x_M, m.
    pub stroke: f64,
    /// x0, m.
    pub x0: f64,
    /// C1, m³/(s Pa).
    pub conductance1: f64,
    /// C2, m³/(s Pa).
    pub conductance2: f64,
    /// C1 for outflow, m³/(s Pa) (= C1 unless the study says otherwise).
    pub conductance1_out: f64,
    /// C2 for outflow, m³/(s Pa).
    pub conductance2_out: f64,
    /// b.
    pub critical_ratio: f64,
    /// b_lam (1: no laminar branch).
    pub laminar_ratio: f64,
    /// ρ0, kg/m³.
    pub rho_anr: f64,
    /// T0, K.
    pub temperature: f64,
    /// P_atm, Pa.
    pub p_atm: f64,
    /// γ.
    pub gamma: f64,
    /// R_s, J/(kg K).
    pub gas_constant: f64,
}

impl Plant {
    /// The flow law of the supply lines (MODEL.md §2.1): `b` and `b_lam`.
    pub fn flow_law(&self) -> FlowLaw {
        FlowLaw::new(self.critical_ratio, self.laminar_ratio)
    }
}

impl Default for Plant {
    fn default() -> Self {
        PlantParams::default()
            .resolve()
            .expect("defaults are valid")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f64, b: f64) -> f64 {
        ((a - b) / b).abs()
    }

    #[test]
    fn derived_defaults_match_model_md_section_1() {
        let p = Plant::default();
        assert!(rel(p.kappa1, 4.696e-5) < 1e-3, "κ1 = {}", p.kappa1);
        assert_eq!(p.kappa1, p.kappa2);
        assert!(
            rel(p.conductance1, 4.937e-11) < 1e-3,
            "C1 = {}",
            p.conductance1
        );
        assert!(
            rel(p.conductance2, 4.846e-11) < 1e-3,
            "C2 = {}",
            p.conductance2
        );
        assert_eq!(p.x0, 0.0055);
    }

    #[test]
    fn overrides_win_over_derivations() {
        let params = PlantParams {
            conductance1: Some(6.0e-11),
            kappa2: Some(5.0e-5),
            x0: Some(0.004),
            ..Default::default()
        };
        let p = params.resolve().unwrap();
        assert_eq!(p.conductance1, 6.0e-11);
        assert_eq!(p.kappa2, 5.0e-5);
        assert_eq!(p.x0, 0.004);
    }

    #[test]
    fn bad_values_are_named() {
        let err = PlantParams {
            nu: -1.0,
            ..Default::default()
        }
        .resolve()
        .unwrap_err();
        assert!(err.to_string().contains("`nu`"), "{err}");
        let err = PlantParams {
            x0: Some(0.02),
            ..Default::default()
        }
        .resolve()
        .unwrap_err();
        assert!(err.to_string().contains("`x0`"), "{err}");
    }

    #[test]
    fn laminar_ratio_lies_above_the_critical_ratio_and_at_most_one() {
        for ok in [0.999, 1.0, 0.6] {
            let p = PlantParams {
                laminar_ratio: ok,
                ..Default::default()
            };
            assert_eq!(p.resolve().unwrap().laminar_ratio, ok);
        }
        for bad in [0.528, 0.3, 1.0 + 1e-12, f64::NAN] {
            let err = PlantParams {
                laminar_ratio: bad,
                ..Default::default()
            }
            .resolve()
            .unwrap_err();
            assert!(err.to_string().contains("`laminar_ratio`"), "{err}");
        }
        let p: PlantParams = toml::from_str("laminar_ratio = 1.0").unwrap();
        assert_eq!(p.value("laminar_ratio"), Some(1.0));
        assert_eq!(PlantParams::default().value("laminar_ratio"), Some(0.999));
    }

    #[test]
    fn every_name_can_be_set_and_read_back_from_the_resolved_plant() {
        let mut p = PlantParams::default();
        p.set("damping", 80.0).unwrap();
        p.set("conductance2", 4.0e-11).unwrap();
        p.set("kappa1", 5.0e-5).unwrap();
        let r = p.resolve().unwrap();
        assert_eq!(
            (r.damping, r.conductance2, r.kappa1),
            (80.0, 4.0e-11, 5.0e-5)
        );
        for name in PlantParams::NAMES {
            let value = if name == "pouches" { 4.0 } else { 0.5 };
            assert!(PlantParams::default().set(name, value).is_ok(), "{name}");
        }
        assert!(p.set("pouches", 2.5).is_err());
        assert_eq!(p.value("damping"), Some(80.0));
        assert!((PlantParams::default().value("conductance1").unwrap() - 4.937e-11).abs() < 1e-14);
        assert_eq!(p.value("viscosity"), None);
        assert!(p.set("viscosity", 1.0).is_err());
    }

    #[test]
    fn unknown_keys_are_rejected() {
        let err = toml::from_str::<PlantParams>("dampin = 3.0").unwrap_err();
        assert!(err.to_string().contains("dampin"), "{err}");
        let ok: PlantParams = toml::from_str("damping = 80.0\npouch_D = 0.01").unwrap();
        assert_eq!(ok.damping, 80.0);
        assert_eq!(ok.pouch_big_d, 0.01);
    }
}
