//! BVH motion capture: parsing and forward kinematics.
//!
//! Any hierarchy, any channel order (the rotation channels are applied in the order listed, i.e.
//! `R = R_1 R_2 R_3` for column vectors), position channels on any joint. A joint's position
//! channels give its translation from the parent *in place of* its OFFSET on that axis, which is
//! how MotionBuilder-style exports (Bandai-Namco among them) write them.

use maskcontrol_motion::quat::{add, axis_rotation, matmul3, matvec3, MAT_IDENTITY};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    Position(usize),
    Rotation(usize),
}

impl Channel {
    fn parse(s: &str) -> Option<Self> {
        let axis = match s.chars().next()?.to_ascii_lowercase() {
            'x' => 0,
            'y' => 1,
            'z' => 2,
            _ => return None,
        };
        match s[1..].to_ascii_lowercase().as_str() {
            "position" => Some(Self::Position(axis)),
            "rotation" => Some(Self::Rotation(axis)),
            _ => None,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct BvhJoint {
    pub name: String,
    pub parent: Option<usize>,
    pub offset: [f64; 3],
    pub channels: Vec<Channel>,
    /// Index of this joint's first channel within a frame's values.
    pub first_channel: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Bvh {
    /// Joints in file order (parents before children).
    pub joints: Vec<BvhJoint>,
    pub frame_time: f64,
    pub num_channels: usize,
    /// `frames x num_channels` values, row-major.
    pub values: Vec<f64>,
}

/// Whitespace tokens with their 1-based line numbers.
struct Tokens<'a> {
    items: Vec<(usize, &'a str)>,
    pos: usize,
}

impl<'a> Tokens<'a> {
    fn next(&mut self, what: &str) -> Result<(usize, &'a str), String> {
        let t = self.items.get(self.pos).copied();
        self.pos += 1;
        t.ok_or_else(|| format!("unexpected end of file, expected {what}"))
    }

    fn expect(&mut self, word: &str) -> Result<usize, String> {
        let (line, t) = self.next(&format!("'{word}'"))?;
        if t.eq_ignore_ascii_case(word) {
            Ok(line)
        } else {
            Err(format!("line {line}: expected '{word}', found '{t}'"))
        }
    }

    fn number(&mut self, what: &str) -> Result<f64, String> {
        let (line, t) = self.next(what)?;
        parse_number(t).ok_or_else(|| format!("line {line}: expected {what}, found '{t}'"))
    }

    fn peek(&self) -> Option<(usize, &'a str)> {
        self.items.get(self.pos).copied()
    }
}

fn parse_number(t: &str) -> Option<f64> {
    t.parse::<f64>().ok().filter(|v| v.is_finite())
}

impl Bvh {
    pub fn parse(text: &str) -> Result<Self, String> {
        let motion_at = text
            .match_indices("MOTION")
            .find(|(i, _)| text[..*i].chars().last().is_none_or(char::is_whitespace))
            .map(|(i, _)| i)
            .ok_or("no MOTION section")?;
        let header_lines = text[..motion_at].lines().count();
        let items = text[..motion_at].lines().enumerate().flat_map(|(i, l)| l.split_whitespace().map(move |t| (i + 1, t))).collect();
        let mut tokens = Tokens { items, pos: 0 };
        tokens.expect("HIERARCHY")?;
        let mut joints = Vec::new();
        let mut num_channels = 0;
        while let Some((line, t)) = tokens.peek() {
            if !t.eq_ignore_ascii_case("ROOT") {
                return Err(format!("line {line}: expected 'ROOT', found '{t}'"));
            }
            tokens.pos += 1;
            parse_joint(&mut tokens, None, &mut joints, &mut num_channels)?;
        }
        if joints.is_empty() {
            return Err("the HIERARCHY section has no joints".into());
        }
        let (frame_time, values) = parse_motion(&text[motion_at..], header_lines, num_channels)?;
        Ok(Self { joints, frame_time, num_channels, values })
    }

    pub fn num_frames(&self) -> usize {
        self.values.len().checked_div(self.num_channels).unwrap_or(0)
    }

    pub fn fps(&self) -> f64 {
        1.0 / self.frame_time
    }

    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Global joint positions, `[frame][joint]`, in the file's units and axes.
    pub fn global_positions(&self) -> Vec<Vec<[f64; 3]>> {
        let n = self.joints.len();
        (0..self.num_frames())
            .map(|f| {
                let values = &self.values[f * self.num_channels..(f + 1) * self.num_channels];
                let mut rot = vec![MAT_IDENTITY; n];
                let mut pos = vec![[0.0; 3]; n];
                for (j, joint) in self.joints.iter().enumerate() {
                    let mut t = joint.offset;
                    let mut r = MAT_IDENTITY;
                    for (k, ch) in joint.channels.iter().enumerate() {
                        let v = values[joint.first_channel + k];
                        match *ch {
                            Channel::Position(axis) => t[axis] = v,
                            Channel::Rotation(axis) => r = matmul3(&r, &axis_rotation(axis, v)),
                        }
                    }
                    (rot[j], pos[j]) = match joint.parent {
                        None => (r, t),
                        Some(p) => (matmul3(&rot[p], &r), add(pos[p], matvec3(&rot[p], t))),
                    };
                }
                pos
            })
            .collect()
    }
}

fn parse_joint(tokens: &mut Tokens, parent: Option<usize>, joints: &mut Vec<BvhJoint>, num_channels: &mut usize) -> Result<(), String> {
    let (line, name) = tokens.next("a joint name")?;
    if name == "{" {
        return Err(format!("line {line}: joint without a name"));
    }
    if joints.iter().any(|j: &BvhJoint| j.name == name) {
        return Err(format!("line {line}: joint '{name}' appears twice"));
    }
    tokens.expect("{")?;
    tokens.expect("OFFSET")?;
    let offset = [tokens.number("an OFFSET x")?, tokens.number("an OFFSET y")?, tokens.number("an OFFSET z")?];
    let index = joints.len();
    joints.push(BvhJoint { name: name.to_string(), parent, offset, channels: vec![], first_channel: *num_channels });
    loop {
        let (line, t) = tokens.next("'}'")?;
        match t.to_ascii_uppercase().as_str() {
            "CHANNELS" => {
                if !joints[index].channels.is_empty() {
                    return Err(format!("line {line}: joint '{name}' has a second CHANNELS line"));
                }
                let count = tokens.number("a channel count")?;
                if count < 0.0 || count.fract() != 0.0 || count > 6.0 {
                    return Err(format!("line {line}: bad channel count {count}"));
                }
                for _ in 0..count as usize {
                    let (l, c) = tokens.next("a channel name")?;
                    let ch = Channel::parse(c).ok_or_else(|| format!("line {l}: unknown channel '{c}'"))?;
                    joints[index].channels.push(ch);
                }
                joints[index].first_channel = *num_channels;
                *num_channels += count as usize;
            }
            "JOINT" => parse_joint(tokens, Some(index), joints, num_channels)?,
            "END" => {
                tokens.expect("Site")?;
                tokens.expect("{")?;
                tokens.expect("OFFSET")?;
                for axis in ["x", "y", "z"] {
                    tokens.number(&format!("an End Site OFFSET {axis}"))?;
                }
                tokens.expect("}")?;
            }
            "}" => return Ok(()),
            _ => return Err(format!("line {line}: unexpected '{t}' in joint '{name}'")),
        }
    }
}

fn parse_motion(section: &str, first_line: usize, num_channels: usize) -> Result<(f64, Vec<f64>), String> {
    let mut lines = section.lines().enumerate().map(|(i, l)| (i + first_line + 1, l.trim())).filter(|(_, l)| !l.is_empty());
    lines.next(); // MOTION
    let (line, frames_line) = lines.next().ok_or("the MOTION section has no 'Frames:' line")?;
    let frames = frames_line
        .strip_prefix("Frames:")
        .and_then(|v| v.trim().parse::<usize>().ok())
        .ok_or_else(|| format!("line {line}: expected 'Frames: N', found '{frames_line}'"))?;
    let (line, time_line) = lines.next().ok_or("the MOTION section has no 'Frame Time:' line")?;
    let frame_time = time_line
        .strip_prefix("Frame Time:")
        .and_then(|v| parse_number(v.trim()))
        .filter(|v| *v > 0.0)
        .ok_or_else(|| format!("line {line}: expected 'Frame Time: <positive seconds>', found '{time_line}'"))?;
    // Every value takes at least two bytes ("0 "): a count that the section cannot hold is
    // refused before anything is allocated for it.
    let capacity = frames.checked_mul(num_channels).filter(|n| *n <= section.len() / 2 + 1).ok_or_else(|| {
        format!("line {line}: 'Frames: {frames}' of {num_channels} channels cannot fit in the {} bytes that follow", section.len())
    })?;
    let mut values = Vec::with_capacity(capacity);
    let mut seen = 0;
    for (line, text) in lines {
        if seen == frames {
            return Err(format!("line {line}: more frame lines than 'Frames: {frames}' declares"));
        }
        let before = values.len();
        for t in text.split_whitespace() {
            values.push(parse_number(t).ok_or_else(|| format!("line {line}: '{t}' is not a finite number"))?);
        }
        let found = values.len() - before;
        if found != num_channels {
            return Err(format!("line {line}: {found} values, the hierarchy has {num_channels} channels"));
        }
        seen += 1;
    }
    if seen < frames {
        return Err(format!("the MOTION section is short: 'Frames: {frames}' but only {seen} frame lines"));
    }
    Ok((frame_time, values))
}

/// SMPL's names of the 22 HumanML3D joints, as BVH joint names.
pub const SMPL_NAMES: [&str; 22] = [
    "Pelvis",
    "L_Hip",
    "R_Hip",
    "Spine1",
    "L_Knee",
    "R_Knee",
    "Spine2",
    "L_Ankle",
    "R_Ankle",
    "Spine3",
    "L_Foot",
    "R_Foot",
    "Neck",
    "L_Collar",
    "R_Collar",
    "Head",
    "L_Shoulder",
    "R_Shoulder",
    "L_Elbow",
    "R_Elbow",
    "L_Wrist",
    "R_Wrist",
];

/// A rig as BVH text on the 22-joint SMPL-named skeleton: metres, Y up, `fps` frames per
/// second, the root with `Xposition Yposition Zposition Zrotation Yrotation Xrotation`, the
/// others with `Zrotation Yrotation Xrotation`; each end joint gets a 5 cm End Site along its bone.
pub fn write_bvh(rig: &maskcontrol_motion::rig::Rig, fps: f64) -> String {
    use maskcontrol_motion::quat::{normalize, scale};
    use maskcontrol_motion::rig::euler_zyx_degrees;
    use maskcontrol_motion::skeleton::PARENTS;
    use std::fmt::Write;
    let children = |j: usize| (0..22).filter(move |c| PARENTS[*c] == j as i32);
    let mut order = Vec::new();
    let mut text = String::from("HIERARCHY\n");
    fn v3(v: [f64; 3]) -> String {
        format!("{:.6} {:.6} {:.6}", v[0], v[1], v[2])
    }
    fn joint(
        j: usize,
        depth: usize,
        rig: &maskcontrol_motion::rig::Rig,
        text: &mut String,
        order: &mut Vec<usize>,
        children: &dyn Fn(usize) -> Vec<usize>,
    ) {
        let pad = "  ".repeat(depth);
        let kind = if depth == 0 { "ROOT" } else { "JOINT" };
        let _ = writeln!(text, "{pad}{kind} {}\n{pad}{{", SMPL_NAMES[j]);
        let _ = writeln!(text, "{pad}  OFFSET {}", v3(rig.offsets[j]));
        let channels = if depth == 0 {
            "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
        } else {
            "CHANNELS 3 Zrotation Yrotation Xrotation"
        };
        let _ = writeln!(text, "{pad}  {channels}");
        order.push(j);
        let kids = children(j);
        if kids.is_empty() {
            let tip = scale(normalize(rig.offsets[j]), 0.05);
            let _ = writeln!(text, "{pad}  End Site\n{pad}  {{\n{pad}    OFFSET {}\n{pad}  }}", v3(tip));
        }
        for c in kids {
            joint(c, depth + 1, rig, text, order, children);
        }
        let _ = writeln!(text, "{pad}}}");
    }
    joint(0, 0, rig, &mut text, &mut order, &|j| children(j).collect());
    let _ = writeln!(text, "MOTION\nFrames: {}\nFrame Time: {:.8}", rig.local.len(), 1.0 / fps);
    for (local, root) in rig.local.iter().zip(&rig.root) {
        let mut values = vec![v3(*root)];
        values.extend(order.iter().map(|j| {
            let [z, y, x] = euler_zyx_degrees(&local[*j]);
            format!("{z:.6} {y:.6} {x:.6}")
        }));
        let _ = writeln!(text, "{}", values.join(" "));
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_JOINTS: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Arm
  {
    OFFSET 10 0 0
    CHANNELS 3 Yrotation Xrotation Zrotation
    End Site
    {
      OFFSET 5 0 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 100 0 0 0 0 0 0 0
1 100 0 0 0 90 0 0 0
";

    #[test]
    fn an_exported_rig_reads_back_to_its_positions() {
        use maskcontrol_motion::rig::solve;
        use maskcontrol_motion::Joints;
        // A pose with every bone off its axis, turned and moved over 10 frames (rigid).
        let pose: [[f64; 3]; 22] = std::array::from_fn(|j| {
            let mut p = [0.0, 0.9, 0.0];
            let mut k = j;
            while k != 0 {
                p = maskcontrol_motion::quat::add(p, [0.05 * (k as f64).sin(), -0.1 + 0.02 * k as f64, 0.04 * (k as f64).cos()]);
                k = maskcontrol_motion::skeleton::PARENTS[k] as usize;
            }
            p
        });
        let frames = (0..10)
            .map(|t| {
                let m = maskcontrol_motion::quat::axis_rotation(1, 9.0 * t as f64);
                pose.map(|p| {
                    maskcontrol_motion::quat::add(matvec3(&m, maskcontrol_motion::quat::sub(p, pose[0])), [0.1 * t as f64, 0.9, 0.0])
                })
            })
            .collect();
        let joints = Joints { frames };
        let text = write_bvh(&solve(&joints).unwrap(), 20.0);
        let bvh = Bvh::parse(&text).unwrap();
        assert_eq!(bvh.num_frames(), 10);
        assert!((bvh.fps() - 20.0).abs() < 1e-6);
        let back = bvh.global_positions();
        for (t, frame) in joints.frames.iter().enumerate() {
            for (j, p) in frame.iter().enumerate() {
                let q = back[t][bvh.joint_index(SMPL_NAMES[j]).unwrap()];
                let d = (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f64>().sqrt();
                assert!(d < 1e-5, "frame {t} joint {j}: {d} m");
            }
        }
    }

    #[test]
    fn forward_kinematics_applies_rotations_in_channel_order() {
        let bvh = Bvh::parse(TWO_JOINTS).unwrap();
        assert_eq!(bvh.num_frames(), 2);
        assert_eq!(bvh.num_channels, 9);
        assert!((bvh.fps() - 30.0).abs() < 1e-3);
        let pos = bvh.global_positions();
        assert_eq!(pos[0][1], [10.0, 100.0, 0.0]);
        // Frame 1: the root turns 90 degrees about Y, so the arm at +X swings to -Z.
        let arm = pos[1][1];
        assert!((arm[0] - 1.0).abs() < 1e-9 && (arm[2] + 10.0).abs() < 1e-9, "{arm:?}");
    }

    #[test]
    fn short_motion_and_bad_values_are_reported_with_lines() {
        let short = TWO_JOINTS.replace("Frames: 2", "Frames: 3");
        assert!(Bvh::parse(&short).unwrap_err().contains("short"));
        let bad = TWO_JOINTS.replace("1 100 0 0 0 90", "1 100 0 0 0 abc");
        let err = Bvh::parse(&bad).unwrap_err();
        assert!(err.contains("line 20") && err.contains("abc"), "{err}");
        let missing = TWO_JOINTS.replace("1 100 0 0 0 90 0 0 0", "1 100 0 0 0 90 0 0");
        assert!(Bvh::parse(&missing).unwrap_err().contains("8 values"));
        assert!(Bvh::parse("HIERARCHY\nROOT A\n{\n").unwrap_err().contains("MOTION"));
    }

    #[test]
    fn a_second_channels_line_is_refused() {
        let twice = TWO_JOINTS.replace(
            "CHANNELS 3 Yrotation Xrotation Zrotation",
            "CHANNELS 3 Yrotation Xrotation Zrotation\n    CHANNELS 3 Yrotation Xrotation Zrotation",
        );
        let err = Bvh::parse(&twice).unwrap_err();
        assert!(err.contains("line 10") && err.contains("second CHANNELS"), "{err}");
    }

    #[test]
    fn a_frame_count_the_file_cannot_hold_is_refused_before_allocating() {
        let huge = TWO_JOINTS.replace("Frames: 2", "Frames: 1000000000");
        let err = Bvh::parse(&huge).unwrap_err();
        assert!(err.contains("Frames: 1000000000") && err.contains("cannot fit"), "{err}");
        let overflow = TWO_JOINTS.replace("Frames: 2", &format!("Frames: {}", usize::MAX));
        assert!(Bvh::parse(&overflow).unwrap_err().contains("cannot fit"));
    }
}
