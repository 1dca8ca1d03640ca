//! Continuous collision detection between consecutive ticks.
//!
//! All motion is linear within a tick: a robot moves from its position at one tick to its
//! position at the next (the world integrates `p += v dt`, so this is exact for robots), and a
//! mover's centre likewise (a mover turning at a waypoint within the tick is taken along the
//! chord). Movers only translate, so in a mover's frame a robot moves linearly too, and every
//! pair is a disc swept along a segment against a disc or a polygon standing still.
//!
//! A pair *overlaps* when it is deeper in contact than the tolerance ([`CONTACT_TOLERANCE`]):
//! touching is not colliding. A *collision* is an event: a pair that starts to overlap. A pair
//! that passes through another within one tick is one event, a pair that stays overlapping
//! over many ticks is one event, and one that separates and overlaps again is another.
//!
//! Static disc obstacles collide as the disc itself (the physical obstacle), not as the
//! polygon ORCA avoids around it.

mod broad;
mod narrow;

use glam::{DVec2, Vec2};
use serde::Serialize;
use world::scenario::{MoverShape, Obstacle, Scenario};

pub use broad::{Aabb, BroadPhase, PairFinder};
pub use narrow::{
    PairSweep, Segment, closest_approach, polygon_contains, polygon_signed_distance, sweep_disc_polygon, sweep_discs,
};

/// Overlaps shallower than this are contact, not collision (m). The ORCA core's corrected
/// variant treats robots overlapping by rounding only (1e-4 of the combined radius) as
/// touching; this is the same idea at the observer, as an absolute depth.
pub const CONTACT_TOLERANCE: f32 = 1.0e-4;

/// A shape robots collide with, standing still in its own frame.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// A disc.
    Disc {
        /// Centre (m).
        center: DVec2,
        /// Radius (m).
        radius: f64,
    },
    /// A polygon (counter-clockwise, possibly non-convex), or a wall of two vertices.
    Polygon(Vec<DVec2>),
}

impl Shape {
    /// A static obstacle, in the world's frame.
    pub fn from_obstacle(obstacle: &Obstacle) -> Shape {
        match obstacle {
            Obstacle::Polygon(vertices) => Shape::Polygon(vertices.iter().map(|v| v.as_dvec2()).collect()),
            Obstacle::Disc { center, radius, .. } => Shape::Disc {
                center: center.as_dvec2(),
                radius: f64::from(*radius),
            },
        }
    }

    /// A mover's shape, around its centre.
    pub fn from_mover(shape: &MoverShape) -> Shape {
        match shape {
            MoverShape::Disc(radius) => Shape::Disc {
                center: DVec2::ZERO,
                radius: f64::from(*radius),
            },
            MoverShape::Polygon(vertices) => Shape::Polygon(vertices.iter().map(|v| v.as_dvec2()).collect()),
        }
    }

    /// Its bounding box in its own frame; `None` for a polygon without vertices.
    pub fn bounds(&self) -> Option<Aabb> {
        match self {
            Shape::Disc { center, radius } => Some(Aabb {
                min: *center - DVec2::splat(*radius),
                max: *center + DVec2::splat(*radius),
            }),
            Shape::Polygon(vertices) => Aabb::around(vertices.iter().copied()),
        }
    }
}

/// A disc of `radius` whose centre moves along `centre`, in the shape's frame, against the
/// shape. `tolerance` is the contact tolerance; `spans` is scratch.
pub fn sweep_disc_shape(
    centre: Segment,
    radius: f64,
    shape: &Shape,
    tolerance: f64,
    spans: &mut Vec<(f64, f64)>,
) -> PairSweep {
    match shape {
        Shape::Disc { center, radius: other } => {
            sweep_discs(centre, Segment::still(*center), radius + other - tolerance)
        }
        Shape::Polygon(vertices) => sweep_disc_polygon(centre, radius - tolerance, vertices, spans),
    }
}

/// Where a body went in one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Travel {
    /// Position at the previous tick (m).
    pub from: Vec2,
    /// Position at this tick (m).
    pub to: Vec2,
    /// Seen for the first time (the first tick, or back from an invalid state): an overlap
    /// already there at the start counts as a collision.
    pub fresh: bool,
}

impl Travel {
    /// First seen at `at`.
    pub fn first(at: Vec2) -> Travel {
        Travel {
            from: at,
            to: at,
            fresh: true,
        }
    }

    fn segment(&self) -> Segment {
        Segment {
            from: self.from.as_dvec2(),
            to: self.to.as_dvec2(),
        }
    }
}

/// What a robot collided with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Other {
    /// Another robot, by index.
    Robot(usize),
    /// A static obstacle, by index in the scenario.
    Obstacle(usize),
    /// A moving obstacle, by index in the scenario.
    Mover(usize),
}

