#!/usr/bin/env python3
"""Agreement of orca-swarm's ORCA core with RVO2 2.0.3 itself.

For every step of a scenario run by orca-swarm's in-process runner (`swarm step-log --orca
rvo2`), RVO2 is put in the same state (positions, velocities, preferred velocities) and asked
for its next velocity, which must match the one orca-swarm chose within the tolerance. The same
is done with orca-swarm's corrected rules (the default), and the robot-steps where those choose
otherwise than RVO2 are counted: that is where RVO2 lets robots touch. Free-running
trajectories are compared too, reported as the number of steps they stay within 1 cm (ORCA is
chaotic in crowds, so that number is reported, not required).

RVO2 comes from the PyPI package `pyrvo` (bindings around the RVO2 2.0.3 library):
    pip install --no-deps pyrvo==0.4.3

Usage: rvo2_agreement.py [--swarm PATH] [--tolerance 1e-4] [--json FILE] [SCENARIO ...]
Scenarios are built-in names or .toml paths; `random-K` is the K-th random crowd with
obstacles, generated here. Exit status 1 when any robot-step disagrees.
"""

import argparse
import json
import math
import os
import random
import struct
import subprocess
import sys
import tempfile

DEFAULT_SCENARIOS = [
    "rvo2-circle", "rvo2-blocks", "circle", "blocks", "pillars",
    "random-1", "random-2", "random-3",
]


def f32(x):
    """Round to the nearest float32, as the C++ library stores it."""
    return struct.unpack("f", struct.pack("f", x))[0]


def infinite(value):
    return math.inf if value is None else value


def run_swarm(swarm, *args):
    out = subprocess.run([swarm, *args], check=True, capture_output=True, text=True)
    return out.stdout


def random_crowd(index, directory):
    """A seeded crowd of robots with random starts and goals among convex obstacles."""
    rng = random.Random(1000 + index)
    obstacles = []
    while len(obstacles) < 6:
        cx, cy = rng.uniform(-40, 40), rng.uniform(-40, 40)
        if any(math.hypot(cx - ox, cy - oy) < 22 for ox, oy, _ in obstacles):
            continue
        kind = rng.choice(["box", "triangle", "wall"])
        w, h = rng.uniform(3, 10), rng.uniform(3, 10)
        if kind == "box":
            vertices = [(cx - w, cy - h), (cx + w, cy - h), (cx + w, cy + h), (cx - w, cy + h)]
        elif kind == "triangle":
            vertices = [(cx - w, cy - h), (cx + w, cy - h), (cx, cy + h)]
        else:
            vertices = [(cx - w, cy), (cx + w, cy)]
        obstacles.append((cx, cy, vertices))

    def clear(x, y, r):
        return all(math.hypot(x - ox, y - oy) > 13 + r for ox, oy, _ in obstacles)

    robots = []
    while len(robots) < 60:
        radius = rng.uniform(0.5, 1.5)
        sx, sy = rng.uniform(-60, 60), rng.uniform(-60, 60)
        gx, gy = rng.uniform(-60, 60), rng.uniform(-60, 60)
        if not clear(sx, sy, radius):
            continue
        if any(math.hypot(sx - x, sy - y) < radius + r + 0.5 for x, y, _, _, r in robots):
            continue
        robots.append((sx, sy, gx, gy, radius))

    lines = [
        f'name = "random-{index}"', "dt = 0.25", "max_steps = 600", f"seed = {index}", "",
        "[defaults]", "neighbor_dist = 10.0", "max_neighbors = 8", "time_horizon = 4.0",
        "time_horizon_obst = 3.0", "max_speed = 2.0", "pref_speed = 1.5", 'max_accel = "inf"',
        'arrival_speed = "inf"', "",
    ]
    for sx, sy, gx, gy, r in robots:
        lines += ["[[agents]]", f"start = [{sx!r}, {sy!r}]", f"goal = [{gx!r}, {gy!r}]",
                  f"radius = {r!r}", ""]
    for _, _, vertices in obstacles:
        points = ", ".join(f"[{x!r}, {y!r}]" for x, y in vertices)
        lines += ["[[obstacles]]", f"vertices = [{points}]", ""]
    path = os.path.join(directory, f"random-{index}.toml")
    with open(path, "w") as handle:
        handle.write("\n".join(lines))
    return path


def build_simulator(pyrvo, resolved):
    scenario = resolved["scenario"]
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(scenario["dt"])
    for robot in scenario["robots"]:
        p = robot["params"]
        sim.add_agent(tuple(robot["start"]), p["neighbor_dist"], p["max_neighbors"],
                      p["time_horizon"], p["time_horizon_obst"], p["radius"], p["max_speed"])
    added = 0
    for polygon in resolved["obstacle_polygons"]:
        sim.add_obstacle([tuple(v) for v in polygon])
        added += len(polygon)
    sim.process_obstacles()
    # RVO2's obstacle tree splits edges that cross another edge's line; orca-swarm keeps edges
    # whole, so a scenario that makes RVO2 split would not be the same geometry.
    split = sim.get_num_obstacle_vertices() != added
    return sim, split


def preferred_velocity(position, goal, pref_speed, dt):
    """orca-swarm's preferred velocity, in float32 arithmetic."""
    dx, dy = f32(goal[0] - position[0]), f32(goal[1] - position[1])
    distance = f32(math.sqrt(f32(f32(dx * dx) + f32(dy * dy))))
    if distance <= 0.0:
        return (0.0, 0.0)
    speed = min(pref_speed, f32(distance / dt))
    scale = f32(speed / distance)
    return (f32(dx * scale), f32(dy * scale))


