//! The TOML configuration: every number of the model, validated by name.
//!
//! `configs/paper.toml` is the default and is embedded here, so a config file only needs the
//! keys it changes: user tables are merged over the default before parsing.

use crate::push::MAX_BACKOFF;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The default config, `configs/paper.toml`.
pub const PAPER_TOML: &str = include_str!("../../../configs/paper.toml");

/// Why a config was rejected.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The config file does not exist.
    #[error("config file not found: {0}")]
    FileNotFound(PathBuf),
    /// The config file could not be read.
    #[error("cannot read config file {path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        message: String,
    },
    /// Not valid TOML.
    #[error("invalid config: {0}")]
    Parse(String),
    /// A key that no section of the default has (`section.key`, or a bare key).
    #[error("unknown config key `{0}`")]
    UnknownKey(String),
    /// A section given a value that is not a table.
    #[error("config key `{0}` is a section: give it a table")]
    NotATable(String),
    /// A value of the wrong type for its key.
    #[error("config key `{key}`: {message}")]
    WrongType {
        /// The key, `section.name`.
        key: String,
        /// What serde expected and got.
        message: String,
    },
    /// An override's bare key exists in several sections.
    #[error("ambiguous config key `{key}`: write it as one of {candidates}")]
    AmbiguousKey {
        /// The key as given.
        key: String,
        /// The qualified spellings it could mean.
        candidates: String,
    },
    /// A value is NaN or infinite.
    #[error("config key `{0}` is not finite")]
    NotFinite(String),
    /// A value is outside its allowed range.
    #[error("config key `{key}` = {value} is out of range: {rule}")]
    OutOfRange {
        /// The key, `section.name`.
        key: String,
        /// The value as given.
        value: String,
        /// What it must satisfy.
        rule: String,
    },
}

/// `[robot]`: which arm, and its base as a table obstacle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// Path to a URDF; empty for the embedded UR5.
    pub urdf: String,
    /// Radius of the robot base obstacle at the origin (m).
    pub base_radius: f64,
    /// A gripper box at the flange: its size along tool0's x, y, z (m), reaching z out of
    /// the flange; zeros for none (as the URDF).
    pub gripper: [f64; 3],
}

/// `[timing]`: the arm's motion limits and the durations of each motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimingConfig {
    /// Scales the joint velocity and acceleration limits, in (0, 1].
    pub velocity_scaling: f64,
    /// Joint velocity limit before scaling (rad/s).
    pub max_joint_velocity: f64,
    /// Joint acceleration limit before scaling (rad/s^2).
    pub max_joint_acceleration: f64,
    /// Tool speed along Cartesian segments (m/s).
    pub cartesian_speed: f64,
    /// Approach height above the grasp or sweep height (m).
    pub approach_height: f64,
    /// Tool height when grasping and placing (m).
    pub grasp_height: f64,
    /// Tool height during a sweep (m).
    pub push_height: f64,
    /// Turn of the sweep pose about the push direction (rad; 0: tool x down, the paper's).
    pub sweep_roll: f64,
    /// Tilt of the sweep pose's tool z below the horizontal, about the horizontal axis
    /// across the push (rad; 0: tool z along the push, the paper's).
    pub sweep_tilt: f64,
    /// Gripper closing time (s).
    pub gripper_close: f64,
    /// Gripper opening time (s).
    pub gripper_open: f64,
    /// Home tool position (x, y, z), tool pointing down (m).
    pub home: [f64; 3],
    /// IK samples along the sweep, ends included.
    pub sweep_samples: usize,
    /// IK samples along each vertical approach or retract segment, ends included.
    pub approach_samples: usize,
    /// Largest joint change between consecutive segment samples before the segment is
    /// declared discontinuous (rad).
    pub max_joint_step: f64,
    /// Check every configuration of an action's trajectory against the table and the base
    /// (false: the kinematic model alone, as before the check existed).
    pub check_collisions: bool,
    /// Clearance every link's collision shape keeps from the table plane and the base (m).
    pub collision_margin: f64,
    /// Largest joint change between checked configurations along a joint path (rad).
    pub collision_step: f64,
}

/// `[scene]`: the table, its objects and goals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    /// Object count per episode, uniform in `[min, max]`.
    pub n_objects: [usize; 2],
    /// Object slots in observations and actions.
    pub max_objects: usize,
    /// Object radius (m).
    pub object_radius: f64,
    /// Object mass (kg).
    pub object_mass: f64,
    /// Object height (m): the cylinders of the 3D execution.
    pub object_height: f64,
    /// Sampling range of object and goal centres in x (m).
    pub workspace_x: [f64; 2],
    /// Sampling range of object and goal centres in y (m).
    pub workspace_y: [f64; 2],
    /// Goal region radius (m).
    pub goal_radius: f64,
    /// Minimum distance between the two goal centres (m).
    pub goal_min_separation: f64,
    /// Table extent in x: an object centre outside has fallen (m).
    pub table_x: [f64; 2],
    /// Table extent in y (m).
    pub table_y: [f64; 2],
}

