//! Lane arithmetic: the same floating-point code on one run (`f64`) or on [`LANES`] runs at once
//! (`F4`, crate-internal), and the lane type the drivers are written over ([`Lanes`]).
//!
//! The plant's right-hand side, the integrator's stages, the controllers' continuous-time stage
//! and the drivers of every time mode ([`crate::numeric::stepper::Lockstep`], the continuous, digital and
//! open-loop runs) are written once over [`Real`] / [`Lanes`]: one run is width 1 (`f64`), a
//! batch width 4 (`F4`). Every operation of `F4` is the `f64` operation applied lane by lane
//! (IEEE add, multiply, divide and square root are correctly rounded, and Rust never contracts
//! `a * b + c` into a fused multiply-add), so lane `i` of a batched run is bit-for-bit the run
//! alone: batching changes the speed, never a result. Branches become selections
//! ([`Real::select_ge`]) that pick the value the branch would have computed; [`Real::max`] is
//! `if a > b { a } else { b }` in both, the vector instruction's rule.
//!
//! On x86-64 `F4` is one 256-bit AVX register and its operations are single instructions
//! (LLVM left the portable four-element arrays as scalar and two-wide code, measured). They
//! need AVX2 at run time: `F4` values exist only behind [`available`], which every constructor
//! of lanes checks ([`Lanes::supported`]) before it makes any. They are single instructions only
//! where they are inlined into code compiled for AVX2: the drivers run their hot loops inside
//! [`Lanes::vectorized`], and everything those call is `#[inline(always)]`; anywhere else each
//! would be a function call. Elsewhere than x86-64 `F4` is the portable array.
//!
//! A run alone (`f64`) is compiled three times on x86-64, and [`Lanes::vectorized`] takes the
//! widest build the CPU has (AVX-512F+VL, else AVX2, else the SSE2 baseline): the same IEEE
//! operations element by element in each, with more registers and three-operand forms, so the
//! same bits; a test holds every build this CPU has to the baseline's.
//!
//! **Tests without AVX2.** A batch then runs alone, so a test that compares a batch with the
//! runs alone would compare a run with itself. Such tests are `#[ignore]`d with that reason
//! where the build machine has no AVX2 (`build.rs` sets `cfg(pouch_batches)` where it has), so
//! `cargo test` lists them as ignored instead of passing them; and they call
//! [`require_batches`] first, which fails, saying why, if the binary runs on a CPU without AVX2
//! anyway. The width-1 path is every run alone: every other test runs it, on any CPU.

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
    /// `if self > other { self } else { other }`, lane by lane.
    fn max(self, other: Self) -> Self;
    /// `if a >= b { x } else { y }`, lane by lane.
    fn select_ge(a: Self, b: Self, x: Self, y: Self) -> Self;
    /// `if a > b { x } else { y }`, lane by lane.
    fn select_gt(a: Self, b: Self, x: Self, y: Self) -> Self;
    /// `f64::round` (halves away from zero), lane by lane, bit for bit: the quantizers of the
    /// digital loop ([`crate::run::digital::quantize`]).
    fn round_half_away(self) -> Self;
}

/// `f64::round` from the truncation `t` of `v` (`t = trunc(v)` up to the sign of a zero), but
/// for the sign: up or down by one where `v − t` (exact) reaches a half. With `v`'s sign
/// (so that −0.3 rounds to −0 as `round` does) it is `v.round()`. The selections of [`Real`],
/// so one run and a batch compute alike.
#[inline(always)]
fn round_from_trunc<T: Real>(v: T, t: T) -> T {
    let d = v - t;
    let one = T::splat(1.0);
    let down = T::select_ge(T::splat(-0.5), d, t - one, t);
    T::select_ge(d, T::splat(0.5), t + one, down)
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
        if self > other { self } else { other }
    }
    #[inline(always)]
    fn select_ge(a: f64, b: f64, x: f64, y: f64) -> f64 {
        if a >= b { x } else { y }
    }
    #[inline(always)]
    fn select_gt(a: f64, b: f64, x: f64, y: f64) -> f64 {
        if a > b { x } else { y }
    }
    /// Without the library call that baseline x86-64 makes of `f64::round` (five per control
    /// update): below 2⁵² in magnitude the conversion to an integer truncates exactly; from 2⁵²
    /// on every value is an integer already (and NaN, ±∞ stay as they are).
    #[inline(always)]
    fn round_half_away(self) -> f64 {
        if self.abs() < 4_503_599_627_370_496.0 {
            // SAFETY: |self| < 2⁵², so finite and inside i64's range.
            let t = unsafe { self.to_int_unchecked::<i64>() } as f64;
            round_from_trunc(self, t).copysign(self)
        } else {
            self
        }
    }
}

