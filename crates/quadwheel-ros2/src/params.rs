//! The node's parameters, from a TOML file: topic names (remappable), frame ids, rates,
//! `use_sim_time`, where the robot starts, the IMU's mount and the onboard stack's settings.
//! Every table refuses unknown fields; every field not given keeps its default; a bad value is
//! refused naming the field.
//!
//! ```toml
//! use_sim_time = true
//! initial_pose = { x = 0.0, y = 0.0, yaw = 0.0 }
//! [topics]
//! depth_image = "/camera/depth/image_rect_raw"
//! [frames]
//! base_link = "base_link"
//! [stack.localizer.camera]          # the depth camera's mount (T_base_camera)
//! translation = [0.28, 0.0, 0.05]
//! rpy = [0.0, 0.1745, 0.0]
//! ```

use std::path::{Path, PathBuf};

use quadwheel_nav::StackConfig;
use serde::{Deserialize, Serialize};

/// A parameters file the node cannot use.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    /// The file could not be read.
    #[error("reading node parameters {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not valid TOML for these parameters (the message names the field and line).
    #[error("node parameters {}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The TOML parser's message.
        message: String,
    },
    /// A value is out of range.
    #[error("node parameters: `{field}`: {reason}")]
    Invalid {
        /// The field (`topics.imu`, `tick_hz`).
        field: String,
        /// What is wrong.
        reason: String,
    },
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> ParamsError {
    ParamsError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

/// Topic names (absolute, or relative to the node's namespace).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Topics {
    /// In: `sensor_msgs/Image`, 16UC1 (mm) or 32FC1 (m).
    pub depth_image: String,
    /// In: `sensor_msgs/CameraInfo` of the depth image.
    pub camera_info: String,
    /// In: `sensor_msgs/Imu`.
    pub imu: String,
    /// In: `sensor_msgs/JointState`, the 16 joints by the project's names.
    pub joint_states: String,
    /// In: `geometry_msgs/PoseStamped` in the map frame.
    pub goal_pose: String,
    /// In: `rosgraph_msgs/Clock` (with `use_sim_time`).
    pub clock: String,
    /// Out: `geometry_msgs/Twist`.
    pub cmd_vel: String,
    /// Out: `nav_msgs/Odometry`.
    pub odom: String,
    /// Out: `tf2_msgs/TFMessage`.
    pub tf: String,
    /// Out: `nav_msgs/OccupancyGrid` (transient local).
    pub map: String,
    /// Out: `nav_msgs/Path`.
    pub plan: String,
    /// Out: `std_msgs/String`, the supervisor's mode.
    pub mode: String,
    /// Out: `sensor_msgs/JointState`, the running policy's joint targets (leg positions, wheel
    /// velocities), when the node runs the policies.
    pub joint_commands: String,
}

impl Default for Topics {
    fn default() -> Self {
        Self {
            depth_image: "/camera/depth/image_rect_raw".into(),
            camera_info: "/camera/depth/camera_info".into(),
            imu: "/imu/data".into(),
            joint_states: "/joint_states".into(),
            goal_pose: "/goal_pose".into(),
            clock: "/clock".into(),
            cmd_vel: "/cmd_vel".into(),
            odom: "/odom".into(),
            tf: "/tf".into(),
            map: "/map".into(),
            plan: "/plan".into(),
            mode: "/quadwheel/mode".into(),
            joint_commands: "/joint_commands".into(),
        }
    }
}

impl Topics {
    /// (field, name) of every topic.
    pub fn all(&self) -> [(&'static str, &str); 13] {
        [
            ("depth_image", &self.depth_image),
            ("camera_info", &self.camera_info),
            ("imu", &self.imu),
            ("joint_states", &self.joint_states),
            ("goal_pose", &self.goal_pose),
            ("clock", &self.clock),
            ("cmd_vel", &self.cmd_vel),
            ("odom", &self.odom),
            ("tf", &self.tf),
            ("map", &self.map),
            ("plan", &self.plan),
            ("mode", &self.mode),
            ("joint_commands", &self.joint_commands),
        ]
    }
}

/// Frame ids (REP-105).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrameIds {
    /// The prior map's frame (goals must come in it).
    pub map: String,
    /// The odometry frame.
    pub odom: String,
    /// The body.
    pub base_link: String,
}

impl Default for FrameIds {
    fn default() -> Self {
        Self {
            map: "map".into(),
            odom: "odom".into(),
            base_link: "base_link".into(),
        }
    }
}

