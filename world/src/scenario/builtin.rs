//! The scenarios that ship with orca-swarm, compiled in.

/// (name, TOML text) of every built-in scenario: the paper's five experiments, the same with
/// the geometry fitted to the paper's ORCA column (`tools/calibrate.py`), then RVO2's own
/// examples.
pub const BUILTIN: &[(&str, &str)] = &[
    ("circle", include_str!("../../scenarios/circle.toml")),
    ("blocks", include_str!("../../scenarios/blocks.toml")),
    ("moving-square", include_str!("../../scenarios/moving-square.toml")),
    ("moving-disc", include_str!("../../scenarios/moving-disc.toml")),
    ("pillars", include_str!("../../scenarios/pillars.toml")),
    ("paper-circle", include_str!("../../scenarios/paper-circle.toml")),
    ("paper-blocks", include_str!("../../scenarios/paper-blocks.toml")),
    (
        "paper-moving-square",
        include_str!("../../scenarios/paper-moving-square.toml"),
    ),
    (
        "paper-moving-disc",
        include_str!("../../scenarios/paper-moving-disc.toml"),
    ),
    ("paper-pillars", include_str!("../../scenarios/paper-pillars.toml")),
    ("rvo2-circle", include_str!("../../scenarios/rvo2-circle.toml")),
    ("rvo2-blocks", include_str!("../../scenarios/rvo2-blocks.toml")),
    ("random-a", include_str!("../../scenarios/random-a.toml")),
    ("random-b", include_str!("../../scenarios/random-b.toml")),
    ("corridor", include_str!("../../scenarios/corridor.toml")),
    ("groups", include_str!("../../scenarios/groups.toml")),
    ("gate", include_str!("../../scenarios/gate.toml")),
    ("maze", include_str!("../../scenarios/maze.toml")),
    ("office", include_str!("../../scenarios/office.toml")),
];

/// (file name, bytes) of every built-in map's YAML and image, as the built-in scenarios name
/// them (beside the scenarios in `world/scenarios/`).
pub const BUILTIN_MAPS: &[(&str, &[u8])] = &[
    ("maze.yaml", include_bytes!("../../scenarios/maze.yaml")),
    ("maze.pgm", include_bytes!("../../scenarios/maze.pgm")),
    ("office.yaml", include_bytes!("../../scenarios/office.yaml")),
    ("office.pgm", include_bytes!("../../scenarios/office.pgm")),
];

/// The TOML text of a built-in scenario.
pub fn builtin(name: &str) -> Option<&'static str> {
    BUILTIN.iter().find(|(n, _)| *n == name).map(|(_, text)| *text)
}

/// The names of the built-in scenarios.
pub fn builtin_names() -> impl Iterator<Item = &'static str> {
    BUILTIN.iter().map(|(name, _)| *name)
}