/// `[pick]`: placement sampling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PickConfig {
    /// Clearance added to 2 r around a place point (m).
    pub padding: f64,
    /// Random place points tried before giving up.
    pub placement_attempts: usize,
}

/// `[push]`: the forearm sweep's geometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PushConfig {
    /// Pusher extent across the push direction (m).
    pub pusher_length: f64,
    /// Pusher extent along the push direction (m).
    pub pusher_width: f64,
    /// Scale of the pusher copy that must be collision-free at the start.
    pub clearance_scale: f64,
    /// Back-off step when searching a free start (m).
    pub backoff_step: f64,
    /// The sweep stops when the pusher centre is this close to the goal centre (m).
    pub stop_distance: f64,
    /// What pushes: the paper's block or the arm's own footprint.
    pub model: PushModel,
}

/// The 2D pusher of a push (`push.model`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PushModel {
    /// The paper's block, `pusher_length` x `pusher_width`, centred on the tool (Sort-v0).
    Paper,
    /// The arm's collision shapes inside the object-height band, projected onto the table at
    /// each instant of the IK-tracked sweep ([`crate::footprint`]; Sort-v1).
    Arm,
}

/// `[physics]`: the rapier2d world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsConfig {
    /// Simulation step (s).
    pub dt: f64,
    /// Solver iterations per step.
    pub solver_iterations: usize,
    /// Contact friction coefficient.
    pub friction: f64,
    /// Contact restitution.
    pub restitution: f64,
    /// Coulomb friction coefficient between objects and table.
    pub table_friction: f64,
    /// Gravity, for the table friction force (m/s^2).
    pub gravity: f64,
    /// Settling ends when every speed is below this (m/s).
    pub settle_speed: f64,
    /// Longest settling phase (s).
    pub settle_time: f64,
    /// Which engine executes a step: the 2D model or the arm in 3D.
    pub execution: ExecutionMode,
}

/// Which engine `step` executes an action with (`physics.execution`); predictions and the
/// planners always use the 2D model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ExecutionMode {
    /// The 2D model: the pick places its object, the push runs in rapier2d.
    #[serde(rename = "2d")]
    Planar,
    /// The arm's collision shapes along its joint trajectory, cylinders on a table, in
    /// rapier3d ([`crate::physics3d`]).
    #[serde(rename = "3d")]
    Spatial,
}

/// `[physics3d]`: the rapier3d world of the 3D execution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Physics3dConfig {
    /// Simulation step (s).
    pub time_step: f64,
    /// Solver iterations (rapier substeps) per step.
    pub solver_substeps: usize,
    /// An object whose axis ends tilted from the vertical by more than this has toppled
    /// (degrees).
    pub topple_angle: f64,
    /// How much the objects' edges are rounded (m; 0: sharp), at most a quarter of their
    /// radius and of their half height.
    pub edge_rounding: f64,
}

/// What a masked action does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InvalidAction {
    /// Change nothing, cost a time penalty.
    Penalize,
    /// Fail with an error.
    Raise,
}

/// What an observation holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ObsMode {
    /// The state vector.
    #[serde(rename = "state")]
    State,
    /// A top-down image.
    #[serde(rename = "pixels")]
    Pixels,
    /// Both, as a dict.
    #[serde(rename = "state+pixels")]
    StatePixels,
}

impl ObsMode {
    /// True when observations carry an image.
    pub fn has_pixels(self) -> bool {
        self != ObsMode::State
    }
}

/// What each slot of the state vector holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StateLayout {
    /// (x, y, is_red, is_blue): the paper's table as it is.
    Absolute,
    /// The absolute four, then the object's offset from its own goal centre (dx, dy =
    /// object - goal), its length and a sorted flag: the same features for every object,
    /// whatever its colour or slot.
    GoalRelative,
}

impl StateLayout {
    /// Floats per slot.
    pub fn slot_len(self) -> usize {
        match self {
            StateLayout::Absolute => 4,
            StateLayout::GoalRelative => 8,
        }
    }
}

/// The terminal cost of a failed episode, per object left unsorted: `"auto"` or seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FailurePenalty {
    /// An upper bound on the time of any pick&place
    /// ([`crate::robot::timing::Timing::pick_time_bound`]), so failing never costs less
    /// than finishing by pick&place would.
    Auto,
    /// These seconds (0 turns the penalty off).
    Seconds(f64),
}

impl Serialize for FailurePenalty {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        match self {
            FailurePenalty::Auto => serializer.serialize_str("auto"),
            FailurePenalty::Seconds(s) => serializer.serialize_f64(*s),
        }
    }
}