/// Where the robot starts in the map: the localizer's initial pose (roll and pitch come from the
/// first IMU sample).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialPose {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Height of the base (m); `None`: the robot's nominal base height.
    pub z: Option<f64>,
    /// Heading (rad).
    pub yaw: f64,
}

impl Default for InitialPose {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: None,
            yaw: 0.0,
        }
    }
}

/// The IMU's mounting.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuMount {
    /// Roll, pitch, yaw of the IMU's axes in the body frame (rad): its readings are rotated by
    /// this into the body frame.
    pub rpy: [f64; 3],
}

impl Default for ImuMount {
    fn default() -> Self {
        Self { rpy: [0.0; 3] }
    }
}

/// Queue depths of the subscriptions (keep-last; sensors are best effort, goals reliable).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QueueDepths {
    /// Depth images and camera info.
    pub depth: usize,
    /// IMU samples (the node drains them continuously; 200 Hz for a 50 Hz tick wants >= 4).
    pub imu: usize,
    /// Joint states.
    pub joint_states: usize,
}

impl Default for QueueDepths {
    fn default() -> Self {
        Self {
            depth: 2,
            imu: 50,
            joint_states: 20,
        }
    }
}

/// The node's parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NodeParams {
    /// The node's name.
    pub node_name: String,
    /// The node's namespace (relative topic names resolve in it).
    pub namespace: String,
    /// The DDS domain (`ROS_DOMAIN_ID`).
    pub domain_id: u16,
    /// The local addresses whose interfaces DDS uses for multicast and advertises (e.g.
    /// `["127.0.0.1"]` to stay on loopback); empty: every interface.
    pub dds_interfaces: Vec<String>,
    /// Take time from `/clock` (the stack does not tick before the first clock message).
    pub use_sim_time: bool,
    /// The stack's tick rate, and `/cmd_vel`, `/odom`, `/tf` (Hz).
    pub tick_hz: f64,
    /// `/map` is published at start and then at most this often, when it changed (s).
    pub map_period_s: f64,
    /// `/quadwheel/mode` is published on every change and at least this often (s).
    pub mode_period_s: f64,
    /// Seed of the stack's sampling (MPPI, relocalisation).
    pub seed: u64,
    /// The robot's parameters (TOML); `None`: the project's `configs/robot.toml`.
    pub robot_config: Option<PathBuf>,
    /// Where the robot starts.
    pub initial_pose: InitialPose,
    /// Topic names.
    pub topics: Topics,
    /// Frame ids.
    pub frames: FrameIds,
    /// The IMU's mount.
    pub imu: ImuMount,
    /// Subscription queue depths.
    pub queues: QueueDepths,
    /// The onboard stack's settings (the fields of `StackConfig`; the depth camera's mount is
    /// `[stack.localizer.camera]`).
    pub stack: StackConfig,
}

impl Default for NodeParams {
    fn default() -> Self {
        Self {
            node_name: "quadwheel".into(),
            namespace: "/".into(),
            domain_id: 0,
            dds_interfaces: Vec::new(),
            use_sim_time: false,
            tick_hz: 50.0,
            map_period_s: 1.0,
            mode_period_s: 1.0,
            seed: 0,
            robot_config: None,
            initial_pose: InitialPose::default(),
            topics: Topics::default(),
            frames: FrameIds::default(),
            imu: ImuMount::default(),
            queues: QueueDepths::default(),
            stack: StackConfig::default(),
        }
    }
}

/// `name` resolved against `namespace` (`/ns` + `imu` -> `/ns/imu`); absolute names unchanged.
pub fn resolve_topic(namespace: &str, name: &str) -> String {
    if name.starts_with('/') {
        name.to_string()
    } else {
        format!("{}/{name}", namespace.trim_end_matches('/'))
    }
}

fn check_frame(field: &str, id: &str) -> Result<(), ParamsError> {
    if id.is_empty() {
        return Err(invalid(field, "is empty"));
    }
    if id.starts_with('/') {
        return Err(invalid(
            field,
            format!("`{id}`: tf2 frame ids do not start with `/`"),
        ));
    }
    if id.chars().any(char::is_whitespace) {
        return Err(invalid(field, format!("`{id}` holds whitespace")));
    }
    Ok(())
}

