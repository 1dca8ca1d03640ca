//! A robot's own position from what a robot has: its odometry, and a LIDAR scan matched
//! against the map it knows (a Kalman filter: odometry predicts, the scan corrects); and what
//! of the scan is neither the map nor a robot it hears from: obstacles of unknown intent, such
//! as a walking person, tracked from scan to scan. Pure.
//!
//! The scan is matched by point-to-line ICP: each return's end point is paired with the
//! nearest wall within a gate, and the position moved to put the end points on their walls in
//! the least-squares sense, a few times over. The fit's information matrix, the sum of the
//! walls' normals' outer products, says how well each direction is held: in a long corridor
//! the scan fixes the position across it and hardly along it, and the filter then trusts
//! odometry along it.

use glam::{Mat2, Vec2};
use world::lidar::{Lidar, OdometryNoise, beam_direction};
use world::physics::Body;
use world::scenario::Sensing;
use world::walls::Walls;

use crate::decide::PerceivedMover;

/// How well a robot knows where it starts (m).
const START_SIGMA: f32 = 0.05;

/// How well a robot taken over mid-run (a new agent process for it) knows where it is at
/// first: its odometer has drifted over the way so far, by tens of centimetres in a room (m).
const RESUMED_SIGMA: f32 = 0.5;

/// A return this many range deviations past the LIDAR's range is no return: no beam of the
/// LIDAR reads so far (a hostile or corrupt scan might).
const PAST_RANGE_SIGMAS: f32 = 10.0;

/// At most this many blobs a scan (the nearest) and tracks: a scan of a thousand stray returns
/// must not become a thousand obstacles.
const MOST_BLOBS: usize = 32;

/// The standard deviation of a tracked blob's position, as a robot takes it (m).
const BLOB_SIGMA: f32 = 0.1;

/// ICP passes per scan.
const PASSES: usize = 4;

/// An end point farther than this from every wall (m), or than three standard deviations of
/// the position, is not the map's.
const LEAST_GATE: f32 = 0.3;

/// Fewer matched returns than this make no correction.
const LEAST_MATCHES: usize = 8;

/// Returns of one blob are at most this far apart (m).
const BLOB_JOIN: f32 = 0.6;

/// A blob this near (m, beyond its radius) to a robot heard from is that robot.
const ROBOT_MATCH: f32 = 0.5;

/// A blob is a track's if within this of where the track was going (m).
const TRACK_GATE: f32 = 1.0;

/// A track unseen for this many scans is dropped.
const FORGET_AFTER: u32 = 5;

/// What a robot believes of its own position.
#[derive(Clone, Debug, PartialEq)]
pub struct Localizer {
    position: Vec2,
    covariance: Mat2,
    /// Whether each of the map's walls was near the robot at the last correction.
    near: Vec<bool>,
}

/// What a correction did with a scan.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Correction {
    /// Returns matched to a wall.
    pub matched: usize,
    /// The end points of the returns no wall explains, with their beams.
    pub unexplained: Vec<(usize, Vec2)>,
}

impl Localizer {
    /// A robot that knows where it starts, to within `sigma` (m).
    pub fn new(start: Vec2, sigma: f32) -> Localizer {
        Localizer {
            position: start,
            covariance: Mat2::from_diagonal(Vec2::splat(sigma * sigma)),
            near: Vec::new(),
        }
    }

    /// Where it believes it is.
    pub fn position(&self) -> Vec2 {
        self.position
    }

    /// The standard deviation of that belief along its least certain direction (m).
    pub fn sigma(&self) -> f32 {
        let c = self.covariance;
        let (a, b, d) = (c.x_axis.x, c.y_axis.x, c.y_axis.y);
        let mean = 0.5 * (a + d);
        let spread = (0.25 * (a - d) * (a - d) + b * b).sqrt();
        (mean + spread).max(0.0).sqrt()
    }

    /// Odometry says the robot moved `displacement` in a step of `dt`.
    pub fn predict(&mut self, displacement: Vec2, dt: f32, noise: &OdometryNoise) {
        self.position += displacement;
        let moved = displacement.length();
        let sigma = (noise.scale_sigma + noise.step_sigma) * moved + noise.bias_walk * dt;
        self.covariance += Mat2::from_diagonal(Vec2::splat(sigma * sigma + 1e-8));
    }

