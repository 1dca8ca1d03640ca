//! `swarm tune`: a genetic algorithm over ORCA-FL's controllers, judged by swarm runs in
//! the process, and fuzzy Q-learning of their rules by the robots as they run. Tiny tunes
//! (two scenarios of 6 robots, a few genomes or rounds) on the test scenarios.

use std::path::Path;

use crate::util::*;

fn scenario(n: u32) -> String {
    format!("{}/tests/scenarios/tune-{n}.toml", env!("CARGO_MANIFEST_DIR"))
}

/// `swarm tune` on tune-1 (train) and tune-2 (test) into `out`, 3 genomes, 1 seed and vmax 5
/// unless `extra` says otherwise.
fn tune(out: &Path, extra: &[&str]) -> std::process::Output {
    let (train, test) = (scenario(1), scenario(2));
    let mut args = vec![
        "tune",
        "--train",
        &train,
        "--test",
        &test,
        "--out",
        out.to_str().unwrap(),
    ];
    // The tiny tune's sizes, where `extra` does not set them (a learning tune has no
    // population).
    let learning = extra.windows(2).any(|pair| pair == ["--method", "fql"]);
    let population = if learning { None } else { Some(("--population", "3")) };
    for (flag, value) in population
        .into_iter()
        .chain([("--seeds", "1"), ("--vmax", "5"), ("--workers", "2")])
    {
        if !extra.contains(&flag) {
            args.extend([flag, value]);
        }
    }
    args.extend_from_slice(extra);
    swarm(&args, "")
}

/// A tune writes its controllers (loadable by a run), its JSON and its learning curve; the
/// same tune again gives the same controllers, and one stopped after a generation and gone on
/// from its checkpoint gives what one that ran through gives.
#[test]
fn a_tune_is_deterministic_resumable_and_its_controllers_run() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let (through, stopped) = (scratch("tune-through"), scratch("tune-stopped"));
    let output = tune(&through, &["--generations", "2"]);
    assert!(output.status.success(), "{}", stderr(&output));
    for file in [
        "flc1.fis",
        "flc2.fis",
        "tuning.json",
        "learning-curve.svg",
        "checkpoint.json",
    ] {
        assert!(through.join(file).is_file(), "{file} is missing: {}", stderr(&output));
    }
    assert!(!through.join("work").exists(), "the candidates' files are left behind");
    let made: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(through.join("tuning.json")).unwrap()).unwrap();
    assert_eq!(made["history"].as_array().unwrap().len(), 2, "{made}");
    assert_eq!(made["configuration"]["train_seeds"], serde_json::json!([1]));
    assert_eq!(made["configuration"]["test_seeds"], serde_json::json!([2]));
    // The elite is kept, and generation 0 holds the untuned controllers: never worse.
    let cost = |value: &serde_json::Value| value.as_f64().unwrap();
    assert!(cost(&made["tuned_cost"][0]) <= cost(&made["untuned_cost"][0]), "{made}");
    // The time to arrive counts below the collisions: a share of max_steps (120) per run.
    let time = made["untuned"][0]["time"].as_f64().unwrap();
    assert!(time > 0.0 && time < 1.0, "{made}");
    // Judged twice (alone, then as genome 0 of generation 0), the untuned cost the same.
    assert_eq!(made["history"][0]["costs"][0], made["untuned_cost"][0], "{made}");

    let output = tune(&stopped, &["--generations", "1"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let output = tune(&stopped, &["--generations", "2"]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("going on from generation 1"),
        "{}",
        stderr(&output)
    );
    // The next generation bred, and the best so far, are the same genomes to the bit.
    let checkpoint = |dir: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join("checkpoint.json")).unwrap()).unwrap()
    };
    let (once, twice) = (checkpoint(&through), checkpoint(&stopped));
    for key in ["population", "best", "untuned"] {
        assert_eq!(
            once[key], twice[key],
            "{key}: gone on from a checkpoint, the tune differs"
        );
    }
    for file in ["flc1.fis", "flc2.fis"] {
        assert_eq!(
            std::fs::read_to_string(through.join(file)).unwrap(),
            std::fs::read_to_string(stopped.join(file)).unwrap(),
            "{file}: a tune gone on from its checkpoint differs from one that ran through"
        );
    }

    assert_controllers_run(&through);
}

