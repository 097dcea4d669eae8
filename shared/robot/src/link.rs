//! Why a datagram on the FRI link was not used, or used only to hold: one named, counted
//! condition per reason, the same list on both ends of the link.
//!
//! Both ends count into a [`LinkConditionCounts`] on their hot path (a plain array, no
//! allocation) and publish it about once a second as a `LinkHealth` message, which
//! `russ status` prints. The first occurrence of each condition is logged with its detail by a
//! thread that is not the 1 kHz one.

use crate::fri::FriError;
use russ_core::messages::LINK_CONDITION_SLOTS;

/// One reason a datagram was refused, ignored or only held on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LinkCondition {
    /// From an address other than the configured peer: dropped unread.
    ForeignSender,
    /// Longer than an FRI message.
    Oversize,
    /// Cut short inside a field.
    Truncated,
    /// Not protobuf, or a known field with the wrong wire type.
    Malformed,
    /// A message identifier other than the expected one.
    WrongMessageIdentifier,
    /// A joint or vector field with another number of values than the schema.
    WrongValueCount,
    /// A field FRI requires is absent.
    MissingRequiredField,
    /// The same sequence counter as the newest message.
    Duplicate,
    /// Older than the newest message.
    Reordered,
    /// A monitoring message without connectionInfo (no session state): not answered.
    NoConnectionInfo,
    /// Commanding, but no measured joint positions: the client holds its last command.
    NoMeasuredJoints,
    /// Commanding, but no external joint torques (no force estimate): the client holds.
    NoExternalTorque,
    /// Measured joints or torques that are not finite: the client holds.
    NonFiniteMeasurement,
    /// A command in a commanding state without joint positions: the robot keeps its last.
    NoCommandedJoints,
    /// A new robot session (sequence counter restarted): the client re-synchronised.
    RobotSessionRestart,
    /// The robot sends at another period than the client's control cycle: the client stands
    /// the arm still (commands the measured joints) instead of running the control law.
    SendPeriodMismatch,
}

impl LinkCondition {
    /// Every condition, in the order of its slot in [`LinkConditionCounts`].
    pub const ALL: [LinkCondition; 16] = [
        LinkCondition::ForeignSender,
        LinkCondition::Oversize,
        LinkCondition::Truncated,
        LinkCondition::Malformed,
        LinkCondition::WrongMessageIdentifier,
        LinkCondition::WrongValueCount,
        LinkCondition::MissingRequiredField,
        LinkCondition::Duplicate,
        LinkCondition::Reordered,
        LinkCondition::NoConnectionInfo,
        LinkCondition::NoMeasuredJoints,
        LinkCondition::NoExternalTorque,
        LinkCondition::NonFiniteMeasurement,
        LinkCondition::NoCommandedJoints,
        LinkCondition::RobotSessionRestart,
        LinkCondition::SendPeriodMismatch,
    ];

    /// The slot of this condition.
    pub fn index(self) -> usize {
        self as usize
    }

    /// A short name for tables and logs.
    pub fn name(self) -> &'static str {
        match self {
            LinkCondition::ForeignSender => "foreign sender",
            LinkCondition::Oversize => "oversize",
            LinkCondition::Truncated => "truncated",
            LinkCondition::Malformed => "malformed",
            LinkCondition::WrongMessageIdentifier => "wrong message id",
            LinkCondition::WrongValueCount => "wrong value count",
            LinkCondition::MissingRequiredField => "missing required field",
            LinkCondition::Duplicate => "duplicate",
            LinkCondition::Reordered => "reordered",
            LinkCondition::NoConnectionInfo => "no connectionInfo",
            LinkCondition::NoMeasuredJoints => "no measured joints",
            LinkCondition::NoExternalTorque => "no external torque",
            LinkCondition::NonFiniteMeasurement => "non-finite measurement",
            LinkCondition::NoCommandedJoints => "no commanded joints",
            LinkCondition::RobotSessionRestart => "robot session restart",
            LinkCondition::SendPeriodMismatch => "send period mismatch",
        }
    }

    /// The condition a decoding error falls under.
    pub fn of_error(error: &FriError) -> LinkCondition {
        match error {
            FriError::TooLong { .. } => LinkCondition::Oversize,
            FriError::Truncated { .. } => LinkCondition::Truncated,
            FriError::Malformed { .. } | FriError::BufferTooSmall => LinkCondition::Malformed,
            FriError::WrongMessageIdentifier { .. } => LinkCondition::WrongMessageIdentifier,
            FriError::WrongJointCount { .. } | FriError::WrongValueCount { .. } => {
                LinkCondition::WrongValueCount
            }
            FriError::MissingField(_) => LinkCondition::MissingRequiredField,
        }
    }
}

const _: () = assert!(LinkCondition::ALL.len() <= LINK_CONDITION_SLOTS);

/// How often each condition occurred.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkConditionCounts {
    counts: [u64; LINK_CONDITION_SLOTS],
}

impl LinkConditionCounts {
    /// Counts one occurrence; true when it is the first of this condition.
    pub fn note(&mut self, condition: LinkCondition) -> bool {
        let slot = &mut self.counts[condition.index()];
        *slot += 1;
        *slot == 1
    }

    pub fn get(&self, condition: LinkCondition) -> u64 {
        self.counts[condition.index()]
    }

    /// All slots, as a `LinkHealth` message carries them.
    pub fn slots(&self) -> &[u64; LINK_CONDITION_SLOTS] {
        &self.counts
    }

    /// The counts of a `LinkHealth` message.
    pub fn from_slots(counts: [u64; LINK_CONDITION_SLOTS]) -> Self {
        LinkConditionCounts { counts }
    }

    /// The conditions that occurred, with their counts.
    pub fn nonzero(&self) -> impl Iterator<Item = (LinkCondition, u64)> + '_ {
        LinkCondition::ALL
            .iter()
            .map(|&c| (c, self.get(c)))
            .filter(|&(_, n)| n > 0)
    }

    /// `name count, name count, ...` of the conditions that occurred, or `none`.
    pub fn summary(&self) -> String {
        let parts: Vec<String> = self
            .nonzero()
            .map(|(c, n)| format!("{} {n}", c.name()))
            .collect();
        if parts.is_empty() {
            "none".into()
        } else {
            parts.join(", ")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slots_follow_the_order_of_all() {
        for (i, c) in LinkCondition::ALL.iter().enumerate() {
            assert_eq!(c.index(), i, "{c:?}");
        }
    }

    #[test]
    fn note_reports_the_first_occurrence_only_and_summary_names_counts() {
        let mut counts = LinkConditionCounts::default();
        assert_eq!(counts.summary(), "none");
        assert!(counts.note(LinkCondition::ForeignSender));
        assert!(!counts.note(LinkCondition::ForeignSender));
        assert!(counts.note(LinkCondition::Truncated));
        assert_eq!(counts.get(LinkCondition::ForeignSender), 2);
        assert_eq!(counts.summary(), "foreign sender 2, truncated 1");
        let back = LinkConditionCounts::from_slots(*counts.slots());
        assert_eq!(back, counts);
    }

    #[test]
    fn decoding_errors_map_to_their_condition() {
        assert_eq!(
            LinkCondition::of_error(&FriError::MissingField("header")),
            LinkCondition::MissingRequiredField
        );
        assert_eq!(
            LinkCondition::of_error(&FriError::Truncated { context: "x" }),
            LinkCondition::Truncated
        );
    }
}