    /// Corrects the belief with `scan` (one range per beam of `lidar`, infinite for none)
    /// against the map's `walls`.
    pub fn correct(&mut self, scan: &[f32], lidar: &Lidar, walls: &Walls) -> Correction {
        let beams = scan.len();
        let reach = lidar.range + 3.0 * self.sigma() + LEAST_GATE;
        self.near.clear();
        self.near.extend(
            walls
                .segments()
                .iter()
                .map(|(a, b)| world::geometry::segment_distance_squared(*a, *b, self.position) <= reach * reach),
        );
        let gate = LEAST_GATE.max(3.0 * self.sigma());
        // The nearest near wall to `point` of those the cells the gate covers hold (any other
        // is beyond the gate, no match), the first of equals by index as a pass over all.
        let nearest = |point: Vec2| -> Option<(f32, Vec2)> {
            let mut best: Option<(f32, usize, Vec2)> = None;
            walls.near(point, gate, |index| {
                if !self.near[index] {
                    return;
                }
                let (a, b) = walls.segments()[index];
                let along = b - a;
                let t = ((point - a).dot(along) / along.length_squared().max(1e-12)).clamp(0.0, 1.0);
                let closest = a + along * t;
                let distance = point.distance(closest);
                let better = best.is_none_or(|(least, first, _)| {
                    distance.total_cmp(&least).then(index.cmp(&first)) == std::cmp::Ordering::Less
                });
                if better {
                    best = Some((distance, index, closest));
                }
            });
            best.map(|(distance, _, closest)| (distance, closest))
        };
        let mut fitted = self.position;
        let mut information = Mat2::ZERO;
        let mut matched = 0;
        for _ in 0..PASSES {
            information = Mat2::ZERO;
            let mut pull = Vec2::ZERO;
            matched = 0;
            for (k, &range) in scan.iter().enumerate() {
                if !range.is_finite() {
                    continue;
                }
                let end = fitted + beam_direction(k, beams) * range;
                let Some((distance, closest)) = nearest(end) else {
                    continue;
                };
                if distance > gate || distance <= 0.0 {
                    continue;
                }
                let normal = (end - closest) / distance;
                information += outer(normal);
                pull += normal * distance;
                matched += 1;
            }
            if matched < LEAST_MATCHES {
                break;
            }
            let regularised = information + Mat2::from_diagonal(Vec2::splat(1e-3 * matched as f32));
            fitted -= regularised.inverse() * pull;
        }
        if matched >= LEAST_MATCHES {
            // The fit's covariance: the range noise (and a cell of map) through the geometry.
            let sigma = lidar.range_sigma + 0.02;
            let regularised = information + Mat2::from_diagonal(Vec2::splat(1e-3 * matched as f32));
            let measurement = regularised.inverse() * (sigma * sigma);
            let gain = self.covariance * (self.covariance + measurement).inverse();
            if gain.is_finite() {
                self.position += gain * (fitted - self.position);
                self.covariance = (Mat2::IDENTITY - gain) * self.covariance;
            }
        }
        let mut unexplained = Vec::new();
        for (k, &range) in scan.iter().enumerate() {
            if !range.is_finite() {
                continue;
            }
            let end = self.position + beam_direction(k, beams) * range;
            if nearest(end).is_none_or(|(distance, _)| distance > gate) {
                unexplained.push((k, end));
            }
        }
        Correction { matched, unexplained }
    }
}

fn outer(v: Vec2) -> Mat2 {
    Mat2::from_cols(v * v.x, v * v.y)
}

/// A run of neighbouring returns, seen as a disc.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Blob {
    /// Its estimated centre (m).
    pub centre: Vec2,
    /// Its estimated radius (m).
    pub radius: f32,
}

