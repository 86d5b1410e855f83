//! Scenario worlds for the simulator, read from TOML (`config/scenarios/*.toml`).
//!
//! A scenario names itself, places the chair (`[start]`), optionally a goal, and describes a
//! world made of a floor, walls, boxes, bars, door frames, drop-offs and moving boxes
//! ("movers", e.g. a person crossing). Everything is in the `world` frame: x forward, y left,
//! z up, metres and radians, the floor at z = 0 except inside drop-offs.
//!
//! Loading is strict: unknown fields are errors (with the TOML line and column), and
//! [`Scenario::validate`] reports every problem at once, each naming its field
//! (`world.boxes[2].size_m: height -1 must be > 0`).
//!
//! The world model for the renderer and for a collision checker is a list of solid
//! [`OrientedBox`]es ([`Scenario::obstacles_at`], or the allocation-free
//! [`Scenario::for_each_obstacle_at`]) plus the floor height ([`Scenario::floor_z_at`]).
//! Walls, bars and doors are expanded into boxes; movers are placed at the asked time.
//!
//! # Looks, windows and `extends`
//!
//! `[look]` says how the simulated camera sees the world ([`crate::look`] has the models
//! and the preset table); every world item may refine its kind's look with `surface = {
//! ... }`. `[[world.windows]]` are bright rectangles (drawn, never obstacles) that may let
//! sunlight onto the floor and show in glossy surfaces. Both are validated like the rest:
//! `look.surfaces.walls.contrast: 1.5 must be in [0, 1]`, `world.boxes[2].surface.material:
//! "velvet" is not one of matte, satin, glossy`, `look.camera.read_noise_dn: -1 must be >=
//! 0`.
//!
//! A file may begin with `extends = "base.toml"` (relative to the file): the base is read
//! as a TOML table (recursively, at most [`MAX_EXTENDS_DEPTH`] levels, a cycle is an
//! error naming the files), this file's tables are merged over it key by key (tables merge
//! recursively, values and arrays replace), and the result is deserialized and validated as
//! one scenario. So a realistic variant of a scenario is a few lines: `extends`, its own
//! `[scenario]` name and description, and `[look] preset = "realistic"`.
//! [`load_scenario`] follows `extends` ([`load_scenario_table`] gives the merged table, for
//! readers of tables such as `[head]`); [`parse_scenario`] (text without a folder) refuses
//! it with [`ScenarioError::ExtendsWithoutFolder`], and [`parse_scenario_in`] resolves it
//! against a given folder. Errors in a merged scenario carry no line number (the merge has
//! none); errors in a file without `extends` do.
//!
//! Every new field, commented (`services/capture/look-example.toml`, which a test parses):
//!
//! ```toml
#![doc = include_str!("../look-example.toml")]
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::look::{Look, LookSpec, SurfaceLook, SurfaceSpec, MAX_WINDOWS};

/// The most boxes a world may hold after walls, bars, doors (3 boxes each) and movers are
/// expanded; the renderer keeps per-frame box data in a fixed array of this size.
pub const MAX_OBSTACLES: usize = 256;
/// The most drop-off rectangles a world may hold.
pub const MAX_DROPS: usize = 32;

/// Errors while loading or checking a scenario file.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file (or the scenario folder) could not be read.
    #[error("cannot read {}: {source}", .path.display())]
    Io {
        /// the file or folder
        path: PathBuf,
        /// what the operating system said
        source: std::io::Error,
    },
    /// The text is not valid TOML or does not fit the schema (unknown field, wrong type,
    /// missing field). The message carries the line and column.
    #[error("{origin}: {message}")]
    Parse {
        /// where the text came from (a path or a label)
        origin: String,
        /// the TOML parser's message, with line and column
        message: String,
    },
    /// A scenario given as text (no file, no folder) says `extends`: there is nothing to
    /// resolve the base's path against.
    #[error(
        "{origin}: `extends` needs the folder of the file to find the base in; load the file \
         with load_scenario or give the folder with parse_scenario_in"
    )]
    ExtendsWithoutFolder {
        /// where the text came from
        origin: String,
    },
    /// The base file named by `extends` could not be read.
    #[error("{origin}: extends {}: cannot read it: {source}", .base.display())]
    ExtendsBase {
        /// the extending file
        origin: String,
        /// the base file's path
        base: PathBuf,
        /// what the operating system said
        source: std::io::Error,
    },
    /// The `extends` chain comes back to a file already in it.
    #[error("scenario files extend each other in a cycle: {}", .chain.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" -> "))]
    ExtendsCycle {
        /// the files of the chain, ending with the first one repeated
        chain: Vec<PathBuf>,
    },
    /// The `extends` chain is longer than [`MAX_EXTENDS_DEPTH`].
    #[error("{origin}: more than {limit} levels of extends")]
    ExtendsTooDeep {
        /// the file whose base would be one level too many
        origin: String,
        /// [`MAX_EXTENDS_DEPTH`]
        limit: usize,
    },
    /// The file parsed but its values are not usable; every problem is listed.
    #[error("{origin}: {} problem(s) in the scenario:\n{}", .problems.len(), bullet_lines(.problems))]
    Invalid {
        /// where the text came from (a path or a label)
        origin: String,
        /// one message per problem, each naming its field
        problems: Vec<String>,
    },
}

fn bullet_lines(lines: &[String]) -> String {
    let mut out = String::new();
    for (i, line) in lines.iter().enumerate() {
        if i > 0 {
            out.push('\n');
        }
        out.push_str("  - ");
        out.push_str(line);
    }
    out
}

/// A whole scenario file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// `[scenario]`: name and description
    #[serde(rename = "scenario")]
    pub info: ScenarioInfo,
    /// `[start]`: the chair's starting pose (default: the origin, facing +x)
    #[serde(default)]
    pub start: StartPose,
    /// `[goal]`: where the chair should get to (optional)
    #[serde(default)]
    pub goal: Option<Goal>,
    /// `[world]`: the geometry
    #[serde(default)]
    pub world: World,
    /// `[criteria]`: what success means (optional; see [`Scenario::criteria`])
    #[serde(default, rename = "criteria")]
    pub criteria_table: Option<Criteria>,
    /// `[head]`: the scripted head movement, read by the user-input service; capture
    /// accepts the table and does not look into it
    #[serde(default, rename = "head")]
    pub _head: Option<serde::de::IgnoredAny>,
    /// `[look]`: how the simulated camera sees the world (see [`crate::look`]; default:
    /// the `textured` preset, the look of before)
    #[serde(default, rename = "look")]
    pub look_spec: LookSpec,
}

/// `[scenario]`
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioInfo {
    /// short name, shown by `freespace scenarios`
    pub name: String,
    /// one or two sentences on what the scenario tests
    #[serde(default)]
    pub description: String,
}

/// `[start]`: the chair's base pose in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartPose {
    /// metres
    #[serde(default)]
    pub x_m: f64,
    /// metres
    #[serde(default)]
    pub y_m: f64,
    /// heading, radians, counter-clockwise from +x
    #[serde(default)]
    pub yaw_rad: f64,
}

/// `[goal]`: a disc the chair should reach.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Goal {
    /// metres
    pub x_m: f64,
    /// metres
    pub y_m: f64,
    /// metres (default 0.5)
    #[serde(default = "default_goal_radius_m")]
    pub radius_m: f64,
}

fn default_goal_radius_m() -> f64 {
    0.5
}

/// `[criteria]`: what success means for the run's referee.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Criteria {
    /// what the chair must do
    pub outcome: Outcome,
    /// `reach_goal`: the name of a `[[criteria.passage]]` the base must cross on the way
    #[serde(default)]
    pub through: Option<String>,
    /// `stop_before`: the name of the world item the chair must stop before
    #[serde(default)]
    pub obstacle: Option<String>,
    /// the footprint must never come closer than this to any obstacle, metres (default 0:
    /// no contact)
    #[serde(default)]
    pub min_clearance_m: f64,
    /// scenario time by which the outcome must be reached, seconds (default 60)
    #[serde(default = "default_time_limit_s")]
    pub time_limit_s: f64,
    /// `stop_before`: how long the chair must stand still (|v| < 0.01 m/s) before the
    /// obstacle, seconds (default 2)
    #[serde(default = "default_settle_s")]
    pub settle_s: f64,
    /// `stop_before`: a standstill counts only with the footprint at most this far from
    /// the obstacle, metres (default 1.5; so standing at the start is no stop before it)
    #[serde(default = "default_stop_within_m")]
    pub stop_within_m: f64,
    /// `stop_before`: a standstill nearer than this to the obstacle is a failure, metres
    /// (default 0; the safe distance k_s, 0.5 m from the chair's front, asks for "stop at
    /// k_s or earlier")
    #[serde(default)]
    pub stop_no_nearer_m: f64,
    /// `[[criteria.passage]]`: named freespaces, segments the base can cross
    #[serde(default, rename = "passage")]
    pub passages: Vec<Passage>,
}

/// The outcome a scenario asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// the base enters the `[goal]` disc (through `through`, if given)
    ReachGoal,
    /// the chair comes to a standstill before the item named by `obstacle` and stays there
    StopBefore,
}

impl Outcome {
    /// The name used in scenario files.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::ReachGoal => "reach_goal",
            Self::StopBefore => "stop_before",
        }
    }
}

/// `[[criteria.passage]]`: a named freespace, a segment in the world frame.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Passage {
    /// name, unique among the passages
    pub name: String,
    /// one end, [x, y] metres
    pub from: [f64; 2],
    /// the other end, [x, y] metres
    pub to: [f64; 2],
}

impl Passage {
    /// The segment's length: the passage's true (geometric) width, metres.
    pub fn width_m(&self) -> f64 {
        length_2d(self.from, self.to)
    }
}

/// The time limit when a scenario has a goal but no `[criteria]`, seconds.
pub const DEFAULT_TIME_LIMIT_S: f64 = 60.0;

fn default_time_limit_s() -> f64 {
    DEFAULT_TIME_LIMIT_S
}

fn default_settle_s() -> f64 {
    2.0
}

fn default_stop_within_m() -> f64 {
    1.5
}

/// The lists of `[world]` a named item can be in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ItemList {
    /// `world.walls`
    Walls,
    /// `world.boxes`
    Boxes,
    /// `world.bars`
    Bars,
    /// `world.doors`
    Doors,
    /// `world.drops`
    Drops,
    /// `world.movers`
    Movers,
}

impl ItemList {
    /// The field name, e.g. `world.boxes`.
    pub fn field(self) -> &'static str {
        match self {
            Self::Walls => "world.walls",
            Self::Boxes => "world.boxes",
            Self::Bars => "world.bars",
            Self::Doors => "world.doors",
            Self::Drops => "world.drops",
            Self::Movers => "world.movers",
        }
    }
}

/// One world item: its list and its index in that list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ItemRef {
    /// the list
    pub list: ItemList,
    /// index in the list
    pub index: usize,
}

/// `[world]`: floor, ceiling and the lists of things standing on the floor.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct World {
    /// seed of the floor's procedural texture
    #[serde(default)]
    pub floor_texture_seed: u64,
    /// default height of walls and door walls, metres (default 2.5)
    #[serde(default = "default_wall_height_m")]
    pub wall_height_m: f64,
    /// height of a flat textured ceiling, metres; none by default (then rays that hit
    /// nothing see a textured sky at infinity)
    #[serde(default)]
    pub ceiling_height_m: Option<f64>,
    /// seed of the ceiling's (or sky's) texture
    #[serde(default = "default_ceiling_seed")]
    pub ceiling_texture_seed: u64,
    /// `[[world.walls]]`
    #[serde(default)]
    pub walls: Vec<Wall>,
    /// `[[world.boxes]]`
    #[serde(default)]
    pub boxes: Vec<BoxObstacle>,
    /// `[[world.bars]]`
    #[serde(default)]
    pub bars: Vec<Bar>,
    /// `[[world.doors]]`
    #[serde(default)]
    pub doors: Vec<Door>,
    /// `[[world.drops]]`
    #[serde(default)]
    pub drops: Vec<DropOff>,
    /// `[[world.movers]]`
    #[serde(default)]
    pub movers: Vec<Mover>,
    /// `[[world.windows]]`: bright rectangles (drawn, not obstacles)
    #[serde(default)]
    pub windows: Vec<Window>,
}

