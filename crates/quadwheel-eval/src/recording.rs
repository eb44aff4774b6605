//! The demo's run as an MCAP file to replay in Foxglove Studio (issue 9, part 3).
//!
//! Why MCAP and not a rerun `.rrd`: the rerun SDK would cost minutes of build on the 2-core
//! machines this project is built on (arrow, a large dependency tree); the `mcap` crate with
//! `default-features = false` (no zstd/lz4: chunks uncompressed) plus JSON costs seconds. The
//! messages are JSON-encoded (message encoding `json`) with Foxglove's well-known schemas given
//! as JSON Schema (schema encoding `jsonschema`), so Foxglove's 3D, Plot and Raw Message panels
//! show them without extension code.
//!
//! Topics (log times in nanoseconds from the trial start; everything in frame `world`, poses on
//! the ground plane z = 0):
//! - `/robot/pose` `foxglove.PoseInFrame`: the true base pose at each recorded instant.
//! - `/robot/pose_estimate` `foxglove.PoseInFrame`: the localizer's estimate at the same instants.
//! - `/tf` `foxglove.FrameTransform`: `world` -> `base_link` from the true pose (follow the robot).
//! - `/plan` `foxglove.PosesInFrame`: each global plan at the time it was made.
//! - `/map` `foxglove.Grid`: the global costmap as a uint8 grid (field `cost`), once at t = 0.
//! - `/obstacles` `foxglove.SceneUpdate`: the world's boxes as cubes, once at t = 0.
//! - `/goal` `foxglove.PoseInFrame`: B, once at t = 0.
//! - `/supervisor/mode` `quadwheel.SupervisorMode` `{mode, reason}`: NAVIGATE at t = 0, then each
//!   supervisor transition.
//! - `/cmd_vel`, `/measured_vel` `quadwheel.Twist2D` `{vx, vy, wz}`: commanded and true body
//!   velocity.
//! - `/localization/error` `quadwheel.LocalizationError` `{error_m}`: per depth frame.
//! - `/depth_points` `foxglove.PointCloud`: the sampled depth points of each depth frame (world
//!   frame, at the estimated camera pose), when the trial recorded them.

use std::collections::BTreeMap;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use quadwheel_map::Costmap2D;
use quadwheel_robot::World;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use crate::mapbuild::EvalError;
use crate::nav::NavTrial;

/// The topics [`write_mcap`] writes (`/depth_points` only when the trial has depth points).
pub const TOPICS: [&str; 12] = [
    "/robot/pose",
    "/robot/pose_estimate",
    "/tf",
    "/plan",
    "/map",
    "/obstacles",
    "/goal",
    "/supervisor/mode",
    "/cmd_vel",
    "/measured_vel",
    "/localization/error",
    "/depth_points",
];

/// What [`write_mcap`] wrote.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordingStats {
    /// The file written.
    pub path: PathBuf,
    /// File size (bytes).
    pub bytes: u64,
    /// Messages written, all topics.
    pub messages: usize,
    /// Messages per topic.
    pub per_topic: BTreeMap<String, usize>,
    /// Log time of the last message (ns from the trial start).
    pub end_ns: u64,
}

fn rec_err(path: &Path, e: impl std::fmt::Display) -> EvalError {
    EvalError::Output {
        path: path.to_path_buf(),
        msg: format!("recording: {e}"),
    }
}

/// Seconds from the trial start to nanoseconds (negative and non-finite times clamp to 0).
pub fn to_ns(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 {
        (t * 1e9).round() as u64
    } else {
        0
    }
}

fn stamp(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn pose_json(x: f64, y: f64, z: f64, yaw: f64) -> Value {
    let (s, c) = (yaw / 2.0).sin_cos();
    json!({
        "position": {"x": x, "y": y, "z": z},
        "orientation": {"x": 0.0, "y": 0.0, "z": s, "w": c}
    })
}

/// Standard base64 (RFC 4648, with padding): Foxglove's JSON encoding of `bytes` fields.
pub fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let n = (u32::from(c[0]) << 16)
            | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
            | u32::from(*c.get(2).unwrap_or(&0));
        out.push(A[(n >> 18) as usize & 63] as char);
        out.push(A[(n >> 12) as usize & 63] as char);
        out.push(if c.len() > 1 {
            A[(n >> 6) as usize & 63] as char
        } else {
            '='
        });
        out.push(if c.len() > 2 {
            A[n as usize & 63] as char
        } else {
            '='
        });
    }
    out
}

