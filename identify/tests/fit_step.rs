//! The fit's integrator step ([`FIT_STEP`]) with the default laminar flow law (MODEL.md §2.1)
//! against 0.1 ms steps.
//!
//! The four-parameter fit of the shared recordings, as `pouch-id fit` runs it, against the same
//! data simulated at 0.1 ms:
//!
//! - each **estimate** re-fitted at 0.1 ms (LM from the fit's optimum) moves by less than a
//!   twentieth of its 95 % interval's width (in log space, where the fit works);
//! - each **interval end** of the fit, re-fitted at 0.1 ms with that parameter held there, has
//!   `Δχ²` within 0.3 of 3.84 under the 0.1 ms likelihood (same variance scale): the fit's
//!   interval is, for the finer simulation, a 94.0–95.8 % interval (χ²₁ at 3.54 and 4.14)
//!   instead of 95 %.
//!
//! With the 1 ms step both hold (shifts 0.0043 of the widths, interval ends at Δχ² 3.80–4.00);
//! with the engine's laminar step (2.5 ms) the first fails: ν moves by 0.080 of its interval's
//! width (3.992 against 4.439); with 1.25 ms the second fails: ν's lower end has Δχ² 4.19
//! under 0.1 ms steps (the estimate's shift, 0.0097 of the width, would pass). Nine re-fits
//! at 0.1 ms: ≈ 3 s since `pouch-identify` is optimised in the test profile (73 s CPU
//! before), so it runs with the suite.

use std::path::Path;

use pouch_identify::command::cli::{FitOptions, run_fit};
use pouch_identify::estimate::fit::{CHI2_95, FIT_TOL, local_fit};
use pouch_identify::estimate::problem::FIT_STEP;

/// The finer step the fit's step is checked against, s.
const FINE_STEP: f64 = 1e-4;

/// Largest estimate shift, as a share of the 95 % interval's log width.
const MAX_SHIFT: f64 = 0.05;

/// Largest `|Δχ² − 3.84|` of an interval end under the fine likelihood.
const MAX_DELTA_CHI2_ERROR: f64 = 0.3;

#[test]
fn fit_step_gives_the_estimates_and_intervals_of_0_1_ms_steps() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../datasets/reference");
    let opts = FitOptions::new(vec![data.join("step_up.csv"), data.join("step_down.csv")]);
    let (coarse, fit) = run_fit(&opts).expect("the reference fit");
    assert_eq!(coarse.step, FIT_STEP);
    let fine = coarse.at_step(FINE_STEP);
    let theta = &fit.log_estimate;
    let (theta_fine, cost_fine) =
        local_fit(&fine, theta.clone(), vec![], FIT_TOL).expect("simulates at 0.1 ms");
    let cov = fit.log_covariance.as_ref().expect("a covariance");
    for (k, p) in fit.parameters.iter().enumerate() {
        assert_eq!(p.ci95_closed, [true, true], "{}", p.name);
        let width = p.ci95[1].ln() - p.ci95[0].ln();
        let shift = (theta_fine[k] - theta[k]) / width;
        eprintln!(
            "{}: {:.6e} at {:.1} ms, {:.6e} at 0.1 ms: {:+.4} of the interval's width",
            p.name,
            p.estimate,
            1e3 * coarse.step,
            theta_fine[k].exp(),
            shift
        );
        assert!(shift.abs() < MAX_SHIFT, "{}: shift {shift}", p.name);
        let s2 = fit.variance_scale * fit.interval_widening[k].powi(2);
        for end in p.ci95 {
            // The others from the covariance's line through the optimum (the profile's first
            // predictor), then re-fitted at 0.1 ms with this one held at the interval's end.
            let d = end.ln() - theta[k];
            let mut start: Vec<f64> = (0..theta.len())
                .map(|j| theta_fine[j] + cov[j][k] / cov[k][k] * d)
                .collect();
            start[k] = end.ln();
            let (_, c) = local_fit(&fine, start, vec![k], FIT_TOL).expect("simulates");
            let delta = 2.0 * (c - cost_fine) / s2;
            eprintln!(
                "  interval end {end:.6e}: Δχ² {delta:.3} at 0.1 ms (3.84 at {:.1} ms)",
                1e3 * coarse.step
            );
            assert!(
                (delta - CHI2_95).abs() < MAX_DELTA_CHI2_ERROR,
                "{} end {end}: Δχ² {delta} under 0.1 ms steps",
                p.name
            );
        }
    }
}