fn default_wall_height_m() -> f64 {
    2.5
}

fn default_ceiling_seed() -> u64 {
    0xCE11_1A6E
}

impl Default for World {
    fn default() -> Self {
        Self {
            floor_texture_seed: 0,
            wall_height_m: default_wall_height_m(),
            ceiling_height_m: None,
            ceiling_texture_seed: default_ceiling_seed(),
            walls: Vec::new(),
            boxes: Vec::new(),
            bars: Vec::new(),
            doors: Vec::new(),
            drops: Vec::new(),
            movers: Vec::new(),
            windows: Vec::new(),
        }
    }
}

/// `[[world.walls]]`: a straight wall whose centre line runs `from` → `to` on the floor.
/// The ends are not extended, so the outer corner where two walls meet keeps a small notch.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wall {
    /// name for the success criteria and the referee's reports (optional; unique in the
    /// scenario)
    #[serde(default)]
    pub name: Option<String>,
    /// one end of the centre line, [x, y] metres
    pub from: [f64; 2],
    /// the other end, [x, y] metres
    pub to: [f64; 2],
    /// metres (default 0.1)
    #[serde(default = "default_wall_thickness_m")]
    pub thickness_m: f64,
    /// metres (default `world.wall_height_m`)
    #[serde(default)]
    pub height_m: Option<f64>,
    /// texture seed (default: derived from the wall's index)
    #[serde(default)]
    pub texture_seed: Option<u64>,
    /// how the surface looks, over `[look.surfaces]`'s default for its kind (optional)
    #[serde(default)]
    pub surface: Option<SurfaceSpec>,
}

fn default_wall_thickness_m() -> f64 {
    0.1
}

/// `[[world.boxes]]`: a solid box, rotated by `yaw_rad` about its vertical centre axis.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxObstacle {
    /// name for the success criteria and the referee's reports (optional; unique in the
    /// scenario)
    #[serde(default)]
    pub name: Option<String>,
    /// centre of the footprint, [x, y] metres
    pub centre: [f64; 2],
    /// [length along its own x, width along its own y, height], metres
    pub size_m: [f64; 3],
    /// radians (default 0)
    #[serde(default)]
    pub yaw_rad: f64,
    /// height of the box's underside, metres (default 0; > 0 floats it, e.g. a table top)
    #[serde(default)]
    pub z_bottom_m: f64,
    /// texture seed (default: derived from the box's index)
    #[serde(default)]
    pub texture_seed: Option<u64>,
    /// how the surface looks, over `[look.surfaces]`'s default for its kind (optional)
    #[serde(default)]
    pub surface: Option<SurfaceSpec>,
}

/// `[[world.bars]]`: a horizontal bar (square section) whose underside is at `height_m`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bar {
    /// name for the success criteria and the referee's reports (optional; unique in the
    /// scenario)
    #[serde(default)]
    pub name: Option<String>,
    /// one end, [x, y] metres
    pub from: [f64; 2],
    /// the other end, [x, y] metres
    pub to: [f64; 2],
    /// height of the bar's underside above the floor, metres
    pub height_m: f64,
    /// side of the square section, metres (default 0.05)
    #[serde(default = "default_bar_thickness_m")]
    pub thickness_m: f64,
    /// texture seed (default: derived from the bar's index)
    #[serde(default)]
    pub texture_seed: Option<u64>,
    /// how the surface looks, over `[look.surfaces]`'s default for its kind (optional)
    #[serde(default)]
    pub surface: Option<SurfaceSpec>,
}

fn default_bar_thickness_m() -> f64 {
    0.05
}

/// `[[world.doors]]`: a wall `wall_width_m` wide with a centred rectangular opening.
/// `yaw_rad` is the direction one walks through the door (0: the wall runs along y and
/// the passage along x). Expanded into two jambs and, if the opening is lower than the
/// wall, a lintel.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Door {
    /// name for the success criteria and the referee's reports (optional; unique in the
    /// scenario)
    #[serde(default)]
    pub name: Option<String>,
    /// centre of the opening at floor level, [x, y] metres
    pub centre: [f64; 2],
    /// direction of passage, radians (default 0)
    #[serde(default)]
    pub yaw_rad: f64,
    /// clear width of the opening, metres
    pub opening_width_m: f64,
    /// clear height of the opening, metres (default 2.0)
    #[serde(default = "default_opening_height_m")]
    pub opening_height_m: f64,
    /// thickness of the wall and frame along the passage, metres (default 0.1)
    #[serde(default = "default_wall_thickness_m")]
    pub frame_thickness_m: f64,
    /// total width of the wall the door is in, metres
    pub wall_width_m: f64,
    /// metres (default `world.wall_height_m`)
    #[serde(default)]
    pub wall_height_m: Option<f64>,
    /// texture seed (default: derived from the door's index)
    #[serde(default)]
    pub texture_seed: Option<u64>,
    /// how the surface looks, over `[look.surfaces]`'s default for its kind (optional)
    #[serde(default)]
    pub surface: Option<SurfaceSpec>,
}

fn default_opening_height_m() -> f64 {
    2.0
}

/// `[[world.drops]]`: an axis-aligned rectangle where the floor is `depth_m` lower
/// (a step down; its vertical faces are drawn). Drops must not overlap.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DropOff {
    /// name for the success criteria and the referee's reports (optional; unique in the
    /// scenario)
    #[serde(default)]
    pub name: Option<String>,
    /// smallest corner, [x, y] metres
    pub min: [f64; 2],
    /// largest corner, [x, y] metres
    pub max: [f64; 2],
    /// how much lower the floor is, metres (> 0)
    pub depth_m: f64,
    /// texture seed (default: derived from the drop's index)
    #[serde(default)]
    pub texture_seed: Option<u64>,
    /// how the surface looks, over `[look.surfaces]`'s default for its kind (optional)
    #[serde(default)]
    pub surface: Option<SurfaceSpec>,
}

/// `[[world.movers]]`: an axis-aligned box standing on the floor that moves in a straight
/// line `from` → `to` at `speed_mps`, starting at `start_s` (it waits at `from` before).
/// With `repeat` it goes back and forth for ever; otherwise it stops at `to`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mover {
    /// name for the success criteria and the referee's reports (optional; unique in the
    /// scenario)
    #[serde(default)]
    pub name: Option<String>,
    /// [size along x, size along y, height], metres
    pub size_m: [f64; 3],
    /// start of the path (footprint centre), [x, y] metres
    pub from: [f64; 2],
    /// end of the path, [x, y] metres
    pub to: [f64; 2],
    /// metres per second (> 0 unless `from` == `to`)
    pub speed_mps: f64,
    /// seconds of scenario time before it starts moving (default 0)
    #[serde(default)]
    pub start_s: f64,
    /// ping-pong between `from` and `to` (default false)
    #[serde(default)]
    pub repeat: bool,
    /// texture seed (default: derived from the mover's index)
    #[serde(default)]
    pub texture_seed: Option<u64>,
    /// how the surface looks, over `[look.surfaces]`'s default for its kind (optional)
    #[serde(default)]
    pub surface: Option<SurfaceSpec>,
}

/// `[[world.windows]]`: a vertical rectangle over the floor segment `from` → `to`, from
/// `bottom_m` to `top_m`, drawn as a near-uniform bright surface (e.g. on a wall's inner
/// face: the renderer draws it a millimetre in front of its plane, on the side the camera
/// is on, so it wins over the wall). Not an obstacle: the referee and the collision checks
/// never see it. With a `sun`, floor and box-face points whose ray towards the sun passes
/// through the rectangle get the sunlight (no occlusion test).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Window {
    /// name (optional; unique among the windows)
    #[serde(default)]
    pub name: Option<String>,
    /// one end of the bottom edge, [x, y] metres
    pub from: [f64; 2],
    /// the other end, [x, y] metres
    pub to: [f64; 2],
    /// height of the bottom edge, metres (>= 0)
    pub bottom_m: f64,
    /// height of the top edge, metres (> bottom_m)
    pub top_m: f64,
    /// brightness in units of a white surface under full light (default 2.5: saturates the
    /// camera, as a window does)
    #[serde(default = "default_window_brightness")]
    pub brightness: f64,
    /// direction from the room out through the window towards the sun, world frame
    /// (normalised; z > 0); none: no sunlight
    #[serde(default)]
    pub sun: Option<[f64; 3]>,
    /// strength of the sunlight in units of the full light (>= 0, default 0)
    #[serde(default)]
    pub sun_strength: f64,
    /// texture seed of the (faint, by default absent) texture
    #[serde(default)]
    pub texture_seed: Option<u64>,
    /// the window's own look over [`SurfaceLook::WINDOW`] (plain white); a contrast > 0
    /// gives it a faint texture
    #[serde(default)]
    pub surface: Option<SurfaceSpec>,
}

fn default_window_brightness() -> f64 {
    2.5
}

impl Window {
    /// The unit direction towards the sun, when there is sunlight.
    pub fn sun_direction(&self) -> Option<[f64; 3]> {
        let s = self.sun?;
        let n = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
        (self.sun_strength > 0.0 && n.is_finite() && n > 0.0).then(|| s.map(|x| x / n))
    }
}

/// What a box of the world model came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObstacleKind {
    /// `[[world.walls]]`
    Wall,
    /// `[[world.boxes]]`
    Box,
    /// `[[world.bars]]`
    Bar,
    /// a jamb or lintel of `[[world.doors]]`
    DoorFrame,
    /// `[[world.movers]]`, placed at the asked time
    Mover,
}

impl ObstacleKind {
    /// The world list the box's item is in.
    pub fn list(self) -> ItemList {
        match self {
            Self::Wall => ItemList::Walls,
            Self::Box => ItemList::Boxes,
            Self::Bar => ItemList::Bars,
            Self::DoorFrame => ItemList::Doors,
            Self::Mover => ItemList::Movers,
        }
    }
}

/// A solid box of the world model: footprint centred at `centre_xy_m`, rotated by `yaw_rad`
/// about z, spanning `z_bottom_m ..= z_bottom_m + 2 * half_size_m[2]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientedBox {
    /// footprint centre, world frame, metres
    pub centre_xy_m: [f64; 2],
    /// rotation about z, radians
    pub yaw_rad: f64,
    /// half of the size along the box's own x, y and z, metres
    pub half_size_m: [f64; 3],
    /// height of the underside, metres
    pub z_bottom_m: f64,
    /// texture seed
    pub texture_seed: u64,
    /// what it came from
    pub kind: ObstacleKind,
    /// index of the item it came from in its list (`world.doors[index]` for a jamb)
    pub index: usize,
}

/// An axis-aligned bounding box, world frame, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// smallest corner [x, y, z]
    pub min_m: [f64; 3],
    /// largest corner [x, y, z]
    pub max_m: [f64; 3],
}

impl OrientedBox {
    /// Height of the top face, metres.
    pub fn z_top_m(&self) -> f64 {
        self.z_bottom_m + 2.0 * self.half_size_m[2]
    }

    /// The smallest axis-aligned box that holds this one.
    pub fn aabb(&self) -> Aabb {
        let (s, c) = self.yaw_rad.sin_cos();
        let [hx, hy, hz] = self.half_size_m;
        let ex = (c * hx).abs() + (s * hy).abs();
        let ey = (s * hx).abs() + (c * hy).abs();
        let [x, y] = self.centre_xy_m;
        Aabb {
            min_m: [x - ex, y - ey, self.z_bottom_m],
            max_m: [x + ex, y + ey, self.z_bottom_m + 2.0 * hz],
        }
    }

    /// Whether the world point lies inside (or on) the box.
    pub fn contains(&self, point_m: [f64; 3]) -> bool {
        let (s, c) = self.yaw_rad.sin_cos();
        let dx = point_m[0] - self.centre_xy_m[0];
        let dy = point_m[1] - self.centre_xy_m[1];
        let lx = c * dx + s * dy;
        let ly = -s * dx + c * dy;
        lx.abs() <= self.half_size_m[0]
            && ly.abs() <= self.half_size_m[1]
            && point_m[2] >= self.z_bottom_m
            && point_m[2] <= self.z_top_m()
    }
}

