//! ORCA-FL acting as designed, and running every built-in scenario.

use agent::controllers;
use agent::orca::{Neighbor, Robot, Variant};
use agent::policy::{Motion, Policy};
use agent::runner::Runner;
use glam::Vec2;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use world::scenario::{Fuzzy, FuzzyNeighbors, Scenario, builtin_names};

thread_local! {
    /// Allocations made by this thread so far.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

/// The system allocator, counting each thread's allocations (tests run on several threads).
struct CountingAllocator;

// SAFETY: every call is passed on to the system allocator unchanged.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // `try_with`: a thread may allocate while its locals are being destroyed.
        let _ = ALLOCATIONS.try_with(|count| count.set(count.get() + 1));
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

fn robot() -> Robot {
    Robot {
        position: Vec2::ZERO,
        velocity: Vec2::new(5.0, 0.0),
        preferred_velocity: Vec2::new(10.0, 0.0),
        radius: 2.0,
        max_speed: 10.0,
        time_horizon: 2.0,
        time_horizon_obst: 2.0,
        variant: Variant::Corrected,
        velocity_reach: None,
    }
}

/// The robot of [`robot`] as its neighbours see it: at rest in acceleration, 10 m/s and
/// 20 m/s² limits, two robots around it.
fn own() -> Motion {
    Motion {
        max_speed: 10.0,
        max_accel: 20.0,
        density: 2,
        ..Motion::default()
    }
}

#[test]
fn near_fast_accelerating_neighbour_gets_more_than_half() {
    let orca_fl = controllers::orca_fl(&Fuzzy::default(), 15.0).unwrap();
    // 1 m between surfaces, at 9 of 10 m/s, speeding up at 15 of 20 m/s².
    let near = Neighbor::reciprocal(Vec2::new(5.0, 0.0), Vec2::new(-9.0, 0.0), 2.0);
    let (s, y) = orca_fl.evaluate(
        &robot(),
        20.0,
        0.1,
        &near,
        Motion::accelerating(Vec2::new(-15.0, 0.0)),
        3,
    );
    assert!(s > 0.5, "responsibility {s}");
    assert!(y > 1.0, "an accelerating neighbour is predicted faster: {y}");
}

#[test]
fn far_slow_neighbour_gets_less_than_half() {
    let orca_fl = controllers::orca_fl(&Fuzzy::default(), 15.0).unwrap();
    // 14 m between surfaces (near the sensor range), at 1 of 10 m/s, slowing down.
    let far = Neighbor::reciprocal(Vec2::new(18.0, 0.0), Vec2::new(-1.0, 0.0), 2.0);
    let (s, y) = orca_fl.evaluate(&robot(), 20.0, 0.1, &far, Motion::accelerating(Vec2::new(5.0, 0.0)), 1);
    assert!(s < 0.5, "responsibility {s}");
    assert!(y < 1.0, "a decelerating neighbour is predicted slower: {y}");
}

#[test]
fn nearest_only_shapes_one_neighbour() {
    let mut settings = Fuzzy::default();
    let mut neighbors = vec![
        Neighbor::reciprocal(Vec2::new(5.0, 0.0), Vec2::new(-9.0, 0.0), 2.0),
        Neighbor::reciprocal(Vec2::new(8.0, 3.0), Vec2::new(-5.0, 0.0), 2.0),
    ];
    let motions = [Motion::default(); 2];
    controllers::orca_fl(&settings, 15.0)
        .unwrap()
        .shape(&robot(), &own(), 0.1, 0.1, &mut neighbors, 2, &motions);
    assert!(neighbors[0].predicted_velocity.is_some());
    assert_eq!(neighbors[1].responsibility, 0.5);
    assert_eq!(neighbors[1].predicted_velocity, None);
    settings.neighbors = FuzzyNeighbors::All;
    controllers::orca_fl(&settings, 15.0)
        .unwrap()
        .shape(&robot(), &own(), 0.1, 0.1, &mut neighbors, 2, &motions);
    assert!(neighbors[1].predicted_velocity.is_some());
}

#[test]
fn orca_fl_runs_every_builtin_scenario() {
    for name in builtin_names() {
        let scenario = Scenario::load(name).unwrap();
        let policy = Policy::OrcaFl(controllers::orca_fl(&scenario.fuzzy, scenario.sensing.range).unwrap());
        let mut runner = Runner::with_policy(&scenario, policy);
        runner.run(|_| {});
        assert!(runner.finished(), "{name}");
        assert!(runner.bodies().iter().all(|b| b.position.is_finite()), "{name}");
    }
}

#[test]
fn orca_fl_differs_from_orca() {
    let scenario = Scenario::load("circle").unwrap();
    let mut orca = Runner::new(&scenario);
    let policy = Policy::OrcaFl(controllers::orca_fl(&scenario.fuzzy, scenario.sensing.range).unwrap());
    let mut orca_fl = Runner::with_policy(&scenario, policy);
    for _ in 0..120 {
        orca.step();
        orca_fl.step();
    }
    assert_ne!(orca.bodies(), orca_fl.bodies());
}

#[test]
fn orca_fl_evaluation_allocates_nothing_once_warm() {
    let orca_fl = controllers::orca_fl(&Fuzzy::default(), 15.0).unwrap();
    // Neighbours near and far, slow and fast, speeding up and slowing down.
    let cases: Vec<(Neighbor, Motion)> = (0..200)
        .map(|i| {
            let t = i as f32 / 199.0;
            let position = Vec2::new(4.0 + 14.0 * t, 3.0 * (7.0 * t).sin());
            let neighbor = Neighbor::reciprocal(position, Vec2::new(-10.0 * (1.0 - t), 1.0), 2.0);
            let acceleration = Vec2::new(20.0 * (11.0 * t).cos(), 0.0);
            (neighbor, Motion::accelerating(acceleration))
        })
        .collect();
    let evaluate_all = || {
        for (i, (neighbor, motion)) in cases.iter().enumerate() {
            std::hint::black_box(orca_fl.evaluate(&robot(), 20.0, 0.1, neighbor, *motion, 1 + i % 6));
        }
    };
    // The first pass grows the buffers to what these cases need.
    evaluate_all();
    let before = ALLOCATIONS.with(Cell::get);
    evaluate_all();
    assert_eq!(ALLOCATIONS.with(Cell::get) - before, 0);
}

/// Robot `a` deciding about `b`: its ORCA-FL neighbour after shaping, and its ORCA line.
fn shaped(orca_fl: &agent::policy::OrcaFl, a: (Robot, Motion), b: (Robot, Motion)) -> (Neighbor, agent::orca::Line) {
    let (robot, own) = a;
    let (other, motion) = b;
    let mut neighbors = [Neighbor::reciprocal(other.position, other.velocity, other.radius)];
    orca_fl.shape(&robot, &own, 0.1, 0.1, &mut neighbors, 1, &[motion]);
    let line = agent::orca::robot_line(&robot, &neighbors[0], 0.1).expect("a line");
    (neighbors[0], line)
}

fn pair_member(position: Vec2, velocity: Vec2, acceleration: Vec2) -> (Robot, Motion) {
    (
        Robot {
            position,
            velocity,
            ..robot()
        },
        Motion { acceleration, ..own() },
    )
}

thread_local! {
    /// The robust controllers, compiled once per thread.
    static ROBUST: agent::policy::OrcaFl = controllers::orca_fl(&Fuzzy::default().robust(), 15.0).unwrap();
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(300))]

    /// The reciprocal reading: both robots of a pair, each from the same broadcast states,
    /// take shares that add up to one and assume the same two velocities, so that their ORCA
    /// lines are the two halves of one avoidance (RVO2's guarantee with unequal shares).
    #[test]
    fn reciprocal_shares_add_up_to_one_and_both_robots_build_one_velocity_obstacle(
        ax in -20.0f32..20.0, ay in -20.0f32..20.0, bx in -20.0f32..20.0, by in -20.0f32..20.0,
        avx in -7.0f32..7.0, avy in -7.0f32..7.0, bvx in -7.0f32..7.0, bvy in -7.0f32..7.0,
        aax in -20.0f32..20.0, bax in -20.0f32..20.0,
    ) {
        let a = pair_member(Vec2::new(ax, ay), Vec2::new(avx, avy), Vec2::new(aax, 0.0));
        let b = pair_member(Vec2::new(bx, by), Vec2::new(bvx, bvy), Vec2::new(0.0, bax));
        proptest::prop_assume!(a.0.position.distance(b.0.position) > 4.5);
        let orca_fl = ROBUST.with(|orca_fl| orca_fl.clone());
        let (b_seen_by_a, line_a) = shaped(&orca_fl, a, b);
        let (a_seen_by_b, line_b) = shaped(&orca_fl, b, a);
        proptest::prop_assert!((b_seen_by_a.responsibility + a_seen_by_b.responsibility - 1.0).abs() < 1e-5);
        // Each robot assumes for itself what the other predicts of it.
        proptest::prop_assert_eq!(b_seen_by_a.own_velocity, a_seen_by_b.predicted_velocity);
        proptest::prop_assert_eq!(a_seen_by_b.own_velocity, b_seen_by_a.predicted_velocity);
        // Opposite boundaries, and the two shifts add up to one whole u.
        proptest::prop_assert!((line_a.direction + line_b.direction).length() < 1e-4, "{:?} {:?}", line_a, line_b);
        let u_a = (line_a.point - b_seen_by_a.own_velocity.unwrap()) / b_seen_by_a.responsibility.max(1e-6);
        let u_b = (line_b.point - a_seen_by_b.own_velocity.unwrap()) / a_seen_by_b.responsibility.max(1e-6);
        if b_seen_by_a.responsibility > 0.05 && a_seen_by_b.responsibility > 0.05 {
            proptest::prop_assert!((u_a + u_b).length() < 1e-3 * (1.0 + u_a.length()), "{:?} {:?}", u_a, u_b);
        }
    }
}

