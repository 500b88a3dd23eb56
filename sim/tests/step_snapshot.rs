//! Snapshot of the integrator's statistics (as diffsol keeps its solvers'): for every bundled
//! study in `studies/` and each of its controllers, the nominal run's status, RMSE, integrator
//! step count (every step, stability sub-steps included: the engine counts no other kind) and
//! stroke-end contacts, held in `step_snapshot.txt` beside this file. A change of step control,
//! of the drivers or of the arithmetic shows as a failure that names the study and controller,
//! instead of passing silently.
//!
//! Besides the bundled studies' nominal runs, a few variants walk the paths those leave out:
//! parameter cycling (MODEL.md §6) in continuous and digital time, a push against a stroke end
//! (stability sub-steps, contacts, a divergence), a regulator lag with latency
//! and sensor noise (§5), and the batched driver (`simulate_batch`, which must give the same).
//!
//! RMSEs are compared to the last bit (`{:?}` prints the shortest string that reads back as the
//! same `f64`). The file was recorded on x86-64 Linux; a platform whose `exp`/`sin` differ in the
//! last bit would fail here, loudly: check the differences, then rewrite the file with
//! `POUCH_UPDATE_SNAPSHOT=1 cargo test -p pouch-sim --test step_snapshot`.
mod common;

use common::bundled;
use pouch_sim::closed_loop::{Scenario, simulate, simulate_batch};
use pouch_sim::disturbance::Disturbance;
use pouch_sim::{RunOutcome, TimeMode};

const SNAPSHOT: &str = "step_snapshot.txt";

/// Every bundled study, in file-name order.
fn bundled_studies() -> Vec<String> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .expect("studies/")
        .filter_map(|e| {
            let name = e.ok()?.file_name().into_string().ok()?;
            name.ends_with(".toml").then_some(name)
        })
        .collect();
    names.sort();
    names
}

/// `(study, variant, controller, scenario)` for every line of the snapshot.
fn cases() -> Vec<(String, &'static str, String, Scenario)> {
    let mut out = Vec::new();
    for name in bundled_studies() {
        let study = bundled(&name);
        for c in 0..study.controllers.len() {
            let s = study.scenario(c);
            let kind = format!("{:?}[{c}]", s.controller.kind()).to_lowercase();
            if name == "paper_sim.toml" || name == "paper_rig.toml" {
                let mut cycled = s.clone();
                cycled.cycling = 0.1;
                out.push((name.clone(), "cycling=0.1", kind.clone(), cycled));
                // Far beyond what the pouches hold: stability sub-steps at a stroke end.
                let mut pushed = s.clone();
                pushed.disturbance = Disturbance::Constant(60.0);
                out.push((name.clone(), "push=60N", kind.clone(), pushed));
            }
            if name == "paper_rig.toml" {
                let mut lag = s.clone();
                if let TimeMode::Digital(d) = &mut lag.time {
                    d.regulator_tau = 0.02;
                    d.latency = 0.003;
                    d.position_noise = 0.005;
                    d.pressure_noise = 0.5;
                }
                out.push((name.clone(), "lag+latency+noise", kind.clone(), lag));
            }
            out.push((name.clone(), "nominal", kind, s));
        }
    }
    out
}

fn line(study: &str, variant: &str, controller: &str, o: &RunOutcome) -> String {
    format!(
        "{study} {variant} {controller} status={:?} rmse_mm={:?} steps={} contacts={}",
        o.status, o.metrics.rmse_mm, o.steps, o.stroke_contacts
    )
}

fn snapshot_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join(SNAPSHOT)
}

/// Fails, naming every run whose line differs from the snapshot's.
fn check(now: &[String]) {
    let recorded = std::fs::read_to_string(snapshot_path()).expect("tests/step_snapshot.txt");
    let recorded: Vec<&str> = recorded.lines().collect();
    let key = |l: &str| l.split(' ').take(3).collect::<Vec<_>>().join(" ");
    let mut diffs = Vec::new();
    for l in now {
        match recorded.iter().find(|r| key(r) == key(l)) {
            Some(r) if r == l => {}
            Some(r) => diffs.push(format!("{}:\n  was {r}\n  now {l}", key(l))),
            None => diffs.push(format!("{}: not in the snapshot\n  now {l}", key(l))),
        }
    }
    for r in &recorded {
        if !now.iter().any(|l| key(l) == key(r)) {
            diffs.push(format!("{}: in the snapshot, no longer run", key(r)));
        }
    }
    assert!(
        diffs.is_empty(),
        "{} of {} runs changed (study variant controller):\n{}",
        diffs.len(),
        now.len(),
        diffs.join("\n")
    );
}

#[test]
fn bundled_studies_keep_their_rmse_and_step_counts() {
    let cases = cases();
    assert!(
        cases.len() >= 21,
        "{} cases: a bundled study went missing",
        cases.len()
    );
    let now: Vec<String> = cases
        .iter()
        .map(|(study, variant, controller, s)| {
            line(study, variant, controller, &simulate(s, |_| {}))
        })
        .collect();
    if std::env::var_os("POUCH_UPDATE_SNAPSHOT").is_some() {
        std::fs::write(snapshot_path(), now.join("\n") + "\n").expect("write the snapshot");
        eprintln!("wrote {}", snapshot_path().display());
        return;
    }
    check(&now);
}

/// The same runs in batches ([`simulate_batch`]): each run as the first lane of a batch of
/// four (with copies of itself in the other lanes, so that every variant, the regulator lag
/// and the stroke-end push included, is batched; only cycling runs alone).
#[test]
#[cfg_attr(
    not(pouch_batches),
    ignore = "this CPU has no AVX2: batches run alone, so lane i == run alone would compare a run with itself"
)]
fn batched_runs_keep_the_same_rmse_and_step_counts() {
    pouch_sim::lanes::require_batches();
    let now: Vec<String> = cases()
        .into_iter()
        .map(|(study, variant, controller, s)| {
            let batch = simulate_batch(&[s.clone(), s.clone(), s.clone(), s]);
            let lines: Vec<String> = batch
                .iter()
                .map(|b| line(&study, variant, &controller, b))
                .collect();
            assert!(lines.iter().all(|l| *l == lines[0]), "{lines:#?}");
            lines[0].clone()
        })
        .collect();
    check(&now);
}
