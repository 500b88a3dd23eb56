//! Fixed-step exponential Runge–Kutta 4 (ETDRK4, Krogstad's stages) with one linear mode
//! treated exactly (MODEL.md §5).
//!
//! The velocity relaxes at `λ = −c/M ≈ −1667 s⁻¹`, which would hold classical RK4 below
//! ~1.6 ms steps although pressures and position move on 10–100 ms scales. Writing
//! `y' = λ P y + N(t, y)`, with `P` the projection on one component `i`, ETDRK4 integrates the
//! linear part exactly and the rest by quadrature with the φ-functions
//! `φ1(z) = (e^z − 1)/z`, `φ2 = (e^z − 1 − z)/z²`, `φ3 = (e^z − 1 − z − z²/2)/z³`, `z = λh`:
//! ```text
//! a_i = e^{z/2} u_i + (h/2) φ1(z/2) N(u)
//! b_i = e^{z/2} u_i + (h/2) φ1(z/2) N(u) + h φ2(z/2) (N(a) − N(u))
//! c_i = e^z u_i + h φ1(z) N(u) + 2h φ2(z) (N(b) − N(u))
//! u_i⁺ = e^z u_i + h [f1 N(u) + 2 f2 (N(a) + N(b)) + f3 N(c)],
//! f1 = φ1 − 3φ2 + 4φ3,  f2 = φ2 − 2φ3,  f3 = −φ2 + 4φ3
//! ```
//! Unlike Lawson's method it keeps the quasi-steady value `−N/λ` of the stiff component, so
//! large `|λh|` stays accurate. On every other component, and with `λ = 0`, the formulas are
//! classical RK4 (bit for bit: the coefficients of `N(u)` in `b_i` and `c_i` are then exactly 0).
//!
//! The stages `b_i`, `c_i` are Krogstad's (2005); Cox and Matthews' (2002),
//! `b_i = e^{z/2} u_i + (h/2) φ1(z/2) N(a)`, `c_i = e^{z/2} a_i + (h/2) φ1(z/2) (2 N(b) − N(u))`,
//! lose more order where `λh` is not small (Hochbruck & Ostermann, 2005: down to two against
//! three): at `λh ≈ −4.2` (2.5 ms steps) the position of a force that changes within the step
//! was off by 8 times more, and `memory_1s`'s `pid` missed the halving rule of MODEL.md §5
//! (+2.2 % against −0.6 %; README "Numerical notes"). Same evaluations, same weights.
//!
//! Fourth order holds where the right-hand side is smooth. With the article's pure (17)
//! (`laminar_ratio = 1`) it is not where a pouch reaches or crosses its regulator pressure (the
//! flow law's `√(P_up − P)`); that, not stability, holds the step at 1 ms. The default laminar
//! branch (MODEL.md §2.1) is smooth there and allows 2.5 ms ([`crate::numeric::step_rule`]).

use crate::numeric::lanes::{Lanes, Real};

/// φ1, φ2, φ3 at `z`, by series near 0 and closed forms elsewhere.
fn phi123(z: f64) -> (f64, f64, f64) {
    if z.abs() < 1.0 {
        // φ_k(z) = Σ_j z^j / (j + k)!
        let (mut p1, mut p2, mut p3) = (0.0, 0.0, 0.0);
        let mut term = 1.0; // z^j / j!
        for j in 0..24 {
            let jf = f64::from(j);
            // z^j/(j+1)! = term / (j+1), etc.
            p1 += term / (jf + 1.0);
            p2 += term / ((jf + 1.0) * (jf + 2.0));
            p3 += term / ((jf + 1.0) * (jf + 2.0) * (jf + 3.0));
            term *= z / (jf + 1.0);
        }
        (p1, p2, p3)
    } else {
        let e = z.exp();
        let p1 = (e - 1.0) / z;
        let p2 = (e - 1.0 - z) / (z * z);
        let p3 = (e - 1.0 - z - 0.5 * z * z) / (z * z * z);
        (p1, p2, p3)
    }
}

/// The exponential coefficients of one step size and one λ (with `T = F4`, one λ per lane).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exponential<T = f64> {
    /// λ of the stiff mode, s⁻¹ (≤ 0); 0 gives classical RK4.
    pub lambda: T,
    /// The step the coefficients are for, s.
    pub h: f64,
    e_half: T,
    g_half: T,
    e_full: T,
    w1: T,
    w2: T,
    w3: T,
    /// `b_i`'s coefficients of `N(u)` and `N(a)`: `(h/2) φ1(z/2) − h φ2(z/2)`, `h φ2(z/2)`.
    b_u: T,
    b_a: T,
    /// `c_i`'s coefficients of `N(u)` and `N(b)`: `h φ1(z) − 2h φ2(z)`, `2h φ2(z)`.
    c_u: T,
    c_b: T,
}