/// A lane type of width `W`: one run (`f64`, `W = 1`) or a batch ([`LANES`] runs in one `F4`).
/// The drivers ([`crate::numeric::stepper::Lockstep`], the continuous, digital and open-loop runs) are
/// written once over it, so that a batch is the run alone by construction.
pub trait Lanes<const W: usize>: Real {
    /// Lanes from a function of the lane index.
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self;
    /// The lanes as an array.
    fn to_array(self) -> [f64; W];
    /// Runs `f` where this lane type's operations are single instructions: for `F4` on x86-64,
    /// inside a function compiled for AVX2 (its intrinsics are calls anywhere else, measured:
    /// ten times slower); for `f64` on x86-64, inside the widest build the CPU has (AVX-512,
    /// else AVX2, else the baseline; see the `f64` impl). Everything `f` calls on the hot path
    /// must be `#[inline(always)]` to be compiled into it.
    fn vectorized<R>(f: impl FnOnce() -> R) -> R;
    /// Whether this CPU can run this lane type (false only for `F4` without AVX2).
    fn supported() -> bool;
    /// The lanes where `a >= b` (false where either is NaN), as bits: lane `i` is bit `i`.
    fn ge_bits(a: Self, b: Self) -> u32;
    /// The lanes where `a > b` (false where either is NaN), as bits.
    fn gt_bits(a: Self, b: Self) -> u32;
    /// The lanes whose value is finite, as bits.
    fn finite_bits(self) -> u32;
}

/// The lanes set in `lanes`, as the bits of [`Lanes::ge_bits`].
#[inline(always)]
pub fn lane_bits<const W: usize>(lanes: &[bool; W]) -> u32 {
    let mut bits = 0;
    for (i, &on) in lanes.iter().enumerate() {
        bits |= u32::from(on) << i;
    }
    bits
}

impl Lanes<1> for f64 {
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> f64 {
        f(0)
    }
    #[inline(always)]
    fn to_array(self) -> [f64; 1] {
        [self]
    }
    /// `f` compiled for the widest instruction set this CPU has
    /// ([`alone_build::run_widest`]): AVX-512, else AVX2, else as it is.
    #[inline(always)]
    fn vectorized<R>(f: impl FnOnce() -> R) -> R {
        #[cfg(target_arch = "x86_64")]
        return alone_build::run_widest(f);
        #[cfg(not(target_arch = "x86_64"))]
        f()
    }
    #[inline(always)]
    fn supported() -> bool {
        true
    }
    #[inline(always)]
    fn ge_bits(a: f64, b: f64) -> u32 {
        u32::from(a >= b)
    }
    #[inline(always)]
    fn gt_bits(a: f64, b: f64) -> u32 {
        u32::from(a > b)
    }
    #[inline(always)]
    fn finite_bits(self) -> u32 {
        u32::from(self.is_finite())
    }
}

impl Lanes<LANES> for F4 {
    #[inline(always)]
    fn from_fn(f: impl FnMut(usize) -> f64) -> F4 {
        F4::from_fn(f)
    }
    #[inline(always)]
    fn to_array(self) -> [f64; LANES] {
        F4::to_array(self)
    }
    #[inline(always)]
    fn vectorized<R>(f: impl FnOnce() -> R) -> R {
        #[cfg(target_arch = "x86_64")]
        {
            /// `f` compiled for AVX2 (a closure called once is inlined into its caller).
            #[target_feature(enable = "avx2")]
            fn avx2<R>(f: impl FnOnce() -> R) -> R {
                f()
            }
            // SAFETY: an `F4` value, and so a call that computes with one, exists only where
            // the CPU has AVX2 (`available`, checked by every constructor of lanes).
            unsafe { avx2(f) }
        }
        #[cfg(not(target_arch = "x86_64"))]
        f()
    }
    #[inline(always)]
    fn supported() -> bool {
        available()
    }
    #[inline(always)]
    fn ge_bits(a: F4, b: F4) -> u32 {
        F4::ge_bits(a, b)
    }
    #[inline(always)]
    fn gt_bits(a: F4, b: F4) -> u32 {
        F4::gt_bits(a, b)
    }
    #[inline(always)]
    fn finite_bits(self) -> u32 {
        F4::finite_bits(self)
    }
}