/// The unexplained end points of a scan from `origin` as blobs: runs of neighbouring beams
/// whose end points are near each other (a scan wraps around), each a disc behind its visible
/// arc; the nearest [`MOST_BLOBS`] of them.
pub fn blobs(unexplained: &[(usize, Vec2)], beams: usize, origin: Vec2) -> Vec<Blob> {
    let mut groups: Vec<Vec<Vec2>> = Vec::new();
    let mut last: Option<(usize, Vec2)> = None;
    for &(k, point) in unexplained {
        let joins = last.is_some_and(|(j, previous)| k == j + 1 && previous.distance(point) <= BLOB_JOIN);
        match groups.last_mut() {
            Some(group) if joins => group.push(point),
            _ => groups.push(vec![point]),
        }
        last = Some((k, point));
    }
    // The last beam's run may continue at beam 0.
    if groups.len() > 1
        && let (Some(&(first, a)), Some(&(end, b))) = (unexplained.first(), unexplained.last())
        && first == 0
        && end + 1 == beams
        && a.distance(b) <= BLOB_JOIN
    {
        let tail = groups.pop().unwrap_or_default();
        groups[0].extend(tail);
    }
    let mut found: Vec<Blob> = groups
        .into_iter()
        .map(|points| {
            let mean = points.iter().copied().sum::<Vec2>() / points.len() as f32;
            let extent = points
                .iter()
                .flat_map(|a| points.iter().map(move |b| a.distance(*b)))
                .fold(0.0, f32::max);
            let radius = (0.5 * extent).max(0.15);
            let away = (mean - origin).normalize_or_zero();
            Blob {
                centre: mean + away * (0.5 * radius),
                radius,
            }
        })
        .collect();
    if found.len() > MOST_BLOBS {
        found.sort_by(|a, b| a.centre.distance(origin).total_cmp(&b.centre.distance(origin)));
        found.truncate(MOST_BLOBS);
    }
    found
}

/// One obstacle of unknown intent, followed from scan to scan.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Track {
    position: Vec2,
    velocity: Vec2,
    radius: f32,
    missed: u32,
}

/// The obstacles of unknown intent a robot follows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BlobTracker {
    tracks: Vec<Track>,
}

impl BlobTracker {
    /// Takes a scan's `blobs`, less those within [`ROBOT_MATCH`] of a robot heard from
    /// (`robots`: position, radius), a step of `dt` after the last.
    pub fn update(&mut self, blobs: &[Blob], robots: &[(Vec2, f32)], dt: f32) {
        let unknown: Vec<Blob> = blobs
            .iter()
            .copied()
            .filter(|blob| {
                robots
                    .iter()
                    .all(|&(position, radius)| blob.centre.distance(position) > radius + blob.radius + ROBOT_MATCH)
            })
            .collect();
        let mut taken = vec![false; unknown.len()];
        for track in &mut self.tracks {
            let expected = track.position + track.velocity * dt;
            let best = unknown
                .iter()
                .enumerate()
                .filter(|(index, blob)| !taken[*index] && blob.centre.distance(expected) <= TRACK_GATE)
                .min_by(|(_, a), (_, b)| a.centre.distance(expected).total_cmp(&b.centre.distance(expected)));
            match best {
                Some((index, blob)) => {
                    taken[index] = true;
                    let residual = blob.centre - expected;
                    track.position = expected + 0.5 * residual;
                    track.velocity += 0.3 * residual / dt.max(1e-6);
                    track.radius = 0.8 * track.radius + 0.2 * blob.radius;
                    track.missed = 0;
                }
                None => {
                    track.position = expected;
                    track.missed += 1;
                }
            }
        }
        self.tracks.retain(|track| track.missed <= FORGET_AFTER);
        for (blob, taken) in unknown.iter().zip(taken) {
            if !taken && self.tracks.len() < MOST_BLOBS {
                self.tracks.push(Track {
                    position: blob.centre,
                    velocity: Vec2::ZERO,
                    radius: blob.radius,
                    missed: 0,
                });
            }
        }
    }

    /// The tracks as moving obstacles to avoid, each of position sigma `sigma`.
    pub fn movers(&self, sigma: f32) -> impl Iterator<Item = PerceivedMover> + '_ {
        self.tracks.iter().map(move |track| PerceivedMover {
            position: track.position,
            velocity: track.velocity,
            radius: track.radius,
            position_sigma: sigma,
        })
    }
}

/// What a robot makes of its odometer and scans: where it is, and the obstacles of unknown
/// intent about it. The in-process runner and a robot's own process run the same.
#[derive(Clone, Debug, PartialEq)]
pub struct Perception {
    localizer: Localizer,
    tracker: BlobTracker,
    /// The odometer's last reading.
    odometer: Vec2,
    /// The robot's speed limit (m/s): an odometer that says it went much farther is wrong.
    max_speed: f32,
    /// Scratch: the scan, returns past the LIDAR's reach made none.
    ranges: Vec<f32>,
}

