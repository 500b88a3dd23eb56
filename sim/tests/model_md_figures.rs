//! The figures of MODEL.md §9 (an independent implementation), reproduced: those for the
//! article's pure (17) (`laminar_ratio = 1`, plant and model) and those for the default laminar
//! branch of §2.1.

mod common;

use common::{bundled, rel, rmse_from, run};
use pouch_sim::controller::{ControllerSpec, NestedGains};
use pouch_sim::model::params::Plant;
use pouch_sim::model::units::mbar_gauge_to_pa;
use pouch_sim::run::disturbance::Disturbance;
use pouch_sim::run::open_loop::simulate_open_loop;
use pouch_sim::{ControllerKind, RunStatus, Scenario};

/// Within a few percent, allowing for the two significant digits MODEL.md prints.
fn close(ours: f64, theirs: f64, what: &str) {
    assert!(
        rel(ours, theirs) < 0.06,
        "{what}: {ours:.4e} vs MODEL.md {theirs:.4e}"
    );
}

/// `s` with the article's pure (17) in the plant and the model (`laminar_ratio = 1`).
fn pure(mut s: Scenario) -> Scenario {
    s.plant.laminar_ratio = 1.0;
    s.model.laminar_ratio = 1.0;
    s
}

#[test]
fn continuous_table_1_runs_match_section_9() {
    let study = bundled("paper_sim.toml");
    for (i, c) in study.controllers.iter().enumerate() {
        let (out, samples) = run(&pure(study.scenario(i)));
        assert_eq!(out.status, RunStatus::Ok);
        let (from_4_5, from_4) = match c.kind() {
            ControllerKind::Nested => (1.1e-4, 0.0093),
            ControllerKind::Simplified => (3.4e-3, 0.014),
            ControllerKind::Pid => (6.5e-2, 0.067),
        };
        close(
            rmse_from(&samples, 4.5),
            from_4_5,
            &format!("{} RMSE t ≥ 4.5 s", c.kind()),
        );
        close(
            out.metrics.rmse_mm,
            from_4,
            &format!("{} RMSE t ≥ 4 s", c.kind()),
        );
        close(
            out.metrics.max_error_mm,
            0.319,
            &format!("{} max |e|", c.kind()),
        );
        // The maximum error is the drift at the enable time.
        let at_on = samples.iter().find(|s| s.t >= 4.0 - 1e-9).unwrap();
        assert!(((at_on.xd - at_on.x) * 1e3).abs() >= out.metrics.max_error_mm - 1e-9);
    }
}

#[test]
fn nested_with_alpha_10_matches_section_9() {
    let study = bundled("paper_sim.toml");
    let mut s = pure(study.scenario(0));
    s.controller = ControllerSpec::Nested(NestedGains {
        k1: 320.0,
        k2: 360.0,
        alpha: 10.0,
    });
    let (_, samples) = run(&s);
    close(
        rmse_from(&samples, 4.5),
        4.4e-4,
        "nested α = 10, RMSE t ≥ 4.5 s",
    );
}

#[test]
fn open_loop_step_matches_section_9() {
    for laminar_ratio in [1.0, 0.999] {
        let p = Plant {
            laminar_ratio,
            ..Plant::default()
        };
        let x_mm = open_loop_x_at_3_s(&p);
        assert!(
            (x_mm - 5.420).abs() < 0.005,
            "laminar_ratio {laminar_ratio}: x(3 s) = {x_mm} mm"
        );
    }
}

/// Open loop from 150/150 mbar, step to 30/350 mbar at 0.5 s: x(3 s), mm.
fn open_loop_x_at_3_s(p: &Plant) -> f64 {
    let pa = |m| mbar_gauge_to_pa(m, p.p_atm);
    let schedule = [(0.0, [pa(150.0), pa(150.0)]), (0.5, [pa(30.0), pa(350.0)])];
    let y0 = [0.0, 0.0, pa(150.0), pa(150.0)];
    let out = simulate_open_loop(
        p,
        0.0,
        y0,
        &schedule,
        &[3.0],
        &Disturbance::None,
        1e-3,
        |_| 1,
    )
    .unwrap();
    out[0][0] * 1e3
}

#[test]
fn digital_pid_matches_the_section_9_anchor() {
    let study = bundled("paper_rig.toml");
    let i = study.find_controller("pid").unwrap();
    let (out, _) = run(&pure(study.scenario(i)));
    assert_eq!(out.status, RunStatus::Ok);
    close(out.metrics.rmse_mm, 0.069, "digital pid RMSE t ≥ 4 s");
}

#[test]
fn continuous_table_1_runs_with_the_laminar_law_match_section_9() {
    let study = bundled("paper_sim.toml");
    assert_eq!(study.plant.laminar_ratio, 0.999, "the default law");
    for (i, c) in study.controllers.iter().enumerate() {
        let (out, _) = run(&study.scenario(i));
        assert_eq!(out.status, RunStatus::Ok);
        let from_4 = match c.kind() {
            ControllerKind::Nested => 0.0094,
            ControllerKind::Simplified => 0.0150,
            ControllerKind::Pid => 0.0671,
        };
        close(
            out.metrics.rmse_mm,
            from_4,
            &format!("laminar {} RMSE t ≥ 4 s", c.kind()),
        );
    }
}

#[test]
fn digital_table_2_runs_with_the_laminar_law_match_section_9() {
    // The rig's defaults of §5 (0.01 mm encoder, 14-bit sensors, 12-bit DAC) at 100 Hz, with
    // the engine's automatic step.
    let study = bundled("paper_rig.toml");
    assert_eq!(study.plant.laminar_ratio, 0.999, "the default law");
    for (i, c) in study.controllers.iter().enumerate() {
        let (out, _) = run(&study.scenario(i));
        let (want, status) = match c.kind() {
            // A limit cycle between the clamps.
            ControllerKind::Nested => (0.092, RunStatus::Oscillating),
            ControllerKind::Simplified => (0.0176, RunStatus::Ok),
            ControllerKind::Pid => (0.0682, RunStatus::Ok),
        };
        assert_eq!(out.status, status, "{}", c.kind());
        close(
            out.metrics.rmse_mm,
            want,
            &format!("laminar digital {} RMSE t ≥ 4 s", c.kind()),
        );
    }
}
