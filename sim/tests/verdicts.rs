//! Run verdicts that mean what a user reads (crate::analysis::classify): a sine reference's forced
//! response is not a limit cycle, a real limit cycle stays one under any reference, and a loop
//! that barely acts is not `ok`. The rig of `studies/paper_rig.toml` (100 Hz, 0.01 mm encoder,
//! 14-bit pressure sensors, 12-bit DAC), Table 2 gains.

mod common;

use common::{bundled, study};
use pouch_sim::config::study::Study;
use pouch_sim::run::closed_loop::simulate;
use pouch_sim::{ControllerKind, RunStatus};

fn rig_text() -> String {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies/paper_rig.toml");
    std::fs::read_to_string(path).unwrap()
}

/// The rig study with a sine reference of `frequency` Hz (1 mm) instead of the cubic.
fn rig_with_sine(frequency: f64) -> Study {
    let text = rig_text().replace(
        "trajectory = \"cubic\"",
        &format!("trajectory = \"sine\"\nfrequency = {frequency}"),
    );
    assert!(text.contains("sine"));
    study(&text)
}

fn status_of(s: &Study, kind: ControllerKind) -> (RunStatus, f64, f64, f64) {
    let i = s.controllers.iter().position(|c| c.kind() == kind).unwrap();
    let o = simulate(&s.scenario(i), |_| {});
    (
        o.status,
        o.metrics.rmse_mm,
        o.oscillation.error_rms_mm,
        o.oscillation.frequency_hz,
    )
}

#[test]
fn simplified_and_pid_track_a_sine_reference_without_oscillating() {
    for f in [0.05, 0.5] {
        let s = rig_with_sine(f);
        for kind in [ControllerKind::Simplified, ControllerKind::Pid] {
            let (status, rmse, residual, _) = status_of(&s, kind);
            // Measured at 0.5 Hz: residual 0.003 (simplified) and 0.006 mm (pid) against the
            // 0.01 mm threshold; RMSE 0.046 and 0.125 mm against 0.3 · 0.707 mm.
            assert_eq!(status, RunStatus::Ok, "{kind:?} at {f} Hz: rmse {rmse}");
            assert!(residual < 0.008, "{kind:?} at {f} Hz: residual {residual}");
            assert!(rmse < 0.2, "{kind:?} at {f} Hz: rmse {rmse}");
        }
    }
}

#[test]
fn nested_at_100_hz_oscillates_under_a_cubic_and_a_sine_reference() {
    let cubic = bundled("paper_rig.toml");
    for (what, s) in [
        ("cubic", cubic),
        ("sine 0.05 Hz", rig_with_sine(0.05)),
        ("sine 0.5 Hz", rig_with_sine(0.5)),
    ] {
        let (status, _, residual, hz) = status_of(&s, ControllerKind::Nested);
        // The ~16 Hz chatter between the clamps, 0.08–0.09 mm RMS: far from the reference.
        assert_eq!(status, RunStatus::Oscillating, "{what}");
        assert!(residual > 0.04, "{what}: {residual}");
        assert!((10.0..25.0).contains(&hz), "{what}: {hz} Hz");
    }
}

#[test]
fn a_loop_that_barely_acts_tracks_poorly_and_table_2_pid_is_ok() {
    let rig = bundled("paper_rig.toml");
    let (status, rmse, _, _) = status_of(&rig, ControllerKind::Pid);
    assert_eq!(status, RunStatus::Ok, "Table 2 PID at 100 Hz: rmse {rmse}");
    // A PID with a fiftieth of Table 2's kp and nothing else: the block barely follows.
    let weak = study(
        &rig_text()
            .replace("kp = 0.1", "kp = 0.002")
            .replace("ki = 0.05", "ki = 0.0")
            .replace("kd = 0.01", "kd = 0.0"),
    );
    let i = weak
        .controllers
        .iter()
        .position(|c| c.kind() == ControllerKind::Pid)
        .unwrap();
    let o = simulate(&weak.scenario(i), |_| {});
    assert_eq!(o.status, RunStatus::PoorTracking, "{o:?}");
    assert!(
        o.metrics.rmse_mm > 0.3 * o.metrics.reference_rms_mm,
        "{:?}",
        o.metrics
    );
    // The cubic's RMS from t_on (hand integral of its pieces over [4, 22] s: ≈ 0.76 mm).
    assert!(
        (o.metrics.reference_rms_mm - 0.76).abs() < 0.02,
        "{}",
        o.metrics.reference_rms_mm
    );
}
