//! The spectral-radius prediction of the sampled loop against the simulated classification on
//! the pouch pair (ideal sensors, so that only the sampling acts): both find the same side of
//! the limit in cases measured on either side of it.

use pouch_sim::RunStatus;
use pouch_sim::analysis::sampled_stability::{predict, predict_all, same_nominal_run};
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

#[test]
fn one_nominal_run_for_cells_that_differ_in_time_mode_only() {
    // A gain map's cells along its ts and latency axes share the continuous-time run of their
    // operating points: each prediction is the one of the scenario alone, to the bit.
    let base = scenario("simplified", &[("alpha", 80.0)], 0.01);
    let with = |ts: f64, latency: f64| {
        let mut s = base.clone();
        let mut d = DigitalSettings::ideal(ts);
        d.latency = latency;
        s.time = TimeMode::Digital(d);
        s
    };
    let mut other_gain = with(0.01, 0.0);
    other_gain.controller.set_gain("alpha", 40.0).unwrap();
    let mut continuous = base.clone();
    continuous.time = TimeMode::Continuous;
    let cells = [
        with(0.02, 0.0),
        with(0.005, 0.0),
        with(0.01, 0.004),
        continuous,
        with(0.01, 2.0), // beyond the longest delay: no prediction
        other_gain,
        with(0.002, 0.0),
    ];
    assert!(same_nominal_run(&cells[0], &cells[4]));
    assert!(!same_nominal_run(&cells[4], &cells[5]));
    let refs: Vec<&Scenario> = cells.iter().collect();
    let together = predict_all(&refs, 2.0);
    let alone: Vec<_> = cells.iter().map(|s| predict(s, 2.0)).collect();
    assert_eq!(together.len(), cells.len());
    for (i, (t, a)) in together.iter().zip(&alone).enumerate() {
        match (t, a) {
            (Some(t), Some(a)) => {
                assert_eq!(t.rho_max.to_bits(), a.rho_max.to_bits(), "cell {i}");
                assert_eq!(t.rho_median.to_bits(), a.rho_median.to_bits(), "cell {i}");
                assert_eq!(
                    t.frequency_hz.to_bits(),
                    a.frequency_hz.to_bits(),
                    "cell {i}"
                );
                assert_eq!(t.points, a.points, "cell {i}");
            }
            (None, None) => {}
            _ => panic!("cell {i}: {t:?} together, {a:?} alone"),
        }
    }
    let predicted = together.iter().filter(|p| p.is_some()).count();
    assert_eq!(predicted, 5, "{together:?}");
    // The sampling period moves the prediction: the cells did not all read one answer.
    assert_ne!(together[0], together[1]);
}
