//! The in-process runner on RVO2's circle benchmark, in time per robot-step.
//!
//! Two windows of 50 steps each: from rest at the start (neighbours on the circle only), and
//! from the moment the robots crowd together near the centre (the expensive part); and one
//! whole run of 250 robots. The same are timed for RVO2 itself by `tools/rvo2_bench.py`.

use std::time::{Duration, Instant};

use agent::bench::{rvo2_circle, rvo2_circle_crowd_step};
use agent::runner::Runner;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

const WINDOW: u64 = 50;

fn circle(c: &mut Criterion) {
    for robots in [250usize, 1000, 5000] {
        let scenario = rvo2_circle(robots);
        let start = Runner::new(&scenario);
        let mut crowd = start.clone();
        for _ in 0..rvo2_circle_crowd_step(robots) {
            crowd.step();
        }
        for (phase, initial) in [("start", &start), ("crowd", &crowd)] {
            let mut group = c.benchmark_group(format!("circle-{phase}"));
            group.throughput(Throughput::Elements(robots as u64 * WINDOW));
            group.sample_size(10);
            group.measurement_time(Duration::from_secs(5));
            group.bench_function(robots.to_string(), |b| {
                b.iter_custom(|iterations| {
                    let mut total = Duration::ZERO;
                    for _ in 0..iterations {
                        let mut runner = initial.clone();
                        let began = Instant::now();
                        for _ in 0..WINDOW {
                            runner.step();
                        }
                        total += began.elapsed();
                    }
                    total
                })
            });
            group.finish();
        }
    }
}

/// A whole run of the 250-robot circle, start to arrival: the average RVO2's own timings of
/// its example describe.
fn circle_full(c: &mut Criterion) {
    let scenario = rvo2_circle(250);
    let mut probe = Runner::new(&scenario);
    while !probe.all_arrived() {
        probe.step();
    }
    let steps = probe.tick();
    let mut group = c.benchmark_group("circle-full");
    group.throughput(Throughput::Elements(250 * steps));
    group.sample_size(10);
    group.bench_function("250", |b| {
        b.iter(|| {
            let mut runner = Runner::new(&scenario);
            for _ in 0..steps {
                runner.step();
            }
            runner.tick()
        })
    });
    group.finish();
}

criterion_group!(benches, circle, circle_full);
criterion_main!(benches);