/// Slots of the per-thread memo of [`Exponential::new`] (direct-mapped on the bits of λ and h).
const MEMO_SLOTS: usize = 64;

thread_local! {
    /// The coefficients computed last on this thread, by slot: a batch's lanes and step lengths
    /// repeat (the sub-step count of a chunk switches back and forth), and each computation
    /// costs two φ series; a lane stepper keeps only the last step length's.
    static MEMO: std::cell::RefCell<[Option<Exponential>; MEMO_SLOTS]> =
        const { std::cell::RefCell::new([None; MEMO_SLOTS]) };
}

impl Exponential {
    /// Coefficients for step `h` (remembered per thread: the same bits as computed anew).
    pub fn new(lambda: f64, h: f64) -> Self {
        let (a, b) = (lambda.to_bits(), h.to_bits());
        let slot = ((a ^ b.rotate_left(29)).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 58) as usize;
        MEMO.with_borrow_mut(|memo| match memo[slot] {
            Some(c) if c.lambda.to_bits() == a && c.h.to_bits() == b => c,
            _ => {
                let c = Self::compute(lambda, h);
                memo[slot] = Some(c);
                c
            }
        })
    }

    /// [`Self::new`] without the memo.
    fn compute(lambda: f64, h: f64) -> Self {
        let z = lambda * h;
        let (q1, q2, _) = phi123(0.5 * z);
        let (p1, p2, p3) = phi123(z);
        let g_half = 0.5 * h * q1;
        Self {
            lambda,
            h,
            e_half: (0.5 * z).exp(),
            g_half,
            e_full: z.exp(),
            w1: h * (p1 - 3.0 * p2 + 4.0 * p3),
            w2: h * (p2 - 2.0 * p3),
            w3: h * (-p2 + 4.0 * p3),
            b_u: g_half - h * q2,
            b_a: h * q2,
            c_u: h * p1 - 2.0 * h * p2,
            c_b: 2.0 * h * p2,
        }
    }

    /// Classical RK4 (no mode treated exactly).
    pub fn none(h: f64) -> Self {
        Self::new(0.0, h)
    }
}

impl<T: Real> Exponential<T> {
    /// The coefficients of each lane, all for the same step (with one lane, those as they are).
    pub(crate) fn of_lanes<const W: usize>(c: &[Exponential; W]) -> Self
    where
        T: Lanes<W>,
    {
        let g = |f: fn(&Exponential) -> f64| T::from_fn(|i| f(&c[i]));
        Self {
            lambda: g(|c| c.lambda),
            h: c[0].h,
            e_half: g(|c| c.e_half),
            g_half: g(|c| c.g_half),
            e_full: g(|c| c.e_full),
            w1: g(|c| c.w1),
            w2: g(|c| c.w2),
            w3: g(|c| c.w3),
            b_u: g(|c| c.b_u),
            b_a: g(|c| c.b_a),
            c_u: g(|c| c.c_u),
            c_b: g(|c| c.c_b),
        }
    }
}

/// A right-hand side `y' = f(t, y)`: any closure, or a type whose [`Rhs::rates`] is marked
/// `#[inline(always)]` so that the stages are compiled into the step (a closure called four
/// times is often kept out of line, and then runs without the caller's vector instructions).
pub trait Rhs<T, const N: usize> {
    /// `f(t, y)`.
    fn rates(&mut self, t: f64, y: &[T; N]) -> [T; N];
}

impl<T, const N: usize, F: FnMut(f64, &[T; N]) -> [T; N]> Rhs<T, N> for F {
    #[inline(always)]
    fn rates(&mut self, t: f64, y: &[T; N]) -> [T; N] {
        self(t, y)
    }
}

/// One step of size `coef.h` from `(t, y)` of `y' = f(t, y)`, the mode of `coef` treated
/// exactly on component `I` (a constant, so that the stages stay in registers).
///
/// `f` is called four times, at `t`, `t + h/2` (twice) and `t + h`.
#[inline]
pub fn rk4_step<T: Real, const N: usize, const I: usize>(
    f: &mut impl Rhs<T, N>,
    t: f64,
    y: &[T; N],
    coef: &Exponential<T>,
) -> [T; N] {
    let first = f.rates(t, y);
    rk4_step_from::<T, N, I>(f, t, y, first, coef)
}