impl<'de> Deserialize<'de> for FailurePenalty {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = FailurePenalty;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("\"auto\" or a number of seconds")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<FailurePenalty, E> {
                match v {
                    "auto" => Ok(FailurePenalty::Auto),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
                }
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<FailurePenalty, E> {
                Ok(FailurePenalty::Seconds(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<FailurePenalty, E> {
                Ok(FailurePenalty::Seconds(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<FailurePenalty, E> {
                Ok(FailurePenalty::Seconds(v as f64))
            }
        }
        deserializer.deserialize_any(Visitor)
    }
}

/// `[render]`: image sizes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderConfig {
    /// Width of `render()` frames (px).
    pub width: u32,
    /// Height of `render()` frames (px).
    pub height: u32,
    /// Width of pixel observations (px).
    pub pixel_width: u32,
    /// Height of pixel observations (px).
    pub pixel_height: u32,
}

/// `[task]`: episode and reward.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// Steps before truncation.
    pub max_steps: usize,
    /// What a masked action does.
    pub invalid_action: InvalidAction,
    /// Time cost of a penalised invalid action (s).
    pub invalid_action_penalty: f64,
    /// Reward per metre of heuristic decrease (potential-based shaping); 0 turns it off.
    pub progress_weight: f64,
    /// Reward added on success.
    pub success_bonus: f64,
    /// Seconds charged, when a step fails the episode (fallen or stuck), per object unsorted
    /// before or after it (whichever are more).
    pub failure_penalty: FailurePenalty,
    /// What an observation holds.
    pub obs_mode: ObsMode,
    /// What each slot of the state vector holds.
    pub state_layout: StateLayout,
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// `[robot]`
    pub robot: RobotConfig,
    /// `[timing]`
    pub timing: TimingConfig,
    /// `[scene]`
    pub scene: SceneConfig,
    /// `[pick]`
    pub pick: PickConfig,
    /// `[push]`
    pub push: PushConfig,
    /// `[physics]`
    pub physics: PhysicsConfig,
    /// `[physics3d]`
    pub physics3d: Physics3dConfig,
    /// `[task]`
    pub task: TaskConfig,
    /// `[render]`
    pub render: RenderConfig,
}

impl Default for Config {
    fn default() -> Self {
        Config::from_table(toml::Table::new()).expect("the embedded paper.toml is valid")
    }
}

fn read_table(path: &Path) -> Result<toml::Table, ConfigError> {
    if !path.exists() {
        return Err(ConfigError::FileNotFound(path.to_path_buf()));
    }
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    text.parse().map_err(|e: toml::de::Error| {
        ConfigError::Parse(format!("{}: {}", path.display(), e.to_string().trim()))
    })
}

fn paper_table() -> toml::Table {
    PAPER_TOML
        .parse()
        .expect("the embedded paper.toml is valid TOML")
}

/// Merges `over` into `base` key by key, recursing into tables.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(key, v);
            }
        }
    }
}

