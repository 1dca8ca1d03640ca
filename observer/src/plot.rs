//! Trajectories as a picture, like the figures of the paper: static obstacles filled, movers'
//! paths and final shapes, each robot's path from its start (dot) toward its goal (cross),
//! and its disc where it ended. SVG or PNG by the file's extension.

use std::fmt;
use std::path::Path;
use std::sync::OnceLock;

use glam::Vec2;
use plotters::coord::Shift;
use plotters::prelude::*;
use world::physics::{Body, mover_pose};
use world::scenario::{MoverShape, Obstacle, Scenario};

use crate::trace::TraceRow;

/// The font plots use when `ORCA_SWARM_FONT` names none: where Debian's fonts-dejavu-core
/// puts DejaVu Sans.
pub const DEFAULT_FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// A path keeps a point only once it is this share of the picture's extent away from the
/// last one kept: finer than a pixel, and a thousand robots over thousands of ticks stay a
/// picture of reasonable size.
const PATH_RESOLUTION: f32 = 1.0 / 2000.0;

/// Sides of the polygons that draw discs.
const DISC_SIDES: usize = 72;

/// Why plots cannot lay out text.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FontError {
    /// The font file tried.
    pub path: String,
    /// What went wrong.
    pub reason: String,
}

impl fmt::Display for FontError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "plots need a TrueType font: {} ({}); set ORCA_SWARM_FONT to one",
            self.path, self.reason
        )
    }
}

impl std::error::Error for FontError {}

/// Registers the font plots lay out their text with, as plotters' "sans-serif": the one
/// `ORCA_SWARM_FONT` names, or [`DEFAULT_FONT`]. Once per process: plotters keeps fonts for
/// the life of the program, so later calls give the first call's result.
pub fn register_font() -> Result<(), FontError> {
    static REGISTERED: OnceLock<Result<(), FontError>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            let path = std::env::var("ORCA_SWARM_FONT").unwrap_or_else(|_| DEFAULT_FONT.to_string());
            let bytes = std::fs::read(&path).map_err(|error| FontError {
                path: path.clone(),
                reason: format!("cannot read it: {error}"),
            })?;
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).map_err(|_| FontError {
                path,
                reason: "not a usable TrueType font".into(),
            })
        })
        .clone()
}

/// The paths of a run, recorded tick by tick.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Paths {
    robots: Vec<Vec<Vec2>>,
    /// The tick of each of a robot's positions (ticks the observer missed, or where the
    /// robot's position was not finite, are not among them).
    robot_ticks: Vec<Vec<u64>>,
    movers: Vec<Vec<Vec2>>,
    /// Where collisions happened, and their causes' names.
    collisions: Vec<(Vec2, &'static str)>,
}

impl Paths {
    /// No path yet, for the scenario's robots and movers.
    pub fn new(scenario: &Scenario) -> Paths {
        Paths {
            robots: vec![Vec::new(); scenario.robots.len()],
            robot_ticks: vec![Vec::new(); scenario.robots.len()],
            movers: vec![Vec::new(); scenario.movers.len()],
            collisions: Vec::new(),
        }
    }

    /// Marks a collision of `robot` at `tick` (where its path was then, or at the last
    /// position recorded before), drawn with `cause` beside it.
    pub fn mark_collision(&mut self, robot: usize, tick: u64, cause: &'static str) {
        let (Some(path), Some(ticks)) = (self.robots.get(robot), self.robot_ticks.get(robot)) else {
            return;
        };
        let at = ticks
            .partition_point(|&recorded| recorded <= tick)
            .checked_sub(1)
            .and_then(|index| path.get(index))
            .or(path.first());
        if let Some(&at) = at {
            self.collisions.push((at, cause));
        }
    }

    /// Adds tick `tick`. Bodies beyond the scenario's, and positions that are not finite, are
    /// left out.
    pub fn record(&mut self, tick: u64, robots: &[Body], movers: &[Body]) {
        for ((path, ticks), body) in self.robots.iter_mut().zip(&mut self.robot_ticks).zip(robots) {
            if body.position.is_finite() {
                path.push(body.position);
                ticks.push(tick);
            }
        }
        for (path, body) in self.movers.iter_mut().zip(movers) {
            if body.position.is_finite() {
                path.push(body.position);
            }
        }
    }

