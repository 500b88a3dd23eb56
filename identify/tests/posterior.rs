//! Posterior samples of the shared recordings' four-parameter fit: the draws are what the data
//! accept.
//!
//! 4000 draws (the default) of the posterior (ν, damping, both conductances): each determined combination
//! varies across them by no more than 3× its stated precision, ≥ 90 % of them have Δχ² below
//! the χ²(4) 95 % quantile, no more than 8 % lie outside a parameter's 95 % profile interval
//! (5 % for a normal posterior), the chains' diagnostics say they converged, and the stored Δχ² of draws re-simulated
//! independently is the Δχ² of their residuals.

use std::path::PathBuf;

use pouch_identify::command::cli::{FitOptions, run_fit};
use pouch_identify::mcmc::posterior::{chi2_95, sample_posterior};

fn shared(file: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../datasets/reference")
        .join(file)
}

#[test]
fn posterior_draws_are_what_the_shared_recordings_accept() {
    let opts = FitOptions::new(vec![shared("step_up.csv"), shared("step_down.csv")]);
    let (problem, fit) = run_fit(&opts).unwrap();
    let post = sample_posterior(&problem, &fit, 4000, 16, 1, |_, _| {}).unwrap();
    eprintln!("{}", post.table());
    let d = &post.diagnostics;
    assert!(post.samples >= 1000);
    assert!((0.15..0.9).contains(&d.acceptance), "{d:?}");
    assert!(d.r_hat.iter().all(|r| *r < 1.1), "{d:?}");
    // Δχ² below χ²(k) at 95 %.
    let k = fit.parameters.len();
    assert!(
        post.share_below_chi2_95 >= 0.9,
        "{}",
        post.share_below_chi2_95
    );
    let below = post.delta_chi2.iter().filter(|v| **v < chi2_95(k)).count();
    assert_eq!(below as f64 / post.samples as f64, post.share_below_chi2_95);
    // Determined combinations: spread across draws against the stated precision.
    assert!(!fit.combinations.is_empty());
    for c in &fit.combinations {
        let i = fit
            .parameters
            .iter()
            .position(|p| p.name == c.of[0])
            .unwrap();
        let j = fit
            .parameters
            .iter()
            .position(|p| p.name == c.of[1])
            .unwrap();
        let logs: Vec<f64> = post
            .draws
            .iter()
            .map(|d| d[i].ln() + c.exponent * d[j].ln())
            .collect();
        let m = logs.iter().sum::<f64>() / logs.len() as f64;
        let sd =
            (logs.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (logs.len() - 1) as f64).sqrt();
        eprintln!(
            "{}: spread {:.3} % across draws, stated ± {:.3} % (ratio {:.2})",
            c.expression,
            100.0 * sd,
            100.0 * c.relative_std_error,
            sd / c.relative_std_error
        );
        assert!(sd <= 3.0 * c.relative_std_error, "{}: {sd}", c.expression);
    }
    // Outside each 95 % profile interval: 5 % of the draws for a normal posterior; no more
    // than a few percent beyond that.
    for (k, p) in fit.parameters.iter().enumerate() {
        let out = post
            .draws
            .iter()
            .filter(|d| !(p.ci95[0]..=p.ci95[1]).contains(&d[k]))
            .count() as f64
            / post.samples as f64;
        eprintln!(
            "{}: {:.1} % of draws outside {:?}",
            p.name,
            100.0 * out,
            p.ci95
        );
        assert!(out <= 0.08, "{}: {out} outside {:?}", p.name, p.ci95);
    }
    // The stored Δχ² of a few draws against their residuals, simulated again.
    for idx in [0, post.samples / 3, post.samples - 1] {
        let theta: Vec<f64> = post.draws[idx].iter().map(|v| v.ln()).collect();
        let r = problem.residuals(&theta).unwrap();
        let chi = (r.iter().map(|v| v * v).sum::<f64>() - 2.0 * fit.cost) / fit.variance_scale;
        assert!(
            (chi.max(0.0) - post.delta_chi2[idx]).abs() < 1e-6 * (1.0 + chi.abs()),
            "draw {idx}: {chi} vs {}",
            post.delta_chi2[idx]
        );
    }
}