impl Config {
    /// The config from a TOML text holding only the keys that differ from the default.
    pub fn from_toml_str(text: &str) -> Result<Config, ConfigError> {
        let table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| ConfigError::Parse(e.to_string().trim().to_string()))?;
        Config::from_table(table)
    }

    /// The config from a TOML file (keys that differ from the default).
    pub fn from_file(path: &Path) -> Result<Config, ConfigError> {
        Config::from_table(read_table(path)?)
    }

    /// The config from an optional TOML file, then entries (as [`Config::qualify_overrides`]
    /// takes them) applied over it, all over the default.
    pub fn build(
        file: Option<&Path>,
        entries: impl IntoIterator<Item = (String, toml::Value)>,
    ) -> Result<Config, ConfigError> {
        let mut table = match file {
            Some(path) => read_table(path)?,
            None => toml::Table::new(),
        };
        merge(&mut table, Config::qualify_overrides(entries)?);
        Config::from_table(table)
    }

    /// The config as TOML text (every key).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a config always serialises")
    }

    /// The keys whose values differ from the default, as `section.key` and value, sorted
    /// by section, then key.
    pub fn diff_from_default(&self) -> Vec<(String, toml::Value)> {
        let table = |c: &Config| -> toml::Table {
            toml::Table::try_from(c).expect("a config always serialises to a table")
        };
        let (ours, default) = (table(self), table(&Config::default()));
        let mut out = Vec::new();
        for (section, values) in ours {
            let (Some(values), Some(base)) = (
                values.as_table(),
                default.get(&section).and_then(|t| t.as_table()),
            ) else {
                continue;
            };
            for (key, value) in values {
                if base.get(key) != Some(value) {
                    out.push((format!("{section}.{key}"), value.clone()));
                }
            }
        }
        out
    }

    /// The config from a parsed table merged over the default. Keys are checked against the
    /// default before serde sees them, so an unknown or mistyped key gets the same one-line
    /// error however it was given (file, section dict, dotted override).
    pub fn from_table(table: toml::Table) -> Result<Config, ConfigError> {
        let paper = paper_table();
        check_keys(&table, &paper)?;
        let mut base = paper.clone();
        merge(&mut base, table.clone());
        let config = deserialize(base).map_err(|e| {
            wrong_type(&table, &paper).unwrap_or_else(|| ConfigError::Parse(e.message().into()))
        })?;
        config.validate()?;
        Ok(config)
    }

    /// Turns flat overrides (`key` or `section.key` to value; a section name to a table)
    /// into a nested table, resolving bare keys to the one section that has them.
    pub fn qualify_overrides(
        overrides: impl IntoIterator<Item = (String, toml::Value)>,
    ) -> Result<toml::Table, ConfigError> {
        let paper = paper_table();
        let mut out = toml::Table::new();
        for (key, value) in overrides {
            let (section, name) = match key.split_once('.') {
                Some((s, n)) => (s.to_string(), Some(n.to_string())),
                // A table is a section (an unknown one is named by `from_table`).
                None if paper.contains_key(&key) || value.is_table() => (key.clone(), None),
                None => {
                    let owners: Vec<&String> = paper
                        .iter()
                        .filter(|(_, t)| t.as_table().is_some_and(|t| t.contains_key(&key)))
                        .map(|(s, _)| s)
                        .collect();
                    match owners.as_slice() {
                        [] => return Err(ConfigError::UnknownKey(key)),
                        [one] => ((*one).clone(), Some(key.clone())),
                        many => {
                            return Err(ConfigError::AmbiguousKey {
                                candidates: many
                                    .iter()
                                    .map(|s| format!("`{s}.{key}`"))
                                    .collect::<Vec<_>>()
                                    .join(", "),
                                key,
                            })
                        }
                    }
                }
            };
            // Unknown sections and keys are left to `from_table`, which names them.
            let entry = out
                .entry(section.clone())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            let toml::Value::Table(target) = entry else {
                unreachable!("sections are tables")
            };
            match name {
                Some(name) => {
                    target.insert(name, value);
                }
                None => match value {
                    toml::Value::Table(t) => merge(target, t),
                    _ => return Err(ConfigError::NotATable(section)),
                },
            }
        }
        Ok(out)
    }

    /// Checks every value: finite, and within its range. The error names the key. Every
    /// number that sets how many times a loop runs is bounded above and below, so no call
    /// can run for long (or forever) with the GIL released.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let t = &self.timing;
        let s = &self.scene;
        let p = &self.push;
        let ph = &self.physics;
        let k = &self.task;
        const EXTENT: Rule = Rule::Between(
            -MAX_EXTENT,
            MAX_EXTENT,
            "m: the table's size sets the longest sweep",
        );
        const GRIPPER: Rule = Rule::Between(0.0, MAX_GRIPPER, "m");
        const GRIPPER_TIME: Rule = Rule::Between(
            0.0,
            MAX_GRIPPER_TIME,
            "s: the 3D execution steps through it",
        );
        let floats: [(&str, f64, Rule); 49] = [
            (
                "robot.base_radius",
                self.robot.base_radius,
                Rule::NonNegative,
            ),
            (
                "timing.velocity_scaling",
                t.velocity_scaling,
                Rule::Fraction,
            ),
            (
                "timing.max_joint_velocity",
                t.max_joint_velocity,
                Rule::Positive,
            ),
            (
                "timing.max_joint_acceleration",
                t.max_joint_acceleration,
                Rule::Positive,
            ),
            ("timing.cartesian_speed", t.cartesian_speed, Rule::Positive),
            ("timing.approach_height", t.approach_height, Rule::Positive),
            ("timing.grasp_height", t.grasp_height, Rule::Positive),
            ("timing.push_height", t.push_height, Rule::Positive),
            (
                "timing.sweep_roll",
                t.sweep_roll,
                Rule::Between(-std::f64::consts::PI, std::f64::consts::PI, "rad"),
            ),
            (
                "timing.sweep_tilt",
                t.sweep_tilt,
                Rule::Between(
                    -std::f64::consts::FRAC_PI_2,
                    std::f64::consts::FRAC_PI_2,
                    "rad",
                ),
            ),
            ("timing.gripper_close", t.gripper_close, GRIPPER_TIME),
            ("timing.gripper_open", t.gripper_open, GRIPPER_TIME),
            ("timing.home[0]", t.home[0], Rule::Any),
            ("timing.home[1]", t.home[1], Rule::Any),
            ("timing.home[2]", t.home[2], Rule::Positive),
            ("timing.max_joint_step", t.max_joint_step, Rule::Positive),
            (
                "timing.collision_margin",
                t.collision_margin,
                Rule::Between(
                    0.0,
                    MAX_COLLISION_MARGIN,
                    "m: more keeps the tool off the grasp and sweep heights",
                ),
            ),
            (
                "timing.collision_step",
                t.collision_step,
                Rule::Between(
                    MIN_COLLISION_STEP,
                    MAX_COLLISION_STEP,
                    "rad: it sets how many configurations a move checks",
                ),
            ),
            ("robot.gripper[0]", self.robot.gripper[0], GRIPPER),
            ("robot.gripper[1]", self.robot.gripper[1], GRIPPER),
            ("robot.gripper[2]", self.robot.gripper[2], GRIPPER),
            ("scene.object_radius", s.object_radius, Rule::Positive),
            ("scene.object_mass", s.object_mass, Rule::Positive),
            (
                "scene.object_height",
                s.object_height,
                Rule::PositiveUpTo(MAX_OBJECT_HEIGHT, "m"),
            ),
            (
                "physics3d.time_step",
                self.physics3d.time_step,
                Rule::Between(MIN_DT, MAX_DT, "s: it sets the physics steps of an action"),
            ),
            (
                "physics3d.topple_angle",
                self.physics3d.topple_angle,
                Rule::PositiveUpTo(90.0, "degrees of tilt"),
            ),
            (
                "physics3d.edge_rounding",
                self.physics3d.edge_rounding,
                Rule::NonNegative,
            ),
            ("scene.workspace_x[0]", s.workspace_x[0], EXTENT),
            ("scene.workspace_x[1]", s.workspace_x[1], EXTENT),
            ("scene.workspace_y[0]", s.workspace_y[0], EXTENT),
            ("scene.workspace_y[1]", s.workspace_y[1], EXTENT),
            (
                "scene.goal_radius",
                s.goal_radius,
                Rule::PositiveUpTo(MAX_GOAL_RADIUS, "m: the place-point grid spans the goal"),
            ),
            (
                "scene.goal_min_separation",
                s.goal_min_separation,
                Rule::NonNegative,
            ),
            ("scene.table_x[0]", s.table_x[0], EXTENT),
            ("scene.table_x[1]", s.table_x[1], EXTENT),
            ("scene.table_y[0]", s.table_y[0], EXTENT),
            ("scene.table_y[1]", s.table_y[1], EXTENT),
            ("pick.padding", self.pick.padding, Rule::NonNegative),
            ("push.pusher_length", p.pusher_length, Rule::Positive),
            ("push.pusher_width", p.pusher_width, Rule::Positive),
            (
                "push.backoff_step",
                p.backoff_step,
                Rule::Between(
                    MIN_BACKOFF_STEP,
                    MAX_BACKOFF,
                    "m: it sets how many sweep starts are tried",
                ),
            ),
            ("push.stop_distance", p.stop_distance, Rule::NonNegative),
            (
                "physics.dt",
                ph.dt,
                Rule::Between(MIN_DT, MAX_DT, "s: it sets the physics steps of a push"),
            ),
            ("physics.friction", ph.friction, Rule::NonNegative),
            ("physics.restitution", ph.restitution, Rule::Fraction0),
            (
                "physics.table_friction",
                ph.table_friction,
                Rule::NonNegative,
            ),
            ("physics.gravity", ph.gravity, Rule::NonNegative),
            ("physics.settle_speed", ph.settle_speed, Rule::Positive),
            (
                "physics.settle_time",
                ph.settle_time,
                Rule::Between(0.0, MAX_SETTLE_TIME, "s: it sets the settling steps"),
            ),
        ];
        for (key, value, rule) in floats {
            rule.check(key, value)?;
        }
        for (key, value) in [
            ("push.clearance_scale", p.clearance_scale),
            ("task.invalid_action_penalty", k.invalid_action_penalty),
            ("task.progress_weight", k.progress_weight),
            ("task.success_bonus", k.success_bonus),
        ] {
            Rule::NonNegative.check(key, value)?;
        }
        if let FailurePenalty::Seconds(v) = k.failure_penalty {
            Rule::NonNegative.check("task.failure_penalty", v)?;
        }
        if p.clearance_scale < 1.0 {
            return Err(out_of_range(
                "push.clearance_scale",
                p.clearance_scale,
                ">= 1",
            ));
        }
        // A round cylinder's core keeps a quarter of the radius and half height at least.
        let most_rounding = 0.25 * s.object_radius.min(0.5 * s.object_height);
        if self.physics3d.edge_rounding > most_rounding {
            return Err(out_of_range(
                "physics3d.edge_rounding",
                self.physics3d.edge_rounding,
                &format!(
                    "in [0, {most_rounding}] m: a quarter of scene.object_radius and of half \
                     scene.object_height"
                ),
            ));
        }
        // The pusher's travel per physics step sets how many steps a sweep takes.
        let min_speed = MIN_STEP_TRAVEL / ph.dt;
        if t.cartesian_speed < min_speed {
            return Err(out_of_range(
                "timing.cartesian_speed",
                t.cartesian_speed,
                &format!(
                    ">= {MIN_STEP_TRAVEL} m / physics.dt = {min_speed} m/s: the pusher must \
                     travel at least {MIN_STEP_TRAVEL} m per physics step"
                ),
            ));
        }
        for (key, range) in [
            ("scene.workspace_x", s.workspace_x),
            ("scene.workspace_y", s.workspace_y),
            ("scene.table_x", s.table_x),
            ("scene.table_y", s.table_y),
        ] {
            if range[0] >= range[1] {
                return Err(out_of_range(
                    key,
                    format!("{range:?}"),
                    "[min, max] with min < max",
                ));
            }
        }
        let counts = [
            ("scene.max_objects", s.max_objects, 1, 64),
            ("physics.solver_iterations", ph.solver_iterations, 1, 64),
            (
                "physics3d.solver_substeps",
                self.physics3d.solver_substeps,
                1,
                64,
            ),
            ("timing.sweep_samples", t.sweep_samples, 2, 1000),
            ("timing.approach_samples", t.approach_samples, 2, 1000),
            (
                "pick.placement_attempts",
                self.pick.placement_attempts,
                1,
                10_000,
            ),
            ("task.max_steps", k.max_steps, 1, 1_000_000),
        ];
        for (key, value, lo, hi) in counts {
            if !(lo..=hi).contains(&value) {
                return Err(out_of_range(key, value, &format!("in [{lo}, {hi}]")));
            }
        }
        let r = &self.render;
        for (key, value) in [
            ("render.width", r.width),
            ("render.height", r.height),
            ("render.pixel_width", r.pixel_width),
            ("render.pixel_height", r.pixel_height),
        ] {
            if !(1..=4096).contains(&value) {
                return Err(out_of_range(key, value, "in [1, 4096]"));
            }
        }
        let g = self.robot.gripper;
        if g.contains(&0.0) && g != [0.0; 3] {
            return Err(out_of_range(
                "robot.gripper",
                format!("{g:?}"),
                "three positive sizes, or [0, 0, 0] for no gripper",
            ));
        }
        let [lo, hi] = s.n_objects;
        if lo < 1 || lo > hi || hi > s.max_objects {
            return Err(out_of_range(
                "scene.n_objects",
                format!("{:?}", s.n_objects),
                &format!(
                    "[min, max] with 1 <= min <= max <= scene.max_objects = {}",
                    s.max_objects
                ),
            ));
        }
        Ok(())
    }
}