/// The start of an overlap within a tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// The robot (for two robots, the lower index).
    pub robot: usize,
    /// What it collided with.
    pub other: Other,
    /// When the overlap began, as a share of the tick (0 = the previous tick).
    pub at: f64,
}

/// What one tick's sweep found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TickContacts {
    /// Overlaps that began in the tick, ordered by time, then robot, then other. A pair that
    /// enters more than once in one tick (only possible around a non-convex polygon) gives
    /// one contact per entry, all at the time of the first.
    pub contacts: Vec<Contact>,
    /// Robot pairs overlapping at the end of the tick.
    pub robot_robot_overlaps: u64,
    /// Robot-obstacle pairs (movers included) overlapping at the end of the tick.
    pub robot_obstacle_overlaps: u64,
    /// The smallest surface distance of two robots within the tick (continuous), among the
    /// pairs that came within the `reach` asked for: exact whenever it is within that reach.
    pub closest: Option<Closest>,
}

/// The closest two robots came.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Closest {
    /// Surface distance (m), negative when overlapping.
    pub gap: f64,
    /// The two robots.
    pub robots: (usize, usize),
    /// When, as a share of the tick.
    pub at: f64,
}

/// Who a broad-phase box belongs to.
#[derive(Clone, Copy, Debug)]
enum Owner {
    Robot(usize),
    Obstacle(usize),
    Mover(usize),
}

/// Detects collisions tick by tick for one scenario's robots, obstacles and movers. It holds
/// the shapes and its buffers, no state of the run: what it finds depends only on the two
/// ticks it is given.
#[derive(Clone, Debug)]
pub struct Detector {
    tolerance: f64,
    broad_phase: BroadPhase,
    radii: Vec<f64>,
    obstacles: Vec<Shape>,
    obstacle_boxes: Vec<Option<Aabb>>,
    movers: Vec<Shape>,
    mover_boxes: Vec<Option<Aabb>>,
    finder: PairFinder,
    boxes: Vec<Aabb>,
    owners: Vec<Owner>,
    pairs: Vec<(u32, u32)>,
    spans: Vec<(f64, f64)>,
}

impl Detector {
    /// A detector for the scenario's robots, static obstacles and movers. A negative or NaN
    /// tolerance is taken as zero.
    pub fn new(scenario: &Scenario, tolerance: f32, broad_phase: BroadPhase) -> Detector {
        let obstacles: Vec<Shape> = scenario.obstacles.iter().map(Shape::from_obstacle).collect();
        let movers: Vec<Shape> = scenario.movers.iter().map(|m| Shape::from_mover(&m.shape)).collect();
        Detector {
            tolerance: f64::from(tolerance).max(0.0),
            broad_phase,
            radii: scenario.robots.iter().map(|r| f64::from(r.params.radius)).collect(),
            obstacle_boxes: obstacles.iter().map(Shape::bounds).collect(),
            obstacles,
            mover_boxes: movers.iter().map(Shape::bounds).collect(),
            movers,
            finder: PairFinder::default(),
            boxes: Vec::new(),
            owners: Vec::new(),
            pairs: Vec::new(),
            spans: Vec::new(),
        }
    }

