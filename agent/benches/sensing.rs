//! What sensing by LIDAR costs, per robot and tick: the world's side (each robot's odometer
//! and scan, `world::simulation` in `Mode::Lidar`), the robot's side (odometry and the scan
//! matched against the map, `agent::localize::Perception`), and whole steps of the in-process
//! runner with exact states and with LIDAR, on the mapped scenarios `maze` and `office`.

use std::time::Duration;

use agent::localize::Perception;
use agent::policy::Policy;
use agent::runner::Runner;
use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use world::scenario::Scenario;
use world::sensing::{Mode, Reading};
use world::simulation::Simulation;

/// Steps into the run before a window is timed: the robots under way, among the walls.
const UNDER_WAY: u64 = 100;

/// Steps timed of a whole runner.
const WINDOW: u64 = 20;

fn scenarios() -> Vec<Scenario> {
    ["maze", "office"]
        .into_iter()
        .map(|name| {
            let scenario = Scenario::load(name).expect("a built-in scenario");
            world::scenario::Algorithm::OrcaRobust
                .configure(scenario)
                .expect("the robust preset")
        })
        .collect()
}

/// The robots where an exact run has them after [`UNDER_WAY`] steps.
fn under_way(scenario: &Scenario) -> Runner {
    let mut runner = Runner::with_policy(scenario, Policy::Orca);
    for _ in 0..UNDER_WAY {
        runner.step();
    }
    runner
}

fn world_side(c: &mut Criterion) {
    let mut group = c.benchmark_group("lidar-world-sense");
    group.sample_size(20);
    group.measurement_time(Duration::from_secs(3));
    for scenario in scenarios() {
        let bodies = under_way(&scenario).bodies().to_vec();
        let mut simulation = Simulation::new(&scenario, Mode::Lidar);
        simulation.set_bodies(&bodies);
        group.throughput(Throughput::Elements(scenario.robots.len() as u64));
        group.bench_function(&scenario.name, |b| b.iter(|| simulation.sense()));
    }
    group.finish();
}

fn robot_side(c: &mut Criterion) {
    let mut group = c.benchmark_group("lidar-robot-perceive");
    group.sample_size(20);
    group.measurement_time(Duration::from_secs(3));
    for scenario in scenarios() {
        let runner = under_way(&scenario);
        let mut simulation = Simulation::new(&scenario, Mode::Lidar);
        simulation.set_bodies(runner.bodies());
        let sensed = simulation.sense().remove(0);
        let Reading::Scan { odometer, ranges } = sensed.own else {
            panic!("a LIDAR Sense has a scan");
        };
        let walls = world::walls::Walls::of(&scenario.obstacle_polygons());
        let spec = &scenario.robots[0];
        let heard: Vec<_> = runner.bodies()[1..]
            .iter()
            .zip(&scenario.robots[1..])
            .map(|(body, robot)| (body.position, robot.params.radius))
            .collect();
        let perception = Perception::new(runner.bodies()[0].position, spec.params.max_speed);
        group.throughput(Throughput::Elements(1));
        group.bench_function(&scenario.name, |b| {
            b.iter_batched_ref(
                || perception.clone(),
                |perception| perception.update(odometer, &ranges, &heard, scenario.dt, &scenario.sensing, &walls),
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();
}

fn runner_steps(c: &mut Criterion) {
    for scenario in scenarios() {
        let mut group = c.benchmark_group(format!("runner-{}", scenario.name));
        group.sample_size(10);
        group.measurement_time(Duration::from_secs(5));
        group.throughput(Throughput::Elements(scenario.robots.len() as u64 * WINDOW));
        for (sensing, start) in [
            ("exact", Runner::with_policy(&scenario, Policy::Orca)),
            ("lidar", Runner::with_lidar(&scenario, Policy::Orca)),
        ] {
            let mut warm = start;
            for _ in 0..UNDER_WAY {
                warm.step();
            }
            group.bench_function(sensing, |b| {
                b.iter_batched_ref(
                    || warm.clone(),
                    |runner| {
                        for _ in 0..WINDOW {
                            runner.step();
                        }
                    },
                    BatchSize::LargeInput,
                )
            });
        }
        group.finish();
    }
}

criterion_group!(benches, world_side, robot_side, runner_steps);
criterion_main!(benches);