/// For tests that compare a batch with the runs alone: panics, saying why, where this CPU
/// cannot run batches (a batch would then run alone, and the test compare a run with itself).
/// Such tests are also `#[cfg_attr(not(pouch_batches), ignore = "…")]`, so that a machine
/// without AVX2 reports them as ignored with the reason rather than passed; this check catches
/// a test binary built on a machine with AVX2 and run on one without.
pub fn require_batches() {
    assert!(
        available(),
        "this CPU has no AVX2: batches run alone here, and a comparison of a batch with the runs \
         alone would be vacuous (build the tests on this machine to have them ignored instead)"
    );
}

/// Whether this CPU can run batches (`F4` needs AVX2-era x86-64; always true elsewhere).
#[inline]
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        true
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod alone_build;

#[cfg(target_arch = "x86_64")]
pub(crate) use avx::F4;
#[cfg(not(target_arch = "x86_64"))]
pub(crate) use portable::F4;

#[cfg(target_arch = "x86_64")]
mod avx {
    //! `F4` as one AVX register. SAFETY (every `unsafe` below): the intrinsics need AVX, and an
    //! `F4` is only ever made after [`super::available`] said the CPU has AVX2.
    use super::{LANES, Real};
    use std::arch::x86_64::*;
    use std::ops::{Add, Div, Mul, Neg, Sub};

    /// [`LANES`] values, one per run of a batch.
    #[derive(Clone, Copy)]
    #[repr(transparent)]
    pub(crate) struct F4(__m256d);

    impl F4 {
        /// Lanes from a function of the lane index, called for lanes 0 to 3 in order (as
        /// `std::array::from_fn` does, whose `try_from_fn` the compiler left out of line in the
        /// hot loops: 9 % of `rig_noise`'s time, measured with perf). The values go into the
        /// register by inserts, not through memory (four scalar stores and a wide load, which
        /// the store buffer cannot forward).
        #[inline(always)]
        pub(crate) fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
            const { assert!(LANES == 4) };
            let (a0, a1, a2, a3) = (f(0), f(1), f(2), f(3));
            unsafe { F4(_mm256_set_pd(a3, a2, a1, a0)) }
        }

        /// The lanes as an array.
        #[inline(always)]
        pub(crate) fn to_array(self) -> [f64; LANES] {
            let mut a = [0.0; LANES];
            unsafe { _mm256_storeu_pd(a.as_mut_ptr(), self.0) };
            a
        }