    /// The paths of a trace; the movers, which a trace does not hold, where they were at each
    /// tick's time. Rows of robots the scenario does not have are left out.
    pub fn from_trace(scenario: &Scenario, rows: &[TraceRow]) -> Paths {
        let mut paths = Paths::new(scenario);
        let mut ticks: Vec<(u64, f32)> = Vec::new();
        for row in rows {
            if let (Some(path), Some(path_ticks)) = (paths.robots.get_mut(row.id), paths.robot_ticks.get_mut(row.id))
                && row.body.position.is_finite()
            {
                path.push(row.body.position);
                path_ticks.push(row.tick);
            }
            if ticks.last().is_none_or(|&(tick, _)| tick != row.tick) {
                ticks.push((row.tick, row.time));
            }
        }
        for (path, mover) in paths.movers.iter_mut().zip(&scenario.movers) {
            path.extend(
                ticks
                    .iter()
                    .map(|&(_, time)| mover_pose(mover, f64::from(mover.speed) * f64::from(time)).position),
            );
        }
        paths
    }

    /// Each robot's positions.
    pub fn robots(&self) -> &[Vec<Vec2>] {
        &self.robots
    }

    /// Each mover's positions.
    pub fn movers(&self) -> &[Vec<Vec2>] {
        &self.movers
    }

    /// The collisions marked: where, and their causes' names.
    pub fn collisions(&self) -> &[(Vec2, &'static str)] {
        &self.collisions
    }
}

/// Why a plot could not be drawn.
#[derive(Debug)]
pub enum PlotError {
    /// The file name ends in neither .svg nor .png.
    Format(String),
    /// No font for the text.
    Font(FontError),
    /// Drawing or writing failed.
    Draw(String),
}

impl fmt::Display for PlotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlotError::Format(path) => write!(f, "a plot must end in .svg or .png, got {path}"),
            PlotError::Font(error) => error.fmt(f),
            PlotError::Draw(message) => write!(f, "drawing the plot: {message}"),
        }
    }
}

impl std::error::Error for PlotError {}

/// How the picture looks.
#[derive(Clone, Debug, PartialEq)]
pub struct PlotOptions {
    /// The title; `None` = the scenario's name.
    pub title: Option<String>,
    /// Width of the picture (px); the height follows the scene, at one scale for x and y.
    pub width: u32,
}

impl Default for PlotOptions {
    fn default() -> Self {
        PlotOptions {
            title: None,
            width: 900,
        }
    }
}

/// Draws the trajectories to `out`, SVG or PNG by its extension.
pub fn draw(scenario: &Scenario, paths: &Paths, out: &Path, options: &PlotOptions) -> Result<(), PlotError> {
    let extension = out.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let png = match extension.as_deref() {
        Some("svg") => false,
        Some("png") => true,
        _ => return Err(PlotError::Format(out.display().to_string())),
    };
    register_font().map_err(PlotError::Font)?;
    let layout = Layout::new(scenario, paths, options.width);
    let title = options.title.clone().unwrap_or_else(|| scenario.name.clone());
    let size = (layout.width, layout.height);
    if png {
        draw_on(
            BitMapBackend::new(out, size).into_drawing_area(),
            scenario,
            paths,
            &layout,
            &title,
        )
    } else {
        draw_on(
            SVGBackend::new(out, size).into_drawing_area(),
            scenario,
            paths,
            &layout,
            &title,
        )
    }
}

const MARGIN: u32 = 15;
const TITLE_HEIGHT: u32 = 36;
const X_LABELS: u32 = 40;
const Y_LABELS: u32 = 55;
const MIN_PLOT_HEIGHT: f64 = 250.0;
const MAX_PLOT_HEIGHT: f64 = 1600.0;