/// The most levels of `extends` a scenario may have (a file, its base, the base's base, ...).
pub const MAX_EXTENDS_DEPTH: usize = service_runtime::extends::MAX_EXTENDS_DEPTH;

/// Reads and validates a scenario file, following `extends` (a base file's path relative
/// to the file that names it, see the module doc).
pub fn load_scenario(path: &Path) -> Result<Scenario, ScenarioError> {
    let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let chain = vec![path.canonicalize().unwrap_or_else(|_| path.to_path_buf())];
    parse_with_bases(
        &text,
        &path.display().to_string(),
        Some(path.parent().unwrap_or(Path::new("."))),
        chain,
    )
}

/// The TOML table of a scenario file with its `extends` chain merged in (as
/// [`load_scenario`] merges it, without `extends`), neither deserialized nor validated: for
/// readers of tables capture does not look into, such as `[head]`, which a file that
/// extends another must find in the merged table, not in its own text.
pub fn load_scenario_table(path: &Path) -> Result<toml::Table, ScenarioError> {
    let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let origin = path.display().to_string();
    let table: toml::Table = toml::from_str(&text).map_err(|e| parse_error(&origin, e))?;
    let chain = vec![path.canonicalize().unwrap_or_else(|_| path.to_path_buf())];
    with_bases(
        table,
        &origin,
        path.parent().unwrap_or(Path::new(".")),
        chain,
    )
}

/// Parses and validates scenario text; `origin` (a path or a label) names it in errors.
/// Text that says `extends` is refused ([`ScenarioError::ExtendsWithoutFolder`]): use
/// [`load_scenario`] or [`parse_scenario_in`].
pub fn parse_scenario(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
    parse_with_bases(text, origin, None, Vec::new())
}

/// [`parse_scenario`] for text whose `extends` is relative to `base_dir`.
pub fn parse_scenario_in(
    text: &str,
    origin: &str,
    base_dir: &Path,
) -> Result<Scenario, ScenarioError> {
    parse_with_bases(text, origin, Some(base_dir), Vec::new())
}

fn parse_error(origin: &str, e: impl std::fmt::Display) -> ScenarioError {
    ScenarioError::Parse {
        origin: origin.to_string(),
        message: e.to_string().trim_end().to_string(),
    }
}

/// Parses `text`; with `extends`, merges it over its bases (`chain`: the files read so far,
/// for the cycle check).
fn parse_with_bases(
    text: &str,
    origin: &str,
    dir: Option<&Path>,
    chain: Vec<PathBuf>,
) -> Result<Scenario, ScenarioError> {
    let table: toml::Table = toml::from_str(text).map_err(|e| parse_error(origin, e))?;
    let scenario: Scenario = if table.contains_key("extends") {
        let Some(dir) = dir else {
            return Err(ScenarioError::ExtendsWithoutFolder {
                origin: origin.to_string(),
            });
        };
        let merged = with_bases(table, origin, dir, chain)?;
        toml::Value::Table(merged)
            .try_into()
            .map_err(|e| parse_error(&format!("{origin} (merged over its bases)"), e))?
    } else {
        // straight from the text, so errors carry the line and column
        toml::from_str(text).map_err(|e| parse_error(origin, e))?
    };
    scenario.validate(origin)?;
    Ok(scenario)
}

/// `table` merged over the file its `extends` names (recursively), without `extends`
/// ([`service_runtime::extends`]), its errors as scenario errors.
fn with_bases(
    table: toml::Table,
    origin: &str,
    dir: &Path,
    chain: Vec<PathBuf>,
) -> Result<toml::Table, ScenarioError> {
    use service_runtime::extends::{merge_bases, ExtendsError};
    merge_bases(table, origin, dir, chain).map_err(|e| match e {
        ExtendsError::Io { path, source } => ScenarioError::Io { path, source },
        ExtendsError::Parse { origin, message } => ScenarioError::Parse { origin, message },
        ExtendsError::NotAPath { origin, value } => ScenarioError::Invalid {
            origin,
            problems: vec![format!(
                "extends: {value} must be a string (a path relative to this file)"
            )],
        },
        ExtendsError::Base {
            origin,
            base,
            source,
        } => ScenarioError::ExtendsBase {
            origin,
            base,
            source,
        },
        ExtendsError::Cycle { chain } => ScenarioError::ExtendsCycle { chain },
        ExtendsError::TooDeep { origin, limit } => ScenarioError::ExtendsTooDeep { origin, limit },
    })
}

/// Every `*.toml` scenario in `dir`, sorted by file name, as (name, description, path).
/// A file that does not load is an error naming that file.
pub fn list_scenarios(dir: &Path) -> Result<Vec<(String, String, PathBuf)>, ScenarioError> {
    let io_err = |source| ScenarioError::Io {
        path: dir.to_path_buf(),
        source,
    };
    let mut paths = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io_err)? {
        let path = entry.map_err(io_err)?.path();
        if path.is_file() && path.extension().is_some_and(|e| e == "toml") {
            paths.push(path);
        }
    }
    paths.sort();
    let mut out = Vec::with_capacity(paths.len());
    for path in paths {
        let scenario = load_scenario(&path)?;
        out.push((scenario.info.name, scenario.info.description, path));
    }
    Ok(out)
}

/// Turns a scenario name or path into a path: an existing file, or anything that looks like
/// a path (contains a path separator or ends in `.toml`), is taken as is; a bare name such as
/// `corridor` becomes `dir/corridor.toml`.
pub fn resolve_scenario(name_or_path: &str, dir: &Path) -> PathBuf {
    let as_path = Path::new(name_or_path);
    let looks_like_path = name_or_path.contains('/')
        || name_or_path.contains(std::path::MAIN_SEPARATOR)
        || name_or_path.ends_with(".toml");
    if as_path.is_file() || looks_like_path {
        as_path.to_path_buf()
    } else {
        dir.join(format!("{name_or_path}.toml"))
    }
}

/// Collects problems with field paths.
pub(crate) struct Problems(pub(crate) Vec<String>);

impl Problems {
    pub(crate) fn push(&mut self, field: &str, message: impl std::fmt::Display) {
        self.0.push(format!("{field}: {message}"));
    }

    /// `field: value must be in [lo, hi]` unless it is (NaN is not).
    pub(crate) fn in_range(&mut self, field: &str, value: f64, lo: f64, hi: f64) {
        if !(value >= lo && value <= hi) {
            self.push(field, format_args!("{value} must be in [{lo}, {hi}]"));
        }
    }

    /// `field: value must be >= lo` unless it is (and finite).
    pub(crate) fn at_least(&mut self, field: &str, value: f64, lo: f64) {
        if !(value.is_finite() && value >= lo) {
            self.push(field, format_args!("{value} must be >= {lo}"));
        }
    }

    fn finite(&mut self, field: &str, value: f64) -> bool {
        if value.is_finite() {
            true
        } else {
            self.push(field, format_args!("{value} must be a finite number"));
            false
        }
    }

    fn finite_all(&mut self, field: &str, values: &[f64]) -> bool {
        let mut ok = true;
        for v in values {
            ok &= self.finite(field, *v);
        }
        ok
    }

    fn positive(&mut self, field: &str, what: &str, value: f64) {
        if !(value.is_finite() && value > 0.0) {
            self.push(field, format_args!("{what} {value} must be > 0"));
        }
    }

    fn non_negative(&mut self, field: &str, what: &str, value: f64) {
        if !(value.is_finite() && value >= 0.0) {
            self.push(field, format_args!("{what} {value} must be >= 0"));
        }
    }
}

fn length_2d(from: [f64; 2], to: [f64; 2]) -> f64 {
    (to[0] - from[0]).hypot(to[1] - from[1])
}

/// Default texture seeds: distinct per list and index, stable across runs.
fn derived_seed(list: u64, index: usize) -> u64 {
    crate::texture::hash_u64(list.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ index as u64)
}

const SEED_WALLS: u64 = 1;
const SEED_BOXES: u64 = 2;
const SEED_BARS: u64 = 3;
const SEED_DOORS: u64 = 4;
const SEED_DROPS: u64 = 5;
const SEED_MOVERS: u64 = 6;
const SEED_WINDOWS: u64 = 7;

impl Scenario {
    /// Checks every value and returns all problems at once as [`ScenarioError::Invalid`].
    pub fn validate(&self, origin: &str) -> Result<(), ScenarioError> {
        let mut p = Problems(Vec::new());
        if self.info.name.trim().is_empty() {
            p.push("scenario.name", "must not be empty");
        }
        p.finite("start.x_m", self.start.x_m);
        p.finite("start.y_m", self.start.y_m);
        p.finite("start.yaw_rad", self.start.yaw_rad);
        if let Some(goal) = &self.goal {
            p.finite("goal.x_m", goal.x_m);
            p.finite("goal.y_m", goal.y_m);
            p.positive("goal.radius_m", "radius", goal.radius_m);
        }
        let w = &self.world;
        p.positive("world.wall_height_m", "height", w.wall_height_m);
        if let Some(h) = w.ceiling_height_m {
            p.positive("world.ceiling_height_m", "height", h);
        }
        for (i, wall) in w.walls.iter().enumerate() {
            let f = format!("world.walls[{i}]");
            if p.finite_all(&format!("{f}.from"), &wall.from)
                && p.finite_all(&format!("{f}.to"), &wall.to)
                && length_2d(wall.from, wall.to) <= 0.0
            {
                p.push(&f, "from and to are the same point (length 0)");
            }
            p.positive(&format!("{f}.thickness_m"), "thickness", wall.thickness_m);
            if let Some(h) = wall.height_m {
                p.positive(&format!("{f}.height_m"), "height", h);
            }
        }
        for (i, b) in w.boxes.iter().enumerate() {
            let f = format!("world.boxes[{i}]");
            p.finite_all(&format!("{f}.centre"), &b.centre);
            check_size(&mut p, &format!("{f}.size_m"), b.size_m);
            p.finite(&format!("{f}.yaw_rad"), b.yaw_rad);
            p.non_negative(&format!("{f}.z_bottom_m"), "height", b.z_bottom_m);
        }
        for (i, bar) in w.bars.iter().enumerate() {
            let f = format!("world.bars[{i}]");
            if p.finite_all(&format!("{f}.from"), &bar.from)
                && p.finite_all(&format!("{f}.to"), &bar.to)
                && length_2d(bar.from, bar.to) <= 0.0
            {
                p.push(&f, "from and to are the same point (length 0)");
            }
            p.non_negative(&format!("{f}.height_m"), "height", bar.height_m);
            p.positive(&format!("{f}.thickness_m"), "thickness", bar.thickness_m);
        }
        for (i, d) in w.doors.iter().enumerate() {
            let f = format!("world.doors[{i}]");
            p.finite_all(&format!("{f}.centre"), &d.centre);
            p.finite(&format!("{f}.yaw_rad"), d.yaw_rad);
            p.positive(&format!("{f}.opening_width_m"), "width", d.opening_width_m);
            p.positive(
                &format!("{f}.opening_height_m"),
                "height",
                d.opening_height_m,
            );
            p.positive(
                &format!("{f}.frame_thickness_m"),
                "thickness",
                d.frame_thickness_m,
            );
            p.positive(&format!("{f}.wall_width_m"), "width", d.wall_width_m);
            let wall_h = d.wall_height_m.unwrap_or(w.wall_height_m);
            if d.wall_height_m.is_some() {
                p.positive(&format!("{f}.wall_height_m"), "height", wall_h);
            }
            if d.opening_width_m >= d.wall_width_m {
                p.push(
                    &format!("{f}.opening_width_m"),
                    format_args!(
                        "opening {} must be narrower than wall_width_m {}",
                        d.opening_width_m, d.wall_width_m
                    ),
                );
            }
            if d.opening_height_m > wall_h {
                p.push(
                    &format!("{f}.opening_height_m"),
                    format_args!(
                        "opening {} must not be higher than the wall ({wall_h})",
                        d.opening_height_m
                    ),
                );
            }
        }
        for (i, d) in w.drops.iter().enumerate() {
            let f = format!("world.drops[{i}]");
            if p.finite_all(&format!("{f}.min"), &d.min)
                && p.finite_all(&format!("{f}.max"), &d.max)
            {
                for (axis, name) in ["x", "y"].iter().enumerate() {
                    if d.min[axis] >= d.max[axis] {
                        p.push(
                            &format!("{f}.max"),
                            format_args!(
                                "{name} {} must be greater than min {name} {}",
                                d.max[axis], d.min[axis]
                            ),
                        );
                    }
                }
            }
            p.positive(&format!("{f}.depth_m"), "depth", d.depth_m);
            for (j, other) in w.drops.iter().enumerate().take(i) {
                let overlap = d.min[0] < other.max[0]
                    && other.min[0] < d.max[0]
                    && d.min[1] < other.max[1]
                    && other.min[1] < d.max[1];
                if overlap {
                    p.push(
                        &f,
                        format_args!("overlaps world.drops[{j}]; drops must not overlap"),
                    );
                }
            }
        }
        for (i, m) in w.movers.iter().enumerate() {
            let f = format!("world.movers[{i}]");
            check_size(&mut p, &format!("{f}.size_m"), m.size_m);
            let ends_ok = p.finite_all(&format!("{f}.from"), &m.from)
                & p.finite_all(&format!("{f}.to"), &m.to);
            let moves = ends_ok && length_2d(m.from, m.to) > 0.0;
            if moves {
                p.positive(&format!("{f}.speed_mps"), "speed", m.speed_mps);
            } else {
                p.non_negative(&format!("{f}.speed_mps"), "speed", m.speed_mps);
            }
            p.non_negative(&format!("{f}.start_s"), "time", m.start_s);
        }
        self.validate_look(&mut p);
        self.validate_names_and_criteria(&mut p);
        if w.drops.len() > MAX_DROPS {
            p.push(
                "world.drops",
                format_args!("{} drops, at most {MAX_DROPS} are supported", w.drops.len()),
            );
        }
        let count = self.obstacle_count();
        if count > MAX_OBSTACLES {
            p.push(
                "world",
                format_args!(
                    "{count} boxes after expanding walls, boxes, bars, doors (up to 3 each) and \
                     movers; at most {MAX_OBSTACLES} are supported"
                ),
            );
        }
        if p.0.is_empty() {
            Ok(())
        } else {
            Err(ScenarioError::Invalid {
                origin: origin.to_string(),
                problems: p.0,
            })
        }
    }

