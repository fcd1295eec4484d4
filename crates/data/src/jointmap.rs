//! Joint maps: which BVH joint (or blend of two) becomes each of the 22 HumanML3D joints.
//!
//! A map is a small TOML file; the presets live in `configs/bvh/`:
//!
//! ```toml
//! name = "bandai-namco"
//! units_to_metres = 0.01
//! up = "y"
//! [joints]
//! pelvis = "Hips"
//! spine2 = { between = ["Spine", "Chest"], weight = 0.5 }  # a joint the source lacks
//! ```

use std::collections::BTreeMap;

use maskcontrol_motion::quat::lerp;
use maskcontrol_motion::{Joints, JOINT_NAMES, NUM_JOINTS};
use serde::Deserialize;

use crate::bvh::Bvh;

pub const PRESETS: [(&str, &str); 3] = [
    ("bandai-namco", include_str!("../../../configs/bvh/bandai-namco.toml")),
    ("cmu", include_str!("../../../configs/bvh/cmu.toml")),
    ("mixamo", include_str!("../../../configs/bvh/mixamo.toml")),
];

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum Source {
    Joint(String),
    /// `lerp(between[0], between[1], weight)` (weight 0.5 unless given).
    Between {
        between: [String; 2],
        weight: Option<f64>,
    },
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MapFile {
    name: String,
    #[serde(default = "one")]
    units_to_metres: f64,
    #[serde(default = "y_up")]
    up: String,
    joints: BTreeMap<String, Source>,
}

fn one() -> f64 {
    1.0
}

fn y_up() -> String {
    "y".into()
}

/// A validated joint map: a source for each of the 22 joints, in SMPL order.
#[derive(Clone, Debug)]
pub struct JointMap {
    pub name: String,
    pub units_to_metres: f64,
    pub z_up: bool,
    pub sources: Vec<Source>,
}

impl JointMap {
    pub fn from_toml(text: &str) -> Result<Self, String> {
        let file: MapFile = toml::from_str(text).map_err(|e| format!("invalid joint map: {e}"))?;
        let z_up = match file.up.to_ascii_lowercase().as_str() {
            "y" => false,
            "z" => true,
            other => return Err(format!("invalid joint map: up must be \"y\" or \"z\", found \"{other}\"")),
        };
        if file.units_to_metres.is_nan() || file.units_to_metres <= 0.0 {
            return Err("invalid joint map: units_to_metres must be positive".into());
        }
        if let Some(unknown) = file.joints.keys().find(|k| !JOINT_NAMES.contains(&k.as_str())) {
            return Err(format!("invalid joint map: '{unknown}' is not a HumanML3D joint (known: {})", JOINT_NAMES.join(", ")));
        }
        let missing: Vec<&str> = JOINT_NAMES.iter().copied().filter(|j| !file.joints.contains_key(*j)).collect();
        if !missing.is_empty() {
            return Err(format!("invalid joint map: no source for {}", missing.join(", ")));
        }
        let sources = JOINT_NAMES.iter().map(|j| file.joints[*j].clone()).collect();
        Ok(Self { name: file.name, units_to_metres: file.units_to_metres, z_up, sources })
    }

    pub fn preset(name: &str) -> Result<Self, String> {
        let (_, text) = PRESETS.iter().find(|(n, _)| *n == name).ok_or_else(|| {
            let names: Vec<&str> = PRESETS.iter().map(|(n, _)| *n).collect();
            format!("unknown preset '{name}' (presets: {})", names.join(", "))
        })?;
        Self::from_toml(text)
    }

    /// The 22 HumanML3D joints of every frame of `bvh`, in metres, Y up (not yet retargeted).
    pub fn apply(&self, bvh: &Bvh) -> Result<Joints, String> {
        let find = |name: &str| bvh.joint_index(name);
        let mut missing: Vec<&str> = Vec::new();
        let mut resolved: Vec<(usize, usize, f64)> = Vec::with_capacity(NUM_JOINTS);
        for source in &self.sources {
            let (a, b, w) = match source {
                Source::Joint(n) => (n.as_str(), n.as_str(), 0.0),
                Source::Between { between, weight } => (between[0].as_str(), between[1].as_str(), weight.unwrap_or(0.5)),
            };
            match (find(a), find(b)) {
                (Some(i), Some(k)) => resolved.push((i, k, w)),
                (ia, ib) => {
                    missing.extend(ia.is_none().then_some(a));
                    missing.extend(ib.is_none().then_some(b));
                }
            }
        }
        if !missing.is_empty() {
            missing.dedup();
            let have: Vec<&str> = bvh.joints.iter().map(|j| j.name.as_str()).collect();
            return Err(format!(
                "the '{}' joint map needs BVH joint(s) {} that this file lacks (it has: {})",
                self.name,
                missing.join(", "),
                have.join(", ")
            ));
        }
        let s = self.units_to_metres;
        let frames = bvh
            .global_positions()
            .iter()
            .map(|pos| {
                std::array::from_fn(|j| {
                    let (a, b, w) = resolved[j];
                    let p = lerp(pos[a], pos[b], w);
                    // Z-up sources: turn -90 degrees about X so that +Z becomes +Y.
                    if self.z_up {
                        [p[0] * s, p[2] * s, -p[1] * s]
                    } else {
                        [p[0] * s, p[1] * s, p[2] * s]
                    }
                })
            })
            .collect();
        Ok(Joints { frames })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_complete() {
        for (name, _) in PRESETS {
            let map = JointMap::preset(name).unwrap();
            assert_eq!(map.sources.len(), NUM_JOINTS);
        }
        assert!(JointMap::preset("vicon").unwrap_err().contains("unknown preset"));
    }

    #[test]
    fn bad_maps_are_explained() {
        let err = JointMap::from_toml("name = \"x\"\n[joints]\npelvis = \"Hips\"\n").unwrap_err();
        assert!(err.contains("no source for left_hip"), "{err}");
        let err = JointMap::from_toml("name = \"x\"\n[joints]\ntail = \"Tail\"\n").unwrap_err();
        assert!(err.contains("'tail' is not a HumanML3D joint"), "{err}");
    }
}
