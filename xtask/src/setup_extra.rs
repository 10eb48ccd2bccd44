//! Extra setup steps owned by later parts of the project (Python peers for the
//! evaluation, ...). Each step checks first and acts only when needed.

/// A setup step: receives whether `apt-get update` already ran this time.
pub type Step = fn(&mut bool) -> Result<(), String>;

/// Every extra step, in order.
pub const STEPS: &[Step] = &[];