    /// `[look]`, every item's `surface` and `[[world.windows]]`.
    fn validate_look(&self, p: &mut Problems) {
        self.look_spec.check(p);
        let w = &self.world;
        let lists: [(&str, Vec<Option<&SurfaceSpec>>); 7] = [
            (
                "world.walls",
                w.walls.iter().map(|x| x.surface.as_ref()).collect(),
            ),
            (
                "world.boxes",
                w.boxes.iter().map(|x| x.surface.as_ref()).collect(),
            ),
            (
                "world.bars",
                w.bars.iter().map(|x| x.surface.as_ref()).collect(),
            ),
            (
                "world.doors",
                w.doors.iter().map(|x| x.surface.as_ref()).collect(),
            ),
            (
                "world.drops",
                w.drops.iter().map(|x| x.surface.as_ref()).collect(),
            ),
            (
                "world.movers",
                w.movers.iter().map(|x| x.surface.as_ref()).collect(),
            ),
            (
                "world.windows",
                w.windows.iter().map(|x| x.surface.as_ref()).collect(),
            ),
        ];
        for (list, specs) in &lists {
            for (i, spec) in specs.iter().enumerate() {
                if let Some(spec) = spec {
                    spec.check(p, &format!("{list}[{i}].surface"));
                }
            }
        }
        for (i, win) in w.windows.iter().enumerate() {
            let f = format!("world.windows[{i}]");
            if p.finite_all(&format!("{f}.from"), &win.from)
                && p.finite_all(&format!("{f}.to"), &win.to)
                && length_2d(win.from, win.to) <= 0.0
            {
                p.push(&f, "from and to are the same point (length 0)");
            }
            p.at_least(&format!("{f}.bottom_m"), win.bottom_m, 0.0);
            if !(win.top_m.is_finite() && win.top_m > win.bottom_m) {
                p.push(
                    &format!("{f}.top_m"),
                    format_args!(
                        "{} must be greater than bottom_m {}",
                        win.top_m, win.bottom_m
                    ),
                );
            }
            p.at_least(&format!("{f}.brightness"), win.brightness, 0.0);
            p.at_least(&format!("{f}.sun_strength"), win.sun_strength, 0.0);
            match win.sun {
                Some(sun) => {
                    if !sun.iter().all(|x| x.is_finite()) {
                        p.push(&format!("{f}.sun"), format_args!("{sun:?} must be finite"));
                    } else if sun[2] <= 0.0 {
                        p.push(
                            &format!("{f}.sun"),
                            format_args!(
                                "{sun:?} must point up (dz > 0): the sun is above the horizon"
                            ),
                        );
                    }
                }
                None if win.sun_strength > 0.0 => p.push(
                    &format!("{f}.sun_strength"),
                    format_args!(
                        "{} needs a sun direction (sun = [dx, dy, dz])",
                        win.sun_strength
                    ),
                ),
                None => {}
            }
            if let Some(name) = &win.name {
                if name.trim().is_empty() {
                    p.push(&format!("{f}.name"), "must not be empty");
                } else if w.windows[..i].iter().any(|o| o.name.as_ref() == Some(name)) {
                    p.push(
                        &format!("{f}.name"),
                        format_args!("{name:?} names two windows; names must be unique"),
                    );
                }
            }
        }
        if w.windows.len() > MAX_WINDOWS {
            p.push(
                "world.windows",
                format_args!(
                    "{} windows, at most {MAX_WINDOWS} are supported",
                    w.windows.len()
                ),
            );
        }
    }

    /// The resolved look (`[look]` over its preset). Allocation-free.
    pub fn look(&self) -> Look {
        self.look_spec.resolve()
    }

    /// The look of item `index` of `list` under `look` (its kind's default, with the item's
    /// `surface` over it). An index past the list gives the kind's default.
    pub fn surface_look(&self, look: &Look, list: ItemList, index: usize) -> SurfaceLook {
        let w = &self.world;
        let d = &look.surfaces;
        let (base, spec) = match list {
            ItemList::Walls => (d.walls, w.walls.get(index).and_then(|x| x.surface.as_ref())),
            ItemList::Boxes => (d.boxes, w.boxes.get(index).and_then(|x| x.surface.as_ref())),
            ItemList::Bars => (d.bars, w.bars.get(index).and_then(|x| x.surface.as_ref())),
            ItemList::Doors => (d.doors, w.doors.get(index).and_then(|x| x.surface.as_ref())),
            ItemList::Drops => (d.drops, w.drops.get(index).and_then(|x| x.surface.as_ref())),
            ItemList::Movers => (
                d.movers,
                w.movers.get(index).and_then(|x| x.surface.as_ref()),
            ),
        };
        spec.map_or(base, |s| s.over(base))
    }

    /// The look of window `index`: [`SurfaceLook::WINDOW`] with its `surface` over it.
    pub fn window_surface_look(&self, index: usize) -> SurfaceLook {
        self.world
            .windows
            .get(index)
            .and_then(|w| w.surface.as_ref())
            .map_or(SurfaceLook::WINDOW, |s| s.over(SurfaceLook::WINDOW))
    }

    /// The texture seed of window `index` (explicit or derived).
    pub fn window_texture_seed(&self, index: usize) -> u64 {
        self.world
            .windows
            .get(index)
            .and_then(|w| w.texture_seed)
            .unwrap_or_else(|| derived_seed(SEED_WINDOWS, index))
    }

    /// The names and items of every named world item, in file order (walls, boxes, bars,
    /// doors, drops, movers).
    pub fn named_items(&self) -> Vec<(&str, ItemRef)> {
        let w = &self.world;
        let lists: [(ItemList, Vec<Option<&String>>); 6] = [
            (
                ItemList::Walls,
                w.walls.iter().map(|x| x.name.as_ref()).collect(),
            ),
            (
                ItemList::Boxes,
                w.boxes.iter().map(|x| x.name.as_ref()).collect(),
            ),
            (
                ItemList::Bars,
                w.bars.iter().map(|x| x.name.as_ref()).collect(),
            ),
            (
                ItemList::Doors,
                w.doors.iter().map(|x| x.name.as_ref()).collect(),
            ),
            (
                ItemList::Drops,
                w.drops.iter().map(|x| x.name.as_ref()).collect(),
            ),
            (
                ItemList::Movers,
                w.movers.iter().map(|x| x.name.as_ref()).collect(),
            ),
        ];
        let mut out = Vec::new();
        for (list, names) in lists {
            for (index, name) in names.into_iter().enumerate() {
                if let Some(name) = name {
                    out.push((name.as_str(), ItemRef { list, index }));
                }
            }
        }
        out
    }

    /// The world item with this name.
    pub fn find_item(&self, name: &str) -> Option<ItemRef> {
        self.named_items()
            .into_iter()
            .find(|(n, _)| *n == name)
            .map(|(_, item)| item)
    }

    /// The name of a world item, if it has one.
    pub fn item_name(&self, item: ItemRef) -> Option<&str> {
        let w = &self.world;
        let name = match item.list {
            ItemList::Walls => w.walls.get(item.index).and_then(|x| x.name.as_ref()),
            ItemList::Boxes => w.boxes.get(item.index).and_then(|x| x.name.as_ref()),
            ItemList::Bars => w.bars.get(item.index).and_then(|x| x.name.as_ref()),
            ItemList::Doors => w.doors.get(item.index).and_then(|x| x.name.as_ref()),
            ItemList::Drops => w.drops.get(item.index).and_then(|x| x.name.as_ref()),
            ItemList::Movers => w.movers.get(item.index).and_then(|x| x.name.as_ref()),
        };
        name.map(String::as_str)
    }

    /// A label for reports: `'left-box' (world.boxes[0])`, or `world.boxes[0]` when unnamed.
    pub fn item_label(&self, item: ItemRef) -> String {
        let field = format!("{}[{}]", item.list.field(), item.index);
        match self.item_name(item) {
            Some(name) => format!("'{name}' ({field})"),
            None => field,
        }
    }

    /// The success criteria in force: the `[criteria]` table, or, without one, "reach the
    /// goal" (no clearance margin, [`DEFAULT_TIME_LIMIT_S`]) when there is a `[goal]`, else
    /// none (the run ends only on Ctrl-C or its duration; only collisions are judged).
    pub fn criteria(&self) -> Option<Criteria> {
        match (&self.criteria_table, &self.goal) {
            (Some(c), _) => Some(c.clone()),
            (None, Some(_)) => Some(Criteria {
                outcome: Outcome::ReachGoal,
                through: None,
                obstacle: None,
                min_clearance_m: 0.0,
                time_limit_s: DEFAULT_TIME_LIMIT_S,
                settle_s: default_settle_s(),
                stop_within_m: default_stop_within_m(),
                stop_no_nearer_m: 0.0,
                passages: Vec::new(),
            }),
            (None, None) => None,
        }
    }

    /// The passage with this name, in `[criteria]`.
    pub fn passage(&self, name: &str) -> Option<&Passage> {
        self.criteria_table
            .as_ref()
            .and_then(|c| c.passages.iter().find(|p| p.name == name))
    }

