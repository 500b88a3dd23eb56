//! Properties the issue asks to be shown: observer rate, τ decay of `nested`, independence of
//! the integrator step, and the digital loop approaching continuous time.

mod common;

use common::{rel, rmse_from, run, slope, study};
use pouch_sim::RunStatus;
use pouch_sim::closed_loop::TimeMode;
use pouch_sim::digital::DigitalSettings;

#[test]
fn observer_converges_at_rate_alpha_for_a_constant_disturbance() {
    // Δ = F̂_tot − F_d obeys Δ̇ = −α Δ when Ḟ_d = 0 and model = plant (MODEL.md §3).
    for alpha in [10.0, 40.0] {
        let s = study(&format!(
            "[run]\nduration = 5.0\nt_on = 4.0\ntrajectory = \"hold\"\ndisturbance = \"constant\"\n\
             disturbance_amplitude = 0.15\n[[controller]]\nkind = \"nested\"\nalpha = {alpha}\n"
        ));
        let (out, samples) = run(&s.scenario(0));
        assert_eq!(out.status, RunStatus::Ok);
        let (t, log_delta): (Vec<f64>, Vec<f64>) = samples
            .iter()
            .filter(|x| x.t >= 4.0 && x.t <= 4.0 + 5.0 / alpha)
            .map(|x| (x.t, (x.fd_hat.unwrap() - 0.15).abs().ln()))
            .unzip();
        let rate = -slope(&t, &log_delta);
        assert!(
            rel(rate, alpha) < 1e-3,
            "fitted rate {rate} for α = {alpha}"
        );
    }
}

#[test]
fn nested_tau_decays_at_rate_k2() {
    // τ = ë + (K1 + K2) ė + K1 K2 e with ë from the true plant; the law imposes τ̇ = −K2 τ.
    let s = study(
        "[run]\nduration = 4.1\nt_on = 4.0\ntrajectory = \"hold\"\nhold_position = 0.002\n\
         disturbance = \"none\"\n[[controller]]\nkind = \"nested\"\nk1 = 320.0\nk2 = 360.0\nalpha = 40.0\n",
    );
    let scenario = s.scenario(0);
    let (out, samples) = run(&scenario);
    assert_eq!(out.status, RunStatus::Ok);
    assert_eq!(out.metrics.clamp_time_s, 0.0, "the law must act unclamped");
    let p = scenario.plant;
    let (k1, k2) = (320.0, 360.0);
    let (t, log_tau): (Vec<f64>, Vec<f64>) = samples
        .iter()
        .filter(|x| x.t >= 4.001 && x.t <= 4.02)
        .map(|x| {
            let g = p.geometry(x.x);
            let acc = (-p.damping * x.xdot + p.force(&g, x.p1, x.p2)) / p.mass;
            let (e, ed, edd) = (x.xd - x.x, -x.xdot, -acc);
            (x.t, (edd + (k1 + k2) * ed + k1 * k2 * e).abs().ln())
        })
        .unzip();
    let rate = -slope(&t, &log_tau);
    assert!(
        rel(rate, k2) < 1e-2,
        "fitted τ decay rate {rate}, K2 = {k2}"
    );
}

fn rmse_with_step(text: &str, index: usize, step: f64) -> f64 {
    let s = study(text);
    let mut scenario = s.scenario(index);
    scenario.step = step;
    let (out, _) = run(&scenario);
    assert_ne!(out.status, RunStatus::Diverged);
    out.metrics.rmse_mm
}

#[test]
fn halving_the_integrator_step_changes_rmse_by_less_than_one_percent() {
    let sim = include_str!("../../studies/paper_sim.toml");
    let rig = include_str!("../../studies/paper_rig.toml");
    // Continuous: all three; digital: simplified and pid (nested at 100 Hz is chaotic, below).
    for (name, text, step, controllers) in [
        ("continuous", sim, 1e-3, 0..3),
        ("digital", rig, 1e-3, 1..3),
    ] {
        for i in controllers {
            let a = rmse_with_step(text, i, step);
            let b = rmse_with_step(text, i, step / 2.0);
            assert!(
                rel(a, b) < 0.01,
                "{name} controller {i}: RMSE {a} at h, {b} at h/2"
            );
        }
    }
}

#[test]
fn digital_nested_at_100_hz_depends_on_the_step_through_its_limit_cycle() {
    // Known limitation, measured: (25) at 100 Hz with a 0.01 mm encoder chatters between the
    // clamps (velocity estimates in steps of 1 mm/s times 2K1K2 + K2² = 3.6e5), a limit cycle
    // in which a small change of the integration moves which sensor codes are crossed, so this
    // run's RMSE moves by up to ~1.5 % with the step (and not under a 1e-6 change of a
    // parameter, which moves it linearly). Not the explicit flow law's chatter at the regulator
    // pressure: with the flow integrated implicitly (an IMEX ARK3 experiment, branch
    // `ark3-experiment`) the RMSE moved as much (−1.4 % at 1 ms, −0.2 % at 0.25 ms against
    // 0.125 ms steps), and the two integrators' 0.125 ms results differ by 0.7 %. Bounded at 3 %.
    let rig = include_str!("../../studies/paper_rig.toml");
    let a = rmse_with_step(rig, 0, 1e-3);
    let b = rmse_with_step(rig, 0, 5e-4);
    let mut perturbed = study(rig).scenario(0);
    perturbed.step = 1e-3;
    perturbed.plant.mass *= 1.0 + 1e-6;
    let (out, _) = run(&perturbed);
    assert_eq!(
        out.status,
        RunStatus::Oscillating,
        "the chatter is a limit cycle"
    );
    assert!(
        rel(a, b) < 0.03,
        "halving the step moved the RMSE by {}",
        rel(a, b)
    );
    assert!(
        rel(out.metrics.rmse_mm, a) < 1e-6,
        "a 1e-6 change of M moved it by more"
    );
}

#[test]
fn digital_loop_approaches_continuous_time_as_the_period_shrinks() {
    let text = include_str!("../../studies/paper_sim.toml");
    let s = study(text);
    for i in 0..3 {
        let mut continuous = s.scenario(i);
        continuous.step = 1e-4;
        let (reference, _) = run(&continuous);
        let mut gaps = Vec::new();
        for ts in [1e-3, 2e-4, 5e-5] {
            let mut digital = continuous.clone();
            digital.time = TimeMode::Digital(DigitalSettings::ideal(ts));
            let (out, samples) = run(&digital);
            assert_eq!(out.status, RunStatus::Ok);
            // Compare like with like: the continuous metrics sample every 1 ms.
            let per_ms = (1e-3 / ts).round() as usize;
            let on_grid: Vec<_> = samples.iter().step_by(per_ms).copied().collect();
            gaps.push(rel(rmse_from(&on_grid, 4.0), reference.metrics.rmse_mm));
        }
        assert!(
            gaps[2] < gaps[0],
            "controller {i}: gaps {gaps:?} do not shrink"
        );
        assert!(
            gaps[2] < 0.01,
            "controller {i}: digital at 50 µs is {:.2} % off",
            gaps[2] * 100.0
        );
    }
}