impl Perception {
    /// A robot at `start`, its odometer reading `start` (it counts from there), that moves at
    /// most `max_speed` (m/s).
    pub fn new(start: Vec2, max_speed: f32) -> Perception {
        Perception {
            localizer: Localizer::new(start, START_SIGMA),
            tracker: BlobTracker::default(),
            odometer: start,
            max_speed,
            ranges: Vec::new(),
        }
    }

    /// A robot taken over mid-run whose odometer reads `odometer`: it believes it is there, to
    /// within [`RESUMED_SIGMA`], until its scans say better.
    pub fn resumed(odometer: Vec2, max_speed: f32) -> Perception {
        Perception {
            localizer: Localizer::new(odometer, RESUMED_SIGMA),
            ..Perception::new(odometer, max_speed)
        }
    }

    /// Takes the odometer's reading and a scan (one range per beam of `sensing`'s LIDAR,
    /// infinite for none) `dt` after the last, the map's `walls` and the robots heard from
    /// (`robots`: position, radius), whose returns are theirs: what the robot now believes of
    /// itself (its velocity the odometer's over `dt`).
    pub fn update(
        &mut self,
        odometer: Vec2,
        ranges: &[f32],
        robots: &[(Vec2, f32)],
        dt: f32,
        sensing: &Sensing,
        walls: &Walls,
    ) -> Body {
        let mut moved = odometer - self.odometer;
        // Twice the speed limit, and a metre for the odometer's own error: farther is no
        // displacement but a corrupt reading, and the next is taken from the last good one.
        if moved.length() <= 2.0 * self.max_speed * dt + 1.0 {
            self.odometer = odometer;
        } else {
            moved = Vec2::ZERO;
        }
        self.localizer.predict(moved, dt, &sensing.odometry);
        let lidar = &sensing.lidar;
        let reach = lidar.range + PAST_RANGE_SIGMAS * lidar.range_sigma;
        self.ranges.clear();
        self.ranges.extend(
            ranges
                .iter()
                .map(|&range| if range <= reach { range } else { f32::INFINITY }),
        );
        let correction = self.localizer.correct(&self.ranges, lidar, walls);
        let position = self.localizer.position();
        self.tracker
            .update(&blobs(&correction.unexplained, ranges.len(), position), robots, dt);
        Body {
            position,
            velocity: moved / dt.max(1e-6),
        }
    }

    /// The standard deviation of its own position (m), as [`Localizer::sigma`].
    pub fn sigma(&self) -> f32 {
        self.localizer.sigma()
    }

    /// The obstacles of unknown intent it follows, to avoid.
    pub fn movers(&self) -> impl Iterator<Item = PerceivedMover> + '_ {
        self.tracker.movers(BLOB_SIGMA)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use world::lidar::{Odometry, scan};

