//! Occupancy-grid maps as ROS's map_server writes them: a PGM image (binary `P5` or ASCII
//! `P2`) and a YAML file beside it that says where the image lies in the world and which grey
//! levels are walls. A map becomes the obstacles ORCA avoids as rectangles of merged cells.
//!
//! Conventions, as map_server's: the image's first row is the map's top; `origin` is the world
//! position of the lower-left corner of the lower-left pixel; a pixel's occupancy is
//! `(255 - value) / 255` (`value / 255` with `negate: 1`), occupied above `occupied_thresh`,
//! free below `free_thresh`, unknown between. Unknown cells are walls here: a robot does not
//! plan through what it has never seen.

use std::path::{Path, PathBuf};

use glam::Vec2;
use serde::{Deserialize, Serialize};

/// The most cells a map may have (as many as a 4096 x 4096 image): a hostile header cannot
/// make the loader allocate more.
pub const MAX_CELLS: usize = 1 << 24;

/// The largest map description read (bytes).
const MAX_YAML_BYTES: u64 = 1 << 20;

/// The largest image read (bytes): an ASCII PGM of [`MAX_CELLS`] pixels of up to 3 digits.
const MAX_IMAGE_BYTES: u64 = 4 * MAX_CELLS as u64 + 4096;

/// The largest cell side accepted (m).
const MAX_RESOLUTION: f64 = 1000.0;

/// The farthest origin accepted (m): within it, single precision still tells apart the
/// corners of cells of a millimetre.
const MAX_ORIGIN: f64 = 1e4;

/// Reads a regular file of at most `limit` bytes: a device, a FIFO or a file too large is an
/// error, never an endless read.
fn read_bounded(path: &Path, limit: u64) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    let metadata = std::fs::metadata(path)?;
    if !metadata.is_file() {
        return Err(std::io::Error::other("not a regular file"));
    }
    if metadata.len() > limit {
        return Err(std::io::Error::other(format!("larger than {limit} bytes")));
    }
    let mut bytes = Vec::new();
    std::fs::File::open(path)?.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(std::io::Error::other(format!("larger than {limit} bytes")));
    }
    Ok(bytes)
}

/// Why a map could not be loaded. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    /// The YAML file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The YAML is not a map description (syntax, a missing or unknown key, a wrong type).
    #[error("{path}: {message}")]
    Description {
        /// The YAML file.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// The image the YAML names could not be read.
    #[error("{yaml}: names image {image}, which cannot be read: {source}")]
    MissingImage {
        /// The YAML file.
        yaml: String,
        /// The image's path as resolved.
        image: String,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The image is not a PGM this loader reads.
    #[error("{path}: not a PGM image: {message}")]
    Image {
        /// The image file.
        path: String,
        /// What is wrong.
        message: String,
    },
}

/// A map's YAML, as map_server reads it.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Description {
    image: String,
    resolution: f64,
    origin: Vec<f64>,
    #[serde(default = "default_occupied")]
    occupied_thresh: f64,
    #[serde(default = "default_free")]
    free_thresh: f64,
    #[serde(default)]
    negate: Flag,
    #[serde(default)]
    mode: Option<String>,
}

fn default_occupied() -> f64 {
    0.65
}

fn default_free() -> f64 {
    0.196
}

/// `negate`: map_server writes 0 or 1; `true`/`false` are read too.
#[derive(Debug, Default, Deserialize)]
#[serde(untagged)]
enum Flag {
    #[default]
    Unset,
    Number(i64),
    Bool(bool),
}

/// An image of grey levels, scaled to 0..=255, first row at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Greymap {
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row-major grey levels, the top row first.
    pub pixels: Vec<u8>,
}

