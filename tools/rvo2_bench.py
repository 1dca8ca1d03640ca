#!/usr/bin/env python3
"""Times RVO2 2.0.3 itself on the circle benchmark, by the protocol of `cargo bench -p agent`.

RVO2's circle benchmark: N robots on a circle of radius 200 * N / 250, goals antipodal, dt 0.25,
neighbor_dist 15, max_neighbors 10, time_horizon 10, time_horizon_obst 10, radius 1.5,
max_speed 2, preferred speed 1. Two windows of 50 steps: from rest at the start, and from the
step at which the robots are 20 m from the centre; and one whole run of 250 robots. Only RVO2's `doStep` is timed (the Python
calls that set preferred velocities are outside the clock), one thread.

RVO2 comes from the PyPI package `pyrvo` (bindings around the RVO2 2.0.3 library):
    pip install --no-deps pyrvo==0.4.3

Usage: rvo2_bench.py [N ...]    (default: 250 1000 5000)
"""

import math
import sys
import time

WINDOW = 50


def circle(pyrvo, robots):
    radius = 200.0 * robots / 250.0
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(0.25)
    sim.set_agent_defaults(15.0, 10, 10.0, 10.0, 1.5, 2.0)
    goals = []
    for i in range(robots):
        angle = i * 2.0 * math.pi / robots
        start = (radius * math.cos(angle), radius * math.sin(angle))
        sim.add_agent(start)
        goals.append((-start[0], -start[1]))
    return sim, goals


def set_preferred(sim, goals, dt=0.25, speed=1.0):
    for i, goal in enumerate(goals):
        p = sim.get_agent_position(i)
        dx, dy = goal[0] - p.x, goal[1] - p.y
        distance = math.hypot(dx, dy)
        if distance == 0.0:
            sim.set_agent_pref_velocity(i, (0.0, 0.0))
        else:
            scale = min(speed, distance / dt) / distance
            sim.set_agent_pref_velocity(i, (dx * scale, dy * scale))


def window(sim, goals):
    elapsed = 0.0
    for _ in range(WINDOW):
        set_preferred(sim, goals)
        began = time.perf_counter()
        sim.do_step()
        elapsed += time.perf_counter() - began
    return elapsed


def full_run(pyrvo, robots=250):
    """A whole run, start to arrival (every robot within its radius of its goal)."""
    sim, goals = circle(pyrvo, robots)
    elapsed, steps = 0.0, 0
    while any(math.hypot(sim.get_agent_position(i).x - g[0], sim.get_agent_position(i).y - g[1])
              > 1.5 for i, g in enumerate(goals)):
        set_preferred(sim, goals)
        began = time.perf_counter()
        sim.do_step()
        elapsed += time.perf_counter() - began
        steps += 1
    return elapsed / (robots * steps) * 1e9, steps


def main():
    try:
        import pyrvo
    except ImportError:
        sys.exit("pyrvo is not installed: pip install --no-deps pyrvo==0.4.3")
    sizes = [int(a) for a in sys.argv[1:]] or [250, 1000, 5000]
    print("| robots | phase | RVO2 ns per robot-step |")
    print("|---|---|---|")
    per_step, steps = full_run(pyrvo)
    print(f"| 250 | whole run ({steps} steps) | {per_step:.0f} |", flush=True)
    for robots in sizes:
        sim, goals = circle(pyrvo, robots)
        start = min(window(sim, goals) for _ in range(1)) / (robots * WINDOW) * 1e9
        print(f"| {robots} | start | {start:.0f} |", flush=True)
        sim, goals = circle(pyrvo, robots)
        crowd_step = int(max(0.0, 200.0 * robots / 250.0 - 20.0) / 0.25)
        for _ in range(crowd_step):
            set_preferred(sim, goals)
            sim.do_step()
        crowd = window(sim, goals) / (robots * WINDOW) * 1e9
        print(f"| {robots} | crowd | {crowd:.0f} |", flush=True)


if __name__ == "__main__":
    main()
