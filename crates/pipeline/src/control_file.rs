//! Control inputs for generation: which joint should be where at which frame.
//!
//! Two forms, both in metres in HumanML3D's frame (Y up; a motion starts with the pelvis above
//! the origin, facing +Z):
//!
//! - a versioned JSON file (version 1):
//!   ```json
//!   {"version": 1, "length": 196, "text": "a person walks forward",
//!    "targets": [{"joint": "pelvis", "frame": 0, "position": [0, 0.95, 0]},
//!                {"joint": "right_wrist", "frames": [40, 80], "positions": [[0.3, 1.2, 0.8], [0.3, 1.5, 1.2]]}]}
//!   ```
//!   `joint` is a name (`pelvis`, `left_wrist`, ...: the 22 of [`JOINT_NAMES`], or an alias
//!   such as `root`, `r_hand`) or an index 0..=21; `length` and `text` are optional (the command line gives them otherwise);
//!   Optional, for Logits Optimization: `"obstacles": [{"center": [0, 1, 2], "radius": 0.5,
//!   "joints": ["pelvis"]}]` (spheres the listed joints stay outside), `"floor": true` (the feet
//!   stay at or above y = 0) and `"weights": {"targets": 1, "obstacles": 1, "floor": 1}`;
//! - a dense `.npy` `[frames, 22, 3]` where NaN (all three coordinates) means "not controlled".
//!
//! Start: the generated motion starts at the origin. When the pelvis is controlled at frame 0
//! away from the origin, [`ControlInput::start_offset`] is that pelvis's ground-plane offset:
//! generation subtracts it from every target and adds it back to the joints it returns, so the
//! targets are hit where the file puts them. Other targets are taken as they are (a first target
//! far from the origin has to be walked to).

use std::collections::BTreeMap;
use std::path::Path;

use maskcontrol_control::{Sphere, Weights};
use maskcontrol_motion::skeleton::{JOINT_NAMES, NUM_JOINTS};
use serde::{Deserialize, Serialize};

use crate::{PipelineError, Result};

pub const CONTROL_VERSION: u32 = 1;

/// One target: joint `joint` at `position` in frame `frame`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    pub frame: usize,
    pub joint: usize,
    pub position: [f32; 3],
}

