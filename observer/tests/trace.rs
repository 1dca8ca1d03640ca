//! The CSV trace: header, tick 0, and floats that read back exactly.

use glam::Vec2;
use observer::trace::{HEADER, TraceError, TraceWriter, read_trace};
use proptest::prelude::*;
use world::physics::Body;

fn body(values: [f32; 4]) -> Body {
    Body {
        position: Vec2::new(values[0], values[1]),
        velocity: Vec2::new(values[2], values[3]),
    }
}

fn same_bits(a: f32, b: f32) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

#[test]
fn header_then_one_row_per_robot_per_tick() {
    let mut writer = TraceWriter::new(Vec::new(), 0.1).unwrap();
    writer
        .write_tick(0, &[body([0.0, 1.0, 0.0, 0.0]), body([2.5, -3.0, 0.0, 0.0])])
        .unwrap();
    writer
        .write_tick(3, &[body([0.1, 1.0, 1.0, 0.0]), body([2.5, -3.0, 0.0, -0.5])])
        .unwrap();
    let text = String::from_utf8(writer.finish().unwrap()).unwrap();
    assert_eq!(
        text,
        format!("{HEADER}\n0,0,0,0,1,0,0\n0,0,1,2.5,-3,0,0\n3,0.3,0,0.1,1,1,0\n3,0.3,1,2.5,-3,0,-0.5\n")
    );
}

#[test]
fn a_wrong_header_or_row_is_an_error_with_its_line() {
    assert!(matches!(read_trace("tick,x\n".as_bytes()), Err(TraceError::Header(_))));
    let text = format!("{HEADER}\n0,0,0,1,2,3,4\n1,0.1,0,1,2,x,4\n");
    match read_trace(text.as_bytes()) {
        Err(TraceError::Row { line, message }) => {
            assert_eq!(line, 3);
            assert!(message.contains("vx"), "{message}");
        }
        other => panic!("{other:?}"),
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// Any f32 at all, subnormals, infinities and NaN included, reads back with its bits.
    #[test]
    fn floats_round_trip_exactly(
        bits in prop::collection::vec(prop::array::uniform4(any::<u32>()), 1..20),
        dt in 1.0e-4f32..1.0,
        tick in 0u64..10_000_000,
    ) {
        let bodies: Vec<Body> = bits.iter().map(|b| body(b.map(f32::from_bits))).collect();
        let mut writer = TraceWriter::new(Vec::new(), dt).unwrap();
        writer.write_tick(tick, &bodies).unwrap();
        let bytes = writer.finish().unwrap();
        let rows = read_trace(bytes.as_slice()).unwrap();
        prop_assert_eq!(rows.len(), bodies.len());
        for (row, body) in rows.iter().zip(&bodies) {
            prop_assert_eq!(row.tick, tick);
            prop_assert_eq!(row.time, observer::metrics::tick_time(tick, dt));
            let pairs = [
                (row.body.position.x, body.position.x),
                (row.body.position.y, body.position.y),
                (row.body.velocity.x, body.velocity.x),
                (row.body.velocity.y, body.velocity.y),
            ];
            for (read, written) in pairs {
                prop_assert!(same_bits(read, written), "{} read back as {}", written, read);
            }
        }
    }
}