/// Reads a PGM image (`P5` binary with one or two bytes per pixel, or `P2` ASCII); `path`
/// names it in errors.
pub fn read_pgm(bytes: &[u8], path: &str) -> Result<Greymap, MapError> {
    let fail = |message: String| MapError::Image {
        path: path.to_string(),
        message,
    };
    let binary = match bytes.get(..2) {
        Some(b"P5") => true,
        Some(b"P2") => false,
        _ => return Err(fail("it does not start with P5 or P2".into())),
    };
    let mut at = 2;
    let mut header = [0usize; 3];
    for (slot, what) in header.iter_mut().zip(["width", "height", "largest grey level"]) {
        *slot = next_number(bytes, &mut at).map_err(|message| fail(format!("its {what}: {message}")))?;
    }
    let [width, height, maxval] = header;
    if width == 0 || height == 0 {
        return Err(fail(format!("it is {width} x {height} pixels")));
    }
    if width.saturating_mul(height) > MAX_CELLS {
        return Err(fail(format!(
            "{width} x {height} pixels are more than the {MAX_CELLS} a map may have"
        )));
    }
    if maxval == 0 || maxval > 65_535 {
        return Err(fail(format!("largest grey level {maxval} (must be 1 to 65535)")));
    }
    let count = width * height;
    let scale = |value: usize| -> Result<u8, MapError> {
        if value > maxval {
            return Err(fail(format!(
                "a pixel of {value} is above the largest grey level {maxval}"
            )));
        }
        Ok(((value * 255 + maxval / 2) / maxval) as u8)
    };
    let mut pixels = Vec::with_capacity(count);
    if binary {
        // Exactly one whitespace byte ends the header.
        if !bytes.get(at).is_some_and(u8::is_ascii_whitespace) {
            return Err(fail("no whitespace after the header".into()));
        }
        at += 1;
        let wide = maxval > 255;
        let needed = count * if wide { 2 } else { 1 };
        let data = bytes.get(at..at + needed).ok_or_else(|| {
            fail(format!(
                "{} bytes of pixels for {width} x {height}, {needed} needed",
                bytes.len().saturating_sub(at)
            ))
        })?;
        if wide {
            for pair in data.chunks_exact(2) {
                pixels.push(scale(usize::from(u16::from_be_bytes([pair[0], pair[1]])))?);
            }
        } else {
            for &value in data {
                pixels.push(scale(usize::from(value))?);
            }
        }
    } else {
        for index in 0..count {
            let value = next_number(bytes, &mut at).map_err(|message| fail(format!("pixel {index}: {message}")))?;
            pixels.push(scale(value)?);
        }
    }
    Ok(Greymap { width, height, pixels })
}

/// The next decimal number of a PGM header (or of a `P2` body), skipping whitespace and
/// `#` comments.
fn next_number(bytes: &[u8], at: &mut usize) -> Result<usize, String> {
    loop {
        match bytes.get(*at) {
            None => return Err("the file ends early".into()),
            Some(b'#') => {
                while bytes.get(*at).is_some_and(|&b| b != b'\n') {
                    *at += 1;
                }
            }
            Some(b) if b.is_ascii_whitespace() => *at += 1,
            Some(_) => break,
        }
    }
    let start = *at;
    while bytes.get(*at).is_some_and(u8::is_ascii_digit) {
        *at += 1;
    }
    if start == *at {
        return Err(format!(
            "`{}` is not a number",
            char::from(bytes[start]).escape_default()
        ));
    }
    // At most 9 digits: no overflow, and far above any real size.
    let digits = &bytes[start..*at];
    if digits.len() > 9 {
        return Err("a number of more than 9 digits".into());
    }
    Ok(digits.iter().fold(0, |n, d| n * 10 + usize::from(d - b'0')))
}

/// A map as cells that are walls or free, in the world's frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OccupancyGrid {
    /// Cells per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Side of a cell (m).
    pub resolution: f32,
    /// World position of the lower-left corner of cell (0, 0) (m).
    pub origin: Vec2,
    /// Row-major, the bottom row (lowest y) first: whether the cell is a wall (occupied or
    /// unknown).
    pub walls: Vec<bool>,
}

impl OccupancyGrid {
    /// Whether cell (`column`, `row`) is a wall; outside the grid is not.
    pub fn is_wall(&self, column: usize, row: usize) -> bool {
        column < self.width && row < self.height && self.walls[row * self.width + column]
    }

    /// The lower-left and upper-right corners of the map (m).
    pub fn bounds(&self) -> (Vec2, Vec2) {
        let size = Vec2::new(self.width as f32, self.height as f32) * self.resolution;
        (self.origin, self.origin + size)
    }