/// Parsed control input, sorted by (frame, joint), one target per (frame, joint).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ControlInput {
    /// Frames of the motion to generate, when the input says.
    pub length: Option<usize>,
    pub text: Option<String>,
    pub targets: Vec<Target>,
    /// Spheres chosen joints stay outside (Logits Optimization only).
    pub obstacles: Vec<Sphere>,
    /// Keep the feet at or above the floor (Logits Optimization only).
    pub floor: bool,
    pub weights: Weights,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum JointRef {
    Index(usize),
    Name(String),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    joint: JointRef,
    #[serde(default)]
    frame: Option<usize>,
    #[serde(default)]
    position: Option<[f64; 3]>,
    #[serde(default)]
    frames: Option<Vec<usize>>,
    #[serde(default)]
    positions: Option<Vec<[f64; 3]>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ObstacleEntry {
    center: [f64; 3],
    radius: f64,
    joints: Vec<JointRef>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileV1 {
    version: u32,
    #[serde(default)]
    length: Option<usize>,
    #[serde(default)]
    text: Option<String>,
    #[serde(default)]
    targets: Vec<Entry>,
    #[serde(default)]
    obstacles: Vec<ObstacleEntry>,
    #[serde(default)]
    floor: bool,
    #[serde(default)]
    weights: Weights,
}

fn obstacle(origin: &str, o: &ObstacleEntry, k: usize) -> Result<Sphere> {
    let what = format!("obstacle {k}");
    if o.center.iter().any(|v| !v.is_finite() || v.abs() > 1e4) {
        return Err(problem(origin, format!("{what}: center {:?} is not a finite position within 10 km", o.center)));
    }
    if !(o.radius.is_finite() && o.radius > 0.0 && o.radius <= 1e3) {
        return Err(problem(origin, format!("{what}: radius {} is not a positive number of metres", o.radius)));
    }
    if o.joints.is_empty() {
        return Err(problem(origin, format!("{what}: name the joints that stay outside (e.g. \"joints\": [\"pelvis\"])")));
    }
    let joints = o
        .joints
        .iter()
        .map(|j| resolve(origin, j, k).map_err(|_| problem(origin, format!("{what}: unknown joint {}", joint_name_of(j)))))
        .collect::<Result<Vec<_>>>()?;
    Ok(Sphere { center: o.center.map(|v| v as f32), radius: o.radius as f32, joints })
}

fn joint_name_of(j: &JointRef) -> String {
    match j {
        JointRef::Index(i) => format!("index {i}"),
        JointRef::Name(n) => format!("{n:?}"),
    }
}

fn check_weights(origin: &str, w: &Weights) -> Result<()> {
    for (name, v) in [("targets", w.targets), ("obstacles", w.obstacles), ("floor", w.floor), ("bones", w.bones)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(problem(origin, format!("weights.{name} = {v}: a weight is a finite number >= 0")));
        }
    }
    Ok(())
}

/// The `"version"` of a parsed `kind` file (a control file, a timeline) is `version`, or the
/// error that names `origin` and says what is wrong.
pub(crate) fn check_version(value: &serde_json::Value, origin: &str, kind: &str, version: u32) -> Result<()> {
    match value.get("version") {
        Some(v) if v.as_u64() == Some(u64::from(version)) => Ok(()),
        Some(v) => Err(problem(origin, format!("{kind} version {v} is not supported (this program reads version {version})"))),
        None => Err(problem(origin, format!("no \"version\" field (expected \"version\": {version})"))),
    }
}

fn problem(origin: &str, what: impl std::fmt::Display) -> PipelineError {
    PipelineError::Input(format!("{origin}: {what}"))
}

/// A joint by name (the 22 of [`JOINT_NAMES`] or an alias such as `root`, `l_wrist`,
/// `right_hand`; case-insensitive) or by index `0..=21`.
pub fn joint_index(name: &str) -> Option<usize> {
    match name.trim().parse::<usize>() {
        Ok(i) => (i < NUM_JOINTS).then_some(i),
        Err(_) => maskcontrol_motion::joint_index(name),
    }
}

fn resolve(origin: &str, joint: &JointRef, k: usize) -> Result<usize> {
    match joint {
        JointRef::Index(i) if *i < NUM_JOINTS => Ok(*i),
        JointRef::Index(i) => Err(problem(origin, format!("target {k}: joint index {i} is not one of 0..={}", NUM_JOINTS - 1))),
        JointRef::Name(n) => {
            joint_index(n).ok_or_else(|| problem(origin, format!("target {k}: unknown joint {n:?} (known: {})", JOINT_NAMES.join(", "))))
        }
    }
}

fn position(origin: &str, p: [f64; 3], k: usize, frame: usize) -> Result<[f32; 3]> {
    if p.iter().any(|v| !v.is_finite() || v.abs() > 1e4) {
        return Err(problem(origin, format!("target {k}, frame {frame}: position {p:?} is not a finite position within 10 km")));
    }
    Ok([p[0] as f32, p[1] as f32, p[2] as f32])
}

impl ControlInput {
    /// Parse a version-1 JSON control file's text; `origin` names it in errors.
    pub fn from_json(text: &str, origin: &str) -> Result<Self> {
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| {
            let hint = if text.contains("NaN") || text.contains("Infinity") {
                " (JSON has no NaN or Infinity: leave an uncontrolled target out)"
            } else {
                ""
            };
            problem(origin, format!("invalid JSON: {e}{hint}"))
        })?;
        check_version(&value, origin, "control file", CONTROL_VERSION)?;
        let file: FileV1 = serde_json::from_value(value).map_err(|e| problem(origin, format!("not a version-1 control file: {e}")))?;
        debug_assert_eq!(file.version, CONTROL_VERSION);
        if file.length == Some(0) {
            return Err(problem(origin, "length 0"));
        }
        let mut targets: BTreeMap<(usize, usize), [f32; 3]> = BTreeMap::new();
        for (k, e) in file.targets.iter().enumerate() {
            let joint = resolve(origin, &e.joint, k)?;
            let pairs: Vec<(usize, [f64; 3])> = match (&e.frame, &e.position, &e.frames, &e.positions) {
                (Some(f), Some(p), None, None) => vec![(*f, *p)],
                (None, None, Some(fs), Some(ps)) if fs.len() == ps.len() && !fs.is_empty() => {
                    fs.iter().copied().zip(ps.iter().copied()).collect()
                }
                (None, None, Some(fs), Some(ps)) => {
                    return Err(problem(origin, format!("target {k}: {} frames but {} positions", fs.len(), ps.len())))
                }
                _ => {
                    return Err(problem(
                        origin,
                        format!("target {k}: give either \"frame\" and \"position\", or \"frames\" and \"positions\""),
                    ))
                }
            };
            for (frame, p) in pairs {
                if let Some(len) = file.length {
                    if frame >= len {
                        return Err(problem(
                            origin,
                            format!("target {k}: frame {frame} is beyond the length {len} (frames are 0..={})", len - 1),
                        ));
                    }
                }
                let p = position(origin, p, k, frame)?;
                if let Some(old) = targets.insert((frame, joint), p) {
                    if old != p {
                        return Err(problem(origin, format!("two different targets for {} at frame {frame}", JOINT_NAMES[joint])));
                    }
                }
            }
        }
        check_weights(origin, &file.weights)?;
        let obstacles = file.obstacles.iter().enumerate().map(|(k, o)| obstacle(origin, o, k)).collect::<Result<Vec<_>>>()?;
        Ok(Self {
            length: file.length,
            text: file.text,
            targets: Self::sorted(targets),
            obstacles,
            floor: file.floor,
            weights: file.weights,
        })
    }

    fn sorted(map: BTreeMap<(usize, usize), [f32; 3]>) -> Vec<Target> {
        map.into_iter().map(|((frame, joint), position)| Target { frame, joint, position }).collect()
    }

    /// A dense array `[frames, 22, 3]` (flattened `data` with its `shape`): NaN triples are
    /// uncontrolled.
    pub fn from_dense(shape: &[usize], data: &[f32], origin: &str) -> Result<Self> {
        if shape.len() != 3 || shape[1] != NUM_JOINTS || shape[2] != 3 || shape[0] == 0 {
            return Err(problem(origin, format!("a dense control array has shape (frames, {NUM_JOINTS}, 3), found {shape:?}")));
        }
        let mut map = BTreeMap::new();
        for (i, p) in data.chunks_exact(3).enumerate() {
            let (frame, joint) = (i / NUM_JOINTS, i % NUM_JOINTS);
            let nan = p.iter().filter(|v| v.is_nan()).count();
            match nan {
                3 => continue,
                0 if p.iter().all(|v| v.is_finite() && v.abs() <= 1e4) => {
                    map.insert((frame, joint), [p[0], p[1], p[2]]);
                }
                0 => {
                    return Err(problem(
                        origin,
                        format!("frame {frame}, {}: {p:?} is not a finite position within 10 km", JOINT_NAMES[joint]),
                    ))
                }
                _ => {
                    return Err(problem(
                        origin,
                        format!("frame {frame}, {}: {p:?} mixes NaN and numbers (NaN in all three means uncontrolled)", JOINT_NAMES[joint]),
                    ))
                }
            }
        }
        Ok(Self { length: Some(shape[0]), targets: Self::sorted(map), ..Self::default() })
    }

    /// Read a `.json` control file or a dense `.npy`.
    pub fn read(path: &Path) -> Result<Self> {
        let origin = path.display().to_string();
        if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("npy")) {
            let a = maskcontrol_data::npy::read(path)?;
            return Self::from_dense(&a.shape, &a.data, &origin);
        }
        let text = std::fs::read_to_string(path).map_err(|e| problem(&origin, format!("cannot read: {e}")))?;
        Self::from_json(&text, &origin)
    }

    /// The version-1 JSON of this input, one entry per joint.
    pub fn to_json(&self) -> String {
        // f32 positions print as the shortest text that reads back to the same f32.
        #[derive(Serialize)]
        struct Out<'a> {
            joint: &'a str,
            frames: Vec<usize>,
            positions: Vec<[f32; 3]>,
        }
        let mut by_joint: BTreeMap<usize, (Vec<usize>, Vec<[f32; 3]>)> = BTreeMap::new();
        for t in &self.targets {
            let e = by_joint.entry(t.joint).or_default();
            e.0.push(t.frame);
            e.1.push(t.position);
        }
        // One line per joint: readable, and diffs stay small.
        let lines: Vec<String> = by_joint
            .into_iter()
            .map(|(j, (frames, positions))| {
                let e = Out { joint: JOINT_NAMES[j], frames, positions };
                format!("    {}", serde_json::to_string(&e).expect("serialisable"))
            })
            .collect();
        let mut head = vec![format!("  \"version\": {CONTROL_VERSION}")];
        if let Some(l) = self.length {
            head.push(format!("  \"length\": {l}"));
        }
        if let Some(t) = &self.text {
            head.push(format!("  \"text\": {}", serde_json::to_string(t).expect("serialisable")));
        }
        head.push(format!("  \"targets\": [\n{}\n  ]", lines.join(",\n")));
        if !self.obstacles.is_empty() {
            let spheres: Vec<String> = self
                .obstacles
                .iter()
                .map(|o| {
                    let joints: Vec<&str> = o.joints.iter().map(|j| JOINT_NAMES[*j]).collect();
                    let v = serde_json::json!({"center": o.center, "radius": o.radius, "joints": joints});
                    format!("    {v}")
                })
                .collect();
            head.push(format!("  \"obstacles\": [\n{}\n  ]", spheres.join(",\n")));
        }
        if self.floor {
            head.push("  \"floor\": true".to_string());
        }
        if self.weights != Weights::default() {
            head.push(format!("  \"weights\": {}", serde_json::to_string(&self.weights).expect("serialisable")));
        }
        format!("{{\n{}\n}}\n", head.join(",\n"))
    }

    /// Fail unless every target lies inside a motion of `length` frames.
    pub fn check_length(&self, length: usize, origin: &str) -> Result<()> {
        match self.targets.iter().find(|t| t.frame >= length) {
            Some(t) => Err(problem(origin, format!("a target at frame {} is beyond the motion's {length} frames", t.frame))),
            None => Ok(()),
        }
    }

    /// The ground-plane offset `[x, 0, z]` of a frame-0 pelvis target (zero without one): see
    /// the module documentation.
    pub fn start_offset(&self) -> [f32; 3] {
        match self.targets.iter().find(|t| t.frame == 0 && t.joint == 0) {
            Some(t) => [t.position[0], 0.0, t.position[2]],
            None => [0.0; 3],
        }
    }

    /// Every target and obstacle moved by `-offset`.
    pub fn shifted(&self, offset: [f32; 3]) -> Self {
        let shift = |p: [f32; 3]| [0, 1, 2].map(|a| p[a] - offset[a]);
        let targets = self.targets.iter().map(|t| Target { position: shift(t.position), ..*t }).collect();
        let obstacles = self.obstacles.iter().map(|o| Sphere { center: shift(o.center), ..o.clone() }).collect();
        Self { targets, obstacles, ..self.clone() }
    }

    /// Whether Logits Optimization has anything to do for this input.
    pub fn has_objective(&self) -> bool {
        !self.targets.is_empty() || !self.obstacles.is_empty() || self.floor
    }

    /// Dense positions `[frames][22][3]` and mask `[frames][22]` (flattened) on a canvas of
    /// `frames`.
    pub fn dense(&self, frames: usize) -> (Vec<f32>, Vec<bool>) {
        let mut positions = vec![0.0f32; frames * NUM_JOINTS * 3];
        let mut mask = vec![false; frames * NUM_JOINTS];
        for t in self.targets.iter().filter(|t| t.frame < frames) {
            let i = t.frame * NUM_JOINTS + t.joint;
            mask[i] = true;
            positions[i * 3..i * 3 + 3].copy_from_slice(&t.position);
        }
        (positions, mask)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        ControlInput::from_json(text, "c.json").unwrap_err().to_string()
    }

    /// The README and docs/results run these: each must stay a valid control file with a text.
    #[test]
    fn every_example_control_file_reads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/control");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "json") {
                let c = ControlInput::read(&path).unwrap_or_else(|e| panic!("{e}"));
                assert!(!c.targets.is_empty() && c.text.is_some(), "{}: targets and a text", path.display());
                n += 1;
            }
        }
        assert!(n >= 7, "the examples: {n}");
    }

    #[test]
    fn reads_both_target_forms_and_round_trips() {
        let text = r#"{"version": 1, "length": 196, "text": "a person waves",
            "targets": [{"joint": "pelvis", "frame": 0, "position": [0, 0.95, 0]},
                        {"joint": 21, "frames": [40, 80], "positions": [[0.1, 1.2, 0.3], [0, 0, 0]]}]}"#;
        let c = ControlInput::from_json(text, "c.json").unwrap();
        assert_eq!(c.length, Some(196));
        assert_eq!(c.text.as_deref(), Some("a person waves"));
        assert_eq!(c.targets.len(), 3);
        // A target at the origin is a target.
        assert_eq!(c.targets[2], Target { frame: 80, joint: 21, position: [0.0, 0.0, 0.0] });
        assert_eq!(ControlInput::from_json(&c.to_json(), "again").unwrap(), c);
        let (p, m) = c.dense(196);
        assert!(m[80 * 22 + 21] && m[0] && m.iter().filter(|x| **x).count() == 3);
        assert_eq!(&p[(40 * 22 + 21) * 3..(40 * 22 + 21) * 3 + 3], &[0.1, 1.2, 0.3]);
        assert_eq!(joint_index("Right-Wrist"), Some(21));
    }

    #[test]
    fn bad_input_is_named() {
        let e = err(r#"{"version": 1, "targets": [{"joint": "left_toe", "frame": 0, "position": [0, 1, 0]}]}"#);
        assert!(e.contains("c.json") && e.contains("unknown joint \"left_toe\""), "{e}");
        let e = err(r#"{"version": 1, "length": 40, "targets": [{"joint": "head", "frame": 40, "position": [0, 1, 0]}]}"#);
        assert!(e.contains("frame 40 is beyond the length 40"), "{e}");
        let e = err(r#"{"version": 1, "targets": [{"joint": "head", "frame": 4, "position": [0, NaN, 0]}]}"#);
        assert!(e.contains("c.json: invalid JSON") && e.contains("no NaN"), "{e}");
        let e = err(r#"{"version": 2, "targets": []}"#);
        assert!(e.contains("version 2 is not supported"), "{e}");
        let e = err(r#"{"targets": []}"#);
        assert!(e.contains("no \"version\""), "{e}");
        let e = err(r#"{"version": 1, "targets": [{"joint": "head", "frames": [1, 2], "positions": [[0, 1, 0]]}]}"#);
        assert!(e.contains("2 frames but 1 positions"), "{e}");
        let e = err(r#"{"version": 1, "targets": [{"joint": "head", "frame": 1, "position": [0, 1]}]}"#);
        assert!(e.contains("not a version-1 control file"), "{e}");
        let e = err(r#"{"version": 1, "targets": [{"joint": 22, "frame": 1, "position": [0, 1, 0]}]}"#);
        assert!(e.contains("joint index 22"), "{e}");
        let e = err(r#"{"version": 1, "targets": [{"joint": 3, "frame": 1, "position": [0, 1, 1e300]}]}"#);
        assert!(e.contains("not a finite position"), "{e}");
        let e = err(
            r#"{"version": 1, "targets": [{"joint": 3, "frame": 1, "position": [0, 1, 0]}, {"joint": "spine1", "frame": 1, "position": [0, 2, 0]}]}"#,
        );
        assert!(e.contains("two different targets for spine1 at frame 1"), "{e}");
    }

    #[test]
    fn dense_arrays() {
        let mut data = vec![f32::NAN; 2 * 22 * 3];
        data[3..6].copy_from_slice(&[0.0, 0.0, 0.0]);
        let c = ControlInput::from_dense(&[2, 22, 3], &data, "d.npy").unwrap();
        assert_eq!(c.targets, vec![Target { frame: 0, joint: 1, position: [0.0; 3] }]);
        assert_eq!(c.length, Some(2));
        let e = ControlInput::from_dense(&[2, 21, 3], &data[..126], "d.npy").unwrap_err().to_string();
        assert!(e.contains("d.npy") && e.contains("(frames, 22, 3)"), "{e}");
        data[7] = 1.0;
        let e = ControlInput::from_dense(&[2, 22, 3], &data, "d.npy").unwrap_err().to_string();
        assert!(e.contains("mixes NaN"), "{e}");
    }

    #[test]
    fn a_start_away_from_the_origin_is_shifted_there() {
        let text = r#"{"version": 1, "targets": [{"joint": "pelvis", "frames": [0, 100], "positions": [[2, 0.9, -1], [3, 0.9, 1]]},
            {"joint": "head", "frame": 50, "position": [2.5, 1.6, 0]}]}"#;
        let c = ControlInput::from_json(text, "c.json").unwrap();
        assert_eq!(c.start_offset(), [2.0, 0.0, -1.0]);
        let s = c.shifted(c.start_offset());
        assert_eq!(s.targets[0].position, [0.0, 0.9, 0.0]);
        assert_eq!(s.targets[1].position, [0.5, 1.6, 1.0]);
        assert_eq!(s.start_offset(), [0.0; 3]);
        // Without a frame-0 pelvis target nothing moves.
        let c = ControlInput::from_json(r#"{"version": 1, "targets": [{"joint": 0, "frame": 5, "position": [2, 0.9, 0]}]}"#, "c").unwrap();
        assert_eq!(c.start_offset(), [0.0; 3]);
    }
}
