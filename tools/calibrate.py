#!/usr/bin/env python3
"""Calibration of the unpublished geometry against the paper's ORCA column of Table III.

The paper gives dt, vmax, the acceleration limit, the robot and obstacle counts and "sensor range
(k size) = 15"; it does not give the robot radius, the time horizon, what "k size" is, the
layouts, or how a collision was counted. This tool fits those to the paper's ORCA collisions and
steps, never to its ORCA-FL numbers, in stages, each run as the multi-process swarm with plain
`orca` (`swarm sweep FILE --vmax 10,20,30 --algorithms orca`):

1. global parameters on today's layouts, ideal sensing (one run per cell: the runs are then
   deterministic): robot radius x time horizon x neighbour model x acceleration limit, every
   combination on `circle` (the experiment with no layout beyond the circle's radius, and the
   fastest), then the --shortlist best of it on all five experiments;
2. the best few of stage 1 again with the scenarios' sensing noise over --seeds seeds, and the
   counting (collision events, or pairs overlapping per tick);
3. a scale of each experiment's layout (every position, size and spacing; not the robots'
   radius or speeds) for the winner, fitted on that experiment's steps and collisions;
4. the hypothesis that the paper's ORCA treated a mover as a reciprocal agent (half the
   avoidance: `[avoidance] mover_share = 0.5`), on the fitted movers.

The misfit of a cell is the difference of log(1 + x) between ours (the mean over seeds) and the
paper's single run; a score is the root mean square over the cells (0: equal everywhere;
0.69: typically a factor of two, in 1 + x). Steps count where the paper has them, as the log
of the ratio, over the runs in which every robot arrived (the step limit where none did).
Stage 2 ranks its noisy runs together with the same combinations' ideal runs of stage 1. The
circle's start jitter is not scaled. The cache is keyed by the scenario text, not by the
binary: after a change of the code, use a fresh --work.

    python3 tools/calibrate.py --swarm target/release/swarm --seeds 3 \\
        --out docs/results/calibration.md --json docs/results/calibration.json \\
        --write-scenarios world/scenarios

Every evaluation is kept in --work (a fixed directory makes a rerun resume).
"""

import argparse
import csv
import hashlib
import itertools
import json
import math
import os
import subprocess
import sys
import tempfile
import tomllib

EXPERIMENTS = ["circle", "blocks", "moving-square", "moving-disc", "pillars"]
SPEEDS = [10.0, 20.0, 30.0]
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Stage 1's grid. "15 m / 10": today's neighbor_dist 15 m, max_neighbors 10 (RVO2's own circle
# example); "15 m / 15": the same range, 15 neighbours; "k = 15": the 15 nearest, at any range.
RADII = [0.5, 1.0, 1.5, 2.0]
HORIZONS = [1.0, 2.0, 5.0, 10.0]
NEIGHBOURS = {"15 m / 10": (15.0, 10), "15 m / 15": (15.0, 15), "k = 15": (1000.0, 15)}
ACCELERATIONS = {"20 m/s^2": 20.0, "instant": "inf"}
SCALES = [0.6, 0.8, 1.0, 1.25]
COUNTINGS = ["events", "pair-ticks"]

# Keys whose values are positions, sizes or spacings of the layout (scaled in stage 3).
LAYOUT_KEYS = {"origin", "spacing", "goal_offset", "goal", "start", "vertices", "center", "radius", "waypoints"}


def paper_orca():
    """The paper's ORCA column: {(experiment, vmax): (collisions, steps or None)}."""
    rows = {}
    with open(os.path.join(ROOT, "src", "experiments", "paper_table3.csv")) as table:
        lines = [line for line in table if not line.startswith("#")]
    for row in csv.DictReader(lines):
        if row["algorithm"] == "orca":
            steps = float(row["steps"]) if row["steps"] else None
            rows[(row["scenario"], float(row["vmax"]))] = (float(row["collisions"]), steps)
    return rows


# --- TOML out (the scenarios use tables, arrays of tables, numbers, strings, arrays) ---

def toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isinf(value):
            return '"inf"'
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(item) for item in value) + "]"
    raise TypeError(f"no TOML for {value!r}")