/// The controllers a tune wrote into `dir` run as the swarm.
fn assert_controllers_run(dir: &Path) {
    let (flc1, flc2) = (dir.join("flc1.fis"), dir.join("flc2.fis"));
    let run = swarm(
        &[
            "run",
            &scenario(2),
            "--algorithm",
            "orca-fl",
            "--max-steps",
            "20",
            "--flc1",
            flc1.to_str().unwrap(),
            "--flc2",
            flc2.to_str().unwrap(),
        ],
        "",
    );
    assert!(run.status.success(), "{}", stderr(&run));
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// With the paper's Monte Carlo fitness, a genome's training cost comes from encounters with
/// a neighbour whose velocity is an Ornstein-Uhlenbeck process, its test from runs.
#[test]
fn a_monte_carlo_tune_trains_on_encounters_and_tests_on_runs() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let (out, again) = (scratch("tune-monte-carlo"), scratch("tune-monte-carlo-again"));
    let flags = ["--fitness", "monte-carlo", "--encounters", "5", "--generations", "2"];
    for dir in [&out, &again] {
        let output = tune(dir, &flags);
        assert!(output.status.success(), "{}", stderr(&output));
    }
    let made = json(&out.join("tuning.json"));
    assert_eq!(made["configuration"]["fitness"], "monte-carlo", "{made}");
    // One training scenario, speed and seed: 5 encounters; the test: one run.
    assert_eq!(made["untuned"][0]["runs"], 5, "{made}");
    assert_eq!(made["untuned"][1]["runs"], 1, "{made}");
    for file in ["flc1.fis", "flc2.fis"] {
        assert_eq!(
            std::fs::read_to_string(out.join(file)).unwrap(),
            std::fs::read_to_string(again.join(file)).unwrap(),
            "{file}: the same tune gave other controllers"
        );
    }
}

/// A learning tune writes its controllers (loadable by a run), its table, its JSON and its
/// learning curve; the same tune again learns the same table to the bit, and so does one
/// stopped after a round and gone on from its checkpoint.
#[test]
fn a_learning_tune_is_deterministic_resumable_and_its_controllers_run() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let (through, again, stopped) = (
        scratch("learn-through"),
        scratch("learn-again"),
        scratch("learn-stopped"),
    );
    let learn = |out: &Path, rounds: &str| {
        let output = tune(out, &["--method", "fql", "--episodes", rounds]);
        assert!(output.status.success(), "{}", stderr(&output));
        output
    };
    learn(&through, "3");
    for file in [
        "flc1.fis",
        "flc2.fis",
        "q-table.json",
        "tuning.json",
        "learning-curve.svg",
        "checkpoint.json",
    ] {
        assert!(through.join(file).is_file(), "{file} is missing");
    }
    assert!(
        !through.join("work").exists(),
        "the judged controllers' files are left behind"
    );
    let made = json(&through.join("tuning.json"));
    assert_eq!(made["history"].as_array().unwrap().len(), 3, "{made}");
    assert_eq!(made["configuration"]["method"], "fql", "{made}");
    assert_eq!(made["configuration"]["tables"], "per-robot", "{made}");
    // It learned: firing was credited to the rules' candidates.
    let table = json(&through.join("q-table.json"));
    let visited: f64 = ["flc1", "flc2"]
        .iter()
        .flat_map(|flc| table[flc]["visits"].as_array().unwrap().iter())
        .map(|visits| visits.as_f64().unwrap())
        .sum();
    assert!(visited > 0.0, "{table}");
    // One table per robot of the training scenario.
    let checkpoint = json(&through.join("checkpoint.json"));
    assert_eq!(checkpoint["tables"].as_array().unwrap().len(), 6);

    learn(&again, "3");
    // Stopped after two rounds and gone on to three: the exploration of round 2 is the same.
    learn(&stopped, "2");
    let output = learn(&stopped, "3");
    assert!(stderr(&output).contains("going on from round 2"), "{}", stderr(&output));
    for dir in [&again, &stopped] {
        assert_eq!(
            json(&through.join("checkpoint.json"))["tables"],
            json(&dir.join("checkpoint.json"))["tables"],
            "{}: the tables differ from a tune that ran through",
            dir.display()
        );
        for file in ["flc1.fis", "flc2.fis", "q-table.json"] {
            assert_eq!(
                std::fs::read_to_string(through.join(file)).unwrap(),
                std::fs::read_to_string(dir.join(file)).unwrap(),
                "{file} differs"
            );
        }
    }

    // One shared table learns too.
    let shared = scratch("learn-shared");
    let output = tune(&shared, &["--method", "fql", "--episodes", "1", "--tables", "shared"]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(
        json(&shared.join("checkpoint.json"))["tables"]
            .as_array()
            .unwrap()
            .len(),
        1
    );

    assert_controllers_run(&through);
}