/// [`rk4_step`] given `first = f(t, y)`, already evaluated (e.g. together with a quantity that
/// chose the step).
#[inline(always)]
pub fn rk4_step_from<T: Real, const N: usize, const I: usize>(
    f: &mut impl Rhs<T, N>,
    t: f64,
    y: &[T; N],
    first: [T; N],
    coef: &Exponential<T>,
) -> [T; N] {
    let i = I;
    let lam = coef.lambda;
    let h = coef.h;
    let hh = 0.5 * h;
    let (h_t, hh_t) = (T::splat(h), T::splat(hh));
    let two = T::splat(2.0);

    // The weighted sum `N(u) + 2 N(a) + 2 N(b) + N(c)` of the other components accumulates as
    // the stages come, in the order of that sum (the same roundings), so that `N(a)` and `N(b)`
    // need not stay live to the end (fewer spilled vectors in the lanes' loops).
    let mut nu = first;
    nu[i] = nu[i] - lam * y[i];
    let mut a = *y;
    for j in 0..N {
        a[j] = y[j] + hh_t * nu[j];
    }
    a[i] = coef.e_half * y[i] + coef.g_half * nu[i];
    let mut sum = nu;

    let mut na = f.rates(t + hh, &a);
    na[i] = na[i] - lam * a[i];
    let mut b = *y;
    for j in 0..N {
        b[j] = y[j] + hh_t * na[j];
        sum[j] = sum[j] + two * na[j];
    }
    b[i] = coef.e_half * y[i] + coef.b_u * nu[i] + coef.b_a * na[i];
    let na_i = na[i];

    let mut nb = f.rates(t + hh, &b);
    nb[i] = nb[i] - lam * b[i];
    let mut c = *y;
    for j in 0..N {
        c[j] = y[j] + h_t * nb[j];
        sum[j] = sum[j] + two * nb[j];
    }
    c[i] = coef.e_full * y[i] + coef.c_u * nu[i] + coef.c_b * nb[i];
    let (nu_i, nab_i) = (nu[i], na_i + nb[i]);

    let mut nc = f.rates(t + h, &c);
    nc[i] = nc[i] - lam * c[i];
    let mut out = *y;
    let sixth = T::splat(h / 6.0);
    for j in 0..N {
        out[j] = y[j] + sixth * (sum[j] + nc[j]);
    }
    out[i] = coef.e_full * y[i] + coef.w1 * nu_i + two * coef.w2 * nab_i + coef.w3 * nc[i];
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stiff linear test model with a closed form: y0' = y1, y1' = −a y1 − b y0 + u.
    fn model(a: f64, b: f64, u: f64) -> impl FnMut(f64, &[f64; 2]) -> [f64; 2] {
        move |_t, y| [y[1], -a * y[1] - b * y[0] + u]
    }

    fn solve(exponential: bool, h: f64, t_end: f64) -> [f64; 2] {
        let (a, b, u) = (1667.0, 2.0e4, 3.0);
        let mut f = model(a, b, u);
        let lw = if exponential {
            Exponential::new(-a, h)
        } else {
            Exponential::none(h)
        };
        let mut y = [0.0, 0.0];
        let n = (t_end / h).round() as usize;
        for k in 0..n {
            y = rk4_step::<f64, 2, 1>(&mut f, k as f64 * h, &y, &lw);
        }
        y
    }

    fn exact(t: f64) -> f64 {
        // Overdamped: roots of s² + a s + b.
        let (a, b, u) = (1667.0f64, 2.0e4f64, 3.0);
        let d = (a * a - 4.0 * b).sqrt();
        let (r1, r2) = ((-a + d) / 2.0, (-a - d) / 2.0);
        let yinf = u / b;
        // y = yinf + c1 e^{r1 t} + c2 e^{r2 t}, y(0) = 0, y'(0) = 0.
        let c1 = -yinf * r2 / (r2 - r1);
        let c2 = yinf * r1 / (r2 - r1);
        yinf + c1 * (r1 * t).exp() + c2 * (r2 * t).exp()
    }

    #[test]
    fn phi_functions_agree_across_the_series_switch() {
        for z in [-0.999_999_9f64, 0.999_999_9] {
            let (a1, a2, a3) = phi123(z);
            let zz = z * (1.0 + 2e-7);
            let e = zz.exp();
            let (b1, b2, b3) = (
                (e - 1.0) / zz,
                (e - 1.0 - zz) / (zz * zz),
                (e - 1.0 - zz - 0.5 * zz * zz) / zz.powi(3),
            );
            assert!((a1 - b1).abs() < 1e-6 && (a2 - b2).abs() < 1e-6 && (a3 - b3).abs() < 1e-6);
        }
        let (p1, p2, p3) = phi123(0.0);
        assert_eq!((p1, p2), (1.0, 0.5));
        assert!((p3 - 1.0 / 6.0).abs() < 1e-16);
    }

    #[test]
    fn remembered_coefficients_are_those_computed_anew() {
        // More pairs than slots, each asked for twice in a row and again after the others
        // (hits, misses and evictions), among them λ = 0 and h = 0.
        let pairs: Vec<(f64, f64)> = (0..200)
            .map(|i| (-1666.7 * f64::from(i % 7), 2.5e-3 / f64::from(1 + i % 16)))
            .chain([(0.0, 0.0), (0.0, 1e-3), (-1e4, 2.5e-3)])
            .collect();
        for _ in 0..2 {
            for &(lambda, h) in &pairs {
                let fresh = Exponential::compute(lambda, h);
                for _ in 0..2 {
                    let c = Exponential::new(lambda, h);
                    let bits = |e: &Exponential| {
                        [
                            e.lambda, e.h, e.e_half, e.g_half, e.e_full, e.w1, e.w2, e.w3, e.b_u,
                            e.b_a, e.c_u, e.c_b,
                        ]
                        .map(f64::to_bits)
                    };
                    assert_eq!(bits(&c), bits(&fresh), "λ {lambda}, h {h}");
                }
            }
        }
    }

    #[test]
    fn classical_rk4_is_fourth_order() {
        // During the fast transient, where the error is far above round-off.
        let t = 0.002;
        let e1 = (solve(false, 1e-4, t)[0] - exact(t)).abs();
        let e2 = (solve(false, 5e-5, t)[0] - exact(t)).abs();
        let order = (e1 / e2).log2();
        assert!((3.6..4.4).contains(&order), "observed order {order}");
    }

    #[test]
    fn exponential_rk4_is_fourth_order_and_stable_beyond_rk4s_limit() {
        let t = 0.002;
        let e1 = (solve(true, 1e-4, t)[0] - exact(t)).abs();
        let e2 = (solve(true, 5e-5, t)[0] - exact(t)).abs();
        let order = (e1 / e2).log2();
        assert!((3.5..4.5).contains(&order), "observed order {order}");
        // h = 2.5 ms: λh = −4.2, outside classical RK4's stability interval.
        let h = 2.5e-3;
        let etd = solve(true, h, 0.5)[0];
        let classical = solve(false, h, 0.5)[0];
        assert!(((etd - exact(0.5)) / exact(0.5)).abs() < 1e-4, "{etd}");
        assert!(!classical.is_finite() || classical.abs() > 1e3 * exact(0.5).abs());
    }

    /// `x' = v`, `v' = −a v + e^{−t/τ}` from the quasi-steady `v(0) = 1/a`: the position under a
    /// force that changes within a step, as a pressure transient does (τ = 10 ms).
    fn transient_error(h: f64) -> f64 {
        let (a, tau, t_end) = (1667.0f64, 0.01f64, 0.02);
        let mut f = move |t: f64, y: &[f64; 2]| [y[1], -a * y[1] + (-t / tau).exp()];
        let coef = Exponential::new(-a, h);
        let mut y = [0.0, 1.0 / a];
        let n = (t_end / h).round() as usize;
        for k in 0..n {
            y = rk4_step::<f64, 2, 1>(&mut f, k as f64 * h, &y, &coef);
        }
        // v = A e^{−t/τ} + B e^{−a t}, A = 1/(a − 1/τ), B = v(0) − A.
        let amp = 1.0 / (a - 1.0 / tau);
        let b = 1.0 / a - amp;
        let x = amp * tau * (1.0 - (-t_end / tau).exp()) + b / a * (1.0 - (-a * t_end).exp());
        (y[0] - x) / x
    }

    #[test]
    fn krogstads_stages_keep_the_position_under_a_changing_force() {
        // Cox–Matthews' stages: 7.9e-4, 6.4e-3, 3.3e-2 at 1.25, 2.5, 5 ms; Krogstad's:
        // −8.1e-5, −8.3e-4, −6.1e-3 (README "Numerical notes").
        let errors = [1.25e-3, 2.5e-3, 5e-3].map(transient_error);
        assert!(errors[0].abs() < 1.5e-4, "{errors:?}");
        assert!(errors[1].abs() < 1.5e-3, "{errors:?}");
        assert!(errors[2].abs() < 1e-2, "{errors:?}");
    }

    #[test]
    fn without_a_mode_the_stages_are_classical_rk4s_bit_for_bit() {
        // `b_i = y + 0·N(u) + (h/2) N(a)`, `c_i = y + 0·N(u) + h N(b)`: Cox–Matthews' stages
        // with λ = 0, to the bit, so that steps without an exact mode did not change.
        for h in [1e-3, 2.5e-3, 1e-3 / 3.0, 0.1] {
            let c = Exponential::none(h);
            assert_eq!((c.b_u, c.c_u), (0.0, 0.0), "h {h}");
            assert_eq!((c.b_a, c.c_b, c.e_full), (c.g_half, h, 1.0), "h {h}");
        }
    }
}