def toml_text(document):
    lines = []
    tables = []
    for key, value in document.items():
        if isinstance(value, dict):
            tables.append((key, value))
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            tables.append((key, value))
        else:
            lines.append(f"{key} = {toml_value(value)}")
    for key, value in tables:
        for entry in value if isinstance(value, list) else [value]:
            lines.append("")
            lines.append(f"[[{key}]]" if isinstance(value, list) else f"[{key}]")
            for inner, item in entry.items():
                lines.append(f"{inner} = {toml_value(item)}")
    return "\n".join(lines) + "\n"


def scaled(value, factor):
    if isinstance(value, list):
        return [scaled(item, factor) for item in value]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return round(float(value) * factor, 4)
    return value


def variant(experiment, params, scale=1.0, mover_share=None):
    """The built-in scenario with `params` in [defaults] and its layout scaled by `scale`."""
    with open(os.path.join(ROOT, "world", "scenarios", experiment + ".toml"), "rb") as source:
        document = tomllib.load(source)
    defaults = document["defaults"]
    defaults["radius"] = params["radius"]
    defaults["time_horizon"] = params["horizon"]
    defaults["time_horizon_obst"] = params["horizon"]
    defaults["neighbor_dist"], defaults["max_neighbors"] = NEIGHBOURS[params["neighbours"]]
    defaults["max_accel"] = ACCELERATIONS[params["acceleration"]]
    if isinstance(defaults["max_accel"], str):
        defaults["max_accel"] = float("inf")
    if scale != 1.0:
        for section in ("circle", "grid", "agents", "obstacles", "movers"):
            for entry in document.get(section, []):
                for key in list(entry):
                    # An [[agents]] entry's radius is the robot's, not the layout's.
                    if key in LAYOUT_KEYS and not (section == "agents" and key == "radius"):
                        entry[key] = scaled(entry[key], scale)
    if mover_share is not None:
        document.setdefault("avoidance", {})["mover_share"] = mover_share
    return document


def evaluate(args, experiment, params, sensing, seeds, scale=1.0, mover_share=None):
    """Runs one variant at the three speeds; returns the sweep's JSON (cached in --work)."""
    text = toml_text(variant(experiment, params, scale, mover_share))
    key = hashlib.sha256(f"{text}|{sensing}|{seeds}".encode()).hexdigest()[:16]
    scenario = os.path.join(args.work, f"{experiment}-{key}.toml")
    output = os.path.join(args.work, f"{experiment}-{key}.json")
    if os.path.exists(output):
        with open(output) as cached:
            return json.load(cached)
    with open(scenario, "w") as out:
        out.write(text)
    command = [args.swarm, "sweep", scenario, "--vmax", ",".join(f"{v:g}" for v in SPEEDS), "--seeds", str(seeds),
               "--algorithms", "orca", "--sensing", sensing, "--json", output + ".part"]
    run = subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if run.returncode != 0:
        sys.exit(f"{' '.join(command)} failed:\n{run.stderr}")
    os.replace(output + ".part", output)
    with open(output) as report:
        return json.load(report)


def cells(points):
    """{vmax: (events mean, pair-ticks mean, steps mean or None, runs all arrived, runs)}."""
    result = {}
    for point in points:
        runs = point["outcome"]["per_seed"]
        events = sum(run["collisions"]["total"] for run in runs) / len(runs)
        ticks = sum(run.get("overlap_ticks", {}).get("robot_robot", 0) + run.get("overlap_ticks", {}).get("robot_obstacle", 0)
                    for run in runs) / len(runs)
        arrived = [run["all_arrived_step"] for run in runs if run["all_arrived_step"] is not None]
        steps = sum(arrived) / len(arrived) if arrived else None
        result[point["vmax"]] = (events, ticks, steps, len(arrived), len(runs))
    return result