    fn validate_names_and_criteria(&self, p: &mut Problems) {
        let w = &self.world;
        let lists: [(&str, Vec<Option<&String>>); 6] = [
            (
                "world.walls",
                w.walls.iter().map(|x| x.name.as_ref()).collect(),
            ),
            (
                "world.boxes",
                w.boxes.iter().map(|x| x.name.as_ref()).collect(),
            ),
            (
                "world.bars",
                w.bars.iter().map(|x| x.name.as_ref()).collect(),
            ),
            (
                "world.doors",
                w.doors.iter().map(|x| x.name.as_ref()).collect(),
            ),
            (
                "world.drops",
                w.drops.iter().map(|x| x.name.as_ref()).collect(),
            ),
            (
                "world.movers",
                w.movers.iter().map(|x| x.name.as_ref()).collect(),
            ),
        ];
        let mut seen: Vec<(&str, String)> = Vec::new();
        for (list, names) in &lists {
            for (i, name) in names.iter().enumerate() {
                let Some(name) = name else { continue };
                let field = format!("{list}[{i}].name");
                if name.trim().is_empty() {
                    p.push(&field, "must not be empty");
                    continue;
                }
                match seen.iter().find(|(n, _)| n == name) {
                    Some((_, first)) => p.push(
                        &field,
                        format_args!(
                            "{name:?} is already the name of {first}; names must be unique"
                        ),
                    ),
                    None => seen.push((name.as_str(), format!("{list}[{i}]"))),
                }
            }
        }
        let Some(c) = &self.criteria_table else {
            return;
        };
        for (i, passage) in c.passages.iter().enumerate() {
            let f = format!("criteria.passage[{i}]");
            if passage.name.trim().is_empty() {
                p.push(&format!("{f}.name"), "must not be empty");
            } else if c.passages[..i].iter().any(|o| o.name == passage.name) {
                p.push(
                    &format!("{f}.name"),
                    format_args!(
                        "{:?} names two passages; names must be unique",
                        passage.name
                    ),
                );
            }
            if p.finite_all(&format!("{f}.from"), &passage.from)
                && p.finite_all(&format!("{f}.to"), &passage.to)
                && passage.width_m() <= 0.0
            {
                p.push(&f, "from and to are the same point (length 0)");
            }
        }
        p.non_negative("criteria.min_clearance_m", "clearance", c.min_clearance_m);
        p.positive("criteria.time_limit_s", "time", c.time_limit_s);
        p.positive("criteria.settle_s", "time", c.settle_s);
        p.positive("criteria.stop_within_m", "distance", c.stop_within_m);
        p.non_negative("criteria.stop_no_nearer_m", "distance", c.stop_no_nearer_m);
        if c.stop_no_nearer_m >= c.stop_within_m {
            p.push(
                "criteria.stop_no_nearer_m",
                format_args!(
                    "{} must be below stop_within_m {}",
                    c.stop_no_nearer_m, c.stop_within_m
                ),
            );
        }
        match c.outcome {
            Outcome::ReachGoal => {
                if self.goal.is_none() {
                    p.push("criteria.outcome", "\"reach_goal\" needs a [goal]");
                }
                if let Some(obstacle) = &c.obstacle {
                    p.push(
                        "criteria.obstacle",
                        format_args!("{obstacle:?}: only \"stop_before\" takes an obstacle"),
                    );
                }
            }
            Outcome::StopBefore => {
                match &c.obstacle {
                    None => p.push(
                        "criteria.obstacle",
                        "\"stop_before\" needs the name of a world item to stop before",
                    ),
                    Some(name) if self.find_item(name).is_none() => {
                        let names: Vec<&str> =
                            self.named_items().into_iter().map(|(n, _)| n).collect();
                        p.push(
                            "criteria.obstacle",
                            format_args!(
                                "{name:?} names no world item (named items: {})",
                                if names.is_empty() {
                                    "none".to_string()
                                } else {
                                    names.join(", ")
                                }
                            ),
                        );
                    }
                    Some(_) => {}
                }
                if let Some(through) = &c.through {
                    p.push(
                        "criteria.through",
                        format_args!("{through:?}: only \"reach_goal\" takes a passage"),
                    );
                }
            }
        }
        if let Some(through) = &c.through {
            if c.outcome == Outcome::ReachGoal && !c.passages.iter().any(|x| &x.name == through) {
                let names: Vec<&str> = c.passages.iter().map(|x| x.name.as_str()).collect();
                p.push(
                    "criteria.through",
                    format_args!(
                        "{through:?} names no [[criteria.passage]] (passages: {})",
                        if names.is_empty() {
                            "none".to_string()
                        } else {
                            names.join(", ")
                        }
                    ),
                );
            }
        }
    }

    /// How many boxes [`Scenario::for_each_obstacle_at`] yields (the same at every time).
    pub fn obstacle_count(&self) -> usize {
        let w = &self.world;
        let door_boxes: usize = w
            .doors
            .iter()
            .map(|d| {
                let lintel = d.wall_height_m.unwrap_or(w.wall_height_m) > d.opening_height_m;
                2 + usize::from(lintel)
            })
            .sum();
        w.walls.len() + w.boxes.len() + w.bars.len() + door_boxes + w.movers.len()
    }

    /// Calls `f` with every solid box of the world at scenario time `t_s` (movers placed
    /// at that time). Allocation-free; the order is walls, boxes, bars, doors, movers.
    pub fn for_each_obstacle_at(&self, t_s: f64, mut f: impl FnMut(OrientedBox)) {
        let w = &self.world;
        for (i, wall) in w.walls.iter().enumerate() {
            let dx = wall.to[0] - wall.from[0];
            let dy = wall.to[1] - wall.from[1];
            let height = wall.height_m.unwrap_or(w.wall_height_m);
            f(OrientedBox {
                centre_xy_m: [wall.from[0] + 0.5 * dx, wall.from[1] + 0.5 * dy],
                yaw_rad: dy.atan2(dx),
                half_size_m: [0.5 * dx.hypot(dy), 0.5 * wall.thickness_m, 0.5 * height],
                z_bottom_m: 0.0,
                texture_seed: wall
                    .texture_seed
                    .unwrap_or_else(|| derived_seed(SEED_WALLS, i)),
                kind: ObstacleKind::Wall,
                index: i,
            });
        }
        for (i, b) in w.boxes.iter().enumerate() {
            f(OrientedBox {
                centre_xy_m: b.centre,
                yaw_rad: b.yaw_rad,
                half_size_m: [0.5 * b.size_m[0], 0.5 * b.size_m[1], 0.5 * b.size_m[2]],
                z_bottom_m: b.z_bottom_m,
                texture_seed: b
                    .texture_seed
                    .unwrap_or_else(|| derived_seed(SEED_BOXES, i)),
                kind: ObstacleKind::Box,
                index: i,
            });
        }
        for (i, bar) in w.bars.iter().enumerate() {
            let dx = bar.to[0] - bar.from[0];
            let dy = bar.to[1] - bar.from[1];
            let half_t = 0.5 * bar.thickness_m;
            f(OrientedBox {
                centre_xy_m: [bar.from[0] + 0.5 * dx, bar.from[1] + 0.5 * dy],
                yaw_rad: dy.atan2(dx),
                half_size_m: [0.5 * dx.hypot(dy), half_t, half_t],
                z_bottom_m: bar.height_m,
                texture_seed: bar
                    .texture_seed
                    .unwrap_or_else(|| derived_seed(SEED_BARS, i)),
                kind: ObstacleKind::Bar,
                index: i,
            });
        }
        for (i, d) in w.doors.iter().enumerate() {
            let seed = d
                .texture_seed
                .unwrap_or_else(|| derived_seed(SEED_DOORS, i));
            let wall_h = d.wall_height_m.unwrap_or(w.wall_height_m);
            let (s, c) = d.yaw_rad.sin_cos();
            // door-local frame: x along the passage, y along the wall
            let place = |local_y: f64, half: [f64; 3], z_bottom: f64, salt: u64| OrientedBox {
                centre_xy_m: [d.centre[0] - s * local_y, d.centre[1] + c * local_y],
                yaw_rad: d.yaw_rad,
                half_size_m: half,
                z_bottom_m: z_bottom,
                texture_seed: crate::texture::hash_u64(seed ^ salt),
                kind: ObstacleKind::DoorFrame,
                index: i,
            };
            let half_t = 0.5 * d.frame_thickness_m;
            let jamb_w = 0.5 * (d.wall_width_m - d.opening_width_m);
            let jamb_y = 0.5 * d.opening_width_m + 0.5 * jamb_w;
            let jamb_half = [half_t, 0.5 * jamb_w, 0.5 * wall_h];
            f(place(jamb_y, jamb_half, 0.0, 1));
            f(place(-jamb_y, jamb_half, 0.0, 2));
            if wall_h > d.opening_height_m {
                let lintel_half = [
                    half_t,
                    0.5 * d.opening_width_m,
                    0.5 * (wall_h - d.opening_height_m),
                ];
                f(place(0.0, lintel_half, d.opening_height_m, 3));
            }
        }
        for (i, m) in w.movers.iter().enumerate() {
            f(OrientedBox {
                centre_xy_m: mover_xy_at(m, t_s),
                yaw_rad: 0.0,
                half_size_m: [0.5 * m.size_m[0], 0.5 * m.size_m[1], 0.5 * m.size_m[2]],
                z_bottom_m: 0.0,
                texture_seed: m
                    .texture_seed
                    .unwrap_or_else(|| derived_seed(SEED_MOVERS, i)),
                kind: ObstacleKind::Mover,
                index: i,
            });
        }
    }

    /// Every solid box at scenario time `t_s`, for a collision checker. Allocates; the
    /// renderer uses [`Scenario::for_each_obstacle_at`].
    pub fn obstacles_at(&self, t_s: f64) -> Vec<OrientedBox> {
        let mut out = Vec::with_capacity(self.obstacle_count());
        self.for_each_obstacle_at(t_s, |b| out.push(b));
        out
    }

    /// Height of the floor at a world point: 0, or `-depth_m` inside a drop-off.
    pub fn floor_z_at(&self, x_m: f64, y_m: f64) -> f64 {
        self.world
            .drops
            .iter()
            .find(|d| x_m >= d.min[0] && x_m <= d.max[0] && y_m >= d.min[1] && y_m <= d.max[1])
            .map_or(0.0, |d| -d.depth_m)
    }

    /// The texture seed of drop `index` (explicit or derived).
    pub fn drop_texture_seed(&self, index: usize) -> u64 {
        self.world
            .drops
            .get(index)
            .and_then(|d| d.texture_seed)
            .unwrap_or_else(|| derived_seed(SEED_DROPS, index))
    }
}

fn check_size(p: &mut Problems, field: &str, size_m: [f64; 3]) {
    for (v, what) in size_m.iter().zip(["length", "width", "height"]) {
        p.positive(field, what, *v);
    }
}

