//! Batched runs ([`simulate_batch`], four plants in lockstep) are bit-for-bit the runs alone.
//! They share the drivers with the runs alone (one code over the lane type), so these tests
//! check the lanes' bookkeeping (grouping by sub-step count, failures, idle lanes) and the
//! vector arithmetic. Without AVX2 a batch runs alone: the tests are then ignored, saying so
//! (`build.rs`, [`pouch_sim::numeric::lanes::require_batches`]).
mod common;

use common::bundled;
use pouch_sim::run::closed_loop::{Scenario, simulate, simulate_batch};
use pouch_sim::run::disturbance::Disturbance;
use pouch_sim::{RunStatus, TimeMode};

/// The rig study's three controllers on plants off by a few percent, a diverging run among
/// them, and an odd count so that the last batch is partly empty.
fn scenarios() -> Vec<Scenario> {
    let study = bundled("paper_rig.toml");
    let mut out = Vec::new();
    for k in 0..7 {
        for c in 0..study.controllers.len() {
            let mut s = study.scenario(c);
            let f = 1.0 + 0.03 * (k as f64 - 3.0);
            s.plant.mass *= f;
            s.plant.damping /= f;
            s.plant.kappa1 *= 2.0 - f;
            s.seed = k;
            if k == 5 {
                s.disturbance = Disturbance::Constant(0.3);
            }
            if k == 5 && c == 1 {
                // An α far beyond the sampled-loop limit: the block hits a stroke end.
                s.controller.set_gain("alpha", 2000.0).unwrap();
            }
            out.push(s);
        }
    }
    out.truncate(out.len() - 2);
    out
}

#[test]
#[cfg_attr(
    not(pouch_batches),
    ignore = "this CPU has no AVX2: batches run alone, so lane i == run alone would compare a run with itself"
)]
fn batched_runs_equal_runs_alone_bit_for_bit() {
    pouch_sim::numeric::lanes::require_batches();
    let scenarios = scenarios();
    assert!(matches!(scenarios[0].time, TimeMode::Digital(_)));
    let batched = simulate_batch(&scenarios);
    assert_eq!(batched.len(), scenarios.len());
    let mut statuses = Vec::new();
    for (s, b) in scenarios.iter().zip(&batched) {
        let alone = simulate(s, |_| {});
        // Debug prints every f64 to the last bit (and NaN equal to NaN, unlike `==`).
        assert_eq!(format!("{alone:?}"), format!("{b:?}"), "{:?}", s.controller);
        statuses.push(alone.status);
    }
    assert!(statuses.contains(&RunStatus::Diverged), "{statuses:?}");
    assert!(statuses.contains(&RunStatus::Ok), "{statuses:?}");
}

#[test]
#[cfg_attr(
    not(pouch_batches),
    ignore = "this CPU has no AVX2: batches run alone, so lane i == run alone would compare a run with itself"
)]
fn batches_with_latency_and_sensor_noise_equal_runs_alone() {
    pouch_sim::numeric::lanes::require_batches();
    // A latency that lands set points between updates (intervals split mid-period) and noisy
    // sensors with a seed per lane.
    let study = bundled("paper_rig.toml");
    let scenarios: Vec<Scenario> = (0..6)
        .map(|k| {
            let mut s = study.scenario(k % 3);
            if let TimeMode::Digital(d) = &mut s.time {
                d.latency = 0.003;
                d.position_noise = 0.005;
                d.pressure_noise = 0.5;
            }
            s.seed = 11 + k as u64;
            s
        })
        .collect();
    for (s, b) in scenarios.iter().zip(simulate_batch(&scenarios)) {
        assert_eq!(format!("{:?}", simulate(s, |_| {})), format!("{b:?}"));
    }
}

#[test]
#[cfg_attr(
    not(pouch_batches),
    ignore = "this CPU has no AVX2: batches run alone, so lane i == run alone would compare a run with itself"
)]
fn batches_fall_back_to_single_runs_where_lanes_cannot_be_shared() {
    pouch_sim::numeric::lanes::require_batches();
    let study = bundled("paper_rig.toml");
    let mut a = study.scenario(1);
    a.cycling = 0.1;
    let b = study.scenario(2);
    let continuous = bundled("paper_sim.toml").scenario(0);
    let scenarios = vec![a.clone(), b.clone(), continuous.clone(), a, b];
    let batched = simulate_batch(&scenarios);
    for (s, out) in scenarios.iter().zip(&batched) {
        assert_eq!(format!("{:?}", simulate(s, |_| {})), format!("{out:?}"));
    }
}

/// Continuous-time runs (the controller inside the right-hand side of every lane): each
/// controller of the simulation study on plants and disturbances off by a few percent, a run
/// that hits a stroke end among them, and an odd count; grouped as `pouch-mc` groups them
/// (one controller per batch).
#[test]
#[cfg_attr(
    not(pouch_batches),
    ignore = "this CPU has no AVX2: batches run alone, so lane i == run alone would compare a run with itself"
)]
fn continuous_batches_equal_runs_alone_bit_for_bit() {
    pouch_sim::numeric::lanes::require_batches();
    let study = bundled("paper_sim.toml");
    let mut statuses = Vec::new();
    for c in 0..study.controllers.len() {
        let scenarios: Vec<Scenario> = (0..6)
            .map(|k| {
                let mut s = study.scenario(c);
                let f = 1.0 + 0.04 * (k as f64 - 2.5);
                s.plant.mass *= f;
                s.plant.damping /= f;
                s.plant.conductance2 *= 2.0 - f;
                if k == 3 {
                    s.disturbance = Disturbance::Constant(0.2);
                }
                if k == 4 {
                    // Far beyond what the pouches can hold: the block reaches a stroke end.
                    s.disturbance = Disturbance::Constant(60.0);
                }
                s
            })
            .collect();
        let batched = simulate_batch(&scenarios);
        assert_eq!(batched.len(), scenarios.len());
        for (s, b) in scenarios.iter().zip(&batched) {
            let alone = simulate(s, |_| {});
            assert_eq!(format!("{alone:?}"), format!("{b:?}"), "{:?}", s.controller);
            statuses.push(alone.status);
        }
        if c < 2 {
            // c/M off by ±20 % straddles the stability rule's threshold for the laws that
            // leave the damping mode explicit: lanes of one batch take different sub-steps.
            let steps: Vec<u64> = batched[..4].iter().map(|o| o.steps).collect();
            assert!(steps.iter().any(|&n| n != steps[0]), "{steps:?}");
        }
    }
    assert!(statuses.contains(&RunStatus::Diverged), "{statuses:?}");
    assert!(statuses.contains(&RunStatus::Ok), "{statuses:?}");
}

