//! Gaze silence: whether the operator's gaze reaches the system at all. The tracker loses the
//! eyes in a blink (100-400 ms), and for good when the operator turns away or the tracker or
//! its bridge stops; past `gaze.silence_ms` without a usable sample the operator's intention
//! is unknown, and every heatmap says so (`russ_core::messages::GazePresence`), so that the
//! controller can act on it as `robot.controller.on_gaze_silence` says.

use russ_core::messages::GazePresence;

/// A change of presence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PresenceChange {
    /// No usable sample for longer than the silence time (`silent_for_ns`; `u64::MAX`: none
    /// ever came).
    SilenceBegan { silent_for_ns: u64 },
    /// A usable sample came after a silence of `silent_for_ns`.
    GazeBack { silent_for_ns: u64 },
}

/// Follows the count of usable samples, once per heatmap.
#[derive(Debug, Clone)]
pub struct PresenceTracker {
    silence_ns: u64,
    usable: u64,
    newest_usable_ns: Option<u64>,
    silent: bool,
    /// Silences that began.
    pub silences: u64,
}

impl PresenceTracker {
    pub fn new(silence_ms: f64) -> Self {
        PresenceTracker {
            silence_ns: (silence_ms * 1e6) as u64,
            usable: 0,
            newest_usable_ns: None,
            silent: false,
            silences: 0,
        }
    }

    /// Takes the number of usable samples so far at `now_ns`: when it grew, the newest came
    /// now. Returns the presence to stamp and the change, if any.
    pub fn update(
        &mut self,
        usable_so_far: u64,
        now_ns: u64,
    ) -> (GazePresence, Option<PresenceChange>) {
        let before = self
            .newest_usable_ns
            .map_or(u64::MAX, |t| now_ns.saturating_sub(t));
        if usable_so_far > self.usable {
            self.usable = usable_so_far;
            self.newest_usable_ns = Some(now_ns);
        }
        let silent_for_ns = self
            .newest_usable_ns
            .map_or(u64::MAX, |t| now_ns.saturating_sub(t));
        let silent = silent_for_ns > self.silence_ns;
        let change = match (self.silent, silent) {
            (false, true) => {
                self.silences += 1;
                Some(PresenceChange::SilenceBegan { silent_for_ns })
            }
            (true, false) => Some(PresenceChange::GazeBack {
                silent_for_ns: before,
            }),
            _ => None,
        };
        self.silent = silent;
        (
            GazePresence {
                silent_for_ns,
                silent: u8::from(silent),
            },
            change,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn silence_begins_past_the_silence_time_and_ends_with_the_next_usable_sample() {
        let mut t = PresenceTracker::new(500.0);
        // Nothing yet: silent from the start, once.
        let (p, change) = t.update(0, 1000 * MS);
        assert_eq!(p.silent_for_ns, u64::MAX);
        assert_eq!(
            change,
            Some(PresenceChange::SilenceBegan {
                silent_for_ns: u64::MAX
            })
        );
        assert_eq!(t.update(0, 1100 * MS).1, None);
        // Samples come: present.
        let (p, change) = t.update(10, 1200 * MS);
        assert_eq!((p.silent, p.silent_for_ns), (0, 0));
        assert!(matches!(change, Some(PresenceChange::GazeBack { .. })));
        // A 400 ms blink is no silence; 600 ms is.
        assert_eq!(t.update(10, 1600 * MS).0.silent, 0);
        let (p, change) = t.update(10, 1800 * MS);
        assert_eq!((p.silent, p.silent_for_ns), (1, 600 * MS));
        assert_eq!(
            change,
            Some(PresenceChange::SilenceBegan {
                silent_for_ns: 600 * MS
            })
        );
        let (_, change) = t.update(11, 2000 * MS);
        assert_eq!(
            change,
            Some(PresenceChange::GazeBack {
                silent_for_ns: 800 * MS
            })
        );
        assert_eq!(t.silences, 2);
    }
}