def misfits(paper, measured, counting, experiments):
    """Squared log misfits of collisions and of steps, over the cells of `experiments`."""
    collisions, steps = [], []
    for experiment in experiments:
        for vmax in SPEEDS:
            paper_collisions, paper_steps = paper[(experiment, vmax)]
            events, ticks, our_steps, _, _ = measured[experiment][vmax]
            ours = events if counting == "events" else ticks
            collisions.append((math.log1p(ours) - math.log1p(paper_collisions)) ** 2)
            if paper_steps is not None:
                # Over the runs in which every robot arrived; the step limit where none did.
                steps.append((math.log((our_steps or 2000.0) / paper_steps)) ** 2)
    return collisions, steps


def rms(values):
    return math.sqrt(sum(values) / len(values)) if values else float("nan")


def score(paper, measured, counting, experiments=EXPERIMENTS):
    collisions, steps = misfits(paper, measured, counting, experiments)
    return rms(collisions), rms(steps)


def describe(params):
    return f"r {params['radius']:g} m, tau {params['horizon']:g} s, {params['neighbours']}, {params['acceleration']}"


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--swarm", default="target/release/swarm")
    parser.add_argument("--seeds", type=int, default=3, help="seeds of the noisy stages")
    parser.add_argument("--final-seeds", type=int, default=10, help="seeds of the fitted scenarios' check")
    parser.add_argument("--shortlist", type=int, default=12, help="stage-1a combinations taken to stage 1b")
    parser.add_argument("--finalists", type=int, default=4, help="stage-1b combinations taken to stage 2")
    parser.add_argument("--work", default=None, help="where the variants and JSON go (resumes)")
    parser.add_argument("--out", default=None, help="the Markdown report")
    parser.add_argument("--json", default=None, help="every evaluation's scores")
    parser.add_argument("--write-scenarios", default=None, help="write paper-*.toml here")
    args = parser.parse_args()
    args.work = args.work or tempfile.mkdtemp(prefix="orca-swarm-calibration-")
    os.makedirs(args.work, exist_ok=True)
    paper = paper_orca()
    record = {"stage1": [], "stage2": [], "stage3": {}, "stage4": {}}
    report = []

    # Stage 1: the global grid, ideal sensing.
    grid = [dict(radius=r, horizon=t, neighbours=n, acceleration=a)
            for r, t, n, a in itertools.product(RADII, HORIZONS, NEIGHBOURS, ACCELERATIONS)]
    circle_only = []
    for index, params in enumerate(grid):
        print(f"stage 1a [{index + 1}/{len(grid)}] {describe(params)}", file=sys.stderr, flush=True)
        measured = {"circle": cells(evaluate(args, "circle", params, "ideal", 1))}
        for counting in COUNTINGS:
            collisions, steps = score(paper, measured, counting, ["circle"])
            circle_only.append((collisions + steps, counting, params))
            record["stage1"].append(dict(params=params, counting=counting, experiments=["circle"],
                                         collisions_rms=collisions, steps_rms=steps))
    circle_only.sort(key=lambda entry: entry[0])
    report.append("## Stage 1a: every combination on `circle`, ideal sensing\n")
    report.append("| rank | parameters | counting | circle misfit (collisions + steps) |")
    report.append("|---|---|---|---|")
    for rank, (total, counting, params) in enumerate(circle_only[:15], 1):
        report.append(f"| {rank} | {describe(params)} | {counting} | {total:.2f} |")
    report.append(f"\n{len(grid)} combinations x 2 countings; the 15 best.\n")
    shortlist = []
    for _, _, params in circle_only:
        if params not in shortlist:
            shortlist.append(params)
        if len(shortlist) == args.shortlist:
            break
    today_params = dict(radius=2.0, horizon=2.0, neighbours="15 m / 10", acceleration="20 m/s^2")
    if today_params not in shortlist:
        shortlist.append(today_params)
    stage1 = []
    for index, params in enumerate(shortlist):
        print(f"stage 1b [{index + 1}/{len(shortlist)}] {describe(params)}", file=sys.stderr, flush=True)
        measured = {e: cells(evaluate(args, e, params, "ideal", 1)) for e in EXPERIMENTS}
        for counting in COUNTINGS:
            collisions, steps = score(paper, measured, counting)
            stage1.append((collisions, steps, counting, params, measured))
            record["stage1"].append(dict(params=params, counting=counting, experiments=EXPERIMENTS,
                                         collisions_rms=collisions, steps_rms=steps))
    stage1.sort(key=lambda entry: entry[0] + entry[1])
    report.append("## Stage 1b: the shortlist on all five experiments, ideal sensing\n")
    report.append("| rank | parameters | counting | collisions misfit | steps misfit | total |")
    report.append("|---|---|---|---|---|---|")
    for rank, (collisions, steps, counting, params, _) in enumerate(stage1[:15], 1):
        report.append(f"| {rank} | {describe(params)} | {counting} | {collisions:.2f} | {steps:.2f} | {collisions + steps:.2f} |")
    today = next(e for e in stage1 if e[3] == today_params and e[2] == "events")
    report.append(f"| today | {describe(today[3])} | events | {today[0]:.2f} | {today[1]:.2f} | {today[0] + today[1]:.2f} |")
    report.append(f"\n{len(shortlist)} combinations x 2 countings, by total misfit.\n")

    # Stage 2: the finalists with noise.
    finalists = []
    for entry in stage1:
        if entry[3] not in finalists:
            finalists.append(entry[3])
        if len(finalists) == args.finalists:
            break
    if today[3] not in finalists:
        finalists.append(today[3])
    stage2 = []
    for index, params in enumerate(finalists):
        print(f"stage 2 [{index + 1}/{len(finalists)}] {describe(params)}", file=sys.stderr, flush=True)
        measured = {e: cells(evaluate(args, e, params, "noisy", args.seeds)) for e in EXPERIMENTS}
        for counting in COUNTINGS:
            collisions, steps = score(paper, measured, counting)
            stage2.append((collisions, steps, counting, params, measured, "noisy"))
            record["stage2"].append(dict(params=params, counting=counting, sensing="noisy", collisions_rms=collisions, steps_rms=steps))
    for entry in stage1:
        if entry[3] in finalists:
            stage2.append(entry[:5] + ("ideal",))
    stage2.sort(key=lambda entry: entry[0] + entry[1])
    report.append(f"## Stage 2: the {len(finalists)} best, with and without the sensing noise ({args.seeds} seeds)\n")
    report.append("| rank | parameters | sensing | counting | collisions misfit | steps misfit | total |")
    report.append("|---|---|---|---|---|---|---|")
    for rank, (collisions, steps, counting, params, _, sensing) in enumerate(stage2, 1):
        report.append(f"| {rank} | {describe(params)} | {sensing} | {counting} | {collisions:.2f} | {steps:.2f} | {collisions + steps:.2f} |")
    best_collisions, best_steps, counting, best, _, sensing = stage2[0]
    seeds = args.seeds if sensing == "noisy" else 1
    report.append(f"\nChosen: {describe(best)}, {sensing} sensing, collisions counted as {counting}.\n")

    # Stage 3: each experiment's layout scale.
    report.append("## Stage 3: the layout of each experiment, scaled\n")
    report.append("| experiment | scale | collisions misfit | steps misfit | total |")
    report.append("|---|---|---|---|---|")
    fitted_scale = {}
    for experiment in EXPERIMENTS:
        options = []
        for scale in SCALES:
            print(f"stage 3 {experiment} x {scale:g}", file=sys.stderr, flush=True)
            measured = {experiment: cells(evaluate(args, experiment, best, sensing, seeds, scale))}
            collisions, steps = score(paper, measured, counting, [experiment])
            options.append((collisions + steps, scale, collisions, steps))
            record["stage3"].setdefault(experiment, []).append(dict(scale=scale, collisions_rms=collisions, steps_rms=steps))
        options.sort()
        fitted_scale[experiment] = options[0][1]
        for total, scale, collisions, steps in sorted(options, key=lambda option: option[1]):
            mark = " (chosen)" if scale == fitted_scale[experiment] else ""
            report.append(f"| {experiment} | {scale:g}{mark} | {collisions:.2f} | {steps:.2f} | {total:.2f} |")
    report.append("")

    # Stage 4: movers as reciprocal agents.
    report.append("## Stage 4: did the paper's ORCA treat a mover as a reciprocal agent?\n")
    report.append("| experiment | mover_share | collisions misfit | steps misfit |")
    report.append("|---|---|---|---|")
    for experiment in ["moving-square", "moving-disc"]:
        for share in [1.0, 0.5]:
            measured = {experiment: cells(evaluate(args, experiment, best, sensing, seeds, fitted_scale[experiment], share))}
            collisions, steps = score(paper, measured, counting, [experiment])
            record["stage4"].setdefault(experiment, []).append(dict(mover_share=share, collisions_rms=collisions, steps_rms=steps))
            report.append(f"| {experiment} | {share:g} | {collisions:.2f} | {steps:.2f} |")
    report.append("")

    # The fitted scenarios, checked over more seeds.
    final_seeds = args.final_seeds if sensing == "noisy" else 1
    report.append(f"## The fitted scenarios, cell by cell ({final_seeds} seed(s), {sensing} sensing, {counting})\n")
    report.append("| experiment | vmax | ours: collisions | paper | ours: steps | paper |")
    report.append("|---|---|---|---|---|---|")
    final = {}
    for experiment in EXPERIMENTS:
        measured = cells(evaluate(args, experiment, best, sensing, final_seeds, fitted_scale[experiment]))
        final[experiment] = measured
        for vmax in SPEEDS:
            events, ticks, steps, all_arrived, runs = measured[vmax]
            ours = events if counting == "events" else ticks
            paper_collisions, paper_steps = paper[(experiment, vmax)]
            shown_steps = f"{steps:.0f}" if steps is not None else "-"
            if steps is not None and all_arrived < runs:
                shown_steps += f" ({all_arrived}/{runs} runs)"
            report.append(f"| {experiment} | {vmax:g} | {ours:.1f} | {paper_collisions:g} | {shown_steps} | "
                          f"{paper_steps:g} |" if paper_steps else
                          f"| {experiment} | {vmax:g} | {ours:.1f} | {paper_collisions:g} | {shown_steps} | - |")
    collisions, steps = score(paper, final, counting)
    report.append(f"\nMisfit over the 15 cells: collisions {collisions:.2f}, steps {steps:.2f}.\n")
    record["chosen"] = dict(params=best, sensing=sensing, counting=counting, scales=fitted_scale,
                            collisions_rms=collisions, steps_rms=steps)

    if args.write_scenarios:
        for experiment in EXPERIMENTS:
            document = variant(experiment, best, fitted_scale[experiment])
            document["name"] = f"paper-{experiment}"
            number = EXPERIMENTS.index(experiment) + 1
            document["description"] = (f"Paper experiment {number} as `{experiment}`, its geometry fitted to the paper's "
                                       f"ORCA column: {describe(best)}, layout x {fitted_scale[experiment]:g}")
            path = os.path.join(args.write_scenarios, f"paper-{experiment}.toml")
            with open(path, "w") as out:
                out.write("# Written by tools/calibrate.py: see docs/scenarios.md, \"Fitted to the paper\".\n")
                out.write(toml_text(document))

    text = "\n".join(report) + "\n"
    if args.out:
        with open(args.out, "w") as out:
            out.write(text)
    if args.json:
        with open(args.json, "w") as out:
            json.dump(record, out, indent=1)
    print(text)


if __name__ == "__main__":
    main()
