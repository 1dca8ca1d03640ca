//! Who is there: which agent process drives each robot ([`Claims`]), which robots the transport
//! reported gone and since when, and when each refused process was last told so. Pure: the
//! time is handed in, and the transport's reports are fed to it; the world process asks it what
//! to make of each message and whom to declare lost.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use crate::claims::{Claim, Claims, MAX_REFUSED};

/// A robot reported gone by the transport is lost once it has also been silent this long (a
/// transport's report can be wrong for a moment, as when a link is re-established).
pub const DEPARTURE_GRACE: Duration = Duration::from_secs(2);

/// A refused process is told again at most this often while it keeps talking (it may have
/// missed the last).
pub const REFUSAL_REPEAT: Duration = Duration::from_secs(1);

/// What to make of a robot's message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// From its driver: act on it.
    Act,
    /// A lost robot (or one whose driver is gone) taken back by this process: it is live again
    /// and the message is acted on.
    Reclaimed,
    /// Another process drives the robot: not acted on; `tell` whether to tell this one now.
    Refused { tell: bool },
    /// Not acted on (a refused process again, a robot beyond the roster, the run is over);
    /// `tell` whether to tell it again that it is refused.
    Ignored { tell: bool },
}

/// The world's view of its agent processes.
#[derive(Clone, Debug)]
pub struct Presence {
    claims: Claims,
    /// Robots the transport reported gone, and since when.
    reported_gone: BTreeMap<usize, Instant>,
    /// When each refused process was last told so.
    told: BTreeMap<(usize, u32), Instant>,
    rejoined: u64,
    closed: bool,
}

impl Presence {
    /// No robot of `robots` driven yet.
    pub fn new(robots: usize) -> Self {
        Self {
            claims: Claims::new(robots),
            reported_gone: BTreeMap::new(),
            told: BTreeMap::new(),
            rejoined: 0,
            closed: false,
        }
    }

    /// The run is over: from now on every message is ignored, and claims nothing.
    pub fn close(&mut self) {
        self.closed = true;
    }

    /// Lost robots taken back so far.
    pub fn rejoined(&self) -> u64 {
        self.rejoined
    }

    /// Processes refused so far.
    pub fn refused(&self) -> u64 {
        self.claims.refused()
    }

    /// The incarnation that drives `robot`, if any.
    pub fn driver(&self, robot: usize) -> Option<u32> {
        self.claims.driver(robot)
    }

    /// Whether a message of live `robot` from `incarnation` would be refused only because its
    /// driver's departure is not known yet: a process restarted at once after a crash. The
    /// caller should look at the transport's departures before [`Presence::admit`].
    pub fn should_look(&self, robot: usize, incarnation: u32, lost: bool) -> bool {
        let stranger = self.claims.driver(robot).is_some_and(|driver| driver != incarnation);
        !self.closed
            && stranger
            && !lost
            && !self.reported_gone.contains_key(&robot)
            && !self.claims.is_refused(robot, incarnation)
    }

    /// What to make of a message of `robot` (`lost`: whether it is lost) from `incarnation`,
    /// at `now` (see `world::claims` for the rule).
    pub fn admit(&mut self, robot: usize, incarnation: u32, lost: bool, now: Instant) -> Verdict {
        if self.closed {
            return Verdict::Ignored { tell: false };
        }
        let gone = self.reported_gone.contains_key(&robot);
        match self.claims.claim(robot, incarnation, lost, gone) {
            Claim::Drives => Verdict::Act,
            Claim::Reclaims => {
                self.reported_gone.remove(&robot);
                self.told.remove(&(robot, incarnation));
                self.rejoined += 1;
                Verdict::Reclaimed
            }
            Claim::Refused => Verdict::Refused {
                tell: self.tell(robot, incarnation, now),
            },
            Claim::Ignored => Verdict::Ignored {
                tell: self.claims.is_refused(robot, incarnation) && self.tell(robot, incarnation, now),
            },
        }
    }

