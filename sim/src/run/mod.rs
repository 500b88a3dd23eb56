//! One run, start to end (MODEL.md §4.4, §5, §6): the closed-loop driver, the sampled loop and
//! the effects of a digital implementation, open-loop schedules, references and disturbances.

pub mod closed_loop;
pub(crate) mod continuous;
pub mod digital;
pub mod digital_loop;
pub mod disturbance;
pub mod open_loop;
pub mod reference;
