//! The in-process runner on every built-in scenario.

use agent::runner::Runner;
use world::scenario::{Scenario, builtin_names};

/// Every built-in scenario runs to its end at the paper's speeds, and each robot moved.
#[test]
fn every_builtin_scenario_runs_to_its_end() {
    for name in builtin_names() {
        let scenario = Scenario::load(name).unwrap();
        let mut runner = Runner::new(&scenario);
        runner.run(|_| {});
        assert!(runner.finished(), "{name}");
        assert!(runner.tick() > 0, "{name}");
        for (spec, body) in scenario.robots.iter().zip(runner.bodies()) {
            assert!(body.position.is_finite() && body.velocity.is_finite(), "{name}");
            assert!(
                body.position.distance(spec.start) > 1.0,
                "{name}: a robot never left its start"
            );
        }
    }
}

/// The paper's experiments at 10 m/s and RVO2's circle end with every robot at its goal.
#[test]
fn circle_and_paper_experiments_arrive() {
    for name in [
        "circle",
        "blocks",
        "pillars",
        "moving-square",
        "moving-disc",
        "rvo2-circle",
    ] {
        let scenario = Scenario::load(name).unwrap();
        let mut runner = Runner::new(&scenario);
        runner.run(|_| {});
        assert!(
            runner.all_arrived(),
            "{name}: not all arrived in {} steps",
            runner.tick()
        );
    }
}

/// Same scenario, same trace: the runner is deterministic.
#[test]
fn runs_are_bit_identical() {
    let scenario = Scenario::load("moving-disc").unwrap();
    let trace = |scenario: &Scenario| {
        let mut runner = Runner::new(scenario);
        let mut states = Vec::new();
        runner.run(|r| {
            states.extend(
                r.bodies()
                    .iter()
                    .map(|b| (b.position.to_array(), b.velocity.to_array())),
            )
        });
        states
    };
    assert_eq!(trace(&scenario), trace(&scenario));
}

/// With a finite acceleration limit no robot's velocity changes faster than the limit.
#[test]
fn acceleration_limit_holds() {
    let scenario = Scenario::load("blocks").unwrap().with_vmax(30.0);
    let mut runner = Runner::new(&scenario);
    let mut before: Vec<_> = runner.bodies().to_vec();
    let dt = scenario.dt;
    runner.run(|r| {
        for ((spec, old), new) in scenario.robots.iter().zip(&before).zip(r.bodies()) {
            let accel = (new.velocity - old.velocity).length() / dt;
            assert!(accel <= spec.params.max_accel * (1.0 + 1e-4), "{accel}");
        }
        before = r.bodies().to_vec();
    });
}
