//! The spectral-radius prediction of the sampled loop against the simulated classification on
//! the pouch pair (ideal sensors, so that only the sampling acts): both find the same side of
//! the limit in cases measured on either side of it.

use pouch_sim::RunStatus;
use pouch_sim::analysis::sampled_stability::predict;
use pouch_sim::config::study::Study;
use pouch_sim::run::closed_loop::{Scenario, TimeMode, simulate};
use pouch_sim::run::digital::DigitalSettings;

fn scenario(controller: &str, gains: &[(&str, f64)], ts: f64) -> Scenario {
    let study = Study::from_str(
        &format!("[run]\ntime = \"digital\"\n[[controller]]\nkind = \"{controller}\"\n"),
        "t.toml",
    )
    .unwrap();
    let mut s = study.scenario(0);
    for (k, v) in gains {
        s.controller.set_gain(k, *v).unwrap();
    }
    s.time = TimeMode::Digital(DigitalSettings::ideal(ts));
    s.step = s.step.min(ts);
    s
}

fn check(s: &Scenario, expect_stable: bool) {
    let p = predict(s, 2.0).unwrap();
    let o = simulate(s, |_| {});
    assert_eq!(
        p.stable(),
        expect_stable,
        "{:?} at ts {:?}: ρ = {}",
        s.controller,
        s.time,
        p.rho_max
    );
    assert_eq!(
        o.status == RunStatus::Ok,
        expect_stable,
        "{:?}: simulated {:?}",
        s.controller,
        o.status
    );
}

#[test]
fn simplified_observer_gain_limit_at_100_hz_lies_between_80_and_160() {
    check(&scenario("simplified", &[("alpha", 80.0)], 0.01), true);
    check(&scenario("simplified", &[("alpha", 160.0)], 0.01), false);
}

#[test]
fn nested_tracks_at_half_a_millisecond_and_not_at_five() {
    // (25) cancels the viscous mode c/M ≈ 1667 s⁻¹ through the sampled loop.
    check(&scenario("nested", &[], 0.0005), true);
    check(&scenario("nested", &[], 0.005), false);
}

#[test]
fn predictions_are_none_in_continuous_time() {
    let mut s = scenario("pid", &[], 0.01);
    s.time = TimeMode::Continuous;
    assert!(predict(&s, 1.0).is_none());
}

#[test]
fn predictions_are_none_beyond_the_longest_delay() {
    // 100 periods of latency are linearised, 150 are not (their cost grows with its cube).
    let mut s = scenario("pid", &[], 0.01);
    let TimeMode::Digital(mut d) = s.time else {
        unreachable!()
    };
    d.latency = 1.0;
    s.time = TimeMode::Digital(d);
    assert!(predict(&s, 5.0).is_some());
    d.latency = 1.5;
    s.time = TimeMode::Digital(d);
    assert!(predict(&s, 5.0).is_none());
}