/// A learning tune's flags and checkpoints that cannot be right are refused before any run.
#[test]
fn a_learning_tune_that_cannot_be_right_is_refused_before_it_runs() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let out = scratch("learn-refused");
    for (extra, says) in [
        (
            vec!["--method", "fql", "--population", "4"],
            "--population is a flag of --method ga",
        ),
        (
            vec!["--method", "fql", "--generations", "4"],
            "--generations is a flag of --method ga",
        ),
        (vec!["--episodes", "3"], "--episodes is a flag of --method fql"),
        (vec!["--tables", "shared"], "--tables is a flag of --method fql"),
        (
            vec!["--method", "fql", "--episodes", "0"],
            "--episodes must be at least 1",
        ),
        (
            vec!["--method", "fql", "--fitness", "monte-carlo"],
            "--fitness is a flag of --method ga",
        ),
        (
            vec!["--method", "fql", "--epsilon", "1.5"],
            "--epsilon 1.5: must be between 0 and 1",
        ),
        (
            vec!["--method", "fql", "--alpha", "NaN"],
            "--alpha NaN: must be between 0 and 1",
        ),
    ] {
        let output = tune(&out, &extra);
        assert!(!output.status.success(), "{extra:?} was taken");
        assert!(stderr(&output).contains(says), "{extra:?}: {}", stderr(&output));
    }
    let fql = ["--method", "fql", "--episodes", "1", "--max-steps", "5"];
    let output = tune(&out, &fql);
    assert!(output.status.success(), "{}", stderr(&output));
    let output = tune(&out, &[&fql[..], &["--seed", "2"]].concat());
    assert!(
        stderr(&output).contains("a checkpoint of another configuration (seed differs)"),
        "{}",
        stderr(&output)
    );
    // The other method's checkpoint, either way.
    let output = tune(&out, &["--generations", "1", "--max-steps", "5"]);
    assert!(
        stderr(&output).contains("a checkpoint of another configuration (method differs)"),
        "{}",
        stderr(&output)
    );
    // A table that does not fit the controllers, and tables for fewer robots.
    let checkpoint = out.join("checkpoint.json");
    let good = std::fs::read_to_string(&checkpoint).unwrap();
    let mut wrong = json(&checkpoint);
    wrong["tables"].as_array_mut().unwrap().pop();
    std::fs::write(&checkpoint, wrong.to_string()).unwrap();
    let output = tune(&out, &["--method", "fql", "--episodes", "2", "--max-steps", "5"]);
    assert!(
        stderr(&output).contains("it holds 5 tables, not one per robot"),
        "{}",
        stderr(&output)
    );
    std::fs::write(&checkpoint, good).unwrap();
    let mut wrong = json(&checkpoint);
    wrong["tables"][0]["flc1"]["q"] = serde_json::json!([1.0]);
    std::fs::write(&checkpoint, wrong.to_string()).unwrap();
    let output = tune(&out, &["--method", "fql", "--episodes", "2", "--max-steps", "5"]);
    assert!(
        stderr(&output).contains("FLC1: the table has 1 q-values"),
        "{}",
        stderr(&output)
    );
}

