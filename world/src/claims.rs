//! Who drives each robot: one agent process at a time, told apart by the incarnation every
//! process draws when it connects (a random number its messages carry).
//!
//! The rule, for a message of robot `r` from incarnation `i`:
//!
//! - the first incarnation heard for `r` drives it;
//! - while `r` is live and its driver's process is not reported gone, any other incarnation is
//!   refused (told once, then ignored): a second process started with a taken id;
//! - once `r` is lost, or its driver is reported gone by the transport, the next incarnation
//!   heard for it takes it back, whether a new process after a crash or the same one after its
//!   link came back; its body stayed where it stopped.
//!
//! No IO here: the world feeds it what it heard and acts on the answer.

/// What to do with a robot's message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Claim {
    /// From the robot's driver: act on it.
    Drives,
    /// The robot was lost (or its driver gone) and this incarnation takes it back: it is live
    /// again, driven by this one; act on the message.
    Reclaims,
    /// Another incarnation drives the robot: refuse this one (first message of it).
    Refused,
    /// From an incarnation refused already: ignore it.
    Ignored,
}

/// At most this many refused incarnations are remembered (each needs a robot's own key to
/// forge in a secured run; past it, strangers are ignored uncounted).
pub const MAX_REFUSED: usize = 4096;

/// Each robot's driver, and the incarnations refused.
#[derive(Clone, Debug, Default)]
pub struct Claims {
    drivers: Vec<Option<u32>>,
    refused: std::collections::BTreeSet<(usize, u32)>,
    refused_total: u64,
}

impl Claims {
    /// No robot of `robots` driven yet.
    pub fn new(robots: usize) -> Self {
        Self {
            drivers: vec![None; robots],
            refused: Default::default(),
            refused_total: 0,
        }
    }

    /// The driver of `robot`, if any.
    pub fn driver(&self, robot: usize) -> Option<u32> {
        self.drivers.get(robot).copied().flatten()
    }

    /// How many incarnations have been refused so far.
    pub fn refused(&self) -> u64 {
        self.refused_total
    }

    /// Whether `incarnation` was refused as `robot`'s driver (and has not driven it since).
    pub fn is_refused(&self, robot: usize, incarnation: u32) -> bool {
        self.refused.contains(&(robot, incarnation))
    }

    /// A message of `robot` from `incarnation`: `lost`, whether the robot is lost;
    /// `driver_gone`, whether the transport reports its process gone. A robot beyond the
    /// roster is [`Claim::Ignored`].
    pub fn claim(&mut self, robot: usize, incarnation: u32, lost: bool, driver_gone: bool) -> Claim {
        let Some(driver) = self.drivers.get_mut(robot) else {
            return Claim::Ignored;
        };
        match *driver {
            None if lost => {
                *driver = Some(incarnation);
                Claim::Reclaims
            }
            None => {
                *driver = Some(incarnation);
                Claim::Drives
            }
            Some(current) if current == incarnation => {
                if lost {
                    Claim::Reclaims
                } else {
                    Claim::Drives
                }
            }
            Some(_) if lost || driver_gone => {
                *driver = Some(incarnation);
                self.refused.remove(&(robot, incarnation));
                Claim::Reclaims
            }
            Some(_) => {
                if self.refused.contains(&(robot, incarnation)) || self.refused.len() >= MAX_REFUSED {
                    Claim::Ignored
                } else {
                    self.refused.insert((robot, incarnation));
                    self.refused_total += 1;
                    Claim::Refused
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_claimant_drives_and_a_second_is_refused_once() {
        let mut claims = Claims::new(4);
        assert_eq!(claims.claim(3, 10, false, false), Claim::Drives);
        assert_eq!(claims.claim(3, 10, false, false), Claim::Drives);
        assert_eq!(claims.claim(3, 20, false, false), Claim::Refused);
        assert_eq!(claims.claim(3, 20, false, false), Claim::Ignored);
        assert_eq!(claims.driver(3), Some(10));
        assert_eq!(claims.refused(), 1);
        // Another robot is another matter.
        assert_eq!(claims.claim(2, 20, false, false), Claim::Drives);
        assert_eq!(claims.claim(9, 20, false, false), Claim::Ignored);
    }

    #[test]
    fn a_lost_robot_is_taken_back_by_whoever_comes_for_it() {
        let mut claims = Claims::new(4);
        claims.claim(3, 10, false, false);
        // A new process after a crash...
        assert_eq!(claims.claim(3, 30, true, false), Claim::Reclaims);
        assert_eq!(claims.driver(3), Some(30));
        // ...and then the old one is a stranger.
        assert_eq!(claims.claim(3, 10, false, false), Claim::Refused);
        // The same process after its link came back.
        assert_eq!(claims.claim(3, 30, true, false), Claim::Reclaims);
        // A robot that never joined and was lost at the start.
        assert_eq!(claims.claim(1, 40, true, false), Claim::Reclaims);
    }

    #[test]
    fn a_newcomer_wins_when_the_driver_is_reported_gone() {
        let mut claims = Claims::new(4);
        claims.claim(3, 10, false, false);
        assert_eq!(claims.claim(3, 20, false, false), Claim::Refused);
        // Restarted a moment after the crash: the robot is not lost yet, its process gone.
        assert_eq!(claims.claim(3, 20, false, true), Claim::Reclaims);
        assert_eq!(claims.driver(3), Some(20));
        assert_eq!(claims.claim(3, 20, false, false), Claim::Drives);
        // The count only grows.
        assert_eq!(claims.refused(), 1);
    }

    #[test]
    fn refusals_are_bounded() {
        let mut claims = Claims::new(1);
        claims.claim(0, 0, false, false);
        for incarnation in 1..=(MAX_REFUSED as u32 + 10) {
            claims.claim(0, incarnation, false, false);
        }
        assert_eq!(claims.refused(), MAX_REFUSED as u64);
        assert_eq!(claims.driver(0), Some(0));
    }
}