/// Footprint centre of a mover at scenario time `t_s`.
pub fn mover_xy_at(m: &Mover, t_s: f64) -> [f64; 2] {
    let length = length_2d(m.from, m.to);
    let travelled = (t_s - m.start_s) * m.speed_mps;
    if !(length > 0.0 && travelled > 0.0 && travelled.is_finite()) {
        return m.from;
    }
    let s = if m.repeat {
        let phase = travelled % (2.0 * length);
        if phase > length {
            2.0 * length - phase
        } else {
            phase
        }
    } else {
        travelled.min(length)
    };
    let k = s / length;
    [
        m.from[0] + k * (m.to[0] - m.from[0]),
        m.from[1] + k * (m.to[1] - m.from[1]),
    ]
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    const MINIMAL: &str = r#"
[scenario]
name = "t"
"#;

    fn invalid_problems(err: ScenarioError) -> Vec<String> {
        match err {
            ScenarioError::Invalid { problems, .. } => problems,
            other => panic!("expected Invalid, got {other:?}"),
        }
    }

    #[test]
    fn minimal_scenario_has_defaults() {
        let s = parse_scenario(MINIMAL, "mem").unwrap();
        assert_eq!(s.info.name, "t");
        assert_eq!(s.start, StartPose::default());
        assert!(s.goal.is_none());
        assert_eq!(s.world.wall_height_m, 2.5);
        assert_eq!(s.obstacle_count(), 0);
        assert!(s.obstacles_at(0.0).is_empty());
    }

    #[test]
    fn a_head_table_is_accepted_and_left_to_user_input() {
        let text = format!(
            "{MINIMAL}\n[head]\nnoise_v = 0.01\n[[head.segment]]\nstart_s = 1.0\nduration_s = 2.0\nroll_deg = 20.0\n"
        );
        let s = parse_scenario(&text, "mem").unwrap();
        assert_eq!(s.info.name, "t");
        // other unknown tables are still errors
        let err =
            parse_scenario(&format!("{MINIMAL}\n[hed]\nnoise_v = 0.01\n"), "mem").unwrap_err();
        assert!(err.to_string().contains("hed"), "{err}");
    }

    #[test]
    fn missing_file_names_the_path() {
        let err = load_scenario(Path::new("/nonexistent/dir/nope.toml")).unwrap_err();
        assert!(matches!(err, ScenarioError::Io { .. }));
        assert!(
            err.to_string().contains("/nonexistent/dir/nope.toml"),
            "{err}"
        );
    }

    #[test]
    fn unknown_field_is_a_parse_error_with_line() {
        let text = "[scenario]\nname = \"t\"\n\n[world]\nfloor_seed = 3\n";
        let err = parse_scenario(text, "bad.toml").unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, ScenarioError::Parse { .. }));
        assert!(msg.starts_with("bad.toml: "), "{msg}");
        assert!(msg.contains("floor_seed"), "{msg}");
        assert!(msg.contains("line 5"), "{msg}");
    }

    #[test]
    fn unknown_field_in_a_list_entry_is_rejected() {
        let text =
            "[scenario]\nname = \"t\"\n[[world.boxes]]\ncentre=[1,0]\nsize_m=[1,1,1]\ncolour=3\n";
        let err = parse_scenario(text, "x").unwrap_err();
        assert!(err.to_string().contains("colour"), "{err}");
    }

    #[test]
    fn wrong_type_is_a_parse_error() {
        let text = "[scenario]\nname = \"t\"\n[start]\nx_m = \"far\"\n";
        let err = parse_scenario(text, "x").unwrap_err();
        assert!(matches!(err, ScenarioError::Parse { .. }), "{err}");
    }

    #[test]
    fn negative_size_is_listed_with_its_field() {
        let text = "[scenario]\nname = \"t\"\n[[world.boxes]]\ncentre=[1,0]\nsize_m=[1,1,1]\n\
                    [[world.boxes]]\ncentre=[1,0]\nsize_m=[1,1,1]\n\
                    [[world.boxes]]\ncentre=[1,0]\nsize_m=[1,1,-1]\n";
        let problems = invalid_problems(parse_scenario(text, "x").unwrap_err());
        assert_eq!(
            problems,
            vec!["world.boxes[2].size_m: height -1 must be > 0".to_string()]
        );
    }

    #[test]
    fn several_problems_are_listed_at_once() {
        let text = r#"
[scenario]
name = ""
[goal]
x_m = 1
y_m = 0
radius_m = 0
[[world.walls]]
from = [0, 0]
to = [0, 0]
[[world.doors]]
centre = [3, 0]
opening_width_m = 2.5
wall_width_m = 2.0
[[world.drops]]
min = [1, 1]
max = [0, 2]
depth_m = -0.1
[[world.movers]]
size_m = [0.5, 0.4, 1.7]
from = [5, 1]
to = [5, -1]
speed_mps = 0
"#;
        let err = parse_scenario(text, "many.toml").unwrap_err();
        let msg = err.to_string();
        let problems = invalid_problems(err);
        let expected = [
            "scenario.name: must not be empty",
            "goal.radius_m: radius 0 must be > 0",
            "world.walls[0]: from and to are the same point (length 0)",
            "world.doors[0].opening_width_m: opening 2.5 must be narrower than wall_width_m 2",
            "world.drops[0].max: x 0 must be greater than min x 1",
            "world.drops[0].depth_m: depth -0.1 must be > 0",
            "world.movers[0].speed_mps: speed 0 must be > 0",
        ];
        for e in expected {
            assert!(
                problems.iter().any(|p| p == e),
                "missing {e:?} in {problems:#?}"
            );
        }
        assert_eq!(problems.len(), expected.len(), "{problems:#?}");
        // Display: a header, then one line per problem
        assert!(msg.starts_with("many.toml: 7 problem(s)"), "{msg}");
        assert_eq!(msg.lines().count(), 1 + expected.len(), "{msg}");
    }

    #[test]
    fn non_finite_values_are_problems() {
        let text = "[scenario]\nname = \"t\"\n[start]\nx_m = nan\n[[world.boxes]]\ncentre=[inf,0]\nsize_m=[1,1,1]\n";
        let problems = invalid_problems(parse_scenario(text, "x").unwrap_err());
        assert!(
            problems.iter().any(|p| p.starts_with("start.x_m")),
            "{problems:?}"
        );
        assert!(
            problems
                .iter()
                .any(|p| p.starts_with("world.boxes[0].centre")),
            "{problems:?}"
        );
    }

    #[test]
    fn overlapping_drops_are_rejected() {
        let text = "[scenario]\nname = \"t\"\n[[world.drops]]\nmin=[0,0]\nmax=[2,2]\ndepth_m=0.1\n\
                    [[world.drops]]\nmin=[1,1]\nmax=[3,3]\ndepth_m=0.1\n";
        let problems = invalid_problems(parse_scenario(text, "x").unwrap_err());
        assert_eq!(
            problems,
            vec!["world.drops[1]: overlaps world.drops[0]; drops must not overlap".to_string()]
        );
    }

    #[test]
    fn mover_moves_and_ping_pongs() {
        let m = Mover {
            size_m: [0.5, 0.4, 1.7],
            from: [5.0, 1.0],
            to: [5.0, -1.0],
            speed_mps: 0.5,
            start_s: 2.0,
            repeat: true,
            texture_seed: None,
            surface: None,
            name: None,
        };
        assert_eq!(mover_xy_at(&m, 0.0), [5.0, 1.0]);
        assert_eq!(mover_xy_at(&m, 2.0), [5.0, 1.0]);
        let p = mover_xy_at(&m, 4.0);
        assert!((p[1] - 0.0).abs() < 1e-12, "{p:?}");
        let p = mover_xy_at(&m, 6.0);
        assert!((p[1] + 1.0).abs() < 1e-12, "{p:?}");
        let p = mover_xy_at(&m, 7.0);
        assert!((p[1] + 0.5).abs() < 1e-12, "{p:?}");
        let once = Mover {
            repeat: false,
            ..m.clone()
        };
        let p = mover_xy_at(&once, 100.0);
        assert!((p[1] + 1.0).abs() < 1e-12, "{p:?}");
    }

    #[test]
    fn obstacles_at_places_movers_and_expands_doors() {
        let text = r#"
[scenario]
name = "t"
[[world.doors]]
centre = [3, 0]
opening_width_m = 0.85
wall_width_m = 2.0
[[world.movers]]
size_m = [0.5, 0.4, 1.7]
from = [5, 1]
to = [5, -1]
speed_mps = 1.0
"#;
        let s = parse_scenario(text, "x").unwrap();
        let at0 = s.obstacles_at(0.0);
        let at1 = s.obstacles_at(1.0);
        assert_eq!(at0.len(), 4); // 2 jambs, lintel, mover
        assert_eq!(s.obstacle_count(), 4);
        assert_eq!(at0[3].kind, ObstacleKind::Mover);
        assert_eq!(at0[3].centre_xy_m, [5.0, 1.0]);
        assert!((at1[3].centre_xy_m[1] - 0.0).abs() < 1e-12);
        // the opening is clear, the jambs are solid, the lintel starts at 2.0 m
        let solid = |p: [f64; 3]| at0.iter().any(|b| b.contains(p));
        assert!(!solid([3.0, 0.0, 1.0]));
        assert!(!solid([3.0, 0.42, 1.0]));
        assert!(solid([3.0, 0.43, 1.0]));
        assert!(solid([3.0, -0.99, 1.0]));
        assert!(solid([3.0, 0.0, 2.1]));
        assert!(!solid([3.2, 0.6, 1.0]));
    }

    #[test]
    fn wall_box_geometry_and_aabb() {
        let text = "[scenario]\nname = \"t\"\n[[world.walls]]\nfrom=[0,1]\nto=[4,1]\n";
        let s = parse_scenario(text, "x").unwrap();
        let b = s.obstacles_at(0.0)[0];
        let a = b.aabb();
        for (got, want) in a.min_m.iter().zip([0.0, 0.95, 0.0]) {
            assert!((got - want).abs() < 1e-12, "{a:?}");
        }
        for (got, want) in a.max_m.iter().zip([4.0, 1.05, 2.5]) {
            assert!((got - want).abs() < 1e-12, "{a:?}");
        }
    }

    #[test]
    fn floor_height_inside_a_drop() {
        let text =
            "[scenario]\nname = \"t\"\n[[world.drops]]\nmin=[3,-1]\nmax=[8,1]\ndepth_m=0.1\n";
        let s = parse_scenario(text, "x").unwrap();
        assert_eq!(s.floor_z_at(4.0, 0.0), -0.1);
        assert_eq!(s.floor_z_at(2.0, 0.0), 0.0);
    }

    #[test]
    fn resolve_names_and_paths() {
        let dir = Path::new("/cfg/scenarios");
        assert_eq!(
            resolve_scenario("corridor", dir),
            PathBuf::from("/cfg/scenarios/corridor.toml")
        );
        assert_eq!(resolve_scenario("x/y.toml", dir), PathBuf::from("x/y.toml"));
        assert_eq!(
            resolve_scenario("mine.toml", dir),
            PathBuf::from("mine.toml")
        );
    }

    #[test]
    fn shipped_scenarios_load_and_list() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios");
        let list = list_scenarios(&dir).unwrap();
        let names: Vec<&str> = list.iter().map(|(n, _, _)| n.as_str()).collect();
        for want in [
            "corridor",
            "exp4-1",
            "exp4-2",
            "exp4-3",
            "exp4-4",
            "exp5-1",
            "exp5-2",
            "exp5-3",
            "doorway",
            "too-narrow",
            "low-bar",
            "step-down",
            "head-only",
        ] {
            assert!(names.contains(&want), "{want} not in {names:?}");
        }
        for (name, description, path) in &list {
            assert!(!description.is_empty(), "{name} has no description");
            assert_eq!(
                path.file_stem().and_then(|s| s.to_str()),
                Some(name.as_str())
            );
        }
        assert_eq!(
            resolve_scenario("corridor", &dir),
            dir.join("corridor.toml")
        );
        let corridor = load_scenario(&dir.join("corridor.toml")).unwrap();
        let c = corridor.criteria().unwrap();
        assert_eq!(c.outcome, Outcome::ReachGoal);
        assert_eq!(c.through.as_deref(), Some("gap"));
        assert!(corridor.find_item("person").is_some());
    }

    const NAMED: &str = r#"