    /// A 20 x 10 m room.
    fn room() -> Walls {
        Walls::of(&[vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(20.0, 0.0),
            Vec2::new(20.0, 10.0),
            Vec2::new(0.0, 10.0),
        ]])
    }

    #[test]
    fn the_scan_holds_what_odometry_lets_drift() {
        // Odometry ten times worse than the default's bias, so that it drifts within the run.
        let (walls, lidar, noise) = (
            room(),
            Lidar::default(),
            OdometryNoise {
                scale_sigma: 0.05,
                bias_walk: 0.02,
                ..OdometryNoise::default()
            },
        );
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let mut odometry = Odometry::new(&noise, &mut rng);
        let start = Vec2::new(2.0, 5.0);
        let (mut truth, mut dead_reckoned) = (start, start);
        let mut localizer = Localizer::new(start, 0.05);
        let mut worst: f32 = 0.0;
        for step in 0..400 {
            // Back and forth along the room at 1.5 m/s.
            let velocity = if (step / 100) % 2 == 0 { 1.5 } else { -1.5 };
            let displacement = Vec2::new(velocity * 0.1, 0.02 * ((step as f32) * 0.1).sin());
            truth += displacement;
            let measured = odometry.measure(displacement, 0.1, &noise, &mut rng);
            dead_reckoned += measured;
            localizer.predict(measured, 0.1, &noise);
            let ranges = scan(truth, &lidar, &walls, &[], &mut rng);
            localizer.correct(&ranges, &lidar, &walls);
            worst = worst.max(localizer.position().distance(truth));
        }
        let drift = dead_reckoned.distance(truth);
        assert!(drift > 0.3, "odometry alone drifted only {drift} m");
        assert!(
            worst < 0.1,
            "the fused estimate was {worst} m off at worst (odometry: {drift} m)"
        );
    }

    #[test]
    fn a_person_in_the_scan_is_a_blob_and_a_robot_heard_from_is_not() {
        let (walls, lidar) = (
            room(),
            Lidar {
                dropout: 0.0,
                ..Lidar::default()
            },
        );
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let me = Vec2::new(5.0, 5.0);
        let person = (Vec2::new(9.0, 5.0), 0.3);
        let robot = (Vec2::new(5.0, 8.0), 0.5);
        let mut tracker = BlobTracker::default();
        let mut walked = person.0;
        for _ in 0..20 {
            walked += Vec2::new(0.0, 0.12);
            let ranges = scan(me, &lidar, &walls, &[(walked, person.1), robot], &mut rng);
            let mut localizer = Localizer::new(me, 0.01);
            let correction = localizer.correct(&ranges, &lidar, &walls);
            let found = blobs(&correction.unexplained, ranges.len(), localizer.position());
            tracker.update(&found, &[robot], 0.1);
        }
        let movers: Vec<PerceivedMover> = tracker.movers(0.1).collect();
        assert_eq!(movers.len(), 1, "{movers:?}");
        assert!(
            movers[0].position.distance(walked) < 0.4,
            "{movers:?} for a person at {walked}"
        );
        assert!((movers[0].velocity - Vec2::new(0.0, 1.2)).length() < 0.5, "{movers:?}");
    }

    /// A scan that is all strays (every other beam a return in the open, farther ones past any
    /// LIDAR's reach) and an odometer that leaps by 1e38 m: the robot stays where it was,
    /// finite, and follows at most [`MOST_BLOBS`] obstacles.
    #[test]
    fn a_hostile_scan_and_odometer_leave_the_belief_finite_and_the_obstacles_few() {
        let sensing = Sensing {
            lidar: Lidar {
                beams: 1440,
                ..Lidar::default()
            },
            ..Sensing::default()
        };
        let walls = room();
        let start = Vec2::new(10.0, 5.0);
        let mut perception = Perception::new(start, 2.0);
        let ranges: Vec<f32> = (0..1440)
            .map(|beam| match beam % 4 {
                0 => 1.0 + (beam % 7) as f32 * 0.3,
                2 => 3.0e38,
                _ => f32::INFINITY,
            })
            .collect();
        for step in 0..3 {
            let odometer = if step == 1 { Vec2::splat(1.0e38) } else { start };
            let belief = perception.update(odometer, &ranges, &[], 0.1, &sensing, &walls);
            assert!(belief.position.is_finite() && belief.velocity.is_finite(), "{belief:?}");
            assert!(belief.position.distance(start) < 0.5, "{belief:?}");
            let movers: Vec<PerceivedMover> = perception.movers().collect();
            assert!(
                !movers.is_empty() && movers.len() <= MOST_BLOBS,
                "{} obstacles",
                movers.len()
            );
            assert!(
                movers
                    .iter()
                    .all(|mover| mover.position.is_finite() && mover.velocity.is_finite())
            );
        }
    }

    /// A robot taken over mid-run starts at its odometer, at rest, uncertain enough for its
    /// scans to pull it in.
    #[test]
    fn a_resumed_robot_starts_at_its_odometer_at_rest() {
        let mut perception = Perception::resumed(Vec2::new(12.0, 5.0), 2.0);
        assert!(perception.sigma() >= RESUMED_SIGMA - 1e-6);
        let belief = perception.update(Vec2::new(12.0, 5.0), &[], &[], 0.1, &Sensing::default(), &room());
        assert_eq!(belief.velocity, Vec2::ZERO);
        assert_eq!(belief.position, Vec2::new(12.0, 5.0));
    }
}