    /// The walls as counter-clockwise rectangles of merged cells: each a run of wall cells
    /// along a row as long as it goes, grown upward while the rows above hold the same run.
    /// They do not overlap; together they cover every wall cell.
    pub fn rectangles(&self) -> Vec<Vec<Vec2>> {
        let mut covered = vec![false; self.walls.len()];
        let open = |covered: &[bool], column: usize, row: usize| {
            self.is_wall(column, row) && !covered[row * self.width + column]
        };
        let mut rectangles = Vec::new();
        for row in 0..self.height {
            let mut column = 0;
            while column < self.width {
                if !open(&covered, column, row) {
                    column += 1;
                    continue;
                }
                let mut end = column;
                while end < self.width && open(&covered, end, row) {
                    end += 1;
                }
                let mut top = row + 1;
                while top < self.height && (column..end).all(|c| open(&covered, c, top)) {
                    top += 1;
                }
                for r in row..top {
                    covered[r * self.width + column..r * self.width + end].fill(true);
                }
                let corner = |c: usize, r: usize| self.origin + Vec2::new(c as f32, r as f32) * self.resolution;
                rectangles.push(vec![
                    corner(column, row),
                    corner(end, row),
                    corner(end, top),
                    corner(column, top),
                ]);
                column = end;
            }
        }
        rectangles
    }
}

/// A map loaded from its YAML, and the file it came from.
#[derive(Clone, Debug, PartialEq)]
pub struct LoadedMap {
    /// The YAML's path as given.
    pub file: String,
    /// Its cells.
    pub grid: OccupancyGrid,
}

/// Reads a map from its YAML file; the image is found relative to the YAML's directory.
pub fn load(yaml_path: &Path) -> Result<LoadedMap, MapError> {
    let file = yaml_path.display().to_string();
    let read_error = |source| MapError::Read {
        path: file.clone(),
        source,
    };
    let bytes = read_bounded(yaml_path, MAX_YAML_BYTES).map_err(read_error)?;
    let text = String::from_utf8(bytes)
        .map_err(|_| read_error(std::io::Error::new(std::io::ErrorKind::InvalidData, "not UTF-8 text")))?;
    let directory = yaml_path.parent().map_or_else(PathBuf::new, Path::to_path_buf);
    from_yaml(&text, &file, |image| {
        let path = directory.join(image);
        read_bounded(&path, MAX_IMAGE_BYTES).map_err(|source| (path.display().to_string(), source))
    })
}