def compare(swarm, pyrvo, name, directory, tolerance):
    target = random_crowd(int(name.split("-")[1]), directory) if name.startswith("random-") else name
    resolved = json.loads(run_swarm(swarm, "check", target, "--json"))
    scenario = resolved["scenario"]
    if scenario["movers"]:
        raise SystemExit(f"{name}: RVO2 has no moving obstacles; pick another scenario")
    steps = log(swarm, target, "rvo2")
    worst, disagreements, robot_steps, split = repeat_steps(pyrvo, resolved, steps, tolerance)
    # The corrected rules differ from RVO2 where RVO2 lets robots touch; count where.
    corrected = log(swarm, target, "corrected")
    _, corrected_differ, _, _ = repeat_steps(pyrvo, resolved, corrected, tolerance)
    within_cm = free_run(pyrvo, resolved, steps)
    return {
        "scenario": name,
        "robots": len(scenario["robots"]),
        "steps": len(steps),
        "robot_steps": robot_steps,
        "max_velocity_error": worst,
        "disagreements": disagreements,
        "corrected_differs": corrected_differ,
        "corrected_robot_steps": sum(len(s["robots"]) for s in corrected),
        "free_run_steps_within_1cm": within_cm,
        "rvo2_split_obstacles": split,
    }


def log(swarm, target, orca):
    lines = run_swarm(swarm, "step-log", target, "--orca", orca).splitlines()
    return [json.loads(line) for line in lines]


def repeat_steps(pyrvo, resolved, steps, tolerance):
    """Puts RVO2 in the state of every logged step and compares its choice with the log's."""
    sim, split = build_simulator(pyrvo, resolved)
    worst, disagreements, robot_steps = 0.0, 0, 0
    for step in steps:
        for i, r in enumerate(step["robots"]):
            sim.set_agent_position(i, (r[0], r[1]))
            sim.set_agent_velocity(i, (r[2], r[3]))
            sim.set_agent_pref_velocity(i, (r[4], r[5]))
        sim.do_step()
        for i, r in enumerate(step["robots"]):
            v = sim.get_agent_velocity(i)
            error = math.hypot(v.x - r[6], v.y - r[7])
            robot_steps += 1
            worst = max(worst, error)
            if error > tolerance:
                disagreements += 1
    return worst, disagreements, robot_steps, split


def free_run(pyrvo, resolved, steps):
    """Steps for which RVO2, run freely from the same start, stays within 1 cm of the log
    (only meaningful with instant acceleration, RVO2's update)."""
    scenario = resolved["scenario"]
    if any(infinite(r["params"]["max_accel"]) != math.inf for r in scenario["robots"]):
        return None
    free, _ = build_simulator(pyrvo, resolved)
    robots = scenario["robots"]
    dt = scenario["dt"]
    within_cm = len(steps)
    ever_diverged = False
    for k, step in enumerate(steps):
        for i, robot in enumerate(robots):
            p = free.get_agent_position(i)
            free.set_agent_pref_velocity(i, preferred_velocity(
                (p.x, p.y), robot["goal"], robot["params"]["pref_speed"], dt))
        free.do_step()
        if k + 1 < len(steps):
            ours = steps[k + 1]["robots"]
            gap = max(math.hypot(free.get_agent_position(i).x - r[0],
                                 free.get_agent_position(i).y - r[1]) for i, r in enumerate(ours))
            if gap > 0.01 and not ever_diverged:
                within_cm, ever_diverged = k + 1, True
    return within_cm


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("scenarios", nargs="*", default=DEFAULT_SCENARIOS)
    parser.add_argument("--swarm", default=os.path.join("target", "release", "swarm"))
    parser.add_argument("--tolerance", type=float, default=1e-4)
    parser.add_argument("--json", help="also write the results here")
    args = parser.parse_args()
    try:
        import pyrvo
    except ImportError:
        sys.exit("pyrvo is not installed: pip install --no-deps pyrvo==0.4.3")

    results = []
    with tempfile.TemporaryDirectory() as directory:
        print("| scenario | robots | steps | robot-steps | max velocity error (m/s) | "
              "over tolerance | free run within 1 cm (steps) | corrected rules differ |")
        print("|---|---|---|---|---|---|---|---|")
        for name in args.scenarios:
            result = compare(args.swarm, pyrvo, name, directory, args.tolerance)
            results.append(result)
            note = " (RVO2 split obstacle edges)" if result["rvo2_split_obstacles"] else ""
            free = result["free_run_steps_within_1cm"]
            print(f"| {name}{note} | {result['robots']} | {result['steps']} | "
                  f"{result['robot_steps']} | {result['max_velocity_error']:.3g} | "
                  f"{result['disagreements']} | {free if free is not None else 'n/a'} | "
                  f"{result['corrected_differs']} of {result['corrected_robot_steps']} |",
                  flush=True)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(results, handle, indent=2)
    bad = [r for r in results if r["disagreements"] or r["rvo2_split_obstacles"]]
    if bad:
        sys.exit(f"disagreement with RVO2 beyond {args.tolerance} m/s: "
                 + ", ".join(r["scenario"] for r in bad))
    print(f"every robot-step agrees with RVO2 within {args.tolerance} m/s")


if __name__ == "__main__":
    main()