/// The paper's reading shares unequally: FLC1 on each robot's own view of the other gives
/// a pair shares that need not add up to one (why `shares = "reciprocal"` exists).
#[test]
fn paper_shares_of_a_pair_need_not_add_up_to_one() {
    let orca_fl = controllers::orca_fl(&Fuzzy::default(), 15.0).unwrap();
    let a = pair_member(Vec2::ZERO, Vec2::new(9.0, 0.0), Vec2::ZERO);
    let b = pair_member(Vec2::new(6.0, 0.0), Vec2::new(-9.0, 0.0), Vec2::ZERO);
    let (b_seen_by_a, _) = shaped(&orca_fl, a, b);
    let (a_seen_by_b, _) = shaped(&orca_fl, b, a);
    let sum = b_seen_by_a.responsibility + a_seen_by_b.responsibility;
    assert!((sum - 1.0).abs() > 0.1, "shares {sum}");
}

/// A reachable prediction moves the neighbour's velocity by no more than its acceleration
/// limit allows within the lead, and never past its speed limit; the paper's does both.
#[test]
fn reachable_prediction_stays_within_the_neighbours_limits() {
    let near = Neighbor::reciprocal(Vec2::new(6.0, 0.0), Vec2::new(-6.0, 0.0), 2.0);
    // 12 of 20 m/s²: the paper's scaling puts 20 on the foot of the Acc term, where no rule
    // fires and FLC2 answers 1.
    let speeding_up = Motion {
        acceleration: Vec2::new(-12.0, 0.0),
        ..own()
    };
    let shape = |fuzzy: &Fuzzy| {
        let mut neighbors = [near];
        controllers::orca_fl(fuzzy, 15.0)
            .unwrap()
            .shape(&robot(), &own(), 0.1, 0.1, &mut neighbors, 1, &[speeding_up]);
        neighbors[0].predicted_velocity.unwrap()
    };
    let paper = shape(&Fuzzy::default());
    let reachable = shape(&Fuzzy::default().robust());
    assert!(
        (paper - near.velocity).length() > 20.0 * 0.1 + 0.5,
        "the paper's: {paper}"
    );
    assert!((reachable - near.velocity).length() <= 20.0 * 0.1 + 1e-4, "{reachable}");
    assert!(reachable.length() <= 10.0 + 1e-4, "{reachable}");
    assert!(
        reachable.x < near.velocity.x,
        "an accelerating neighbour is predicted faster: {reachable}"
    );
}