/// Reads a map from the YAML `text` (`file` names it in errors); `image` reads the image it
/// names, or says which path it tried and why that failed.
pub fn from_yaml(
    text: &str,
    file: &str,
    image: impl FnOnce(&str) -> Result<Vec<u8>, (String, std::io::Error)>,
) -> Result<LoadedMap, MapError> {
    let wrong = |message: String| MapError::Description {
        path: file.to_string(),
        message,
    };
    let description: Description = yaml_serde::from_str(text).map_err(|error| wrong(error.to_string()))?;
    let resolution = description.resolution;
    if !(resolution.is_finite() && (1e-3..=MAX_RESOLUTION).contains(&resolution)) {
        return Err(wrong(format!(
            "`resolution`: must be 0.001 to {MAX_RESOLUTION} metres, got {resolution}"
        )));
    }
    let [x, y, yaw] = description.origin[..] else {
        return Err(wrong(format!(
            "`origin`: must be [x, y, yaw], got {} numbers",
            description.origin.len()
        )));
    };
    if ![x, y, yaw].iter().all(|v| v.is_finite() && v.abs() <= MAX_ORIGIN) {
        return Err(wrong(format!(
            "`origin`: [{x}, {y}, {yaw}] is not three numbers within {MAX_ORIGIN} m"
        )));
    }
    if yaw != 0.0 {
        return Err(wrong(format!(
            "`origin`: a yaw of {yaw} rad: rotated maps are not supported"
        )));
    }
    let (occupied, free) = (description.occupied_thresh, description.free_thresh);
    for (key, value) in [("occupied_thresh", occupied), ("free_thresh", free)] {
        if !(0.0..=1.0).contains(&value) {
            return Err(wrong(format!("`{key}`: must be in [0, 1], got {value}")));
        }
    }
    if free > occupied {
        return Err(wrong(format!(
            "`free_thresh` {free} is above `occupied_thresh` {occupied}"
        )));
    }
    let negate = match description.negate {
        Flag::Unset | Flag::Number(0) | Flag::Bool(false) => false,
        Flag::Number(1) | Flag::Bool(true) => true,
        Flag::Number(other) => return Err(wrong(format!("`negate`: must be 0 or 1, got {other}"))),
    };
    match description.mode.as_deref() {
        None | Some("trinary") | Some("scale") => {}
        Some(other) => {
            return Err(wrong(format!(
                "`mode`: {other:?} is not supported (\"trinary\" or \"scale\")"
            )));
        }
    }
    if description.image.is_empty() {
        return Err(wrong("`image`: empty".into()));
    }
    let bytes = image(&description.image).map_err(|(image, source)| MapError::MissingImage {
        yaml: file.to_string(),
        image,
        source,
    })?;
    let image_name = Path::new(file).parent().map_or_else(
        || description.image.clone(),
        |dir| dir.join(&description.image).display().to_string(),
    );
    let greymap = read_pgm(&bytes, &image_name)?;
    let (width, height) = (greymap.width, greymap.height);
    // Every cell's corners apart in single precision, where the cores compute.
    let farthest = x.abs().max(y.abs()) + width.max(height) as f64 * resolution;
    if resolution < farthest * 8.0 * f64::from(f32::EPSILON) {
        return Err(wrong(format!(
            "`resolution`: {resolution} m cells reach {farthest} m from 0, too far for single precision to keep their corners apart"
        )));
    }
    let mut walls = vec![false; width * height];
    for (index, &value) in greymap.pixels.iter().enumerate() {
        let (column, image_row) = (index % width, index / width);
        let occupancy = if negate {
            f64::from(value) / 255.0
        } else {
            f64::from(255 - value) / 255.0
        };
        // Occupied (above occupied_thresh) and unknown (between the thresholds) are walls.
        walls[(height - 1 - image_row) * width + column] = occupancy >= free;
    }
    Ok(LoadedMap {
        file: file.to_string(),
        grid: OccupancyGrid {
            width,
            height,
            resolution: resolution as f32,
            origin: Vec2::new(x as f32, y as f32),
            walls,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pgm(width: usize, height: usize, pixels: &[u8]) -> Vec<u8> {
        let mut bytes = format!("P5\n# a comment\n{width} {height}\n255\n").into_bytes();
        bytes.extend_from_slice(pixels);
        bytes
    }

    fn yaml(extra: &str) -> String {
        format!("image: m.pgm\nresolution: 0.5\norigin: [-1.0, 2.0, 0.0]\n{extra}")
    }

    fn load_with(text: &str, image: Vec<u8>) -> Result<LoadedMap, MapError> {
        from_yaml(text, "dir/m.yaml", move |_| Ok(image))
    }

    #[test]
    fn the_first_row_of_the_image_is_the_top_of_the_map() {
        // 3 x 2: a wall at the image's top-left pixel, unknown grey at its bottom-right.
        let map = load_with(&yaml(""), pgm(3, 2, &[0, 254, 254, 254, 254, 128])).unwrap();
        let grid = &map.grid;
        assert_eq!((grid.width, grid.height, grid.resolution), (3, 2, 0.5));
        assert!(grid.is_wall(0, 1), "top-left pixel is the top row");
        assert!(grid.is_wall(2, 0), "unknown is a wall");
        assert_eq!(grid.walls.iter().filter(|&&w| w).count(), 2);
        assert_eq!(grid.bounds(), (Vec2::new(-1.0, 2.0), Vec2::new(0.5, 3.0)));
    }

    #[test]
    fn negate_swaps_black_and_white() {
        let map = load_with(&yaml("negate: 1\n"), pgm(2, 1, &[0, 255])).unwrap();
        assert_eq!(map.grid.walls, vec![false, true]);
    }

    #[test]
    fn ascii_and_wide_images_read_alike() {
        let ascii = read_pgm(b"P2\n2 2\n# grey\n15\n0 15\n15 0\n", "a.pgm").unwrap();
        let mut wide = b"P5 2 2 65535\n".to_vec();
        for value in [0u16, 65535, 65535, 0] {
            wide.extend_from_slice(&value.to_be_bytes());
        }
        let wide = read_pgm(&wide, "w.pgm").unwrap();
        assert_eq!(ascii, wide);
        assert_eq!(ascii.pixels, vec![0, 255, 255, 0]);
    }

    #[test]
    fn rectangles_merge_runs_and_cover_every_wall_once() {
        // An L of walls and a lone cell: rows bottom-up.
        let walls = [
            "X..X", //
            "X...", //
            "XXX.", //
        ];
        let width = 4;
        let mut cells = Vec::new();
        for row in walls.iter().rev() {
            cells.extend(row.chars().map(|c| c == 'X'));
        }
        let grid = OccupancyGrid {
            width,
            height: walls.len(),
            resolution: 1.0,
            origin: Vec2::ZERO,
            walls: cells,
        };
        let rectangles = grid.rectangles();
        let area: f32 = rectangles.iter().map(|r| crate::geometry::signed_area(r)).sum();
        assert_eq!(area, 6.0, "every wall cell once, all counter-clockwise");
        assert_eq!(rectangles.len(), 3, "{rectangles:?}");
        assert_eq!(
            rectangles[0],
            vec![
                Vec2::ZERO,
                Vec2::new(3.0, 0.0),
                Vec2::new(3.0, 1.0),
                Vec2::new(0.0, 1.0)
            ]
        );
    }

    #[test]
    fn bad_maps_are_refused_with_the_file_and_the_reason() {
        let refusal = |text: &str, image: Vec<u8>| load_with(text, image).unwrap_err().to_string();
        let image = || pgm(1, 1, &[255]);
        for (text, image, says) in [
            (
                yaml(""),
                b"P6 1 1 255 x".to_vec(),
                "dir/m.pgm: not a PGM image: it does not start with P5 or P2",
            ),
            (
                yaml(""),
                b"P5 2 2 255\n\x00".to_vec(),
                "1 bytes of pixels for 2 x 2, 4 needed",
            ),
            (yaml(""), b"P5 0 2 255\n".to_vec(), "it is 0 x 2 pixels"),
            (yaml(""), b"P5 100000 100000 255\n".to_vec(), "more than the 16777216"),
            (
                yaml(""),
                b"P2 1 1 9 10".to_vec(),
                "a pixel of 10 is above the largest grey level 9",
            ),
            (yaml(""), b"P5 1".to_vec(), "its height: the file ends early"),
            (
                "image: m.pgm\nresolution: -1\norigin: [0, 0, 0]\n".into(),
                image(),
                "`resolution`",
            ),
            (
                "image: m.pgm\nresolution: 1\norigin: [0, 0]\n".into(),
                image(),
                "got 2 numbers",
            ),
            (
                "image: m.pgm\nresolution: 1\norigin: [0, 0, 0.5]\n".into(),
                image(),
                "rotated maps",
            ),
            (
                "image: m.pgm\nresolution: 1e39\norigin: [0, 0, 0]\n".into(),
                image(),
                "must be 0.001 to 1000",
            ),
            (
                "image: m.pgm\nresolution: 0.01\norigin: [1e6, 0, 0]\n".into(),
                image(),
                "within 10000 m",
            ),
            (yaml("free_thresh: 0.9\n"), image(), "above `occupied_thresh`"),
            (yaml("negate: 2\n"), image(), "must be 0 or 1"),
            (yaml("mode: raw\n"), image(), "not supported"),
            (yaml("colour: red\n"), image(), "unknown field `colour`"),
            (
                "resolution: 1\norigin: [0, 0, 0]\n".into(),
                image(),
                "missing field `image`",
            ),
            ("image: [\n".into(), image(), "dir/m.yaml: "),
        ] {
            let said = refusal(&text, image);
            assert!(said.contains(says), "{said:?} does not say {says:?}");
            assert!(said.contains("dir/m."), "{said:?} names no file");
        }
        let missing = from_yaml(&yaml(""), "dir/m.yaml", |image| {
            Err((
                format!("dir/{image}"),
                std::io::Error::from(std::io::ErrorKind::NotFound),
            ))
        })
        .unwrap_err()
        .to_string();
        assert!(
            missing.starts_with("dir/m.yaml: names image dir/m.pgm, which cannot be read"),
            "{missing}"
        );
    }
}
