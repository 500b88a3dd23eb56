//! Properties the issue asks to be shown: observer rate, τ decay of `nested`, independence of
//! the integrator step, and the digital loop approaching continuous time.

mod common;

use common::{bundled, rel, rmse_from, run, slope, study};
use pouch_sim::RunStatus;
use pouch_sim::config::study::Study;
use pouch_sim::numeric::step_rule::LAMINAR_STEP;
use pouch_sim::run::closed_loop::{CONTINUOUS_SAMPLE, Scenario, TimeMode};
use pouch_sim::run::digital::DigitalSettings;
use pouch_sim::run::disturbance::Disturbance;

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

/// A fine step for the reference of the halving rule, s: 0.5 ms, within 0.01 % of 0.125 ms on
/// the runs below (measured with `examples/accuracy`).
const REFERENCE_STEP: f64 = 5e-4;

/// Mean RMSE of `s` at integrator step `step` (an upper bound on the engine's) over `seeds`:
/// each seed draws the sensor noise and, when the study's disturbance is `random`, the
/// disturbance too, as `pouch-mc` does per sample.
fn mean_rmse(study: &Study, s: &Scenario, seeds: std::ops::RangeInclusive<u64>, step: f64) -> f64 {
    let random = matches!(s.disturbance, Disturbance::Random { .. });
    let n = seeds.clone().count() as f64;
    seeds
        .map(|seed| {
            let mut s = Scenario { seed, ..s.clone() };
            if random {
                s.disturbance = study.disturbance(seed);
            }
            s.step = step;
            let (out, _) = run(&s);
            assert_ne!(out.status, RunStatus::Diverged);
            out.metrics.rmse_mm
        })
        .sum::<f64>()
        / n
}

#[test]
fn halving_the_automatic_step_changes_rmse_by_less_than_one_percent() {
    // MODEL.md §5, with the engine's own step h (the default laminar law: 2.5 ms in digital
    // time, four per 10 ms period, eight per 20 ms; the 1 ms sampling in continuous time): the
    // RMSE at h against h/2, and against a 0.5 ms reference — the second because a step that the
    // stability rule cuts in two anyway equals its half (a 10 ms step is taken as two of 5 ms on
    // these runs), and the halving alone would then pass for any step. Continuous: all three;
    // digital without noise: simplified and pid (nested at 100 Hz is a limit cycle, below), at
    // the rig's 10 ms and at gain_limits' longest period, 20 ms. With noisy pressure sensors
    // (rig_noise) any change of the integration flips sensor codes somewhere, so one run's RMSE
    // moves by up to 2 % even between 1 ms and 0.5 ms steps (measured): the rule is checked on
    // the mean over eight samples of noise and random disturbance (as pouch-mc draws them), for
    // all three. Checked once: with a 10 ms step (taken as two of 5 ms) rig_noise's nested
    // fails against the reference (+1.5 %), with 5 ms against its half (+1.3 %).
    let cases = [
        ("paper_sim.toml", None, 0..3, 1..=1),
        ("paper_rig.toml", None, 1..3, 1..=1),
        ("gain_limits.toml", Some(0.02), 1..3, 1..=1),
        ("rig_noise.toml", None, 0..3, 1..=8),
    ];
    for (name, ts, controllers, seeds) in cases {
        let study = bundled(name);
        for i in controllers {
            let mut s = study.scenario(i);
            if let (Some(ts), TimeMode::Digital(d)) = (ts, &mut s.time) {
                d.ts = ts;
            }
            let h = engine_step(&s);
            let at = |step: f64| mean_rmse(&study, &s, seeds.clone(), step);
            let (a, b, r) = (at(h), at(h / 2.0), at(REFERENCE_STEP));
            assert!(
                rel(a, b) < 0.01 && rel(a, r) < 0.01,
                "{name} (ts {ts:?}) controller {i}: RMSE {a} at h = {h} s, {b} at h/2, {r} at \
                 {REFERENCE_STEP} s"
            );
        }
    }
}

#[test]
fn the_engine_splits_a_control_period_into_the_fewest_equal_steps() {
    // n = the smallest count with T_s / n ≤ the longest step, whatever the rounding of the
    // times and of T_s / h: the engine's 2.5 ms, and a longest step of 10/3 ms given as it is
    // (0.01 / (0.01 / 3) must be 3 steps, not 4); the 1 ms sampling of continuous time stays.
    let text = "[run]\ntime = \"digital\"\nduration = 1.4\nt_on = 0.5\n\
                [[controller]]\nkind = \"simplified\"\n";
    let periods = [1e-3, 2e-3, 5e-3, 7e-3, 1e-2, 2e-2];
    let cases = [
        (None, [1, 1, 2, 3, 4, 8]),
        (Some(1e-2 / 3.0), [1, 1, 2, 3, 3, 6]),
    ];
    for (fixed, counts) in cases {
        for (ts, n) in periods.into_iter().zip(counts) {
            let mut s = study(text).scenario(0);
            let TimeMode::Digital(d) = &mut s.time else {
                unreachable!()
            };
            d.ts = ts;
            if let Some(h) = fixed {
                s.step = h;
                s.fixed_step = true;
            }
            let longest = fixed.unwrap_or(LAMINAR_STEP);
            // The table itself: n steps of ts / n fit the longest step, n − 1 would not.
            assert!(ts / n as f64 <= longest * (1.0 + 1e-12));
            assert!(n == 1 || ts / (n - 1) as f64 > longest);
            let (out, _) = run(&s);
            assert_ne!(out.status, RunStatus::Diverged, "ts {ts}");
            assert_eq!(
                out.steps,
                (1.4 / ts).round() as u64 * n,
                "ts {ts}, longest step {longest}: {n} steps per period"
            );
        }
    }
    let continuous = bundled("paper_sim.toml").scenario(0);
    assert_eq!(engine_step(&continuous), CONTINUOUS_SAMPLE);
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
    assert_eq!(engine_step(&loose.scenario(0)), LAMINAR_STEP);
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
fn digital_pid_regulating_at_one_encoder_step_keeps_the_rule() {
    // memory_1s's pid holds x = 0 against a random disturbance for 0.8 s with an RMSE of about
    // one encoder step (0.012 mm), its set points kicked by the velocity quanta (0.01 mm per
    // 10 ms times kd: 10 mbar). One run's RMSE moves by up to 20 % at 1–1.25 ms steps and 60 %
    // at 1.67–2.5 ms, as sensor codes flip, so the rule is checked on the mean over 200
    // samples of noise and disturbance (README, Numerical notes). With Cox–Matthews' stages it
    // moved +2.2 % at the engine's 2.5 ms and +5.3 % at 10/3 ms (then bounded here at 4 %);
    // with Krogstad's, measured: −0.48 % at 2.5 ms (−0.47 % against 1.25 ms), +0.05 % at
    // 5/3 ms, −1.8 % at 10/3 ms, which this bound fails.
    let study = bundled("memory_1s.toml");
    let s = study.scenario(2);
    assert_eq!(s.controller.kind(), pouch_sim::ControllerKind::Pid);
    let at = |step: f64| mean_rmse(&study, &s, 1..=200, step);
    let reference = at(1.25e-4);
    let third = at(1e-2 / 6.0);
    let h = engine_step(&s);
    let (engine, half) = (at(h), at(h / 2.0));
    assert!(
        rel(third, reference) < 0.01,
        "{third} at 5/3 ms, {reference}"
    );
    assert!(
        rel(engine, reference) < 0.01 && rel(engine, half) < 0.01,
        "{engine} at the engine's step, {half} at its half, {reference}"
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
