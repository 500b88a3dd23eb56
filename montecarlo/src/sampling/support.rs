//! What a study's distributions can draw: every plant parameter's draws, alone and together,
//! must make a valid plant whose stroke holds the reference — checked at the ends of each
//! distribution (its values at probability `SUPPORT_TAIL`, 1e-9, from either end), so that whether a
//! study runs never depends on the seed or the sample count. A refusal says how much of the
//! distribution is inadmissible.

use pouch_sim::config::study::Study;

use crate::sampling::distribution::Dist;

/// Probability left in each tail when checking what a distribution can draw.
const SUPPORT_TAIL: f64 = 1e-9;

/// Refuses a distribution of plant parameter `name` whose draws can leave the parameter's
/// admissible range: its values at probability [`SUPPORT_TAIL`] and `1 − SUPPORT_TAIL` (the
/// ends of a uniform, ±6σ of a normal) must each make a valid plant with the study's other
/// values, whose stroke holds the reference. Otherwise whether the study runs would depend on
/// the seed and the sample count. Jointly: [`check_joint_support`].
pub(crate) fn check_support(study: &Study, name: &str, dist: &Dist) -> Result<(), String> {
    for lower in [true, false] {
        let at = |share: f64| dist.quantile(if lower { share } else { 1.0 - share });
        if let Err(e) = plant_with(study, [(name, at(SUPPORT_TAIL))]) {
            let share = invalid_share(|share| plant_with(study, [(name, at(share))]).is_err());
            let end = if lower { "lowest" } else { "highest" };
            return Err(format!(
                "{share} of its draws (the {end}): {e}; narrow it, or bound it (`low`/`high` \
                 of a uniform or truncated_normal)"
            ));
        }
    }
    Ok(())
}

/// How much of a distribution's tail is inadmissible, in words: the tail share where
/// `invalid(share)` (the value at that share from the end) turns valid, by bisection between
/// [`SUPPORT_TAIL`] (invalid) and the median; "at least half" when the median is invalid too.
fn invalid_share(invalid: impl Fn(f64) -> bool) -> String {
    if invalid(0.5) {
        return "at least half".into();
    }
    let (mut bad, mut good) = (SUPPORT_TAIL, 0.5);
    for _ in 0..60 {
        let mid = 0.5 * (bad + good);
        if invalid(mid) {
            bad = mid;
        } else {
            good = mid;
        }
    }
    if bad >= 1e-3 {
        format!("about {:.1} %", 100.0 * bad)
    } else {
        format!("a share of about {bad:.1e}")
    }
}

/// Whether the study's plant with `values` set is valid and its stroke holds the reference.
fn plant_with<'a>(
    study: &Study,
    values: impl IntoIterator<Item = (&'a str, f64)>,
) -> Result<(), String> {
    let mut params = study.plant_params.clone();
    for (name, v) in values {
        params.set(name, v).map_err(|e| e.to_string())?;
    }
    let plant = params.resolve().map_err(|e| e.to_string())?;
    study.reference_within_stroke(&plant)
}

/// The most sampled plant parameters whose joint ends are all checked (2^n corners).
const MAX_JOINT_CHECK: usize = 12;

/// Refuses sampled plant parameters whose draws, each admissible alone ([`check_support`]),
/// can together make an invalid plant or one whose stroke does not hold the reference (`x0`
/// and `stroke` both drawn, say): every corner of their ends is checked, for up to
/// [`MAX_JOINT_CHECK`] parameters.
pub(crate) fn check_joint_support(study: &Study, plant: &[(String, Dist)]) -> Result<(), String> {
    let n = plant.len();
    if !(2..=MAX_JOINT_CHECK).contains(&n) {
        return Ok(());
    }
    let ends: Vec<[f64; 2]> = plant
        .iter()
        .map(|(_, d)| [d.quantile(SUPPORT_TAIL), d.quantile(1.0 - SUPPORT_TAIL)])
        .collect();
    for corner in 0..(1usize << n) {
        let values = plant
            .iter()
            .zip(&ends)
            .enumerate()
            .map(|(k, ((name, _), e))| (name.as_str(), e[(corner >> k) & 1]));
        if let Err(e) = plant_with(study, values) {
            let at: Vec<String> = plant
                .iter()
                .enumerate()
                .map(|(k, (name, _))| {
                    let end = if (corner >> k) & 1 == 0 {
                        "lower"
                    } else {
                        "upper"
                    };
                    format!("`{name}` at its {end} end")
                })
                .collect();
            return Err(format!(
                "with {} (probability {SUPPORT_TAIL:e} each), {e}; narrow them",
                at.join(", ")
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_refusal_says_how_much_of_a_distribution_is_inadmissible() {
        let study = |unc: &str| {
            Study::from_str(
                &format!(
                    "[uncertainty]\n[uncertainty.plant]\n{unc}\n[[controller]]\nkind = \"pid\"\n"
                ),
                "s.toml",
            )
            .unwrap()
        };
        // Uniform on [−0.5 M, 2.5 M]: the masses ≤ 0 are a sixth of the draws.
        let e = crate::sampling::uncertainty::Uncertainty::from_study(&study(
            "mass = { dist = \"uniform\", rel = 1.5 }",
        ))
        .unwrap_err()
        .to_string();
        assert!(e.contains("about 16.7 % of its draws (the lowest)"), "{e}");
        // Bisection against a known boundary, both wordings.
        assert_eq!(invalid_share(|u| u < 0.25), "about 25.0 %");
        assert_eq!(invalid_share(|u| u < 3e-6), "a share of about 3.0e-6");
        assert_eq!(invalid_share(|_| true), "at least half");
    }
}