fn deserialize(table: toml::Table) -> Result<Config, toml::de::Error> {
    toml::Value::Table(table).try_into()
}

/// Every section of `table` is a section of the default holding a table, and every key in
/// it a key of that section.
fn check_keys(table: &toml::Table, paper: &toml::Table) -> Result<(), ConfigError> {
    for (section, value) in table {
        let Some(known) = paper.get(section).and_then(toml::Value::as_table) else {
            let first = value.as_table().and_then(|t| t.keys().next());
            return Err(ConfigError::UnknownKey(match first {
                Some(name) => format!("{section}.{name}"),
                None => section.clone(),
            }));
        };
        let toml::Value::Table(entries) = value else {
            return Err(ConfigError::NotATable(section.clone()));
        };
        if let Some(name) = entries.keys().find(|name| !known.contains_key(*name)) {
            return Err(ConfigError::UnknownKey(format!("{section}.{name}")));
        }
    }
    Ok(())
}

/// The first key of `table` (known keys only) whose value alone, over the default, fails to
/// deserialize: serde's errors locate the key only in their multi-line display.
fn wrong_type(table: &toml::Table, paper: &toml::Table) -> Option<ConfigError> {
    for (section, entries) in table {
        for (name, value) in entries.as_table()? {
            let mut one = paper.clone();
            if let Some(toml::Value::Table(t)) = one.get_mut(section) {
                t.insert(name.clone(), value.clone());
            }
            if let Err(e) = deserialize(one) {
                return Some(ConfigError::WrongType {
                    key: format!("{section}.{name}"),
                    message: e.message().to_string(),
                });
            }
        }
    }
    None
}