    /// The contact tolerance in use (m).
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }

    /// Sweeps one tick. `robots[i]` is robot i's travel, `None` to leave it out (an invalid
    /// state); likewise `movers`. Robot pairs are examined for the closest approach when
    /// their swept discs come within `reach` (m) of each other; collisions need no reach.
    ///
    /// Slices shorter than the scenario's leave the missing bodies out; longer ones are cut.
    pub fn sweep(&mut self, robots: &[Option<Travel>], movers: &[Option<Travel>], reach: f64, out: &mut TickContacts) {
        out.contacts.clear();
        out.robot_robot_overlaps = 0;
        out.robot_obstacle_overlaps = 0;
        out.closest = None;
        let half_reach = if reach > 0.0 { 0.5 * reach } else { 0.0 };

        self.boxes.clear();
        self.owners.clear();
        for (id, travel) in robots.iter().enumerate().take(self.radii.len()) {
            if let Some(travel) = travel {
                self.boxes
                    .push(Aabb::swept_disc(travel.segment(), self.radii[id] + half_reach));
                self.owners.push(Owner::Robot(id));
            }
        }
        let robot_boxes = self.boxes.len();
        for (index, shape_box) in self.obstacle_boxes.iter().enumerate() {
            if let Some(b) = shape_box {
                self.boxes.push(*b);
                self.owners.push(Owner::Obstacle(index));
            }
        }
        for (index, travel) in movers.iter().enumerate().take(self.movers.len()) {
            if let (Some(travel), Some(b)) = (travel, self.mover_boxes[index]) {
                self.boxes.push(b.swept(travel.segment()));
                self.owners.push(Owner::Mover(index));
            }
        }

        self.finder
            .find(self.broad_phase, &self.boxes, robot_boxes, &mut self.pairs);

        for &(i, j) in &self.pairs {
            let Owner::Robot(robot) = self.owners[i as usize] else {
                continue;
            };
            let Some(travel) = robots[robot] else {
                continue;
            };
            let path = travel.segment();
            let radius = self.radii[robot];
            let (sweep, other) = match self.owners[j as usize] {
                Owner::Robot(other) => {
                    let Some(other_travel) = robots[other] else {
                        continue;
                    };
                    let other_path = other_travel.segment();
                    let combined = radius + self.radii[other];
                    let (gap, at) = closest_approach(path, other_path, combined);
                    let robots = (robot.min(other), robot.max(other));
                    // Ties go to the lowest pair, whatever order the broad phase found them in.
                    if gap <= reach && out.closest.is_none_or(|c| (gap, robots) < (c.gap, c.robots)) {
                        out.closest = Some(Closest { gap, robots, at });
                    }
                    let mut sweep = sweep_discs(path, other_path, combined - self.tolerance);
                    if travel.fresh || other_travel.fresh {
                        sweep = counted_from_start(sweep);
                    }
                    out.robot_robot_overlaps += u64::from(sweep.overlapping_after);
                    (sweep, Other::Robot(other))
                }
                Owner::Obstacle(index) => {
                    // The robot's box above may be grown by the reach; the obstacle needs none.
                    if !Aabb::swept_disc(path, radius).overlaps(&self.boxes[j as usize]) {
                        continue;
                    }
                    let mut sweep =
                        sweep_disc_shape(path, radius, &self.obstacles[index], self.tolerance, &mut self.spans);
                    if travel.fresh {
                        sweep = counted_from_start(sweep);
                    }
                    out.robot_obstacle_overlaps += u64::from(sweep.overlapping_after);
                    (sweep, Other::Obstacle(index))
                }
                Owner::Mover(index) => {
                    if !Aabb::swept_disc(path, radius).overlaps(&self.boxes[j as usize]) {
                        continue;
                    }
                    let Some(mover_travel) = movers[index] else {
                        continue;
                    };
                    let relative = path.relative_to(mover_travel.segment());
                    let mut sweep =
                        sweep_disc_shape(relative, radius, &self.movers[index], self.tolerance, &mut self.spans);
                    if travel.fresh || mover_travel.fresh {
                        sweep = counted_from_start(sweep);
                    }
                    out.robot_obstacle_overlaps += u64::from(sweep.overlapping_after);
                    (sweep, Other::Mover(index))
                }
            };
            if let Some(at) = sweep.first_entry {
                let (robot, other) = match other {
                    Other::Robot(other) => (robot.min(other), Other::Robot(robot.max(other))),
                    other => (robot, other),
                };
                for _ in 0..sweep.entries {
                    out.contacts.push(Contact { robot, other, at });
                }
            }
        }
        out.contacts.sort_by(|a, b| {
            a.at.total_cmp(&b.at)
                .then(a.robot.cmp(&b.robot))
                .then(a.other.cmp(&b.other))
        });
    }

    /// The smallest surface distance between two of the robots at `positions` (`None` for a
    /// robot left out), found by widening the reach until a pair is within it; `None` for
    /// fewer than two robots. For the first tick, before any reach is known.
    pub fn closest_gap(&mut self, positions: &[Option<Vec2>]) -> Option<Closest> {
        let robots: Vec<Option<Travel>> = positions.iter().map(|p| p.map(Travel::first)).collect();
        let points: Vec<DVec2> = positions.iter().flatten().map(|p| p.as_dvec2()).collect();
        let scene = Aabb::around(points.iter().copied())?;
        let largest = (scene.max - scene.min).max_element() + 2.0 * self.radii.iter().copied().fold(0.0, f64::max);
        let mut reach = self.radii.iter().copied().fold(0.0, f64::max).max(1.0e-3);
        let mut found = TickContacts::default();
        // A pair found within the reach is the closest: any closer pair is within it too.
        // Once the reach spans the scene every pair is examined.
        for _ in 0..128 {
            self.sweep_robots_only(&robots, reach, &mut found);
            if found.closest.is_some_and(|c| c.gap <= reach) || reach > 2.0 * largest || !reach.is_finite() {
                return found.closest;
            }
            reach *= 4.0;
        }
        found.closest
    }

    fn sweep_robots_only(&mut self, robots: &[Option<Travel>], reach: f64, out: &mut TickContacts) {
        let obstacle_boxes = std::mem::take(&mut self.obstacle_boxes);
        self.sweep(robots, &[], reach, out);
        self.obstacle_boxes = obstacle_boxes;
    }
}

/// A pair seen for the first time: an overlap at the start is a new one.
fn counted_from_start(sweep: PairSweep) -> PairSweep {
    if sweep.overlapping_before {
        PairSweep {
            entries: sweep.entries + 1,
            first_entry: Some(0.0),
            ..sweep
        }
    } else {
        sweep
    }
}