    /// Whether to tell a refused process so now: at most every [`REFUSAL_REPEAT`], and for
    /// at most [`MAX_REFUSED`] processes (one told already is told again even when that many
    /// are remembered: the bound is on how many, not on how often).
    fn tell(&mut self, robot: usize, incarnation: u32, now: Instant) -> bool {
        if let Some(&told) = self.told.get(&(robot, incarnation)) {
            if now.saturating_duration_since(told) < REFUSAL_REPEAT {
                return false;
            }
        } else if self.told.len() >= MAX_REFUSED {
            return false;
        }
        self.told.insert((robot, incarnation), now);
        true
    }

    /// The transport reports `robot`'s process gone at `now` (a report seen already keeps
    /// its first time).
    pub fn reported_gone(&mut self, robot: usize, now: Instant) {
        self.reported_gone.entry(robot).or_insert(now);
    }

    /// The robots reported gone for which `spoke` holds spoke: whatever the transport said,
    /// their processes are there. Costs the robots reported gone, not the roster.
    pub fn spoke_where(&mut self, spoke: impl Fn(usize) -> bool) {
        self.reported_gone.retain(|&robot, _| !spoke(robot));
    }

    /// The robots reported gone at least [`DEPARTURE_GRACE`] before `now` that have not spoken
    /// since (`spoke`): silence confirms the report. They are forgotten here; the caller
    /// declares them lost.
    pub fn confirmed_gone(&mut self, now: Instant, spoke: impl Fn(usize) -> bool) -> Vec<usize> {
        let confirmed: Vec<usize> = self
            .reported_gone
            .iter()
            .filter(|&(&robot, &since)| now.saturating_duration_since(since) >= DEPARTURE_GRACE && !spoke(robot))
            .map(|(&robot, _)| robot)
            .collect();
        for robot in &confirmed {
            self.reported_gone.remove(robot);
        }
        confirmed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_process_is_refused_and_told_at_most_once_a_second() {
        let start = Instant::now();
        let mut presence = Presence::new(2);
        assert_eq!(presence.admit(1, 10, false, start), Verdict::Act);
        assert!(
            presence.should_look(1, 20, false),
            "a stranger: its rival may be gone unseen"
        );
        assert_eq!(presence.admit(1, 20, false, start), Verdict::Refused { tell: true });
        assert!(!presence.should_look(1, 20, false), "refused already");
        let soon = start + REFUSAL_REPEAT / 2;
        assert_eq!(presence.admit(1, 20, false, soon), Verdict::Ignored { tell: false });
        let later = start + REFUSAL_REPEAT;
        assert_eq!(presence.admit(1, 20, false, later), Verdict::Ignored { tell: true });
        assert_eq!((presence.refused(), presence.driver(1)), (1, Some(10)));
    }

    #[test]
    fn a_robot_reported_gone_is_confirmed_by_silence_or_cleared_by_speaking() {
        let start = Instant::now();
        let mut presence = Presence::new(3);
        presence.reported_gone(0, start);
        presence.reported_gone(1, start);
        presence.reported_gone(0, start + DEPARTURE_GRACE);
        assert!(
            presence
                .confirmed_gone(start + DEPARTURE_GRACE / 2, |_| false)
                .is_empty(),
            "within the grace"
        );
        presence.spoke_where(|robot| robot == 1);
        assert_eq!(
            presence.confirmed_gone(start + DEPARTURE_GRACE, |robot| robot == 2),
            [0]
        );
        assert!(
            presence
                .confirmed_gone(start + DEPARTURE_GRACE * 2, |_| false)
                .is_empty(),
            "forgotten once told"
        );
    }

    #[test]
    fn a_newcomer_takes_a_robot_whose_driver_is_reported_gone() {
        let start = Instant::now();
        let mut presence = Presence::new(1);
        presence.admit(0, 10, false, start);
        presence.reported_gone(0, start);
        assert!(!presence.should_look(0, 20, false));
        assert_eq!(presence.admit(0, 20, false, start), Verdict::Reclaimed);
        assert_eq!((presence.rejoined(), presence.driver(0)), (1, Some(20)));
        // Taken back: no longer reported gone.
        assert!(presence.confirmed_gone(start + DEPARTURE_GRACE, |_| false).is_empty());
    }

    #[test]
    fn nothing_claims_once_the_run_is_over() {
        let mut presence = Presence::new(1);
        presence.close();
        assert_eq!(
            presence.admit(0, 10, true, Instant::now()),
            Verdict::Ignored { tell: false }
        );
        assert_eq!(presence.driver(0), None);
    }
}