/// The picture's size and the data ranges, chosen so that a metre is as long in x as in y.
struct Layout {
    width: u32,
    height: u32,
    x: (f64, f64),
    y: (f64, f64),
    /// A path point closer than this to the last one kept is left out (m).
    resolution: f32,
}

impl Layout {
    fn new(scenario: &Scenario, paths: &Paths, width: u32) -> Layout {
        let width = width.clamp(200, 8000);
        let mut points: Vec<Vec2> = Vec::new();
        let largest_radius = scenario.robots.iter().map(|r| r.params.radius).fold(0.0, f32::max);
        points.extend(scenario.robots.iter().flat_map(|r| [r.start, r.goal]));
        points.extend(paths.robots.iter().flatten());
        for obstacle in &scenario.obstacles {
            points.extend(obstacle_outline(obstacle));
        }
        for (mover, path) in scenario.movers.iter().zip(&paths.movers) {
            let reach = mover.shape.bounding_radius();
            for p in path.iter().chain(&mover.waypoints) {
                points.extend([*p - Vec2::splat(reach), *p + Vec2::splat(reach)]);
            }
        }
        points.retain(|p| p.is_finite());
        let (low, high) = points.iter().fold(
            (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY)),
            |(lo, hi), p| (lo.min(*p), hi.max(*p)),
        );
        let (low, high) = if low.x <= high.x {
            (low, high)
        } else {
            (Vec2::splat(-1.0), Vec2::splat(1.0))
        };
        let pad = largest_radius + 0.05 * (high - low).max_element().max(1.0);
        let (mut x0, mut x1) = (f64::from(low.x - pad), f64::from(high.x + pad));
        let (mut y0, mut y1) = (f64::from(low.y - pad), f64::from(high.y + pad));

        let plot_width = f64::from(width - 2 * MARGIN - Y_LABELS);
        let mut scale = plot_width / (x1 - x0);
        let mut plot_height = (y1 - y0) * scale;
        if plot_height < MIN_PLOT_HEIGHT {
            plot_height = MIN_PLOT_HEIGHT;
            let grow = (plot_height / scale - (y1 - y0)) / 2.0;
            (y0, y1) = (y0 - grow, y1 + grow);
        } else if plot_height > MAX_PLOT_HEIGHT {
            plot_height = MAX_PLOT_HEIGHT;
            scale = plot_height / (y1 - y0);
            let grow = (plot_width / scale - (x1 - x0)) / 2.0;
            (x0, x1) = (x0 - grow, x1 + grow);
        }
        let height = plot_height.round() as u32 + 2 * MARGIN + X_LABELS + TITLE_HEIGHT;
        Layout {
            width,
            height,
            x: (x0, x1),
            y: (y0, y1),
            resolution: ((x1 - x0).max(y1 - y0) as f32) * PATH_RESOLUTION,
        }
    }
}

/// The points of a path worth drawing, and always its last.
fn thinned(path: &[Vec2], resolution: f32) -> Vec<(f64, f64)> {
    let mut kept: Vec<Vec2> = Vec::new();
    for (k, &p) in path.iter().enumerate() {
        let last = k + 1 == path.len();
        if kept.last().is_none_or(|q| q.distance(p) >= resolution) || last {
            kept.push(p);
        }
    }
    kept.iter().map(|p| (f64::from(p.x), f64::from(p.y))).collect()
}

fn disc_points(center: Vec2, radius: f32) -> Vec<(f64, f64)> {
    (0..DISC_SIDES)
        .map(|k| {
            let angle = std::f64::consts::TAU * k as f64 / DISC_SIDES as f64;
            (
                f64::from(center.x) + f64::from(radius) * angle.cos(),
                f64::from(center.y) + f64::from(radius) * angle.sin(),
            )
        })
        .collect()
}

/// The obstacle's physical outline: the polygon, or the disc itself.
fn obstacle_outline(obstacle: &Obstacle) -> Vec<Vec2> {
    match obstacle {
        Obstacle::Polygon(vertices) => vertices.clone(),
        Obstacle::Disc { center, radius, .. } => disc_points(*center, *radius)
            .into_iter()
            .map(|(x, y)| Vec2::new(x as f32, y as f32))
            .collect(),
    }
}

