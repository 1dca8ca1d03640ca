#!/usr/bin/env python3
"""Ablations of the robust parts: which of them matters where.

For each of the paper's five experiments it writes scenario variants that turn one part on over
the built-in scenario (or, for the fuzzy arms, one controller over robust ORCA), runs each as the
multi-process swarm with `swarm sweep SCENARIO --vmax 10,20,30 --seeds K`, and compares every
arm with its baseline over the same seeds: the mean of the per-seed differences in collisions and
its 95% interval (Student's t), as `swarm table` pairs its arms.

    python3 tools/ablation.py --swarm target/release/swarm --seeds 5 --out docs/results/ablation.md

The variants and the sweeps' JSON go to --work (a temporary directory by default).
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile

EXPERIMENTS = ["circle", "blocks", "moving-square", "moving-disc", "pillars"]

ROBUST_AVOIDANCE = """[avoidance]
acceleration = true
uncertainty = true
clearance = 0.3
clearance_steps = 1.0
horizon = "physical"
"""

ROBUST_FUZZY = """neighbors = "all"
scaling = "clamped"
accel_at_limit = 250.0
"""

# (name, algorithm, appended TOML, baseline name). The baselines run first.
ARMS = [
    ("orca", "orca", "", None),
    ("horizon only", "orca", '[avoidance]\nhorizon = "physical"\n', "orca"),
    ("acceleration only", "orca", "[avoidance]\nacceleration = true\n", "orca"),
    ("uncertainty only", "orca", "[avoidance]\nuncertainty = true\n", "orca"),
    ("clearance only", "orca", "[avoidance]\nclearance = 0.3\nclearance_steps = 1.0\n", "orca"),
    ("robust orca (all four)", "orca", ROBUST_AVOIDANCE, "orca"),
    ("+ FLC1 reciprocal shares", "orca-fl", ROBUST_AVOIDANCE + "\n[fuzzy]\n" + ROBUST_FUZZY + 'shares = "reciprocal"\nprediction = "off"\n', "robust orca (all four)"),
    ("+ FLC2 reachable prediction", "orca-fl", ROBUST_AVOIDANCE + "\n[fuzzy]\n" + ROBUST_FUZZY + 'shares = "half"\nprediction = "reachable"\n', "robust orca (all four)"),
    ("+ both (orca-fl-robust)", "orca-fl", ROBUST_AVOIDANCE + "\n[fuzzy]\n" + ROBUST_FUZZY + 'shares = "reciprocal"\nprediction = "reachable"\n', "robust orca (all four)"),
]

# Student's t, 97.5% quantile, by degrees of freedom.
T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228,
        11: 2.201, 12: 2.179, 13: 2.160, 14: 2.145, 15: 2.131, 19: 2.093, 29: 2.045}


def t975(degrees):
    known = [d for d in T975 if d <= degrees]
    return T975[max(known)] if known else float("nan")


def paired(baseline, arm):
    """Mean and half the 95% interval of arm - baseline over the seeds both have."""
    differences = [arm[seed] - baseline[seed] for seed in sorted(arm) if seed in baseline]
    n = len(differences)
    if n == 0:
        return None, None, 0
    mean = sum(differences) / n
    if n < 2:
        return mean, None, n
    variance = sum((d - mean) ** 2 for d in differences) / (n - 1)
    return mean, t975(n - 1) * math.sqrt(variance / n), n


def by_seed(points, vmax):
    """Collisions by seed of the sweep point at `vmax`."""
    for point in points:
        if abs(point["vmax"] - vmax) < 1e-6:
            return {run["seed"]: run["collisions"]["total"] for run in point["outcome"]["per_seed"]}
    return {}


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--swarm", default="target/release/swarm")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--speeds", default="10,20,30")
    parser.add_argument("--experiments", default=",".join(EXPERIMENTS))
    parser.add_argument("--work", default=None, help="where the variants and JSON go")
    parser.add_argument("--out", default=None, help="the Markdown table (else stdout)")
    args = parser.parse_args()
    work = args.work or tempfile.mkdtemp(prefix="orca-swarm-ablation-")
    os.makedirs(work, exist_ok=True)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    speeds = [float(v) for v in args.speeds.split(",")]

    results = {}
    for experiment in args.experiments.split(","):
        with open(os.path.join(root, "world", "scenarios", experiment + ".toml")) as source:
            base = source.read()
        for index, (name, algorithm, extra, _) in enumerate(ARMS):
            scenario = os.path.join(work, f"{experiment}-{index}.toml")
            with open(scenario, "w") as variant:
                variant.write(base.rstrip() + "\n\n" + extra)
            output = os.path.join(work, f"{experiment}-{index}.json")
            command = [args.swarm, "sweep", scenario, "--vmax", args.speeds, "--seeds", str(args.seeds),
                       "--algorithms", algorithm, "--json", output]
            print(f"{experiment}: {name}", file=sys.stderr, flush=True)
            run = subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            if run.returncode != 0:
                sys.exit(f"{' '.join(command)} failed:\n{run.stderr}")
            with open(output) as report:
                results[(experiment, name)] = json.load(report)

    lines = ["| scenario | vmax | arm | baseline | collisions per run | arm - baseline (mean ± 95%) | interval below zero |",
             "|---|---|---|---|---|---|---|"]
    for experiment in args.experiments.split(","):
        for vmax in speeds:
            for name, _, _, baseline in ARMS:
                arm = by_seed(results[(experiment, name)], vmax)
                mean_arm = sum(arm.values()) / len(arm) if arm else float("nan")
                if baseline is None:
                    lines.append(f"| {experiment} | {vmax:g} | {name} | - | {mean_arm:.1f} | - | - |")
                    continue
                mean, half, n = paired(by_seed(results[(experiment, baseline)], vmax), arm)
                if mean is None:
                    lines.append(f"| {experiment} | {vmax:g} | {name} | {baseline} | {mean_arm:.1f} | no pairs | - |")
                    continue
                interval = f"{mean:.1f} ± {half:.1f}" if half is not None else f"{mean:.1f}"
                below = "-" if half is None else ("yes" if mean + half < 0 else "no")
                lines.append(f"| {experiment} | {vmax:g} | {name} | {baseline} | {mean_arm:.1f} | {interval} | {below} |")
    lines.append("")
    lines.append(f"{args.seeds} seeds per cell (1 to {args.seeds}); each arm paired with its baseline over the seeds "
                 "both ran; the interval is Student's t over the paired differences.")
    table = "\n".join(lines) + "\n"
    if args.out:
        with open(args.out, "w") as out:
            out.write(table)
    print(table)


if __name__ == "__main__":
    main()
