//! The phases of a protocol run, as results name them, and how a phase fails.

use std::sync::atomic::{AtomicBool, Ordering};

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::sim::FailureReason;

/// A direction of a trial's load, in the object frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Direction {
    /// Along +x.
    #[serde(rename = "+x")]
    PlusX,
    /// Along −x.
    #[serde(rename = "-x")]
    MinusX,
    /// Along +y.
    #[serde(rename = "+y")]
    PlusY,
    /// Along −y.
    #[serde(rename = "-y")]
    MinusY,
    /// Along +z.
    #[serde(rename = "+z")]
    PlusZ,
    /// Along −z.
    #[serde(rename = "-z")]
    MinusZ,
}

impl Direction {
    /// The six directions of `six_axis_gravity`, in trial order.
    pub const ALL: [Direction; 6] = [
        Direction::PlusX,
        Direction::MinusX,
        Direction::PlusY,
        Direction::MinusY,
        Direction::PlusZ,
        Direction::MinusZ,
    ];

    /// `+x`, `-x`, ... as outputs write it.
    pub fn as_str(self) -> &'static str {
        match self {
            Direction::PlusX => "+x",
            Direction::MinusX => "-x",
            Direction::PlusY => "+y",
            Direction::MinusY => "-y",
            Direction::PlusZ => "+z",
            Direction::MinusZ => "-z",
        }
    }

    /// The unit vector (object frame).
    pub fn vector(self) -> [f64; 3] {
        match self {
            Direction::PlusX => [1.0, 0.0, 0.0],
            Direction::MinusX => [-1.0, 0.0, 0.0],
            Direction::PlusY => [0.0, 1.0, 0.0],
            Direction::MinusY => [0.0, -1.0, 0.0],
            Direction::PlusZ => [0.0, 0.0, 1.0],
            Direction::MinusZ => [0.0, 0.0, -1.0],
        }
    }
}

impl fmt::Display for Direction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A phase of a run: where a grasp failed (`failed_trial` in results: `squeeze`, `release`, or
/// a trial's direction).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub enum Phase {
    /// The hand closes pregrasp → grasp → squeeze on the free object (`dexgraspbench`).
    Approach,
    /// The fingers press on the object held fixed.
    Squeeze,
    /// The object is free and settles into the grasp, without load.
    Release,
    /// A trial with the load along a direction.
    Trial(Direction),
}

impl Phase {
    /// `squeeze`, `release`, `+x`, ... as outputs write it.
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Approach => "approach",
            Phase::Squeeze => "squeeze",
            Phase::Release => "release",
            Phase::Trial(direction) => direction.as_str(),
        }
    }
}

impl fmt::Display for Phase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl From<Phase> for String {
    fn from(phase: Phase) -> String {
        phase.as_str().to_string()
    }
}

impl TryFrom<String> for Phase {
    type Error = String;

    fn try_from(text: String) -> Result<Phase, String> {
        let phases = [Phase::Approach, Phase::Squeeze, Phase::Release]
            .into_iter()
            .chain(Direction::ALL.map(Phase::Trial));
        phases
            .into_iter()
            .find(|p| p.as_str() == text)
            .ok_or_else(|| format!("unknown phase '{text}'"))
    }
}

/// Why and where a grasp failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Failure {
    pub reason: FailureReason,
    /// `None` for failures outside the simulated phases (the pre-check) and for a contact
    /// set lost after the squeeze or the release.
    pub phase: Option<Phase>,
}

impl Failure {
    pub fn unstable(phase: Phase) -> Self {
        Self {
            reason: FailureReason::UnstableSimulation,
            phase: Some(phase),
        }
    }

    pub fn slipped(phase: Phase) -> Self {
        Self {
            reason: FailureReason::Slipped,
            phase: Some(phase),
        }
    }

    /// No contact carries force at the end of `phase`.
    pub fn lost_contact(phase: Phase) -> Self {
        Self {
            reason: FailureReason::LostContact,
            phase: Some(phase),
        }
    }

    pub fn without_phase(reason: FailureReason) -> Self {
        Self {
            reason,
            phase: None,
        }
    }
}

/// How often (in steps) the protocol's step loops look at the cancellation flag: a step is
/// tens of microseconds, so a cancelled job stops within milliseconds.
const CANCEL_CHECK_STEPS: usize = 32;

/// `Err(cancelled)` when `cancel` is set, looked at on every [`CANCEL_CHECK_STEPS`]-th `step`
/// of a phase's loop.
pub(crate) fn check_cancel(cancel: &AtomicBool, step: usize) -> crate::error::Result<()> {
    if step.is_multiple_of(CANCEL_CHECK_STEPS) && cancel.load(Ordering::Relaxed) {
        return Err(crate::sim::cancelled());
    }
    Ok(())
}