impl NodeParams {
    /// Parses and validates a parameters file's text (`path` names it in errors).
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, ParamsError> {
        let p: NodeParams = toml::from_str(text).map_err(|e| ParamsError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        p.validate()?;
        Ok(p)
    }

    /// Reads, parses and validates a parameters file.
    pub fn load(path: &Path) -> Result<Self, ParamsError> {
        let text = std::fs::read_to_string(path).map_err(|source| ParamsError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// A topic's full name (resolved against the namespace).
    pub fn topic(&self, name: &str) -> String {
        resolve_topic(&self.namespace, name)
    }

    /// Checks every value, naming the first bad field.
    pub fn validate(&self) -> Result<(), ParamsError> {
        ros2_client::NodeName::new(&self.namespace, &self.node_name).map_err(|e| {
            invalid(
                "node_name",
                format!("`{}` in `{}`: {e}", self.node_name, self.namespace),
            )
        })?;
        if self.domain_id > 232 {
            return Err(invalid(
                "domain_id",
                format!("{} is over 232", self.domain_id),
            ));
        }
        for (i, a) in self.dds_interfaces.iter().enumerate() {
            a.parse::<std::net::IpAddr>()
                .map_err(|e| invalid(format!("dds_interfaces[{i}]"), format!("`{a}`: {e}")))?;
        }
        let rates = [
            (
                "tick_hz",
                self.tick_hz,
                self.tick_hz > 0.0 && self.tick_hz <= 1000.0,
            ),
            ("map_period_s", self.map_period_s, self.map_period_s > 0.0),
            (
                "mode_period_s",
                self.mode_period_s,
                self.mode_period_s > 0.0,
            ),
        ];
        for (f, v, ok) in rates {
            if !ok || !v.is_finite() {
                return Err(invalid(f, format!("{v} is out of range")));
            }
        }
        let ip = &self.initial_pose;
        for (f, v) in [
            ("initial_pose.x", ip.x),
            ("initial_pose.y", ip.y),
            ("initial_pose.yaw", ip.yaw),
            ("initial_pose.z", ip.z.unwrap_or(0.0)),
        ] {
            if !v.is_finite() {
                return Err(invalid(f, format!("{v} is not finite")));
            }
        }
        for (i, v) in self.imu.rpy.iter().enumerate() {
            if !v.is_finite() {
                return Err(invalid(
                    format!("imu.rpy[{i}]"),
                    format!("{v} is not finite"),
                ));
            }
        }
        for (f, d) in [
            ("queues.depth", self.queues.depth),
            ("queues.imu", self.queues.imu),
            ("queues.joint_states", self.queues.joint_states),
        ] {
            if d == 0 {
                return Err(invalid(f, "is 0"));
            }
        }
        let mut seen: Vec<(&str, String)> = Vec::new();
        for (f, name) in self.topics.all() {
            let full = self.topic(name);
            ros2_client::Name::parse(&full)
                .map_err(|e| invalid(format!("topics.{f}"), format!("`{name}`: {e}")))?;
            if let Some((other, _)) = seen.iter().find(|(_, n)| *n == full) {
                return Err(invalid(
                    format!("topics.{f}"),
                    format!("`{full}` is also topics.{other}"),
                ));
            }
            seen.push((f, full));
        }
        check_frame("frames.map", &self.frames.map)?;
        check_frame("frames.odom", &self.frames.odom)?;
        check_frame("frames.base_link", &self.frames.base_link)?;
        let fr = &self.frames;
        if fr.map == fr.odom || fr.map == fr.base_link || fr.odom == fr.base_link {
            return Err(invalid("frames", "map, odom and base_link must differ"));
        }
        self.stack
            .validate()
            .map_err(|e| invalid("stack", e.to_string()))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<NodeParams, ParamsError> {
        NodeParams::from_toml_str(text, Path::new("test.toml"))
    }

    fn field_of(e: &ParamsError) -> String {
        match e {
            ParamsError::Invalid { field, .. } => field.clone(),
            other => panic!("not a field error: {other}"),
        }
    }

    #[test]
    fn empty_file_is_the_defaults() {
        let p = parse("").expect("defaults");
        assert_eq!(p, NodeParams::default());
        assert_eq!(p.topics.depth_image, "/camera/depth/image_rect_raw");
        assert_eq!(p.topics.mode, "/quadwheel/mode");
        assert_eq!(p.tick_hz, 50.0);
        assert!(!p.use_sim_time);
    }

    #[test]
    fn topics_remap_and_partial_tables_keep_defaults() {
        let p = parse(
            "use_sim_time = true\nnamespace = \"/robot1\"\n[topics]\nimu = \"imu/filtered\"\n[frames]\nbase_link = \"base\"\n[stack]\nlocal_map_size = 4.0\n[stack.localizer.camera]\ntranslation = [0.28, 0.0, 0.05]\n",
        )
        .expect("valid");
        assert!(p.use_sim_time);
        assert_eq!(p.topic(&p.topics.imu), "/robot1/imu/filtered");
        assert_eq!(p.topic(&p.topics.cmd_vel), "/cmd_vel");
        assert_eq!(p.frames.base_link, "base");
        assert_eq!(p.frames.map, "map");
        assert_eq!(p.stack.local_map_size, 4.0);
        assert_eq!(p.stack.localizer.camera.translation, [0.28, 0.0, 0.05]);
        assert_eq!(p.stack.mppi, StackConfig::default().mppi);
    }

    #[test]
    fn unknown_fields_are_refused_with_their_name_and_line() {
        let e = parse("tick_hz = 50.0\ntick_rate = 10.0\n").expect_err("unknown");
        let s = e.to_string();
        assert!(s.contains("tick_rate") && s.contains("line 2"), "{s}");
        let e = parse("[topics]\nimu_raw = \"/x\"\n").expect_err("unknown in table");
        assert!(e.to_string().contains("imu_raw"), "{e}");
        let e = parse("[stack]\nlive_mapp = true\n").expect_err("unknown in stack");
        assert!(e.to_string().contains("live_mapp"), "{e}");
    }

    #[test]
    fn bad_values_are_refused_naming_the_field() {
        assert_eq!(field_of(&parse("tick_hz = 0.0").expect_err("0")), "tick_hz");
        assert_eq!(
            field_of(&parse("tick_hz = nan").expect_err("nan")),
            "tick_hz"
        );
        assert_eq!(
            field_of(&parse("map_period_s = -1.0").expect_err("neg")),
            "map_period_s"
        );
        assert_eq!(
            field_of(&parse("domain_id = 300").expect_err("domain")),
            "domain_id"
        );
        assert_eq!(
            field_of(&parse("[topics]\nimu = \"/imu//data\"").expect_err("slash")),
            "topics.imu"
        );
        assert_eq!(
            field_of(&parse("[topics]\ncmd_vel = \"/cmd vel\"").expect_err("space")),
            "topics.cmd_vel"
        );
        assert_eq!(
            field_of(&parse("[topics]\nplan = \"/odom\"").expect_err("dup")),
            "topics.plan"
        );
        assert_eq!(
            field_of(&parse("[frames]\nodom = \"/odom\"").expect_err("frame")),
            "frames.odom"
        );
        assert_eq!(
            field_of(&parse("[frames]\nmap = \"\"").expect_err("empty")),
            "frames.map"
        );
        assert_eq!(
            field_of(&parse("[frames]\nodom = \"base_link\"").expect_err("same")),
            "frames"
        );
        assert_eq!(
            field_of(&parse("initial_pose = { x = inf }").expect_err("inf")),
            "initial_pose.x"
        );
        assert_eq!(
            field_of(&parse("[imu]\nrpy = [0.0, nan, 0.0]").expect_err("rpy")),
            "imu.rpy[1]"
        );
        assert_eq!(
            field_of(&parse("[queues]\nimu = 0").expect_err("q")),
            "queues.imu"
        );
        assert_eq!(
            field_of(&parse("node_name = \"9lives\"").expect_err("node")),
            "node_name"
        );
        let e = parse("[stack]\nlocal_map_size = -2.0").expect_err("stack");
        assert_eq!(field_of(&e), "stack");
        assert!(e.to_string().contains("local_map_size"), "{e}");
    }

    #[test]
    fn example_params_file_parses() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("ros2-node.example.toml");
        let p = NodeParams::load(&path).expect("the shipped example parses");
        assert!(p.use_sim_time);
    }

    #[test]
    fn missing_file_is_an_io_error_naming_it() {
        let e = NodeParams::load(Path::new("/nonexistent/params.toml")).expect_err("io");
        assert!(matches!(e, ParamsError::Io { .. }));
        assert!(e.to_string().contains("/nonexistent/params.toml"), "{e}");
    }

    #[test]
    fn relative_topics_resolve_in_the_namespace() {
        assert_eq!(resolve_topic("/", "imu"), "/imu");
        assert_eq!(resolve_topic("/r1", "imu"), "/r1/imu");
        assert_eq!(resolve_topic("/r1/", "a/b"), "/r1/a/b");
        assert_eq!(resolve_topic("/r1", "/abs"), "/abs");
    }
}
