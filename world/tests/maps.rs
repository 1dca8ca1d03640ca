//! Scenarios that name an occupancy map: the built-in maps load as the walls ORCA avoids,
//! a map file is found beside its scenario, and every mistake in a map, or a robot placed in
//! its walls, is an error that names the file and says what is wrong.

use std::path::PathBuf;

use glam::Vec2;
use world::scenario::{Route, Scenario};

/// A directory of its own under the system's temporary directory, removed when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Scratch {
        let dir = std::env::temp_dir().join(format!("orca-swarm-maps-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Scratch(dir)
    }

    fn write(&self, name: &str, bytes: &[u8]) -> PathBuf {
        let path = self.0.join(name);
        std::fs::write(&path, bytes).unwrap();
        path
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A 10 x 10 m room of 1 m cells: walls all round, free inside.
fn room_pgm() -> Vec<u8> {
    let mut bytes = b"P5\n10 10\n255\n".to_vec();
    for row in 0..10 {
        for column in 0..10 {
            let wall = row == 0 || row == 9 || column == 0 || column == 9;
            bytes.push(if wall { 0 } else { 254 });
        }
    }
    bytes
}

const ROOM_YAML: &str = "image: room.pgm\nresolution: 1.0\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n\
                         occupied_thresh: 0.65\nfree_thresh: 0.196\n";

fn scenario_text(map: &str, start: [f32; 2], goal: [f32; 2]) -> String {
    format!(
        "name = \"room\"\ndt = 0.1\nmax_steps = 100\nmap = \"{map}\"\n[defaults]\nradius = 0.5\n\
         [[agents]]\nstart = [{}, {}]\ngoal = [{}, {}]\n",
        start[0], start[1], goal[0], goal[1]
    )
}

fn load(dir: &Scratch, text: &str) -> Result<Scenario, String> {
    let path = dir.write("room.toml", text.as_bytes());
    Scenario::load(path.to_str().unwrap()).map_err(|error| error.to_string())
}

#[test]
fn the_builtin_maps_are_walls_of_merged_cells_with_every_robot_clear_of_them() {
    for name in ["maze", "office"] {
        let scenario = Scenario::load(name).unwrap();
        let map = scenario.map.as_ref().expect("names a map");
        assert_eq!(map.file, format!("{name}.yaml"));
        assert_eq!(scenario.planner.route, Route::Planned);
        let walls = &scenario.obstacles[map.first_obstacle..];
        // Merged: far fewer rectangles than wall cells.
        assert!(walls.len() > 10 && walls.len() < 200, "{name}: {} walls", walls.len());
        for robot in &scenario.robots {
            for point in [robot.start, robot.goal] {
                let clear = walls
                    .iter()
                    .map(|w| w.signed_distance(point))
                    .fold(f32::INFINITY, f32::min);
                assert!(clear >= robot.params.radius, "{name}: {point} is {clear} m from a wall");
            }
        }
    }
}

#[test]
fn a_map_is_found_beside_its_scenario_and_becomes_counter_clockwise_walls() {
    let dir = Scratch::new("beside");
    dir.write("room.pgm", &room_pgm());
    dir.write("room.yaml", ROOM_YAML.as_bytes());
    let scenario = load(&dir, &scenario_text("room.yaml", [2.0, 2.0], [8.0, 8.0])).unwrap();
    let map = scenario.map.as_ref().unwrap();
    assert_eq!((map.lower, map.upper), (Vec2::ZERO, Vec2::splat(10.0)));
    let walls = scenario.obstacle_polygons();
    assert_eq!(walls.len(), 4, "a ring of 4 merged runs: {walls:?}");
    let area: f32 = walls.iter().map(|w| world::geometry::signed_area(w)).sum();
    assert_eq!(area, 36.0, "the 36 wall cells, each once, counter-clockwise");
}

#[test]
fn map_mistakes_name_the_file_and_what_is_wrong() {
    let dir = Scratch::new("mistakes");
    let scenario = |dir: &Scratch| dir.0.join("room.toml").display().to_string();
    // The YAML is missing.
    let said = load(&dir, &scenario_text("room.yaml", [2.0, 2.0], [8.0, 8.0])).unwrap_err();
    assert!(
        said.contains(&format!("{}:4: `map`: cannot read", scenario(&dir))),
        "{said}"
    );
    assert!(said.contains("room.yaml"), "{said}");
    // It names an image that is not there.
    dir.write("room.yaml", ROOM_YAML.as_bytes());
    let said = load(&dir, &scenario_text("room.yaml", [2.0, 2.0], [8.0, 8.0])).unwrap_err();
    assert!(
        said.contains("room.yaml: names image") && said.contains("room.pgm, which cannot be read"),
        "{said}"
    );
    // The image is no PGM.
    dir.write("room.pgm", b"GIF89a");
    let said = load(&dir, &scenario_text("room.yaml", [2.0, 2.0], [8.0, 8.0])).unwrap_err();
    assert!(said.contains("room.pgm: not a PGM image"), "{said}");
    dir.write("room.pgm", &room_pgm());
    // A start in a wall, a goal in a wall, a goal off the map.
    for (start, goal, says) in [
        (
            [0.5, 5.0],
            [5.0, 5.0],
            "starts at (0.5, 5), inside a wall of map room.yaml",
        ),
        (
            [5.0, 5.0],
            [9.5, 5.0],
            "has its goal at (9.5, 5), inside a wall of map room.yaml",
        ),
        (
            [5.0, 5.0],
            [15.0, 5.0],
            "has its goal at (15, 5), outside map room.yaml",
        ),
    ] {
        let said = load(&dir, &scenario_text("room.yaml", start, goal)).unwrap_err();
        assert!(said.contains(says), "{said}");
        assert!(said.starts_with(&scenario(&dir)), "{said}");
    }
}

#[test]
fn a_goal_can_be_moved_but_not_into_a_wall() {
    let mut scenario = Scenario::load("maze").unwrap();
    scenario.set_goal(0, Vec2::new(7.75, 7.75)).unwrap();
    assert_eq!(scenario.robots[0].goal, Vec2::new(7.75, 7.75));
    let refused = scenario.set_goal(0, Vec2::new(0.1, 10.0)).unwrap_err();
    assert!(refused.contains("inside a wall of map maze.yaml"), "{refused}");
    assert!(scenario.set_goal(99, Vec2::ZERO).unwrap_err().contains("no robot 99"));
    assert!(scenario.set_goal(0, Vec2::NAN).is_err());
}

#[test]
fn a_walking_person_keeps_to_the_free_space_for_the_whole_run() {
    let scenario = Scenario::load("maze").unwrap();
    let person = &scenario.movers[0];
    assert_eq!(person.motion, world::scenario::Motion::Walk);
    assert_eq!(person.waypoints[0], Vec2::new(22.75, 22.75));
    let route = &person.waypoints;
    let length: f32 = route.windows(2).map(|pair| pair[0].distance(pair[1])).sum();
    let run = person.speed * scenario.dt * scenario.max_steps as f32;
    assert!(length >= run, "a route of {length} m for a run of {run} m");
    let radius = person.shape.bounding_radius();
    for pair in route.windows(2) {
        for k in 0..=20 {
            let point = pair[0].lerp(pair[1], k as f32 / 20.0);
            let clear = scenario
                .obstacles
                .iter()
                .map(|w| w.signed_distance(point))
                .fold(f32::INFINITY, f32::min);
            assert!(clear >= radius - 1e-3, "{point} is {clear} m from a wall");
        }
    }
    // The same file, the same walk; another walk_seed, another walk.
    assert_eq!(Scenario::load("maze").unwrap().movers[0].waypoints, *route);
    let dir = Scratch::new("walk");
    for (name, bytes) in world::scenario::BUILTIN_MAPS {
        dir.write(name, bytes);
    }
    let text = world::scenario::builtin("maze").unwrap();
    let other = text.replace("motion = \"walk\"", "motion = \"walk\"\nwalk_seed = 99");
    let path = dir.write("maze.toml", other.as_bytes());
    let other = Scenario::load(path.to_str().unwrap()).unwrap();
    assert_ne!(other.movers[0].waypoints, *route);
    // In a wall, a walker is refused; a walk_seed is only for a walker.
    let walled = text.replace("waypoints = [[22.75, 22.75]]", "waypoints = [[0.2, 22.75]]");
    let said = Scenario::load(dir.write("walled.toml", walled.as_bytes()).to_str().unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        said.contains("`movers[0].waypoints`: a walker of radius 0.3 m starts at (0.2, 22.75), in or against a wall"),
        "{said}"
    );
    let seeded = text.replace("motion = \"walk\"", "motion = \"loop\"\nwalk_seed = 3");
    let said = Scenario::load(dir.write("seeded.toml", seeded.as_bytes()).to_str().unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        said.contains("`movers[0].walk_seed`: only for motion = \"walk\""),
        "{said}"
    );
}

#[test]
fn a_map_that_names_a_device_or_a_fifo_is_refused_not_read_forever() {
    let dir = Scratch::new("devices");
    let fifo = dir.0.join("fifo.pgm");
    assert!(
        std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    for image in ["/dev/zero", fifo.to_str().unwrap()] {
        let yaml = ROOM_YAML.replace("image: room.pgm", &format!("image: {image}"));
        dir.write("room.yaml", yaml.as_bytes());
        let said = load(&dir, &scenario_text("room.yaml", [2.0, 2.0], [8.0, 8.0])).unwrap_err();
        assert!(
            said.contains("which cannot be read: not a regular file"),
            "{image}: {said}"
        );
    }
    dir.write("room.yaml", b"image: /dev/zero\nresolution: 1\norigin: [0, 0, 0]\n");
    std::fs::remove_file(dir.0.join("room.yaml")).unwrap();
    std::os::unix::fs::symlink("/dev/zero", dir.0.join("room.yaml")).unwrap();
    let said = load(&dir, &scenario_text("room.yaml", [2.0, 2.0], [8.0, 8.0])).unwrap_err();
    assert!(
        said.contains("cannot read") && said.contains("not a regular file"),
        "{said}"
    );
}

#[test]
fn a_goal_inside_an_obstacle_is_refused_only_where_robots_plan_or_a_map_walls_it() {
    // RVO2's crowds put goals where a robot can only push against an obstacle: kept for
    // straight routes; a robot that plans has no path there.
    let text = |route: &str| {
        format!(
            "name = \"g\"\ndt = 0.1\nmax_steps = 10\n[planner]\nroute = \"{route}\"\n\
             [[obstacles]]\nvertices = [[4.0, -1.0], [6.0, -1.0], [6.0, 1.0], [4.0, 1.0]]\n\
             [[agents]]\nstart = [0.0, 0.0]\ngoal = [5.0, 0.0]\nradius = 0.5\n"
        )
    };
    assert!(Scenario::from_toml(&text("straight"), "g.toml").is_ok());
    let said = Scenario::from_toml(&text("planned"), "g.toml").unwrap_err().to_string();
    assert!(said.contains("has its goal at (5, 0), inside obstacles[0]"), "{said}");
}
