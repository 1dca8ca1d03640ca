//! Time per tick of the tally (collision detection and metrics) for crowds of robots.

use std::hint::black_box;

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use observer::collide::BroadPhase;
use observer::metrics::{Settings, Tally};
use world::physics::Body;
use world::scenario::Scenario;

/// `robots` robots on a circle heading straight for the opposite point, 2 m discs spaced
/// 2.5 radii apart on the circle; the ticks from step `from`, `count` of them.
fn circle(robots: usize, from: u64, count: u64) -> (Scenario, Vec<Vec<Body>>) {
    let radius = robots as f32 * 5.0 / std::f32::consts::TAU;
    let text = format!(
        "name = \"bench\"\ndt = 0.1\nmax_steps = 1000\n[defaults]\nradius = 2.0\nmax_speed = 10.0\n\
         [[circle]]\ncount = {robots}\nradius = {radius}\n"
    );
    let scenario = Scenario::from_toml(&text, "bench").expect("a valid scenario");
    let ticks = (from..from + count)
        .map(|tick| {
            scenario
                .robots
                .iter()
                .map(|r| {
                    let direction = (r.goal - r.start).normalize_or_zero();
                    Body {
                        position: r.start + direction * (tick as f32 * 1.0),
                        velocity: direction * 10.0,
                    }
                })
                .collect()
        })
        .collect();
    (scenario, ticks)
}

fn tally(c: &mut Criterion) {
    let mut group = c.benchmark_group("tally");
    // The circle's radius is about 800 m: from rest, and halfway in (robots twice as close).
    for (name, from) in [("circle-1000-start", 0), ("circle-1000-halfway", 400)] {
        let (scenario, ticks) = circle(1000, from, 20);
        group.throughput(Throughput::Elements(ticks.len() as u64));
        for (label, broad_phase) in [("grid", BroadPhase::Grid), ("all-pairs", BroadPhase::AllPairs)] {
            group.bench_function(format!("{name}/{label}"), |b| {
                b.iter_batched(
                    || {
                        Tally::with_settings(
                            &scenario,
                            Settings {
                                broad_phase,
                                ..Settings::default()
                            },
                        )
                    },
                    |mut tally| {
                        for (k, robots) in ticks.iter().enumerate() {
                            black_box(tally.observe(k as u64, robots, &[], &[]).ok());
                        }
                        tally
                    },
                    BatchSize::LargeInput,
                )
            });
        }
    }
    group.finish();
}

criterion_group!(benches, tally);
criterion_main!(benches);