fn out_of_range(key: &str, value: impl std::fmt::Display, rule: &str) -> ConfigError {
    ConfigError::OutOfRange {
        key: key.to_string(),
        value: value.to_string(),
        rule: rule.to_string(),
    }
}

/// Largest coordinate of the workspace and the table (m): far beyond a UR5's reach, and it
/// bounds the length of any sweep.
pub const MAX_EXTENT: f64 = 5.0;

/// Largest collision margin (m): the tool works 0.05 m above the table.
pub const MAX_COLLISION_MARGIN: f64 = 0.05;

/// Smallest step between checked configurations (rad): a move of 4 pi checks at most
/// about 12,600.
pub const MIN_COLLISION_STEP: f64 = 1e-3;

/// Largest step between checked configurations (rad): a link 0.8 m out moves 0.4 m.
pub const MAX_COLLISION_STEP: f64 = 0.5;

/// Largest gripper size (m).
pub const MAX_GRIPPER: f64 = 0.5;

/// Longest gripper closing or opening (s).
pub const MAX_GRIPPER_TIME: f64 = 60.0;

/// Largest object height (m).
pub const MAX_OBJECT_HEIGHT: f64 = 1.0;

/// Largest goal radius (m): the fallback grid of place points spans the goal disk.
pub const MAX_GOAL_RADIUS: f64 = 1.0;

