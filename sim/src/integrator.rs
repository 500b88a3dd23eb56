//! Fixed-step Runge–Kutta 4 in Lawson form: one linear mode treated exactly (MODEL.md §5).
//!
//! The velocity relaxes at `λ = −c/M ≈ −1667 s⁻¹`, which would hold classical RK4 below
//! ~1.6 ms steps although pressures and position move on 10–100 ms scales. Writing
//! `y' = λ P y + N(t, y)`, with `P` the projection on one component, and integrating
//! `w(s) = e^{−λ P s} y(t + s)` by RK4 (Lawson's method) makes the step exact for that mode:
//! ```text
//! Y1 = y                      K1 = N(t, Y1)
//! Y2 = E½ (y + h/2 K1)        K2 = E½⁻¹ N(t + h/2, Y2)
//! Y3 = E½ y + h/2 N(t+h/2, Y2)  (…)          E½ = e^{λ h/2} on the stiff component
//! y⁺ = E y + h/6 (E K1 + 2 E½ N2 + 2 E½ N3 + N4)
//! ```
//! With `λ = 0` this is classical RK4. The order is four in both cases.

/// The exponential factors of one step size and one λ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lawson {
    /// λ of the stiff mode, s⁻¹ (≤ 0); 0 gives classical RK4.
    pub lambda: f64,
    /// Index of the component the mode lives on.
    pub index: usize,
    half: f64,
    full: f64,
}

impl Lawson {
    /// Factors for step `h`.
    pub fn new(lambda: f64, index: usize, h: f64) -> Self {
        let half = (0.5 * lambda * h).exp();
        Self {
            lambda,
            index,
            half,
            full: half * half,
        }
    }

    /// Classical RK4 (no mode treated exactly).
    pub fn none(index: usize) -> Self {
        Self {
            lambda: 0.0,
            index,
            half: 1.0,
            full: 1.0,
        }
    }
}

/// One step of size `h` from `(t, y)` of `y' = f(t, y)`, the mode `lawson` treated exactly.
///
/// `f` is called four times, at `t`, `t + h/2` (twice) and `t + h`.
#[inline]
pub fn rk4_step<const N: usize>(
    f: &mut impl FnMut(f64, &[f64; N]) -> [f64; N],
    t: f64,
    y: &[f64; N],
    h: f64,
    lawson: &Lawson,
) -> [f64; N] {
    let i = lawson.index;
    let (lam, e, e2) = (lawson.lambda, lawson.half, lawson.full);
    let hh = 0.5 * h;

    let mut k1 = f(t, y);
    k1[i] -= lam * y[i];
    let mut y2 = [0.0; N];
    for j in 0..N {
        y2[j] = y[j] + hh * k1[j];
    }
    y2[i] = e * (y[i] + hh * k1[i]);

    let mut n2 = f(t + hh, &y2);
    n2[i] -= lam * y2[i];
    let mut y3 = [0.0; N];
    for j in 0..N {
        y3[j] = y[j] + hh * n2[j];
    }
    y3[i] = e * y[i] + hh * n2[i];

    let mut n3 = f(t + hh, &y3);
    n3[i] -= lam * y3[i];
    let mut y4 = [0.0; N];
    for j in 0..N {
        y4[j] = y[j] + h * n3[j];
    }
    y4[i] = e2 * y[i] + h * e * n3[i];

    let mut n4 = f(t + h, &y4);
    n4[i] -= lam * y4[i];
    let mut out = [0.0; N];
    for j in 0..N {
        out[j] = y[j] + h / 6.0 * (k1[j] + 2.0 * n2[j] + 2.0 * n3[j] + n4[j]);
    }
    out[i] = e2 * y[i] + h / 6.0 * (e2 * k1[i] + 2.0 * e * n2[i] + 2.0 * e * n3[i] + n4[i]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stiff linear test model with a closed form: y0' = y1, y1' = −a y1 − b y0 + u.
    fn model(a: f64, b: f64, u: f64) -> impl FnMut(f64, &[f64; 2]) -> [f64; 2] {
        move |_t, y| [y[1], -a * y[1] - b * y[0] + u]
    }

    fn solve(lawson_on: bool, h: f64, t_end: f64) -> [f64; 2] {
        let (a, b, u) = (1667.0, 2.0e4, 3.0);
        let mut f = model(a, b, u);
        let lw = if lawson_on {
            Lawson::new(-a, 1, h)
        } else {
            Lawson::none(1)
        };
        let mut y = [0.0, 0.0];
        let n = (t_end / h).round() as usize;
        for k in 0..n {
            y = rk4_step(&mut f, k as f64 * h, &y, h, &lw);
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
    fn classical_rk4_is_fourth_order() {
        // During the fast transient, where the error is far above round-off.
        let t = 0.002;
        let e1 = (solve(false, 1e-4, t)[0] - exact(t)).abs();
        let e2 = (solve(false, 5e-5, t)[0] - exact(t)).abs();
        let order = (e1 / e2).log2();
        assert!((3.6..4.4).contains(&order), "observed order {order}");
    }

    #[test]
    fn lawson_rk4_is_fourth_order_and_stable_beyond_rk4s_limit() {
        let t = 0.002;
        let e1 = (solve(true, 1e-4, t)[0] - exact(t)).abs();
        let e2 = (solve(true, 5e-5, t)[0] - exact(t)).abs();
        let order = (e1 / e2).log2();
        assert!((3.5..4.5).contains(&order), "observed order {order}");
        // h = 2.5 ms: λh = −4.2, outside classical RK4's stability interval.
        let h = 2.5e-3;
        let lawson = solve(true, h, 0.5)[0];
        let classical = solve(false, h, 0.5)[0];
        assert!(
            ((lawson - exact(0.5)) / exact(0.5)).abs() < 1e-2,
            "{lawson}"
        );
        assert!(!classical.is_finite() || classical.abs() > 1e3 * exact(0.5).abs());
    }
}
