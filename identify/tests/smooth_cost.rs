//! The fit's cost is a smooth function of the parameters: at a fixed damping on the ν–conductance
//! ridge of the reference recordings, re-fits from five starts spread along the ridge agree.
//! (Without the sub-step floor they stopped in false minima: Δχ² 5.48 to 69.7 where the profile
//! is 2.83.)

use std::path::Path;

use pouch_identify::command::cli::{FitOptions, build_problem};
use pouch_identify::estimate::fit::{FIT_TOL, local_fit};

#[test]
fn refits_at_a_fixed_damping_agree_from_starts_along_the_ridge() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../datasets/reference");
    let opts = FitOptions::new(vec![data.join("step_up.csv"), data.join("step_down.csv")]);
    let problem = build_problem(&opts).expect("the reference problem");
    // Near the optimum (ν 4.40, c 78.2, C1 6.27e-11, C2 4.26e-11), damping held at 64.4: the
    // ridge ν·C2² = const, c/C1 = const, entered from ν at 0.7 … 1.3 times.
    let damping = 64.4f64;
    let costs: Vec<f64> = [0.7, 0.85, 1.0, 1.15, 1.3]
        .iter()
        .map(|f: &f64| {
            let theta = vec![
                (4.40 * f).ln(),
                damping.ln(),
                (6.27e-11 * damping / 78.2).ln(),
                (4.26e-11 / f.sqrt()).ln(),
            ];
            local_fit(&problem, theta, vec![1], FIT_TOL)
                .expect("simulates")
                .1
        })
        .collect();
    let (lo, hi) = costs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &c| {
            (a.min(c), b.max(c))
        });
    // 1e-3 in cost is 0.002 in Δχ² (variance scale ≈ 1).
    assert!(hi - lo < 1e-3, "re-fit costs {costs:?}");
}