// Minimal JSON Schemas of the messages (Foxglove picks panels by the schema NAME; the schema text
// documents the fields).
const TIME: &str =
    r#"{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}}"#;
const VEC3: &str = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}}"#;
const QUAT: &str = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}"#;

fn pose_schema() -> String {
    format!(r#"{{"type":"object","properties":{{"position":{VEC3},"orientation":{QUAT}}}}}"#)
}

fn schema_text(name: &str) -> String {
    let pose = pose_schema();
    let fields = r#"{"type":"array","items":{"type":"object","properties":{"name":{"type":"string"},"offset":{"type":"integer"},"type":{"type":"integer"}}}}"#;
    let body = match name {
        "foxglove.PoseInFrame" => {
            format!(r#""timestamp":{TIME},"frame_id":{{"type":"string"}},"pose":{pose}"#)
        }
        "foxglove.PosesInFrame" => format!(
            r#""timestamp":{TIME},"frame_id":{{"type":"string"}},"poses":{{"type":"array","items":{pose}}}"#
        ),
        "foxglove.FrameTransform" => format!(
            r#""timestamp":{TIME},"parent_frame_id":{{"type":"string"}},"child_frame_id":{{"type":"string"}},"translation":{VEC3},"rotation":{QUAT}"#
        ),
        "foxglove.Grid" => format!(
            r#""timestamp":{TIME},"frame_id":{{"type":"string"}},"pose":{pose},"column_count":{{"type":"integer"}},"cell_size":{{"type":"object","properties":{{"x":{{"type":"number"}},"y":{{"type":"number"}}}}}},"row_stride":{{"type":"integer"}},"cell_stride":{{"type":"integer"}},"fields":{fields},"data":{{"type":"string","contentEncoding":"base64"}}"#
        ),
        "foxglove.PointCloud" => format!(
            r#""timestamp":{TIME},"frame_id":{{"type":"string"}},"pose":{pose},"point_stride":{{"type":"integer"}},"fields":{fields},"data":{{"type":"string","contentEncoding":"base64"}}"#
        ),
        "foxglove.SceneUpdate" => format!(
            r#""deletions":{{"type":"array"}},"entities":{{"type":"array","items":{{"type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"id":{{"type":"string"}},"lifetime":{TIME},"frame_locked":{{"type":"boolean"}},"cubes":{{"type":"array","items":{{"type":"object","properties":{{"pose":{pose},"size":{VEC3},"color":{{"type":"object"}}}}}}}}}}}}}}"#
        ),
        "quadwheel.SupervisorMode" => {
            r#""mode":{"type":"string"},"reason":{"type":"string"}"#.to_string()
        }
        "quadwheel.Twist2D" => {
            r#""vx":{"type":"number"},"vy":{"type":"number"},"wz":{"type":"number"}"#.to_string()
        }
        "quadwheel.LocalizationError" => r#""error_m":{"type":"number"}"#.to_string(),
        _ => String::new(),
    };
    format!(r#"{{"title":"{name}","type":"object","properties":{{{body}}}}}"#)
}

/// The schema name of each topic.
fn topic_schema(topic: &str) -> &'static str {
    match topic {
        "/robot/pose" | "/robot/pose_estimate" | "/goal" => "foxglove.PoseInFrame",
        "/tf" => "foxglove.FrameTransform",
        "/plan" => "foxglove.PosesInFrame",
        "/map" => "foxglove.Grid",
        "/obstacles" => "foxglove.SceneUpdate",
        "/supervisor/mode" => "quadwheel.SupervisorMode",
        "/cmd_vel" | "/measured_vel" => "quadwheel.Twist2D",
        "/localization/error" => "quadwheel.LocalizationError",
        _ => "foxglove.PointCloud",
    }
}

/// The time (s) of each `driven`/`estimated` sample: the velocity record's times when it matches,
/// else evenly spread over the trial.
fn sample_times(trial: &NavTrial) -> Vec<f64> {
    let n = trial.driven.len();
    if trial.velocity.len() == n {
        trial.velocity.iter().map(|v| v.0).collect()
    } else {
        (1..=n)
            .map(|i| trial.time_s * i as f64 / n as f64)
            .collect()
    }
}

/// Every message of the recording as (topic, log time ns, JSON), in topic-then-time order.
fn messages(
    world: &World,
    costmap: &Costmap2D,
    trial: &NavTrial,
) -> Vec<(&'static str, u64, Value)> {
    let mut out: Vec<(&'static str, u64, Value)> = Vec::new();
    let times = sample_times(trial);
    for (i, (p, &t)) in trial.driven.iter().zip(&times).enumerate() {
        let ns = to_ns(t);
        out.push((
            "/robot/pose",
            ns,
            json!({"timestamp": stamp(ns), "frame_id": "world", "pose": pose_json(p[0], p[1], 0.0, p[2])}),
        ));
        let (s, c) = (p[2] / 2.0).sin_cos();
        out.push((
            "/tf",
            ns,
            json!({"timestamp": stamp(ns), "parent_frame_id": "world", "child_frame_id": "base_link",
                   "translation": {"x": p[0], "y": p[1], "z": 0.0},
                   "rotation": {"x": 0.0, "y": 0.0, "z": s, "w": c}}),
        ));
        if let Some(e) = trial.estimated.get(i) {
            out.push((
                "/robot/pose_estimate",
                ns,
                json!({"timestamp": stamp(ns), "frame_id": "world", "pose": pose_json(e[0], e[1], 0.0, e[2])}),
            ));
        }
    }
    // Plans: the timed record, else the first (and a different last) plan.
    let plans: Vec<(f64, &[(f64, f64)])> = if trial.plans.is_empty() {
        let mut v = vec![(0.0, trial.first_plan.as_slice())];
        if trial.last_plan != trial.first_plan && !trial.last_plan.is_empty() {
            v.push((trial.time_s, trial.last_plan.as_slice()));
        }
        v
    } else {
        trial
            .plans
            .iter()
            .map(|(t, p)| (*t, p.as_slice()))
            .collect()
    };
    for (t, plan) in plans {
        let ns = to_ns(t);
        let poses: Vec<Value> = plan
            .iter()
            .enumerate()
            .map(|(k, &(x, y))| {
                // Heading along the path (towards the next point; the last keeps the previous).
                let (a, b) = if k + 1 < plan.len() {
                    (plan[k], plan[k + 1])
                } else if k > 0 {
                    (plan[k - 1], plan[k])
                } else {
                    ((x, y), (x + 1.0, y))
                };
                pose_json(x, y, 0.0, (b.1 - a.1).atan2(b.0 - a.0))
            })
            .collect();
        out.push((
            "/plan",
            ns,
            json!({"timestamp": stamp(ns), "frame_id": "world", "poses": poses}),
        ));
    }
    // The costmap, once: cell (0, 0) at the origin corner, columns along +x, rows along +y.
    let w = costmap.width;
    out.push((
        "/map",
        0,
        json!({
            "timestamp": stamp(0), "frame_id": "world",
            "pose": pose_json(costmap.origin[0], costmap.origin[1], 0.0, 0.0),
            "column_count": w,
            "cell_size": {"x": costmap.resolution, "y": costmap.resolution},
            "row_stride": w, "cell_stride": 1,
            "fields": [{"name": "cost", "offset": 0, "type": 1}],
            "data": base64(&costmap.data),
        }),
    ));
    let cubes: Vec<Value> = world
        .boxes
        .iter()
        .map(|b| {
            let color = if b.in_prior_map {
                json!({"r": 0.45, "g": 0.45, "b": 0.5, "a": 0.8})
            } else {
                json!({"r": 0.9, "g": 0.4, "b": 0.1, "a": 0.8})
            };
            json!({"pose": pose_json(b.center[0], b.center[1], b.center[2], b.yaw),
                   "size": {"x": b.size[0], "y": b.size[1], "z": b.size[2]}, "color": color})
        })
        .collect();
    let empty: Vec<Value> = Vec::new();
    out.push((
        "/obstacles",
        0,
        json!({"deletions": empty, "entities": [{
            "timestamp": stamp(0), "frame_id": "world", "id": "obstacles",
            "lifetime": stamp(0), "frame_locked": false, "metadata": empty,
            "arrows": empty, "cubes": cubes, "spheres": empty, "cylinders": empty,
            "lines": empty, "triangles": empty, "texts": empty, "models": empty}]}),
    ));
    out.push((
        "/goal",
        0,
        json!({"timestamp": stamp(0), "frame_id": "world",
               "pose": pose_json(world.goal.x, world.goal.y, 0.0, world.goal.yaw)}),
    ));
    out.push((
        "/supervisor/mode",
        0,
        json!({"mode": "NAVIGATE", "reason": "start"}),
    ));
    for tr in &trial.modes {
        out.push((
            "/supervisor/mode",
            to_ns(tr.time_s),
            json!({"mode": tr.to.to_string(), "reason": tr.reason}),
        ));
    }
    for (t, cmd, meas) in &trial.velocity {
        let ns = to_ns(*t);
        out.push((
            "/cmd_vel",
            ns,
            json!({"vx": cmd[0], "vy": cmd[1], "wz": cmd[2]}),
        ));
        out.push((
            "/measured_vel",
            ns,
            json!({"vx": meas[0], "vy": meas[1], "wz": meas[2]}),
        ));
    }
    for e in &trial.loc_error {
        out.push(("/localization/error", to_ns(e[0]), json!({"error_m": e[1]})));
    }
    for (t, pts) in &trial.depth_points {
        let ns = to_ns(*t);
        let mut data = Vec::with_capacity(pts.len() * 12);
        for p in pts {
            for c in p {
                data.extend_from_slice(&c.to_le_bytes());
            }
        }
        out.push((
            "/depth_points",
            ns,
            json!({
                "timestamp": stamp(ns), "frame_id": "world",
                "pose": pose_json(0.0, 0.0, 0.0, 0.0),
                "point_stride": 12,
                "fields": [{"name": "x", "offset": 0, "type": 7},
                           {"name": "y", "offset": 4, "type": 7},
                           {"name": "z", "offset": 8, "type": 7}],
                "data": base64(&data),
            }),
        ));
    }
    out
}

/// Writes `trial` on `world` (with the global `costmap`) to an MCAP file at `path` (temp file in
/// the same folder, then renamed onto `path`; the folder is created if missing). See the module
/// docs for the topics. Messages are written in log-time order.
pub fn write_mcap(
    path: &Path,
    world: &World,
    costmap: &Costmap2D,
    trial: &NavTrial,
) -> Result<RecordingStats, EvalError> {
    if costmap.data.len() != costmap.width * costmap.height {
        return Err(rec_err(
            path,
            format!(
                "costmap data has {} cells, not {} x {}",
                costmap.data.len(),
                costmap.width,
                costmap.height
            ),
        ));
    }
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| EvalError::io(dir, e))?;
    let name = path
        .file_name()
        .and_then(|s| s.to_str())
        .unwrap_or("run.mcap");
    let tmp = dir.join(format!(".{name}.tmp"));
    let mut msgs = messages(world, costmap, trial);
    msgs.sort_by_key(|m| m.1); // stable: per-topic order kept at equal times
    let file = std::fs::File::create(&tmp).map_err(|e| EvalError::io(&tmp, e))?;
    let opts = mcap::WriteOptions::new()
        .compression(None)
        .profile("")
        .library(concat!("quadwheel-eval ", env!("CARGO_PKG_VERSION")));
    let mut w = opts
        .create(BufWriter::new(file))
        .map_err(|e| rec_err(&tmp, e))?;
    let mut channels: BTreeMap<&str, (u16, u32)> = BTreeMap::new();
    let mut per_topic: BTreeMap<String, usize> = BTreeMap::new();
    let mut end_ns = 0u64;
    for (topic, ns, value) in &msgs {
        let (id, seq) = match channels.get_mut(topic) {
            Some(c) => c,
            None => {
                let sname = topic_schema(topic);
                let sid = w
                    .add_schema(sname, "jsonschema", schema_text(sname).as_bytes())
                    .map_err(|e| rec_err(&tmp, e))?;
                let cid = w
                    .add_channel(sid, topic, "json", &BTreeMap::new())
                    .map_err(|e| rec_err(&tmp, e))?;
                channels.entry(topic).or_insert((cid, 0))
            }
        };
        let data = serde_json::to_vec(value).map_err(|e| rec_err(&tmp, e))?;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: *id,
                sequence: *seq,
                log_time: *ns,
                publish_time: *ns,
            },
            &data,
        )
        .map_err(|e| rec_err(&tmp, e))?;
        *seq += 1;
        *per_topic.entry((*topic).to_string()).or_insert(0) += 1;
        end_ns = end_ns.max(*ns);
    }
    w.finish().map_err(|e| rec_err(&tmp, e))?;
    let mut inner = w.into_inner();
    inner.flush().map_err(|e| EvalError::io(&tmp, e))?;
    drop(inner);
    std::fs::rename(&tmp, path).map_err(|e| EvalError::io(path, e))?;
    let bytes = std::fs::metadata(path)
        .map_err(|e| EvalError::io(path, e))?
        .len();
    tracing::info!(path = %path.display(), bytes, messages = msgs.len(), "recording written");
    Ok(RecordingStats {
        path: path.to_path_buf(),
        bytes,
        messages: msgs.len(),
        per_topic,
        end_ns,
    })
}
