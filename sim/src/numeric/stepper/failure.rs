//! Why an integration stopped early: a state that is no longer finite, a stroke-end contact
//! where contacts count as divergence, or a state too stiff to follow (MODEL.md §5).

/// Why an integration stopped early.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepFailure {
    /// The state stopped being finite at time `t`.
    NonFinite {
        /// s.
        t: f64,
    },
    /// The block hit a stroke end at time `t` where contacts count as divergence.
    StrokeContact {
        /// s.
        t: f64,
    },
    /// The state at time `t` was so stiff that the stability rule asked for sub-steps shorter
    /// than [`MIN_SUBSTEP`](super::MIN_SUBSTEP): no plant of physical size does (a pouch's pneumatic spring rings
    /// at a few kHz, `ρ` ~ 3e4 1/s, against the 2e6 1/s this bound allows), and following it
    /// would take unbounded time. The run has diverged.
    Stiff {
        /// s.
        t: f64,
    },
}

impl StepFailure {
    /// When it happened, s.
    pub fn time(self) -> f64 {
        match self {
            StepFailure::NonFinite { t }
            | StepFailure::StrokeContact { t }
            | StepFailure::Stiff { t } => t,
        }
    }
}