/// Runs that blow up or stiffen without bound (issue 15: a 1e6 N disturbance, and `nu` drawn
/// from a lognormal with σ = 50 hung `pouch-mc run` while `trace` returned) end as `diverged`
/// in a batch exactly as alone, after a bounded number of steps, in digital and continuous time.
#[test]
#[cfg_attr(
    not(pouch_batches),
    ignore = "this CPU has no AVX2: batches run alone, so lane i == run alone would compare a run with itself"
)]
fn runaway_runs_end_as_diverged_in_batches_as_alone() {
    pouch_sim::numeric::lanes::require_batches();
    for study in ["paper_rig.toml", "paper_sim.toml"] {
        let study = bundled(study);
        let mut scenarios = Vec::new();
        for c in 0..study.controllers.len() {
            for k in 0..4 {
                let mut s = study.scenario(c);
                match k {
                    0 => s.disturbance = Disturbance::Constant(1e6),
                    1 => s.plant.nu *= 1e40,
                    2 => s.plant.nu /= 1e40,
                    _ => {}
                }
                scenarios.push(s);
            }
        }
        let batched = simulate_batch(&scenarios);
        for (i, (s, b)) in scenarios.iter().zip(&batched).enumerate() {
            let alone = simulate(s, |_| {});
            assert_eq!(format!("{alone:?}"), format!("{b:?}"), "{:?}", s.controller);
            // A batch of one (what `pouch-mc run --samples 1` runs): the other lanes idle.
            let single = simulate_batch(std::slice::from_ref(s));
            assert_eq!(format!("{alone:?}"), format!("{:?}", single[0]));
            // 22 000 one-millisecond chunks, a few sub-steps each where a run is stiff: a
            // runaway run must not take more than a normal one's order of steps.
            assert!(b.steps < 200_000, "{i}: {} steps", b.steps);
            if i % 4 < 2 {
                assert_eq!(b.status, RunStatus::Diverged, "{i}: {b:?}");
            }
            if i % 4 == 3 {
                assert_ne!(b.status, RunStatus::Diverged, "{i}: {b:?}");
            }
        }
    }
}

/// Regulator lags (their outputs are states: the whole state's steps under held set points)
/// batch too: four lanes with the same lag, plants off by a few percent, equal the runs alone.
#[test]
#[cfg_attr(
    not(pouch_batches),
    ignore = "this CPU has no AVX2: batches run alone, so lane i == run alone would compare a run with itself"
)]
fn batches_with_regulator_lag_equal_runs_alone() {
    pouch_sim::numeric::lanes::require_batches();
    let study = bundled("paper_rig.toml");
    let scenarios: Vec<Scenario> = (0..7)
        .map(|k| {
            let mut s = study.scenario(k % 3);
            if let TimeMode::Digital(d) = &mut s.time {
                d.regulator_tau = 0.02;
                d.latency = 0.003;
            }
            s.plant.mass *= 1.0 + 0.03 * (k as f64 - 3.0);
            if k == 5 {
                s.disturbance = Disturbance::Constant(60.0);
            }
            s
        })
        .collect();
    let mut statuses = Vec::new();
    for (s, b) in scenarios.iter().zip(simulate_batch(&scenarios)) {
        let alone = simulate(s, |_| {});
        assert_eq!(format!("{alone:?}"), format!("{b:?}"), "{:?}", s.controller);
        statuses.push(alone.status);
    }
    assert!(statuses.contains(&RunStatus::Ok), "{statuses:?}");
}

#[test]
#[cfg_attr(
    not(pouch_batches),
    ignore = "this CPU has no AVX2: batches run alone, so lane i == run alone would compare a run with itself"
)]
fn random_disturbances_of_each_lane_equal_runs_alone_bit_for_bit() {
    pouch_sim::numeric::lanes::require_batches();
    // Each sample its own random disturbance (as in a study), digital and continuous; one lane
    // of the last batch with another knot spacing, so it takes the lane-by-lane path.
    for file in ["paper_rig.toml", "paper_sim.toml"] {
        let study = bundled(file);
        let scenarios: Vec<Scenario> = (0..8u64)
            .map(|k| {
                let mut s = study.scenario(2);
                let spacing = if k == 6 { 0.3 } else { 0.5 };
                s.disturbance = Disturbance::random(0.2, 0.2, spacing, 22.0, 11 + k);
                s
            })
            .collect();
        for (s, b) in scenarios.iter().zip(&simulate_batch(&scenarios)) {
            let alone = simulate(s, |_| {});
            assert_eq!(format!("{alone:?}"), format!("{b:?}"), "{file}");
        }
    }
}