fn draw_on<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    scenario: &Scenario,
    paths: &Paths,
    layout: &Layout,
    title: &str,
) -> Result<(), PlotError> {
    let failed = |error: DrawingAreaErrorKind<DB::ErrorType>| PlotError::Draw(error.to_string());
    root.fill(&WHITE).map_err(failed)?;
    let (top, body) = root.split_vertically(TITLE_HEIGHT);
    top.titled(title, ("sans-serif", 20)).map_err(failed)?;
    let mut chart = ChartBuilder::on(&body)
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(layout.x.0..layout.x.1, layout.y.0..layout.y.1)
        .map_err(failed)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .bold_line_style(BLACK.mix(0.08))
        .light_line_style(TRANSPARENT)
        .draw()
        .map_err(failed)?;

    let obstacle_fill = RGBColor(150, 150, 150);
    for obstacle in &scenario.obstacles {
        let outline: Vec<(f64, f64)> = obstacle_outline(obstacle)
            .iter()
            .map(|p| (f64::from(p.x), f64::from(p.y)))
            .collect();
        if outline.len() == 2 {
            // A wall: no inside to fill.
            chart
                .draw_series(std::iter::once(PathElement::new(
                    outline,
                    obstacle_fill.stroke_width(3),
                )))
                .map_err(failed)?;
        } else {
            chart
                .draw_series(std::iter::once(Polygon::new(outline, obstacle_fill.filled())))
                .map_err(failed)?;
        }
    }

    let mover_color = RGBColor(220, 120, 30);
    for (mover, path) in scenario.movers.iter().zip(&paths.movers) {
        let line = thinned(path, layout.resolution);
        chart
            .draw_series(std::iter::once(PathElement::new(
                line,
                mover_color.mix(0.6).stroke_width(1),
            )))
            .map_err(failed)?;
        let Some(last) = path.last().copied().or_else(|| mover.waypoints.first().copied()) else {
            continue;
        };
        let shape = match &mover.shape {
            MoverShape::Disc(radius) => disc_points(last, *radius),
            MoverShape::Polygon(vertices) => vertices
                .iter()
                .map(|v| (f64::from(last.x + v.x), f64::from(last.y + v.y)))
                .collect(),
        };
        chart
            .draw_series(std::iter::once(Polygon::new(shape, mover_color.mix(0.45).filled())))
            .map_err(failed)?;
    }

    for (id, (spec, path)) in scenario.robots.iter().zip(&paths.robots).enumerate() {
        let color = Palette99::pick(id).to_rgba();
        let line = thinned(path, layout.resolution);
        chart
            .draw_series(std::iter::once(PathElement::new(line, color.stroke_width(1))))
            .map_err(failed)?;
        let start = (f64::from(spec.start.x), f64::from(spec.start.y));
        let goal = (f64::from(spec.goal.x), f64::from(spec.goal.y));
        chart
            .draw_series([Circle::new(start, 3, color.filled())])
            .map_err(failed)?;
        chart
            .draw_series([Cross::new(goal, 4, color.stroke_width(2))])
            .map_err(failed)?;
        if let Some(&end) = path.last() {
            chart
                .draw_series(std::iter::once(Polygon::new(
                    disc_points(end, spec.params.radius),
                    color.mix(0.35).filled(),
                )))
                .map_err(failed)?;
        }
    }
    // Collisions last, on top: a red ring where each happened, its cause beside it.
    let red = RGBColor(200, 20, 20);
    for &(at, cause) in &paths.collisions {
        let at = (f64::from(at.x), f64::from(at.y));
        chart
            .draw_series([Circle::new(at, 6, red.stroke_width(2))])
            .map_err(failed)?;
        chart
            .draw_series([Text::new(
                cause.to_string(),
                at,
                ("sans-serif", 11).into_font().color(&red),
            )])
            .map_err(failed)?;
    }
    root.present().map_err(failed)
}