        /// The lanes where `a >= b` (ordered), as bits.
        #[inline(always)]
        pub(crate) fn ge_bits(a: F4, b: F4) -> u32 {
            unsafe { _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(a.0, b.0)) as u32 }
        }

        /// The lanes where `a > b` (ordered), as bits.
        #[inline(always)]
        pub(crate) fn gt_bits(a: F4, b: F4) -> u32 {
            unsafe { _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(a.0, b.0)) as u32 }
        }

        /// The finite lanes, as bits: `|v| < ∞` (false for ±∞ and NaN), as `is_finite`.
        #[inline(always)]
        pub(crate) fn finite_bits(self) -> u32 {
            unsafe {
                let abs = _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0);
                let inf = _mm256_set1_pd(f64::INFINITY);
                _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(abs, inf)) as u32
            }
        }
    }

    impl std::fmt::Debug for F4 {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "F4({:?})", self.to_array())
        }
    }

    impl PartialEq for F4 {
        fn eq(&self, other: &F4) -> bool {
            self.to_array() == other.to_array()
        }
    }

    macro_rules! lane_op {
        ($trait:ident, $method:ident, $intrinsic:ident) => {
            impl $trait for F4 {
                type Output = F4;
                #[inline(always)]
                fn $method(self, r: F4) -> F4 {
                    unsafe { F4($intrinsic(self.0, r.0)) }
                }
            }
        };
    }
    lane_op!(Add, add, _mm256_add_pd);
    lane_op!(Sub, sub, _mm256_sub_pd);
    lane_op!(Mul, mul, _mm256_mul_pd);
    lane_op!(Div, div, _mm256_div_pd);

    impl Neg for F4 {
        type Output = F4;
        #[inline(always)]
        fn neg(self) -> F4 {
            // The sign bit flipped, as `-x` does.
            unsafe { F4(_mm256_xor_pd(self.0, _mm256_set1_pd(-0.0))) }
        }
    }

    impl Real for F4 {
        #[inline(always)]
        fn splat(v: f64) -> F4 {
            unsafe { F4(_mm256_set1_pd(v)) }
        }
        #[inline(always)]
        fn sqrt(self) -> F4 {
            unsafe { F4(_mm256_sqrt_pd(self.0)) }
        }
        #[inline(always)]
        fn max(self, other: F4) -> F4 {
            // `a > b ? a : b`, the second operand when unordered: the scalar rule.
            unsafe { F4(_mm256_max_pd(self.0, other.0)) }
        }
        #[inline(always)]
        fn select_ge(a: F4, b: F4, x: F4, y: F4) -> F4 {
            blend_where::<_CMP_GE_OQ>(a, b, x, y)
        }
        #[inline(always)]
        fn select_gt(a: F4, b: F4, x: F4, y: F4) -> F4 {
            blend_where::<_CMP_GT_OQ>(a, b, x, y)
        }
        #[inline(always)]
        fn round_half_away(self) -> F4 {
            // Truncation of every value (an integer from 2⁵² on, ±∞ and NaN as they are: then
            // `v − t` is 0 or NaN and the value stays), then the scalar rule.
            let t = unsafe {
                F4(_mm256_round_pd::<{ _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC }>(self.0))
            };
            copysign(super::round_from_trunc(self, t), self)
        }
    }

    /// `x`'s magnitude with `s`'s sign, lane by lane, as `f64::copysign`.
    #[inline(always)]
    fn copysign(x: F4, s: F4) -> F4 {
        unsafe {
            let sign = _mm256_set1_pd(-0.0);
            F4(_mm256_or_pd(
                _mm256_andnot_pd(sign, x.0),
                _mm256_and_pd(sign, s.0),
            ))
        }
    }

    /// `x` where the comparison `CMP` of `a` and `b` holds, `y` elsewhere, lane by lane.
    #[inline(always)]
    fn blend_where<const CMP: i32>(a: F4, b: F4, x: F4, y: F4) -> F4 {
        unsafe { F4(_mm256_blendv_pd(y.0, x.0, _mm256_cmp_pd::<CMP>(a.0, b.0))) }
    }
}

/// The portable four lanes, also in x86-64 test builds: there they run the drivers' batch
/// bookkeeping (groups by sub-step count, failing and idle lanes) on any CPU, AVX2 or not.
#[cfg(all(test, target_arch = "x86_64"))]
pub(crate) use portable::F4 as Portable4;

#[cfg(any(test, not(target_arch = "x86_64")))]
mod portable {
    //! `F4` as four `f64`s, lane by lane.
    #[cfg(target_arch = "x86_64")]
    use super::Lanes;
    use super::{LANES, Real};
    use std::ops::{Add, Div, Mul, Neg, Sub};

    /// [`LANES`] values, one per run of a batch.
    #[derive(Debug, Clone, Copy, PartialEq)]
    #[repr(align(32))]
    pub(crate) struct F4([f64; LANES]);

    impl F4 {
        /// Lanes from a function of the lane index.
        #[inline(always)]
        pub(crate) fn from_fn(f: impl FnMut(usize) -> f64) -> Self {
            F4(std::array::from_fn(f))
        }

        /// The lanes as an array.
        #[inline(always)]
        pub(crate) fn to_array(self) -> [f64; LANES] {
            self.0
        }

        /// Bit `i` set where `f` holds of lane `i`.
        #[inline(always)]
        fn bits(f: impl Fn(usize) -> bool) -> u32 {
            (0..LANES).fold(0, |m, i| m | (u32::from(f(i)) << i))
        }

        /// The lanes where `a >= b`, as bits.
        #[inline(always)]
        pub(crate) fn ge_bits(a: F4, b: F4) -> u32 {
            Self::bits(|i| a.0[i] >= b.0[i])
        }

        /// The lanes where `a > b`, as bits.
        #[inline(always)]
        pub(crate) fn gt_bits(a: F4, b: F4) -> u32 {
            Self::bits(|i| a.0[i] > b.0[i])
        }

        /// The finite lanes, as bits.
        #[inline(always)]
        pub(crate) fn finite_bits(self) -> u32 {
            Self::bits(|i| self.0[i].is_finite())
        }
    }

