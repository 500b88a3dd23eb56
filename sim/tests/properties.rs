//! Properties the issue asks to be shown: observer rate, τ decay of `nested`, independence of
//! the integrator step, and the digital loop approaching continuous time.

mod common;

use common::{bundled, rel, rmse_from, run, slope, study};
use pouch_sim::RunStatus;
use pouch_sim::run::closed_loop::{CONTINUOUS_SAMPLE, Scenario, TimeMode};
use pouch_sim::run::digital::DigitalSettings;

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

/// The step the engine takes for `s`'s intervals (the control period or the 1 ms sampling).
fn engine_step(s: &Scenario) -> f64 {
    s.plant_step(match s.time {
        TimeMode::Digital(d) => d.ts,
        TimeMode::Continuous => CONTINUOUS_SAMPLE,
    })
}

/// RMSE of `s` at its engine step and at half of it, mean over sensor-noise seeds `seeds`.
fn rmse_at_step_and_half(s: &Scenario, seeds: std::ops::RangeInclusive<u64>) -> (f64, f64) {
    let h = engine_step(s);
    let mean_at = |step: f64| {
        let n = seeds.clone().count() as f64;
        seeds
            .clone()
            .map(|seed| {
                let mut s = Scenario { seed, ..s.clone() };
                s.step = step;
                let (out, _) = run(&s);
                assert_ne!(out.status, RunStatus::Diverged);
                out.metrics.rmse_mm
            })
            .sum::<f64>()
            / n
    };
    (mean_at(h), mean_at(h / 2.0))
}

#[test]
fn halving_the_automatic_step_changes_rmse_by_less_than_one_percent() {
    // MODEL.md §5, with the engine's own step (the default laminar law: 2.5 ms in digital
    // time, the 1 ms sampling in continuous time). Continuous: all three; digital without
    // noise: simplified and pid (nested at 100 Hz is a limit cycle, below). With noisy pressure
    // sensors (rig_noise) any change of the integration flips sensor codes somewhere, so one
    // run's RMSE moves by up to 1.4 % even between 1 ms and 0.5 ms steps (measured, with the
    // pure law too): the rule is checked on the mean over eight noise seeds, for all three.
    let cases = [
        ("paper_sim.toml", 0..3, 1..=1),
        ("paper_rig.toml", 1..3, 1..=1),
        ("rig_noise.toml", 0..3, 1..=8),
    ];
    for (name, controllers, seeds) in cases {
        let study = bundled(name);
        for i in controllers {
            let s = study.scenario(i);
            let (a, b) = rmse_at_step_and_half(&s, seeds.clone());
            assert!(
                rel(a, b) < 0.01,
                "{name} controller {i}: RMSE {a} at h = {} s, {b} at h/2",
                engine_step(&s)
            );
        }
    }
}

#[test]
fn the_engine_step_per_bundled_study() {
    // A snapshot: the step the engine takes and the integrator steps of each bundled study's
    // nominal runs, per controller (digital time: 2.5 ms with the default laminar law, four
    // per 10 ms period; continuous time: the 1 ms sampling; the pure law falls back to 1 ms).
    let counts: Vec<(String, f64, Vec<u64>)> = [
        "paper_sim.toml",
        "paper_uncertainty.toml",
        "paper_rig.toml",
        "rig_noise.toml",
        "gain_limits.toml",
    ]
    .iter()
    .map(|name| {
        let study = bundled(name);
        let steps = (0..study.controllers.len())
            .map(|i| run(&study.scenario(i)).0.steps)
            .collect();
        (name.to_string(), engine_step(&study.scenario(0)), steps)
    })
    .collect();
    let want: Vec<(String, f64, Vec<u64>)> = SNAPSHOT
        .iter()
        .map(|(n, h, s)| (n.to_string(), *h, s.to_vec()))
        .collect();
    assert_eq!(counts, want);
    let mut pure = bundled("paper_rig.toml").scenario(2);
    pure.plant.laminar_ratio = 1.0;
    pure.model.laminar_ratio = 1.0;
    assert_eq!(engine_step(&pure), 1e-3);
    assert_eq!(run(&pure).0.steps, 22_000);
    // `[solver] step` is an upper bound.
    let capped = study(
        "[run]\ntime = \"digital\"\n[solver]\nstep = 0.001\n[[controller]]\nkind = \"pid\"\n",
    );
    assert_eq!(engine_step(&capped.scenario(0)), 1e-3);
    let loose =
        study("[run]\ntime = \"digital\"\n[solver]\nstep = 0.1\n[[controller]]\nkind = \"pid\"\n");
    assert_eq!(engine_step(&loose.scenario(0)), 2.5e-3);
}

/// Bundled study, the engine's step (s) and the integrator steps per controller.
const SNAPSHOT: [(&str, f64, &[u64]); 5] = [
    ("paper_sim.toml", 1e-3, &[22_000, 22_000, 22_000]),
    ("paper_uncertainty.toml", 1e-3, &[22_000, 22_000, 22_000]),
    ("paper_rig.toml", 2.5e-3, &[8_800, 8_800, 8_800]),
    ("rig_noise.toml", 2.5e-3, &[8_800, 8_800, 8_800]),
    ("gain_limits.toml", 2.5e-3, &[8_800, 8_800, 8_800]),
];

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