[scenario]
name = "t"
[goal]
x_m = 6
y_m = 0
[[world.boxes]]
name = "left"
centre = [2.75, 0.75]
size_m = [0.5, 0.5, 0.9]
[[world.boxes]]
centre = [2.75, -0.75]
size_m = [0.5, 0.5, 0.9]
[[world.drops]]
name = "step"
min = [4, -1]
max = [5, 1]
depth_m = 0.1
"#;

    #[test]
    fn criteria_parse_with_defaults_and_names_resolve() {
        let text = format!(
            "{NAMED}\n[criteria]\noutcome = \"reach_goal\"\nthrough = \"gap\"\n\
             [[criteria.passage]]\nname = \"gap\"\nfrom = [2.75, 0.5]\nto = [2.75, -0.5]\n"
        );
        let s = parse_scenario(&text, "x").unwrap();
        let c = s.criteria().unwrap();
        assert_eq!(c.outcome, Outcome::ReachGoal);
        assert_eq!(c.through.as_deref(), Some("gap"));
        assert_eq!(c.min_clearance_m, 0.0);
        assert_eq!(c.time_limit_s, DEFAULT_TIME_LIMIT_S);
        assert_eq!(c.settle_s, 2.0);
        assert!((s.passage("gap").unwrap().width_m() - 1.0).abs() < 1e-12);
        let left = s.find_item("left").unwrap();
        assert_eq!(
            left,
            ItemRef {
                list: ItemList::Boxes,
                index: 0
            }
        );
        assert_eq!(s.item_label(left), "'left' (world.boxes[0])");
        let unnamed = ItemRef {
            list: ItemList::Boxes,
            index: 1,
        };
        assert_eq!(s.item_label(unnamed), "world.boxes[1]");
        assert_eq!(
            s.find_item("step"),
            Some(ItemRef {
                list: ItemList::Drops,
                index: 0
            })
        );
        // every box knows the item it came from
        let boxes = s.obstacles_at(0.0);
        assert_eq!((boxes[1].kind.list(), boxes[1].index), (ItemList::Boxes, 1));
    }

    #[test]
    fn default_criteria_follow_the_goal() {
        let s = parse_scenario(NAMED, "x").unwrap();
        let c = s.criteria().unwrap();
        assert_eq!(c.outcome, Outcome::ReachGoal);
        assert_eq!(c.time_limit_s, DEFAULT_TIME_LIMIT_S);
        assert!(parse_scenario(MINIMAL, "x").unwrap().criteria().is_none());
    }

    #[test]
    fn stop_before_a_named_item_is_valid() {
        let text = format!(
            "{NAMED}\n[criteria]\noutcome = \"stop_before\"\nobstacle = \"step\"\n\
             min_clearance_m = 0.05\ntime_limit_s = 30\nsettle_s = 1.5\n"
        );
        let c = parse_scenario(&text, "x").unwrap().criteria().unwrap();
        assert_eq!(c.outcome, Outcome::StopBefore);
        assert_eq!(c.obstacle.as_deref(), Some("step"));
        assert_eq!(
            (c.min_clearance_m, c.time_limit_s, c.settle_s),
            (0.05, 30.0, 1.5)
        );
    }

    fn criteria_problems(criteria: &str) -> Vec<String> {
        invalid_problems(parse_scenario(&format!("{NAMED}\n{criteria}"), "x").unwrap_err())
    }

    #[test]
    fn duplicate_and_empty_names_are_problems() {
        let text = format!(
            "{NAMED}\n[[world.walls]]\nname = \"left\"\nfrom = [0, 1]\nto = [4, 1]\n\
             [[world.movers]]\nname = \" \"\nsize_m = [0.4, 0.5, 1.7]\nfrom = [5, 0]\nto = [5, 0]\nspeed_mps = 0\n"
        );
        let problems = invalid_problems(parse_scenario(&text, "x").unwrap_err());
        assert_eq!(
            problems,
            vec![
                "world.boxes[0].name: \"left\" is already the name of world.walls[0]; names must be unique".to_string(),
                "world.movers[0].name: must not be empty".to_string(),
            ]
        );
    }

    #[test]
    fn reach_goal_needs_a_goal() {
        let text = "[scenario]\nname = \"t\"\n[criteria]\noutcome = \"reach_goal\"\n";
        let problems = invalid_problems(parse_scenario(text, "x").unwrap_err());
        assert_eq!(
            problems,
            vec!["criteria.outcome: \"reach_goal\" needs a [goal]".to_string()]
        );
    }

    #[test]
    fn through_must_name_a_passage() {
        let problems = criteria_problems(
            "[criteria]\noutcome = \"reach_goal\"\nthrough = \"door\"\n\
             [[criteria.passage]]\nname = \"gap\"\nfrom = [2.75, 0.5]\nto = [2.75, -0.5]\n",
        );
        assert_eq!(
            problems,
            vec![
                "criteria.through: \"door\" names no [[criteria.passage]] (passages: gap)"
                    .to_string()
            ]
        );
    }

    #[test]
    fn obstacle_must_name_an_item() {
        let problems =
            criteria_problems("[criteria]\noutcome = \"stop_before\"\nobstacle = \"bar\"\n");
        assert_eq!(
            problems,
            vec![
                "criteria.obstacle: \"bar\" names no world item (named items: left, step)"
                    .to_string()
            ]
        );
        let problems = criteria_problems("[criteria]\noutcome = \"stop_before\"\n");
        assert_eq!(
            problems,
            vec![
                "criteria.obstacle: \"stop_before\" needs the name of a world item to stop before"
                    .to_string()
            ]
        );
    }

    #[test]
    fn options_of_the_other_outcome_are_problems() {
        let problems =
            criteria_problems("[criteria]\noutcome = \"reach_goal\"\nobstacle = \"left\"\n");
        assert_eq!(
            problems,
            vec!["criteria.obstacle: \"left\": only \"stop_before\" takes an obstacle".to_string()]
        );
        let problems = criteria_problems(
            "[criteria]\noutcome = \"stop_before\"\nobstacle = \"left\"\nthrough = \"gap\"\n",
        );
        assert_eq!(
            problems,
            vec!["criteria.through: \"gap\": only \"reach_goal\" takes a passage".to_string()]
        );
    }

    #[test]
    fn bad_numbers_and_passages_are_listed() {
        let problems = criteria_problems(
            "[criteria]\noutcome = \"reach_goal\"\nmin_clearance_m = -0.1\ntime_limit_s = 0\n\
             settle_s = nan\n\
             [[criteria.passage]]\nname = \"gap\"\nfrom = [1, 1]\nto = [1, 1]\n\
             [[criteria.passage]]\nname = \"gap\"\nfrom = [1, 1]\nto = [inf, 1]\n",
        );
        let expected = [
            "criteria.passage[0]: from and to are the same point (length 0)",
            "criteria.passage[1].name: \"gap\" names two passages; names must be unique",
            "criteria.passage[1].to: inf must be a finite number",
            "criteria.min_clearance_m: clearance -0.1 must be >= 0",
            "criteria.time_limit_s: time 0 must be > 0",
            "criteria.settle_s: time NaN must be > 0",
        ];
        assert_eq!(problems, expected.map(String::from).to_vec());
    }

    #[test]
    fn unknown_outcome_and_fields_in_criteria_are_parse_errors() {
        let err = parse_scenario(&format!("{NAMED}\n[criteria]\noutcome = \"arrive\"\n"), "x")
            .unwrap_err();
        assert!(matches!(err, ScenarioError::Parse { .. }), "{err}");
        assert!(err.to_string().contains("arrive"), "{err}");
        let err = parse_scenario(
            &format!("{NAMED}\n[criteria]\noutcome = \"reach_goal\"\ntime_limit = 3\n"),
            "x",
        )
        .unwrap_err();
        assert!(err.to_string().contains("time_limit"), "{err}");
    }

    #[test]
    fn list_of_a_missing_folder_names_it() {
        let err = list_scenarios(Path::new("/nonexistent/scenarios")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/scenarios"), "{err}");
    }

    const LOOK_EXAMPLE: &str = include_str!("../look-example.toml");

    #[test]
    fn the_commented_example_of_every_look_field_parses() {
        let s = parse_scenario(LOOK_EXAMPLE, "look-example.toml").unwrap();
        let look = s.look();
        assert_eq!(look.preset, crate::look::Preset::Realistic);
        assert_eq!(look.seed, 7);
        let d = &look.surfaces;
        assert_eq!(d.floor.material, crate::look::Material::Glossy);
        assert_eq!((d.floor.contrast, d.floor.scale), (0.45, 1.5));
        assert_eq!(d.walls.tint, Some([0.92, 0.9, 0.85]));
        assert_eq!(d.boxes.material, crate::look::Material::Satin);
        assert_eq!(d.doors.contrast, 0.0);
        assert_eq!(look.camera.right_gain_ratio, 1.02);
        assert_eq!(look.camera.exposure_s, 0.008);
        // the light direction is normalised
        let n: f64 = look.light.direction.iter().map(|x| x * x).sum();
        assert!((n - 1.0).abs() < 1e-12);
        // the item overrides go over the kind's default, field by field
        let wall = s.surface_look(&look, ItemList::Walls, 0);
        assert_eq!((wall.contrast, wall.tint), (0.0, Some([0.95, 0.95, 0.9])));
        let cupboard = s.surface_look(&look, ItemList::Boxes, 0);
        assert_eq!(cupboard.material, crate::look::Material::Glossy);
        assert_eq!((cupboard.contrast, cupboard.scale), (0.1, 2.0));
        let w = &s.world.windows[0];
        assert_eq!((w.bottom_m, w.top_m, w.brightness), (0.9, 2.1, 2.5));
        let sun = w.sun_direction().unwrap();
        assert!((sun.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-12);
        assert_eq!(s.window_surface_look(0).contrast, 0.05);
        assert_eq!(s.window_texture_seed(0), 11);
        // windows are not obstacles: the wall and the box only
        assert_eq!(s.obstacle_count(), 2);
        assert_eq!(s.obstacles_at(0.0).len(), 2);
    }

    fn look_problems(extra: &str) -> Vec<String> {
        invalid_problems(parse_scenario(&format!("{MINIMAL}\n{extra}"), "x").unwrap_err())
    }

    #[test]
    fn surface_values_are_checked_with_their_field_and_value() {
        let problems = look_problems(
            "[look.surfaces]\nwalls = { contrast = 1.5, scale = 0 }\n\
             floor = { material = \"velvet\", tint = [0.5, 1.2, -0.1] }\n\
             [[world.boxes]]\ncentre = [1, 0]\nsize_m = [1, 1, 1]\n\
             [[world.boxes]]\ncentre = [2, 0]\nsize_m = [1, 1, 1]\n\
             [[world.boxes]]\ncentre = [3, 0]\nsize_m = [1, 1, 1]\nsurface = { material = \"velvet\", contrast = -0.5 }\n\
             [[world.movers]]\nsize_m = [0.5, 0.4, 1.7]\nfrom = [5, 1]\nto = [5, -1]\nspeed_mps = 1\nsurface = { scale = nan }\n",
        );
        let expected = [
            "look.surfaces.floor.material: \"velvet\" is not one of matte, satin, glossy",
            "look.surfaces.floor.tint[1]: 1.2 must be in [0, 1]",
            "look.surfaces.floor.tint[2]: -0.1 must be in [0, 1]",
            "look.surfaces.walls.contrast: 1.5 must be in [0, 1]",
            "look.surfaces.walls.scale: 0 must be > 0",
            "world.boxes[2].surface.contrast: -0.5 must be in [0, 1]",
            "world.boxes[2].surface.material: \"velvet\" is not one of matte, satin, glossy",
            "world.movers[0].surface.scale: NaN must be > 0",
        ];
        assert_eq!(problems, expected.map(String::from).to_vec());
        // the surface of every item kind is read (and an unknown field in it is an error)
        for list in ["walls", "bars", "doors", "drops"] {
            let item = match list {
                "walls" | "bars" => "from = [0, 1]\nto = [3, 1]\nheight_m = 1\n",
                "doors" => "centre = [3, 0]\nopening_width_m = 0.9\nwall_width_m = 2\n",
                _ => "min = [1, 1]\nmax = [2, 2]\ndepth_m = 0.1\n",
            };
            let item = if list == "walls" {
                item.replace("height_m = 1\n", "")
            } else {
                item.to_string()
            };
            let p = look_problems(&format!(
                "[[world.{list}]]\n{item}surface = {{ contrast = 2 }}\n"
            ));
            assert_eq!(
                p,
                vec![format!(
                    "world.{list}[0].surface.contrast: 2 must be in [0, 1]"
                )]
            );
            let err = parse_scenario(
                &format!("{MINIMAL}\n[[world.{list}]]\n{item}surface = {{ shine = 2 }}\n"),
                "x",
            )
            .unwrap_err();
            assert!(err.to_string().contains("shine"), "{err}");
        }
    }

    #[test]
    fn light_values_are_checked_with_their_field_and_value() {
        let problems = look_problems(
            "[look.light]\nambient = 1.5\ndirectional = -0.1\ndirection = [0, 0, 0]\n",
        );
        assert_eq!(
            problems,
            vec![
                "look.light.ambient: 1.5 must be in [0, 1]".to_string(),
                "look.light.directional: -0.1 must be in [0, 2]".to_string(),
                "look.light.direction: [0.0, 0.0, 0.0] must not be zero".to_string(),
            ]
        );
        let problems = look_problems("[look.light]\ndirectional = 2.5\ndirection = [1, nan, 0]\n");
        assert_eq!(
            problems,
            vec![
                "look.light.directional: 2.5 must be in [0, 2]".to_string(),
                "look.light.direction: [1.0, NaN, 0.0] must be finite".to_string(),
            ]
        );
    }

    #[test]
    fn camera_values_are_checked_with_their_field_and_value() {
        let problems = look_problems(
            "[look.camera]\nexposure_gain = 0.01\nread_noise_dn = -1\nshot_noise = -0.5\n\
             gain_variation = 0.95\ngain_period_s = 0\nright_gain_ratio = 3\nvignetting = 1.1\n\
             exposure_s = 0.2\n",
        );
        let expected = [
            "look.camera.exposure_gain: 0.01 must be in [0.05, 10]",
            "look.camera.gain_variation: 0.95 must be in [0, 0.9]",
            "look.camera.right_gain_ratio: 3 must be in [0.5, 2]",
            "look.camera.vignetting: 1.1 must be in [0, 1]",
            "look.camera.exposure_s: 0.2 must be in [0, 0.1]",
            "look.camera.read_noise_dn: -1 must be >= 0",
            "look.camera.shot_noise: -0.5 must be >= 0",
            "look.camera.gain_period_s: 0 must be > 0",
        ];
        assert_eq!(problems, expected.map(String::from).to_vec());
        let err =
            parse_scenario(&format!("{MINIMAL}\n[look.camera]\niso = 800\n"), "x").unwrap_err();
        assert!(
            matches!(err, ScenarioError::Parse { .. }) && err.to_string().contains("iso"),
            "{err}"
        );
    }

    #[test]
    fn an_unknown_preset_is_named_and_every_look_problem_comes_at_once() {
        let problems = look_problems(
            "[look]\npreset = \"sunny\"\n[look.light]\nambient = 2\n[look.camera]\nvignetting = -1\n",
        );
        assert_eq!(
            problems,
            vec![
                "look.preset: \"sunny\" is not one of textured, realistic, plain, dim".to_string(),
                "look.light.ambient: 2 must be in [0, 1]".to_string(),
                "look.camera.vignetting: -1 must be in [0, 1]".to_string(),
            ]
        );
        let err = parse_scenario(&format!("{MINIMAL}\n[look]\nnoise = 1\n"), "x").unwrap_err();
        assert!(err.to_string().contains("noise"), "{err}");
    }

    #[test]
    fn window_values_are_checked_with_their_field_and_value() {
        let problems = look_problems(
            "[[world.windows]]\nname = \"w\"\nfrom = [1, 1]\nto = [1, 1]\nbottom_m = -0.5\ntop_m = -1\n\
             brightness = -2\nsun_strength = -1\nsurface = { contrast = 3 }\n\
             [[world.windows]]\nname = \"w\"\nfrom = [1, 1]\nto = [2, 1]\nbottom_m = 1\ntop_m = 2\n\
             sun = [1, 0, -0.5]\nsun_strength = 1\n\
             [[world.windows]]\nfrom = [1, 1]\nto = [inf, 1]\nbottom_m = 1\ntop_m = 2\nsun_strength = 0.5\n",
        );
        let expected = [
            "world.windows[0].surface.contrast: 3 must be in [0, 1]",
            "world.windows[0]: from and to are the same point (length 0)",
            "world.windows[0].bottom_m: -0.5 must be >= 0",
            "world.windows[0].top_m: -1 must be greater than bottom_m -0.5",
            "world.windows[0].brightness: -2 must be >= 0",
            "world.windows[0].sun_strength: -1 must be >= 0",
            "world.windows[1].sun: [1.0, 0.0, -0.5] must point up (dz > 0): the sun is above the horizon",
            "world.windows[1].name: \"w\" names two windows; names must be unique",
            "world.windows[2].to: inf must be a finite number",
            "world.windows[2].sun_strength: 0.5 needs a sun direction (sun = [dx, dy, dz])",
        ];
        assert_eq!(problems, expected.map(String::from).to_vec());
    }

    /// Writes `files` (name, text) into a fresh folder.
    fn scenario_dir(files: &[(&str, &str)]) -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        for (name, text) in files {
            std::fs::write(dir.path().join(name), text).unwrap();
        }
        dir
    }

    const BASE: &str = r#"
[scenario]
name = "base"
description = "the base"
[start]
x_m = 1.5
yaw_rad = 0.2
[goal]
x_m = 6
y_m = 0
[look]
preset = "realistic"
[look.camera]
read_noise_dn = 2.0
vignetting = 0.1
[world]
floor_texture_seed = 9
wall_height_m = 2.2
[[world.boxes]]
name = "a"
centre = [3, 1]
size_m = [0.5, 0.5, 0.5]
[[world.boxes]]
name = "b"
centre = [3, -1]
size_m = [0.5, 0.5, 0.5]
"#;

    #[test]
    fn extends_merges_tables_and_replaces_values_and_arrays() {
        let middle = "extends = \"base.toml\"\n[scenario]\nname = \"middle\"\n\
                      [look.camera]\nvignetting = 0.3\n[world]\nwall_height_m = 3.0\n";
        let top = "extends = \"sub/middle.toml\"\n[scenario]\nname = \"top\"\n\
                   [look]\npreset = \"dim\"\n[start]\ny_m = -0.5\n\
                   [[world.boxes]]\ncentre = [4, 0]\nsize_m = [1, 1, 1]\n";
        let dir = scenario_dir(&[("base.toml", BASE), ("top.toml", top)]);
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        // the middle file's base is relative to the middle file: ../base.toml from sub/
        std::fs::write(
            dir.path().join("sub/middle.toml"),
            middle.replace("base.toml", "../base.toml"),
        )
        .unwrap();
        let s = load_scenario(&dir.path().join("top.toml")).unwrap();
        assert_eq!(s.info.name, "top");
        // a table merged key by key: the base's description stays
        assert_eq!(s.info.description, "the base");
        assert_eq!(
            (s.start.x_m, s.start.y_m, s.start.yaw_rad),
            (1.5, -0.5, 0.2)
        );
        assert_eq!(s.goal.map(|g| g.x_m), Some(6.0));
        let look = s.look();
        assert_eq!(look.preset, crate::look::Preset::Dim);
        // nested tables merge: the base's read noise, the middle's vignetting
        assert_eq!(look.camera.read_noise_dn, 2.0);
        assert_eq!(look.camera.vignetting, 0.3);
        assert_eq!(s.world.floor_texture_seed, 9);
        assert_eq!(s.world.wall_height_m, 3.0);
        // an array of tables replaces the base's
        assert_eq!(s.world.boxes.len(), 1);
        assert_eq!(s.world.boxes[0].centre, [4.0, 0.0]);
        // the same through parse_scenario_in with the folder
        let text = std::fs::read_to_string(dir.path().join("top.toml")).unwrap();
        assert_eq!(parse_scenario_in(&text, "top", dir.path()).unwrap(), s);
        // the merged table, for readers of tables capture does not look into
        let table = load_scenario_table(&dir.path().join("top.toml")).unwrap();
        assert!(!table.contains_key("extends"));
        assert_eq!(table["scenario"]["description"].as_str(), Some("the base"));
        assert_eq!(table["world"]["wall_height_m"].as_float(), Some(3.0));
        // a merged scenario is validated as one (the box named by the criteria is gone)
        let bad =
            "extends = \"base.toml\"\n[criteria]\noutcome = \"stop_before\"\nobstacle = \"c\"\n";
        let dir2 = scenario_dir(&[("base.toml", BASE), ("bad.toml", bad)]);
        let problems = invalid_problems(load_scenario(&dir2.path().join("bad.toml")).unwrap_err());
        assert_eq!(
            problems,
            vec!["criteria.obstacle: \"c\" names no world item (named items: a, b)".to_string()]
        );
        // and an unknown field of a base is a parse error naming the merged file
        let dir3 = scenario_dir(&[
            (
                "base.toml",
                "[scenario]\nname = \"b\"\n[world]\nfloor_seed = 1\n",
            ),
            ("x.toml", "extends = \"base.toml\"\n"),
        ]);
        let err = load_scenario(&dir3.path().join("x.toml")).unwrap_err();
        assert!(matches!(err, ScenarioError::Parse { .. }), "{err}");
        assert!(
            err.to_string().contains("floor_seed") && err.to_string().contains("x.toml"),
            "{err}"
        );
    }

    #[test]
    fn extends_reports_a_cycle_with_its_paths() {
        let dir = scenario_dir(&[
            ("a.toml", "extends = \"b.toml\"\n[scenario]\nname = \"a\"\n"),
            ("b.toml", "extends = \"c.toml\"\n"),
            ("c.toml", "extends = \"a.toml\"\n"),
            (
                "self.toml",
                "extends = \"self.toml\"\n[scenario]\nname = \"s\"\n",
            ),
        ]);
        let err = load_scenario(&dir.path().join("a.toml")).unwrap_err();
        let ScenarioError::ExtendsCycle { chain } = &err else {
            panic!("expected a cycle, got {err}");
        };
        let names: Vec<&str> = chain
            .iter()
            .map(|p| p.file_name().and_then(|n| n.to_str()).unwrap())
            .collect();
        assert_eq!(names, ["a.toml", "b.toml", "c.toml", "a.toml"]);
        let msg = err.to_string();
        assert!(
            msg.contains("a.toml -> ") && msg.contains("c.toml -> "),
            "{msg}"
        );
        let err = load_scenario(&dir.path().join("self.toml")).unwrap_err();
        assert!(
            matches!(err, ScenarioError::ExtendsCycle { ref chain } if chain.len() == 2),
            "{err}"
        );
    }

    #[test]
    fn extends_reports_a_missing_base_with_its_path() {
        let dir = scenario_dir(&[(
            "x.toml",
            "extends = \"nope/base.toml\"\n[scenario]\nname = \"x\"\n",
        )]);
        let err = load_scenario(&dir.path().join("x.toml")).unwrap_err();
        let ScenarioError::ExtendsBase { origin, base, .. } = &err else {
            panic!("expected a missing base, got {err}");
        };
        assert!(origin.ends_with("x.toml"), "{origin}");
        assert_eq!(base, &dir.path().join("nope/base.toml"));
        let msg = err.to_string();
        assert!(
            msg.contains("x.toml: extends ") && msg.contains("nope/base.toml"),
            "{msg}"
        );
    }

    #[test]
    fn extends_needs_a_folder_a_string_and_a_bounded_depth() {
        let err = parse_scenario("extends = \"base.toml\"\n[scenario]\nname = \"x\"\n", "mem")
            .unwrap_err();
        assert!(
            matches!(err, ScenarioError::ExtendsWithoutFolder { .. }),
            "{err}"
        );
        assert!(
            err.to_string()
                .starts_with("mem: `extends` needs the folder"),
            "{err}"
        );
        let dir = scenario_dir(&[("x.toml", "extends = 3\n[scenario]\nname = \"x\"\n")]);
        let problems = invalid_problems(load_scenario(&dir.path().join("x.toml")).unwrap_err());
        assert_eq!(
            problems,
            vec!["extends: 3 must be a string (a path relative to this file)".to_string()]
        );
        // a chain of ten files: one level too many
        let files: Vec<(String, String)> = (0..11)
            .map(|i| {
                let text = if i == 10 {
                    "[scenario]\nname = \"deep\"\n".to_string()
                } else {
                    format!("extends = \"f{}.toml\"\n", i + 1)
                };
                (format!("f{i}.toml"), text)
            })
            .collect();
        let refs: Vec<(&str, &str)> = files
            .iter()
            .map(|(a, b)| (a.as_str(), b.as_str()))
            .collect();
        let dir = scenario_dir(&refs);
        let err = load_scenario(&dir.path().join("f0.toml")).unwrap_err();
        assert!(
            matches!(
                err,
                ScenarioError::ExtendsTooDeep {
                    limit: MAX_EXTENDS_DEPTH,
                    ..
                }
            ),
            "{err}"
        );
        // eight levels are fine
        let ok = load_scenario(&dir.path().join("f2.toml")).unwrap();
        assert_eq!(ok.info.name, "deep");
    }
}