/// What cannot make a tune is refused before any run, saying what is wrong.
#[test]
fn a_tune_that_cannot_be_right_is_refused_before_it_runs() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let out = scratch("tune-refused");
    for (extra, says) in [
        (vec!["--population", "1"], "--population must be at least 2"),
        (vec!["--generations", "0"], "--generations must be at least 1"),
        (vec!["--seeds", "0"], "--seeds must be at least 1"),
        (vec!["--vmax", "-3"], "a speed limit must be a positive number"),
        (vec!["--vmax", "5,6,5"], "--vmax 5 is named twice"),
        (vec!["--seeds", "100000"], "at most 10000"),
        (vec!["--workers", "0"], "--workers must be between 1 and 64"),
        (vec!["--base", "orca"], "tuned in orca-fl"),
        (vec!["--base", "orca-fl-tuned"], "tuned in orca-fl"),
    ] {
        let output = tune(&out, &extra);
        assert!(!output.status.success(), "{extra:?} was taken");
        assert!(stderr(&output).contains(says), "{extra:?}: {}", stderr(&output));
    }
    let (train, test) = (scenario(1), scenario(2));
    for (args, says) in [
        (
            vec!["--train", &train, "--test", &train],
            "both a training and a test scenario",
        ),
        (vec!["--train", "", "--test", &test], "--train names no scenario"),
        (vec!["--train", "no-such-scenario", "--test", &test], "no-such-scenario"),
        (vec!["--train", &train, "--test", &test, "--test", &test], "named twice"),
    ] {
        let output = swarm(
            &[&["tune", "--out", out.to_str().unwrap()], args.as_slice()].concat(),
            "",
        );
        assert!(!output.status.success(), "{args:?} was taken");
        assert!(stderr(&output).contains(says), "{args:?}: {}", stderr(&output));
    }
    // A checkpoint of another configuration (another seed of the draws), and one that is not.
    std::fs::create_dir_all(&*out).unwrap();
    let checkpoint = out.join("checkpoint.json");
    let output = tune(&out, &["--generations", "1", "--max-steps", "5"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let output = tune(&out, &["--generations", "1", "--max-steps", "5", "--seed", "2"]);
    assert!(
        stderr(&output).contains("a checkpoint of another configuration (seed differs)"),
        "{}",
        stderr(&output)
    );
    // Valid JSON of the right configuration, but wrong within: no best genome after a
    // generation, then a genome's value out of bounds.
    let good = std::fs::read_to_string(&checkpoint).unwrap();
    let mut wrong: serde_json::Value = serde_json::from_str(&good).unwrap();
    wrong["best"] = serde_json::Value::Null;
    std::fs::write(&checkpoint, wrong.to_string()).unwrap();
    let output = tune(&out, &["--generations", "2", "--max-steps", "5"]);
    assert!(
        stderr(&output).contains("a best genome with no generation run"),
        "{}",
        stderr(&output)
    );
    let mut wrong: serde_json::Value = serde_json::from_str(&good).unwrap();
    wrong["population"][1]["flc1"]["parameters"][0] = serde_json::json!(1e300);
    std::fs::write(&checkpoint, wrong.to_string()).unwrap();
    let output = tune(&out, &["--generations", "2", "--max-steps", "5"]);
    assert!(stderr(&output).contains("out of bounds"), "{}", stderr(&output));
    std::fs::write(&checkpoint, "{\"configuration\": 3}").unwrap();
    let output = tune(&out, &["--generations", "1", "--max-steps", "5"]);
    assert!(
        stderr(&output).contains("not a checkpoint of swarm tune"),
        "{}",
        stderr(&output)
    );
    // Another tune holding the directory.
    let held = std::fs::File::open(out.join("lock")).unwrap();
    // SAFETY: flock on a descriptor this test owns; released when it is dropped.
    assert_eq!(
        unsafe { libc::flock(std::os::fd::AsRawFd::as_raw_fd(&held), libc::LOCK_EX) },
        0
    );
    let output = tune(&out, &["--generations", "1", "--max-steps", "5"]);
    assert!(
        stderr(&output).contains("another tune is writing here"),
        "{}",
        stderr(&output)
    );
    drop(held);
    // `swarm run --flc1` with an algorithm that has no controllers.
    let output = swarm(&["run", &test, "--algorithm", "orca", "--flc1", "x.fis"], "");
    assert!(
        stderr(&output).contains("--flc1 is for the orca-fl algorithms"),
        "{}",
        stderr(&output)
    );
}

/// `swarm sweep` (and `swarm table`, which shares its batch) runs the orca-fl-tuned arm with
/// the controllers of `--tuned DIR`, paired with the others by seed; without `--tuned`, or
/// with a directory that is not a tune's, it is refused before any run.
#[test]
fn the_tuned_arm_runs_the_tuned_controllers_beside_the_others() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let tuned = scratch("tune-arm");
    let output = tune(
        &tuned,
        &["--population", "2", "--generations", "1", "--max-steps", "30"],
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let sweep = |extra: &[&str]| {
        let scenario = scenario(2);
        let mut args = vec![
            "sweep",
            &scenario,
            "--vmax",
            "5",
            "--algorithms",
            "orca-fl,orca-fl-tuned",
            "--seeds",
            "2",
            "--max-steps",
            "30",
        ];
        args.extend_from_slice(extra);
        swarm(&args, "")
    };
    let json = tuned.join("sweep.json");
    let output = sweep(&["--tuned", tuned.to_str().unwrap(), "--json", json.to_str().unwrap()]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        stdout(&output).contains("orca-fl-tuned: the controllers in"),
        "{}",
        stdout(&output)
    );
    let points: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let tuned_point = points
        .as_array()
        .unwrap()
        .iter()
        .find(|point| point["algorithm"] == "orca-fl-tuned")
        .unwrap_or_else(|| panic!("no tuned arm: {points}"));
    assert_eq!(tuned_point["outcome"]["runs"], 2, "{tuned_point}");
    assert!(
        tuned_point["paired"].is_object(),
        "not paired with orca-fl: {tuned_point}"
    );

    let output = sweep(&[]);
    assert!(!output.status.success());
    assert!(
        stderr(&output).contains("runs the controllers of --tuned DIR"),
        "{}",
        stderr(&output)
    );
    let not_a_tune = scratch("tune-arm-empty");
    std::fs::create_dir_all(&*not_a_tune).unwrap();
    let output = sweep(&["--tuned", not_a_tune.to_str().unwrap()]);
    assert!(!output.status.success());
    assert!(stderr(&output).contains("tuning.json"), "{}", stderr(&output));
    let output = swarm(&["run", &scenario(2), "--algorithm", "orca-fl-tuned"], "");
    assert!(stderr(&output).contains("give both"), "{}", stderr(&output));
}
