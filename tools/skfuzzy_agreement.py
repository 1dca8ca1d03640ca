#!/usr/bin/env python3
"""Agreement of orca-swarm's fuzzy engine with scikit-fuzzy on the two ORCA-FL controllers.

Each .fis file is read here, the same Mamdani system is evaluated with scikit-fuzzy's
membership functions and defuzzification (min AND, min implication, max aggregation,
centroid) on a fine output universe, and compared with `swarm fis eval` at a few hundred
input points: random ones (seeded) and the corners of every term. scikit-fuzzy integrates the
aggregate as a polyline through its universe samples; with 40001 samples that is within
about 1e-7 of the exact centroid orca-swarm computes (the error falls as the square of the
sample spacing).

    python3 -m pip install scikit-fuzzy==0.5.0
    cargo build --release && python3 tools/skfuzzy_agreement.py

Exit status 1 when any output differs by more than the tolerance (1e-6).
"""

import argparse
import itertools
import os
import random
import re
import subprocess
import sys


def parse_fis(text):
    """The parts of a MATLAB .fis file this comparison needs."""
    sections, current = {}, None
    for raw in text.splitlines():
        line = raw.split("%")[0].strip()
        if not line:
            continue
        if line.startswith("["):
            current = line.strip("[]")
            sections[current] = [] if current == "Rules" else {}
        elif current == "Rules":
            sections[current].append(line)
        else:
            key, value = (part.strip() for part in line.split("=", 1))
            sections[current][key] = value

    def variable(section):
        numbers = lambda s: [float(v) for v in s.strip("[]").replace(",", " ").split()]
        terms = []
        for k in range(1, int(section["NumMFs"]) + 1):
            match = re.match(r"'([^']*)'\s*:\s*'([^']*)'\s*,\s*(\[.*\])", section[f"MF{k}"])
            name, kind, params = match.group(1), match.group(2), numbers(match.group(3))
            if kind != "trimf":
                raise SystemExit(f"only trimf is compared here, found {kind}")
            terms.append((name, params))
        return {"range": numbers(section["Range"]), "terms": terms}

    system = sections["System"]
    for key, expected in [("AndMethod", "'min'"), ("ImpMethod", "'min'"),
                          ("AggMethod", "'max'"), ("DefuzzMethod", "'centroid'")]:
        if system.get(key) != expected:
            raise SystemExit(f"only MATLAB's defaults are compared here, {key} is {system.get(key)}")
    inputs = [variable(sections[f"Input{i}"]) for i in range(1, int(system["NumInputs"]) + 1)]
    outputs = [variable(sections[f"Output{i}"]) for i in range(1, int(system["NumOutputs"]) + 1)]
    rules = []
    for line in sections.get("Rules", []):
        match = re.match(r"([-\d\s]+),([-\d\s]+)\(([\d.]+)\)\s*:\s*(\d)", line)
        antecedent = [int(v) for v in match.group(1).split()]
        consequent = [int(v) for v in match.group(2).split()]
        rules.append((antecedent, consequent, float(match.group(3)), int(match.group(4))))
    return inputs, outputs, rules


def skfuzzy_eval(fuzz, np, system, point, samples, cache={}):
    inputs, outputs, rules = system
    clipped = [min(max(x, v["range"][0]), v["range"][1]) for x, v in zip(point, inputs)]
    degrees = [[float(fuzz.trimf(np.array([x]), params)[0]) for _, params in v["terms"]]
               for x, v in zip(clipped, inputs)]
    results = []
    for o, output in enumerate(outputs):
        lo, hi = output["range"]
        key = (id(system), o, samples)
        if key not in cache:
            universe = np.linspace(lo, hi, samples)
            cache[key] = (universe, [fuzz.trimf(universe, params) for _, params in output["terms"]])
        universe, term_mfs = cache[key]
        aggregate = np.zeros_like(universe)
        for antecedent, consequent, weight, connection in rules:
            values = []
            for i, term in enumerate(antecedent):
                if term != 0:
                    d = degrees[i][abs(term) - 1]
                    values.append(1.0 - d if term < 0 else d)
            strength = (min(values) if connection == 1 else max(values)) if values else 1.0
            strength *= weight
            term = consequent[o]
            if term == 0 or strength <= 0:
                continue
            mf = term_mfs[abs(term) - 1]
            if term < 0:
                mf = 1.0 - mf
            aggregate = np.fmax(aggregate, np.fmin(strength, mf))
        if aggregate.sum() == 0:
            results.append(0.5 * (lo + hi))
        else:
            results.append(float(fuzz.defuzz(universe, aggregate, "centroid")))
    return results


def points_for(system, count, seed):
    inputs = system[0]
    rng = random.Random(seed)
    points = [[rng.uniform(*v["range"]) for v in inputs] for _ in range(count)]
    # The corners of every term, in every combination of a few.
    corners = [sorted({min(max(p, v["range"][0]), v["range"][1])
                       for _, params in v["terms"] for p in params}) for v in inputs]
    combos = list(itertools.product(*corners))
    rng.shuffle(combos)
    return points + [list(c) for c in combos[:count // 2]]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("files", nargs="*", default=["agent/fis/flc1.fis", "agent/fis/flc2.fis"])
    parser.add_argument("--swarm", default=os.path.join("target", "release", "swarm"))
    parser.add_argument("--points", type=int, default=300)
    parser.add_argument("--samples", type=int, default=40001)
    parser.add_argument("--tolerance", type=float, default=1e-6)
    args = parser.parse_args()
    try:
        import numpy as np
        import skfuzzy as fuzz
    except ImportError:
        sys.exit("scikit-fuzzy is not installed: python3 -m pip install scikit-fuzzy==0.5.0")

    failed = False
    print("| controller | points | max difference | over tolerance |")
    print("|---|---|---|---|")
    for path in args.files:
        with open(path) as handle:
            system = parse_fis(handle.read())
        points = points_for(system, args.points, seed=7)
        csv = "".join(",".join(repr(x) for x in p) + "\n" for p in points)
        ours = subprocess.run([args.swarm, "fis", "eval", path], input=csv, text=True,
                              capture_output=True, check=True).stdout.split()
        worst, bad = 0.0, 0
        for point, line in zip(points, ours):
            theirs = skfuzzy_eval(fuzz, np, system, point, args.samples)
            for a, b in zip((float(v) for v in line.split(",")), theirs):
                difference = abs(a - b)
                worst = max(worst, difference)
                if difference > args.tolerance:
                    bad += 1
                    if bad <= 5:
                        print(f"  {path} at {point}: ours {a!r}, scikit-fuzzy {b!r}", file=sys.stderr)
        failed |= bad > 0 or len(ours) != len(points)
        print(f"| {os.path.basename(path)} | {len(points)} | {worst:.2e} | {bad} |", flush=True)
    if failed:
        sys.exit(f"disagreement with scikit-fuzzy beyond {args.tolerance}")
    print(f"every output agrees with scikit-fuzzy within {args.tolerance}")


if __name__ == "__main__":
    main()
