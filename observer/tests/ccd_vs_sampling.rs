//! The continuous detector against dense time sampling on random pairs. Sampling misses
//! grazing contacts, so the comparison has a margin: whenever sampling sees an overlap deeper
//! than 1e-3 the detector must report one, and whenever the detector reports none the sampled
//! minimum distance must be at least -tolerance.

mod common;

use common::*;
use glam::{DVec2, Vec2};
use observer::collide::{
    BroadPhase, CONTACT_TOLERANCE, Detector, PairSweep, Segment, Shape, TickContacts, Travel, polygon_signed_distance,
    sweep_disc_shape, sweep_discs,
};
use proptest::prelude::*;

const SUBSTEPS: usize = 2000;
const DEEP: f64 = 1.0e-3;

fn tolerance() -> f64 {
    f64::from(CONTACT_TOLERANCE)
}

/// Smallest sampled surface distance over the tick.
fn sampled_min(gap_at: impl Fn(f64) -> f64) -> f64 {
    (0..=SUBSTEPS)
        .map(|k| gap_at(k as f64 / SUBSTEPS as f64))
        .fold(f64::INFINITY, f64::min)
}

fn reports_overlap(sweep: &PairSweep) -> bool {
    sweep.entries > 0 || sweep.overlapping_before || sweep.overlapping_after
}

fn check(sweep: PairSweep, sampled: f64) -> Result<(), TestCaseError> {
    if sampled < -DEEP {
        prop_assert!(reports_overlap(&sweep), "sampled overlap {sampled}, detector {sweep:?}");
    }
    if !reports_overlap(&sweep) {
        prop_assert!(sampled >= -tolerance() - 1e-9, "detector saw none, sampled {sampled}");
    }
    Ok(())
}

fn point() -> impl Strategy<Value = DVec2> {
    (-6.0f32..6.0, -6.0f32..6.0).prop_map(|(x, y)| Vec2::new(x, y).as_dvec2())
}

/// A star-shaped polygon around `centre`, counter-clockwise, possibly non-convex; three to
/// eight vertices, or a wall of two.
fn polygon_shape() -> impl Strategy<Value = Vec<DVec2>> {
    (
        point(),
        prop::collection::vec(0.3f32..4.0, 2..9),
        0.0f32..std::f32::consts::TAU,
    )
        .prop_map(|(centre, radii, phase)| {
            let count = radii.len();
            radii
                .iter()
                .enumerate()
                .map(|(i, &r)| {
                    let angle = phase + i as f32 * std::f32::consts::TAU / count as f32;
                    centre + Vec2::new(r * angle.cos(), r * angle.sin()).as_dvec2()
                })
                .collect()
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn two_moving_discs(a0 in point(), a1 in point(), b0 in point(), b1 in point(), ra in 0.05f64..2.0, rb in 0.05f64..2.0) {
        let (a, b) = (Segment { from: a0, to: a1 }, Segment { from: b0, to: b1 });
        let sweep = sweep_discs(a, b, ra + rb - tolerance());
        let sampled = sampled_min(|t| a.at(t).distance(b.at(t)) - ra - rb);
        check(sweep, sampled)?;
    }

    #[test]
    fn a_moving_disc_against_a_polygon(from in point(), to in point(), radius in 0.05f64..1.5, vertices in polygon_shape()) {
        let centre = Segment { from, to };
        let shape = Shape::Polygon(vertices.clone());
        let sweep = sweep_disc_shape(centre, radius, &shape, tolerance(), &mut Vec::new());
        let sampled = sampled_min(|t| {
            let p = centre.at(t);
            // A wall of two vertices has no inside: its distance is never negative.
            polygon_signed_distance(&vertices, p) - radius
        });
        check(sweep, sampled)?;
    }

    #[test]
    fn a_robot_against_a_moving_polygon_through_the_detector(
        from in point(), to in point(), radius in 0.05f32..1.5,
        m0 in point(), m1 in point(), vertices in polygon_shape(),
    ) {
        // The mover's shape around its centre: the polygon as generated, less its first vertex.
        let around: Vec<DVec2> = vertices.iter().map(|v| *v - vertices[0]).collect();
        let shape: Vec<(f32, f32)> = around.iter().map(|v| (v.x as f32, v.y as f32)).collect();
        let mover = polygon_mover(&shape, &[(0.0, 0.0)], 0.0);
        let scenario = scenario(&[radius], vec![], vec![mover]);
        let mut detector = Detector::new(&scenario, CONTACT_TOLERANCE, BroadPhase::Grid);
        let f32_point = |p: DVec2| Vec2::new(p.x as f32, p.y as f32);
        let robot = Travel { from: f32_point(from), to: f32_point(to), fresh: false };
        let mover_travel = Travel { from: f32_point(m0), to: f32_point(m1), fresh: false };
        let mut found = TickContacts::default();
        detector.sweep(&[Some(robot)], &[Some(mover_travel)], 0.0, &mut found);
        let polygon_f32: Vec<DVec2> = shape.iter().map(|&(x, y)| DVec2::new(f64::from(x), f64::from(y))).collect();
        let robot_path = Segment { from: robot.from.as_dvec2(), to: robot.to.as_dvec2() };
        let mover_path = Segment { from: mover_travel.from.as_dvec2(), to: mover_travel.to.as_dvec2() };
        let sampled = sampled_min(|t| {
            polygon_signed_distance(&polygon_f32, robot_path.at(t) - mover_path.at(t)) - f64::from(radius)
        });
        let reported = !found.contacts.is_empty() || found.robot_obstacle_overlaps > 0
            || sweep_disc_shape(robot_path.relative_to(mover_path), f64::from(radius), &Shape::Polygon(polygon_f32.clone()), tolerance(), &mut Vec::new()).overlapping_before;
        if sampled < -DEEP {
            prop_assert!(reported, "sampled overlap {sampled}, detector {found:?}");
        }
        if !reported {
            prop_assert!(sampled >= -tolerance() - 1e-9, "detector saw none, sampled {sampled}");
        }
    }
}
