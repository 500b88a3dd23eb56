//! Unit conversions at the edges: mm ↔ m and mbar gauge ↔ Pa absolute.
//!
//! Inside the engine every quantity is SI with absolute pressures; files and reports use
//! millimetres and millibar gauge (MODEL.md, preamble). Convert once, here: for one value
//! (`f64`) or one per lane of a batch ([`Real`]), the same operation.

use crate::numeric::lanes::Real;

/// Pascal per millibar.
pub const PA_PER_MBAR: f64 = 100.0;
/// Metres per millimetre.
pub const M_PER_MM: f64 = 1e-3;

/// Gauge pressure in mbar to absolute pressure in Pa.
#[inline(always)]
pub fn mbar_gauge_to_pa<T: Real>(mbar: T, p_atm: T) -> T {
    p_atm + mbar * T::splat(PA_PER_MBAR)
}

/// Absolute pressure in Pa to gauge pressure in mbar.
#[inline(always)]
pub fn pa_to_mbar_gauge<T: Real>(pa: T, p_atm: T) -> T {
    (pa - p_atm) / T::splat(PA_PER_MBAR)
}

/// Millimetres to metres.
#[inline]
pub fn mm_to_m(mm: f64) -> f64 {
    mm * M_PER_MM
}

/// Metres to millimetres.
#[inline(always)]
pub fn m_to_mm<T: Real>(m: T) -> T {
    m / T::splat(M_PER_MM)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips() {
        let p_atm = 101_325.0;
        assert_eq!(mbar_gauge_to_pa(150.0, p_atm), 116_325.0);
        assert!((pa_to_mbar_gauge(mbar_gauge_to_pa(37.5, p_atm), p_atm) - 37.5).abs() < 1e-12);
        assert!((m_to_mm(mm_to_m(1.234)) - 1.234).abs() < 1e-15);
    }
}
