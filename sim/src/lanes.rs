//! Lane arithmetic: the same floating-point code on one run (`f64`) or on [`LANES`] runs at once
//! ([`F4`]).
//!
//! The plant's right-hand side and the integrator's stages are written once over [`Real`].
//! Every operation of [`F4`] is the `f64` operation applied lane by lane (IEEE add, multiply,
//! divide and square root are correctly rounded, and Rust never contracts `a * b + c` into a
//! fused multiply-add), so lane `i` of a batched run is bit-for-bit the run alone: batching
//! changes the speed, never a result. Branches become selections ([`Real::select_ge`]) that
//! pick the value the branch would have computed.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// Runs per batch.
pub const LANES: usize = 4;

/// Arithmetic shared by a single run and a batch of runs.
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// The same value in every lane.
    fn splat(v: f64) -> Self;
    /// Square root, lane by lane.
    fn sqrt(self) -> Self;
    /// [`f64::max`], lane by lane.
    fn max(self, other: Self) -> Self;
    /// `if a >= b { x } else { y }`, lane by lane.
    fn select_ge(a: Self, b: Self, x: Self, y: Self) -> Self;
    /// `if a > b { x } else { y }`, lane by lane.
    fn select_gt(a: Self, b: Self, x: Self, y: Self) -> Self;
}

impl Real for f64 {
    #[inline(always)]
    fn splat(v: f64) -> f64 {
        v
    }
    #[inline(always)]
    fn sqrt(self) -> f64 {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn max(self, other: f64) -> f64 {
        f64::max(self, other)
    }
    #[inline(always)]
    fn select_ge(a: f64, b: f64, x: f64, y: f64) -> f64 {
        if a >= b { x } else { y }
    }
    #[inline(always)]
    fn select_gt(a: f64, b: f64, x: f64, y: f64) -> f64 {
        if a > b { x } else { y }
    }
}

/// [`LANES`] values, one per run of a batch.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(align(32))]
pub struct F4(pub [f64; LANES]);

impl F4 {
    /// Lanes from a function of the lane index.
    #[inline(always)]
    pub fn from_fn(f: impl FnMut(usize) -> f64) -> Self {
        F4(std::array::from_fn(f))
    }
}

macro_rules! lane_op {
    ($trait:ident, $method:ident, $op:tt) => {
        impl $trait for F4 {
            type Output = F4;
            #[inline(always)]
            fn $method(self, r: F4) -> F4 {
                let (a, b) = (self.0, r.0);
                F4([a[0] $op b[0], a[1] $op b[1], a[2] $op b[2], a[3] $op b[3]])
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl Neg for F4 {
    type Output = F4;
    #[inline(always)]
    fn neg(self) -> F4 {
        F4(self.0.map(|v| -v))
    }
}

impl Real for F4 {
    #[inline(always)]
    fn splat(v: f64) -> F4 {
        F4([v; LANES])
    }
    #[inline(always)]
    fn sqrt(self) -> F4 {
        F4(self.0.map(f64::sqrt))
    }
    #[inline(always)]
    fn max(self, other: F4) -> F4 {
        F4::from_fn(|i| self.0[i].max(other.0[i]))
    }
    #[inline(always)]
    fn select_ge(a: F4, b: F4, x: F4, y: F4) -> F4 {
        blend(F4::from_fn(|i| mask(a.0[i] >= b.0[i])), x, y)
    }
    #[inline(always)]
    fn select_gt(a: F4, b: F4, x: F4, y: F4) -> F4 {
        blend(F4::from_fn(|i| mask(a.0[i] > b.0[i])), x, y)
    }
}

/// All ones (as an f64's bits) where `c`, zero elsewhere: a comparison result the vector units
/// produce without branches.
#[inline(always)]
fn mask(c: bool) -> f64 {
    f64::from_bits(if c { u64::MAX } else { 0 })
}

/// `x` where `m` is all ones, `y` where it is zero, bit by bit.
#[inline(always)]
fn blend(m: F4, x: F4, y: F4) -> F4 {
    F4::from_fn(|i| {
        let m = m.0[i].to_bits();
        f64::from_bits((x.0[i].to_bits() & m) | (y.0[i].to_bits() & !m))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A little of everything the kernel does, branchy in `f64`.
    fn scalar(a: f64, b: f64) -> f64 {
        let (hi, lo) = if a >= b { (a, b) } else { (b, a) };
        let r = lo / hi;
        let f = if r > 0.5 {
            (1.0 - r * r).max(0.0).sqrt()
        } else {
            1.0
        };
        -(hi * f) + 0.1 * a
    }

    fn generic<T: Real>(a: T, b: T) -> T {
        let hi = T::select_ge(a, b, a, b);
        let lo = T::select_ge(a, b, b, a);
        let r = lo / hi;
        let f = (T::splat(1.0) - r * r).max(T::splat(0.0)).sqrt();
        let f = T::select_gt(r, T::splat(0.5), f, T::splat(1.0));
        -(hi * f) + T::splat(0.1) * a
    }

    #[test]
    fn lanes_are_bit_identical_to_scalar_code() {
        let a = [1.0, 2.5, 3.0, 1e-300];
        let b = [2.0, 2.5, 0.1, 7.0];
        let lanes = generic(F4(a), F4(b));
        for i in 0..LANES {
            assert_eq!(lanes.0[i].to_bits(), scalar(a[i], b[i]).to_bits());
            assert_eq!(generic(a[i], b[i]).to_bits(), scalar(a[i], b[i]).to_bits());
        }
    }
}