    macro_rules! lane_op {
        ($trait:ident, $method:ident, $op:tt) => {
            impl $trait for F4 {
                type Output = F4;
                #[inline(always)]
                fn $method(self, r: F4) -> F4 {
                    F4::from_fn(|i| self.0[i] $op r.0[i])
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
            F4::from_fn(|i| Real::max(self.0[i], other.0[i]))
        }
        #[inline(always)]
        fn select_ge(a: F4, b: F4, x: F4, y: F4) -> F4 {
            F4::from_fn(|i| if a.0[i] >= b.0[i] { x.0[i] } else { y.0[i] })
        }
        #[inline(always)]
        fn select_gt(a: F4, b: F4, x: F4, y: F4) -> F4 {
            F4::from_fn(|i| if a.0[i] > b.0[i] { x.0[i] } else { y.0[i] })
        }
        #[inline(always)]
        fn round_half_away(self) -> F4 {
            F4(self.0.map(Real::round_half_away))
        }
    }

    /// In x86-64 test builds (elsewhere this is `super::F4`, whose impl is above).
    #[cfg(target_arch = "x86_64")]
    impl Lanes<LANES> for F4 {
        fn from_fn(f: impl FnMut(usize) -> f64) -> F4 {
            F4::from_fn(f)
        }
        fn to_array(self) -> [f64; LANES] {
            F4::to_array(self)
        }
        fn vectorized<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        fn supported() -> bool {
            true
        }
        fn ge_bits(a: F4, b: F4) -> u32 {
            F4::ge_bits(a, b)
        }
        fn gt_bits(a: F4, b: F4) -> u32 {
            F4::gt_bits(a, b)
        }
        fn finite_bits(self) -> u32 {
            F4::finite_bits(self)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A little of everything the kernel does, branchy in `f64`.
    fn scalar(a: f64, b: f64) -> f64 {
        let (hi, lo) = if a >= b { (a, b) } else { (b, a) };
        let r = lo / hi;
        let s = 1.0 - r * r;
        let f = if r > 0.5 {
            (if s > 0.0 { s } else { 0.0 }).sqrt()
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
    #[cfg_attr(
        not(pouch_batches),
        ignore = "this CPU has no AVX2: batches run alone, so lane i == run alone would compare a run with itself"
    )]
    fn lanes_are_bit_identical_to_scalar_code() {
        require_batches();
        let a = [1.0, 2.5, 3.0, 1e-300];
        let b = [2.0, 2.5, 0.1, 7.0];
        let lanes = generic(F4::from_fn(|i| a[i]), F4::from_fn(|i| b[i]));
        for i in 0..LANES {
            assert_eq!(lanes.to_array()[i].to_bits(), scalar(a[i], b[i]).to_bits());
            assert_eq!(generic(a[i], b[i]).to_bits(), scalar(a[i], b[i]).to_bits());
        }
        // Negation flips the sign bit, zeros included; max takes the second when unordered.
        let z = -F4::from_fn(|i| [0.0, -0.0, 1.5, f64::NAN][i]);
        let expect = [-0.0f64, 0.0, -1.5];
        for (i, e) in expect.iter().enumerate() {
            assert_eq!(z.to_array()[i].to_bits(), e.to_bits());
        }
        // Rounding as `f64::round`: halves away from zero, their neighbours, −0 for small
        // negatives, values from 2⁵² on and the infinities as they are.
        let values = [
            0.5,
            -0.5,
            2.5,
            -2.5,
            0.499_999_999_999_999_94,
            -0.3,
            -0.0,
            0.0,
            1e-300,
            -0.7,
            4_503_599_627_370_495.5,
            -4_503_599_627_370_495.5,
            9.007_199_254_740_993e15,
            -1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            1234.5f64.next_up(),
            -1234.5f64.next_down(),
            7.5e-3 / 6.3e-5,
            -150.000_000_000_000_03,
        ];
        for v in values.chunks(LANES) {
            let r = F4::from_fn(|i| v[i]).round_half_away().to_array();
            for i in 0..LANES {
                assert_eq!(r[i].to_bits(), v[i].round().to_bits(), "{:e}", v[i]);
                assert_eq!(v[i].round_half_away().to_bits(), v[i].round().to_bits());
            }
        }
        assert!(F4::splat(f64::NAN).round_half_away().to_array()[0].is_nan());
        let m = F4::from_fn(|i| [f64::NAN, 1.0, 2.0, 3.0][i]).max(F4::splat(2.0));
        for i in 0..LANES {
            let x = [f64::NAN, 1.0, 2.0, 3.0][i];
            assert_eq!(m.to_array()[i].to_bits(), Real::max(x, 2.0).to_bits());
        }
    }
}