/// Smallest back-off step of the sweep start search (m): at most
/// [`crate::push::MAX_BACKOFF`] / this starts are tried.
pub const MIN_BACKOFF_STEP: f64 = 1e-4;

/// Smallest physics step (s).
pub const MIN_DT: f64 = 1e-3;

/// Largest physics step (s).
pub const MAX_DT: f64 = 0.1;

/// Longest settling phase (s).
pub const MAX_SETTLE_TIME: f64 = 10.0;

/// Least travel of the pusher per physics step (m), a tenth of the default's: with
/// [`MAX_EXTENT`] it caps a sweep at some 30,000 steps.
pub const MIN_STEP_TRAVEL: f64 = 5e-4;

#[derive(Clone, Copy)]
enum Rule {
    Any,
    /// In [lo, hi], with the unit and why it is bounded.
    Between(f64, f64, &'static str),
    /// In (0, hi], with the unit and why it is bounded.
    PositiveUpTo(f64, &'static str),
    Positive,
    NonNegative,
    /// In (0, 1].
    Fraction,
    /// In [0, 1].
    Fraction0,
}

impl Rule {
    fn check(self, key: &str, v: f64) -> Result<(), ConfigError> {
        if !v.is_finite() {
            return Err(ConfigError::NotFinite(key.to_string()));
        }
        let (ok, rule) = match self {
            Rule::Any => (true, String::new()),
            Rule::Between(lo, hi, why) => {
                ((lo..=hi).contains(&v), format!("in [{lo}, {hi}] {why}"))
            }
            Rule::PositiveUpTo(hi, why) => (v > 0.0 && v <= hi, format!("in (0, {hi}] {why}")),
            Rule::Positive => (v > 0.0, "> 0".into()),
            Rule::NonNegative => (v >= 0.0, ">= 0".into()),
            Rule::Fraction => (v > 0.0 && v <= 1.0, "in (0, 1]".into()),
            Rule::Fraction0 => ((0.0..=1.0).contains(&v), "in [0, 1]".into()),
        };
        if ok {
            Ok(())
        } else {
            Err(out_of_range(key, v, &rule))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_the_paper_setup() {
        let c = Config::default();
        assert_eq!(c.timing.velocity_scaling, 0.5);
        assert_eq!(c.scene.n_objects, [3, 10]);
        assert_eq!(c.push.pusher_length, 0.32);
    }

    #[test]
    fn unknown_key_is_named() {
        let err = Config::from_toml_str("[timing]\nvelocity_scalin = 0.3\n").unwrap_err();
        assert!(err.to_string().contains("velocity_scalin"), "{err}");
    }

    #[test]
    fn nan_is_named() {
        let err = Config::from_toml_str("[physics]\ndt = nan\n").unwrap_err();
        assert!(
            matches!(err, ConfigError::NotFinite(ref k) if k == "physics.dt"),
            "{err}"
        );
    }

    #[test]
    fn out_of_range_is_named() {
        let err = Config::from_toml_str("[timing]\nvelocity_scaling = 1.5\n").unwrap_err();
        assert!(err.to_string().contains("timing.velocity_scaling"), "{err}");
        let err = Config::from_toml_str("[scene]\nn_objects = [5, 3]\n").unwrap_err();
        assert!(err.to_string().contains("scene.n_objects"), "{err}");
    }

    /// Each number that sets a loop count, with a value beyond its bound on either side
    /// where it has two, as a TOML section, key and value.
    const LOOP_BOUNDS: [(&str, &str, &str); 32] = [
        ("timing", "gripper_close", "61.0"),
        ("timing", "gripper_open", "-1.0"),
        ("push", "backoff_step", "1e-9"),
        ("push", "backoff_step", "1.0"),
        ("physics", "dt", "1e-9"),
        ("physics", "dt", "0.2"),
        ("physics", "settle_time", "100.0"),
        ("physics", "settle_time", "-1.0"),
        ("physics", "solver_iterations", "0"),
        ("physics", "solver_iterations", "65"),
        ("pick", "placement_attempts", "0"),
        ("pick", "placement_attempts", "20000"),
        ("timing", "sweep_samples", "1"),
        ("timing", "sweep_samples", "5000"),
        ("timing", "approach_samples", "1"),
        ("timing", "approach_samples", "5000"),
        ("timing", "cartesian_speed", "0.001"),
        ("task", "max_steps", "0"),
        ("task", "max_steps", "2000000"),
        ("render", "width", "0"),
        ("render", "height", "5000"),
        ("render", "pixel_width", "5000"),
        ("render", "pixel_height", "0"),
        ("scene", "max_objects", "0"),
        ("scene", "max_objects", "65"),
        ("scene", "n_objects", "[0, 3]"),
        ("scene", "n_objects", "[3, 11]"),
        ("scene", "goal_radius", "2.0"),
        ("scene", "table_x", "[-100.0, 0.0]"),
        ("scene", "table_y", "[-0.8, 100.0]"),
        ("scene", "workspace_x", "[-9.0, -0.25]"),
        ("scene", "workspace_y", "[-0.3, 9.0]"),
    ];

    #[test]
    fn every_loop_count_is_bounded_by_name() {
        for (section, key, value) in LOOP_BOUNDS {
            let err = Config::from_toml_str(&format!("[{section}]\n{key} = {value}\n"))
                .expect_err(&format!("{section}.{key} = {value} passed"));
            let ConfigError::OutOfRange {
                key: named, rule, ..
            } = &err
            else {
                panic!("{section}.{key} = {value}: {err}");
            };
            assert!(
                named.starts_with(&format!("{section}.{key}")),
                "{section}.{key} = {value}: {err}"
            );
            assert!(rule.chars().any(|c| c.is_ascii_digit()), "no range: {err}");
        }
    }

    #[test]
    fn the_bounds_themselves_pass() {
        let edge = format!(
            "[physics]\ndt = {MIN_DT}\nsettle_time = {MAX_SETTLE_TIME}\n\
             [timing]\ncartesian_speed = {}\n[push]\nbackoff_step = {MIN_BACKOFF_STEP}\n\
             [scene]\ngoal_radius = {MAX_GOAL_RADIUS}\ntable_x = [-{MAX_EXTENT}, 0.0]\n",
            MIN_STEP_TRAVEL / MIN_DT
        );
        Config::from_toml_str(&edge).unwrap();
    }

    #[test]
    fn the_diff_lists_only_changed_keys() {
        assert!(Config::default().diff_from_default().is_empty());
        let c =
            Config::from_toml_str("[scene]\nn_objects = [3, 6]\n[task]\nmax_steps = 60\n").unwrap();
        let keys: Vec<String> = c.diff_from_default().into_iter().map(|(k, _)| k).collect();
        assert_eq!(keys, ["scene.n_objects", "task.max_steps"]);
    }

    #[test]
    fn overrides_resolve_bare_and_qualified_keys() {
        let table = Config::qualify_overrides([
            ("velocity_scaling".to_string(), toml::Value::Float(0.25)),
            ("scene.max_objects".to_string(), toml::Value::Integer(12)),
        ])
        .unwrap();
        let c = Config::from_table(table).unwrap();
        assert_eq!(c.timing.velocity_scaling, 0.25);
        assert_eq!(c.scene.max_objects, 12);
        let err =
            Config::qualify_overrides([("nope".to_string(), toml::Value::Integer(1))]).unwrap_err();
        assert!(matches!(err, ConfigError::UnknownKey(ref k) if k == "nope"));
    }

    fn section(name: &str, key: &str, value: toml::Value) -> (String, toml::Value) {
        let mut t = toml::Table::new();
        t.insert(key.to_string(), value);
        (name.to_string(), toml::Value::Table(t))
    }

    #[test]
    fn a_bad_key_reads_the_same_however_it_is_given() {
        let cases = [
            ("n_objectz", toml::Value::Integer(3), "unknown config key `scene.n_objectz`"),
            (
                "n_objects",
                toml::Value::String("x".into()),
                "config key `scene.n_objects`: invalid type: string \"x\", expected an array of length 2",
            ),
        ];
        for (key, value, message) in cases {
            let dotted = Config::build(None, [(format!("scene.{key}"), value.clone())]);
            let nested = Config::build(None, [section("scene", key, value.clone())]);
            let text = format!("[scene]\n{key} = {value}\n");
            for err in [dotted, nested, Config::from_toml_str(&text)] {
                assert_eq!(err.unwrap_err().to_string(), message);
            }
        }
        let err = Config::from_toml_str("[scnee]\nn_objects = [3, 3]\n").unwrap_err();
        assert_eq!(err.to_string(), "unknown config key `scnee.n_objects`");
        let nested = Config::build(
            None,
            [section("scnee", "n_objects", toml::Value::Integer(3))],
        );
        assert_eq!(
            nested.unwrap_err().to_string(),
            "unknown config key `scnee.n_objects`"
        );
        let err = Config::build(None, [("scene".to_string(), toml::Value::Integer(3))]);
        assert!(matches!(err, Err(ConfigError::NotATable(ref k)) if k == "scene"));
        let err = Config::from_toml_str("task = 3\n").unwrap_err();
        assert!(matches!(err, ConfigError::NotATable(ref k) if k == "task"));
        let err = Config::from_toml_str("[task]\nmax_steps = 1.5\n").unwrap_err();
        assert!(
            matches!(err, ConfigError::WrongType { ref key, .. } if key == "task.max_steps"),
            "{err}"
        );
    }
}
