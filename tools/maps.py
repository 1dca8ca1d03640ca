#!/usr/bin/env python3
"""Writes the built-in occupancy maps (world/scenarios/{maze,office}.{pgm,yaml}) as ROS's
map_server reads them: a binary PGM (0 = wall, 254 = free) and its YAML. Deterministic: the
maze is carved from a fixed seed. Run from the repository's root: python3 tools/maps.py
"""
import random

RESOLUTION = 0.25  # m per pixel
WALL, FREE = 0, 254


def write(name, rows, description):
    """rows: the map bottom row first (y up), as lists of booleans (True = wall)."""
    height, width = len(rows), len(rows[0])
    with open(f"world/scenarios/{name}.pgm", "wb") as out:
        out.write(f"P5\n# {description}\n{width} {height}\n255\n".encode())
        for row in reversed(rows):  # a PGM's first row is the map's top
            out.write(bytes(WALL if wall else FREE for wall in row))
    with open(f"world/scenarios/{name}.yaml", "w") as out:
        out.write(
            f"# {description}\n"
            f"image: {name}.pgm\n"
            f"resolution: {RESOLUTION}\n"
            "origin: [0.0, 0.0, 0.0]\n"
            "negate: 0\n"
            "occupied_thresh: 0.65\n"
            "free_thresh: 0.196\n"
        )


def blank(width_m, height_m):
    return [[False] * round(width_m / RESOLUTION) for _ in range(round(height_m / RESOLUTION))]


def fill(rows, x0, y0, x1, y1):
    """Walls over the rectangle [x0, x1) x [y0, y1), in metres."""
    for r in range(round(y0 / RESOLUTION), min(round(y1 / RESOLUTION), len(rows))):
        for c in range(round(x0 / RESOLUTION), min(round(x1 / RESOLUTION), len(rows[0]))):
            rows[r][c] = True


def maze():
    cells, pitch, thick = 8, 5.0, 0.5
    size = cells * pitch + thick
    rows = blank(size, size)
    # Every wall of the grid of cells, then a seeded depth-first carve, then a few more
    # openings so that there is more than one way between most cells (a robot can replan).
    east = {(i, j) for i in range(cells - 1) for j in range(cells)}  # wall east of (i, j)
    north = {(i, j) for i in range(cells) for j in range(cells - 1)}  # wall north of (i, j)
    rng = random.Random(7)
    seen, stack = {(0, 0)}, [(0, 0)]
    while stack:
        i, j = stack[-1]
        options = [(i + di, j + dj) for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
                   if 0 <= i + di < cells and 0 <= j + dj < cells and (i + di, j + dj) not in seen]
        if not options:
            stack.pop()
            continue
        a, b = rng.choice(options)
        if a != i:
            east.discard((min(a, i), j))
        else:
            north.discard((i, min(b, j)))
        seen.add((a, b))
        stack.append((a, b))
    for wall in rng.sample(sorted(east), 2):
        east.discard(wall)
    for wall in rng.sample(sorted(north), 2):
        north.discard(wall)
    fill(rows, 0, 0, size, thick)
    fill(rows, 0, size - thick, size, size)
    fill(rows, 0, 0, thick, size)
    fill(rows, size - thick, 0, size, size)
    for i, j in east:
        x = (i + 1) * pitch
        fill(rows, x, j * pitch, x + thick, (j + 1) * pitch + thick)
    for i, j in north:
        y = (j + 1) * pitch
        fill(rows, i * pitch, y, (i + 1) * pitch + thick, y + thick)
    write("maze", rows, "an 8 x 8 maze of 5 m cells, 0.5 m walls, carved from seed 7 with 4 extra openings")


def office():
    width, height, thick = 48.0, 26.0, 0.5
    rows = blank(width, height)
    fill(rows, 0, 0, width, thick)
    fill(rows, 0, height - thick, width, height)
    fill(rows, 0, 0, thick, height)
    fill(rows, width - thick, 0, width, height)
    corridor = (11.0, 15.0)  # y range of the corridor
    door = 2.0
    for k in range(4):
        x0 = k * 12.0
        centre = x0 + 6.0
        # The rooms' walls on the corridor, each with a door in the middle.
        for y in (corridor[0] - thick, corridor[1]):
            fill(rows, x0, y, centre - door / 2, y + thick)
            fill(rows, centre + door / 2, y, x0 + 12.0 + thick, y + thick)
        if k > 0:  # walls between rooms
            fill(rows, x0, 0, x0 + thick, corridor[0])
            fill(rows, x0, corridor[1], x0 + thick, height)
    write("office", rows, "an office: 8 rooms of 12 x 10.5 m on a 4 m corridor, 2 m doors")


maze()
office()
