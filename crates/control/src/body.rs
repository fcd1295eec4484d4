//! The body stage (ours; the reference stops at the decoded motion): the final joints are made
//! into a rigid skeleton whose feet plant, while the targets, obstacles and floor still hold.
//!
//! Why: the decoder's skeleton is not rigid (each bone's length ranges over 4 cm on average in a
//! text-only motion, 12-29 cm where Logits Optimization pulled a hand along a path), and its
//! stance feet drift: the expectation over the codebook averages the swing away and the feet
//! slide instead of stepping (issue 38's measurements, docs/results/realism.md).
//!
//! **Rigid.** The joints are re-parametrised as the rig `export bvh` writes: the root's position,
//! a frame for each of the two joints with three children (pelvis and spine3, built from two free
//! vectors by Gram-Schmidt), and a free direction for every other bone. Every bone keeps one
//! length, its median over the motion (the motion's own proportions, which the text and the
//! targets were optimised with; HumanML3D's canonical skeleton would move every joint of a
//! motion decoded a little taller or shorter), or the targets' where they pin both its ends
//! over most of the motion (a timeline's stitched body, an edit's kept joints), and a
//! three-child joint's children keep their median offsets in its frame. So the output is rigid
//! by construction, and the rig reproduces it.
//!
//! **Feet that plant.** Over each span of at least two frames where the decoded foot contact
//! (features 259..263) says a foot joint is down, the joint is near the floor
//! ([`CONTACT_GATE`]) and slower than [`PLANT_SPEED`], the joint is pulled to one point: the
//! span's mean horizontal position, at the span's mean height clamped to the floor and to the
//! data's contact height ([`CONTACT_HEIGHT`]). The speed test matters: in a decoded walk the
//! contact is on for 87-93 % of the frames, swings included, and the toes never rise above
//! 6 cm, so the decoded contact alone would plant a foot for the whole walk.
//!
//! **Toes that swing.** Between two plants of a toe, where it travels a step ([`STEP_LENGTH`]),
//! it is lifted to at least a half sine of [`SWING_HEIGHT`]: a foot that moves over the floor
//! is in the air, as the data's are (the decoder averages the swing away; issue 38).
//!
//! Over that parametrisation L-BFGS minimises the objective (the targets after Logits
//! Optimization; without it the targeted joints held where they came in, so that the stage
//! adds no control; obstacles; the feet above the floor always), the plants ([`FOOT_WEIGHT`]),
//! the squared distance to the decoded joints (the nearest rigid body, [`KEEP_WEIGHT`]) and
//! the squared second difference of the change ([`SMOOTH_WEIGHT`]): a foot pulled onto its
//! plant takes its neighbouring frames with it instead of popping in and out. Frame 0's root
//! keeps its horizontal position, so the features re-derived from the result start where the
//! control frame puts them.

use burn::prelude::*;
use burn::tensor::TensorData;
use maskcontrol_motion::skeleton::{LEFT_FOOT_JOINTS, NUM_JOINTS, PARENTS, RIGHT_FOOT_JOINTS};
use maskcontrol_motion::ControlTargets;
use serde::{Deserialize, Serialize};

use crate::lbfgs::minimize_lbfgs;
use crate::objective::{bone_lengths, host, Objective};
use crate::stage::{Evaluated, Progress, StageReport};
use crate::{LbfgsSettings, OptimizationConfig, Weights};

/// What the body stage does.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BodySettings {
    /// One length per bone for the whole motion.
    pub rigid: bool,
    /// The feet hold still where the decoded contacts put them down.
    pub foot_lock: bool,
    /// L-BFGS passes at most (each a forward and backward of the joints alone, no decoder).
    pub iters: usize,
    /// Weight of the motion's own jerk (its mean square, in units of [`JERK_SCALE`]): 0 leaves
    /// the optimisation's high-frequency wobble; [`BODY_SMOOTHNESS`] brings the jerk to the
    /// data's (docs/results/realism.md, "Smoothness").
    pub smoothness: f64,
}

/// The jerk term's unit: (1000 m/s³)², so that weight 1 makes a motion shaking at the data's
/// jerk (60-100 m/s³) cost about as much as a target 1 mm off.
pub const JERK_SCALE: f64 = 1e-6;

/// The stage's default budget (docs/results/realism.md).
pub const BODY_ITERS: usize = 150;
/// The default weight of the motion's jerk: the data's jerk on val and test at +0.001 FID
/// (docs/results/realism.md, "Smoothness").
pub const BODY_SMOOTHNESS: f64 = 0.03;

impl Default for BodySettings {
    fn default() -> Self {
        Self { rigid: true, foot_lock: true, iters: BODY_ITERS, smoothness: BODY_SMOOTHNESS }
    }
}

impl BodySettings {
    /// The stage off: the decoded joints as they are.
    pub fn off() -> Self {
        Self { rigid: false, foot_lock: false, iters: 0, smoothness: 0.0 }
    }

    pub fn is_on(&self) -> bool {
        (self.rigid || self.foot_lock) && self.iters > 0
    }
}

/// The targets' weight in this stage (the targeted joints where they came in, under no
/// Logits Optimization), over the request's: a target wins over a plant.
pub const TARGET_BOOST: f64 = 100.0;

/// Weight of the foot plants, beside the targets' 1 (both mean squared metres).
pub const FOOT_WEIGHT: f64 = 1.0;
/// Weight of the mean squared distance to the decoded joints.
pub const KEEP_WEIGHT: f64 = 0.1;
/// Weight of the mean squared second difference (m per frame²) of the change.
pub const SMOOTH_WEIGHT: f64 = 10.0;
/// A foot joint plants only slower than this (m/s, horizontal, in the decoded motion): the
/// decoded contact is on through most of a gliding walk's swing.
pub const PLANT_SPEED: f64 = 0.5;
/// The peak height (m) a swinging toe is lifted to at least, over a half sine between its
/// plants: the data's walking toes peak at 11 cm, decoded ones at 5-8 (issue 38). Chosen on
/// 30 validation clips (pelvis, `accurate`) over 0.08 / 0.10 / 0.11: skating 0.125 / 0.093 /
/// 0.086 against the ground truth's 0.087, FID 0.198 / 0.203 / 0.207 (docs/results/realism.md).
pub const SWING_HEIGHT: f64 = 0.10;
/// A toe's travel (m) between plants that counts as a step (and is lifted).
pub const STEP_LENGTH: f64 = 0.1;
/// HumanML3D's frame rate.
const FPS: f64 = 20.0;
/// A foot joint counts as down only below this height (m): ankles, then toes. Above it the
/// decoded contact is not believed (HumanML3D's contact label is a speed test alone).
pub const CONTACT_GATE: [f64; 2] = [0.16, 0.06];
/// The highest a planted ankle and toe stand (m): the 95th percentile of the data's contact
/// frames (600 Bandai-Namco clips in HumanML3D's skeleton: ankles 0.124-0.130, toes 0.022-0.024).
pub const CONTACT_HEIGHT: [f64; 2] = [0.13, 0.025];

/// The foot joints in the order of the contact features, with their kind (0 ankle, 1 toe).
const FEET: [(usize, usize); 4] =
    [(LEFT_FOOT_JOINTS[0], 0), (LEFT_FOOT_JOINTS[1], 1), (RIGHT_FOOT_JOINTS[0], 0), (RIGHT_FOOT_JOINTS[1], 1)];

/// Joints with three children; each gets a frame.
const FRAMED: [usize; 2] = [0, 9];

/// The joints whose bone swings alone (their parent has one child): the others hang off a frame.
fn swung() -> Vec<usize> {
    (1..NUM_JOINTS).filter(|j| !FRAMED.contains(&(PARENTS[*j] as usize))).collect()
}

/// A framed joint's (primary child, the two children whose difference is the secondary
/// direction), as `maskcontrol_motion::rig` builds its frames.
fn frame_children(joint: usize) -> (usize, usize, usize) {
    match joint {
        0 => (3, 1, 2),
        9 => (12, 13, 14),
        _ => unreachable!("only the pelvis and spine3 have frames"),
    }
}

type V3 = [f64; 3];

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn distance(a: V3, b: V3) -> f64 {
    dot(sub(a, b), sub(a, b)).sqrt()
}
fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn unit(a: V3) -> V3 {
    let n = dot(a, a).sqrt().max(1e-12);
    a.map(|v| v / n)
}
/// The columns `(e1, e2, e3)` of the frame of `primary` and `secondary` (Gram-Schmidt).
fn frame(primary: V3, secondary: V3) -> [V3; 3] {
    let e1 = unit(primary);
    let e2 = unit(cross(e1, secondary));
    [e1, e2, cross(e2, e1)]
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        0.0
    } else {
        v[v.len() / 2]
    }
}

/// One batch's decoded joints on the host, `[b][frame][joint]`.
struct Decoded {
    joints: Vec<Vec<[V3; NUM_JOINTS]>>,
    lengths: Vec<usize>,
}

impl Decoded {
    fn new(joints: &Tensor<4>, lengths: &[usize]) -> Self {
        let [b, f, _, _] = joints.dims();
        let v = host(joints.clone());
        let at = |k: usize, t: usize, j: usize| -> V3 { std::array::from_fn(|i| v[((k * f + t) * NUM_JOINTS + j) * 3 + i] as f64) };
        let joints = (0..b).map(|k| (0..f).map(|t| std::array::from_fn(|j| at(k, t, j))).collect()).collect();
        Decoded { joints, lengths: lengths.iter().map(|l| (*l).clamp(1, f)).collect() }
    }

    /// Each joint's bone length, its median over sample `k`'s frames (0 for the root); where
    /// `pinned` gives a bone its length (both ends targeted over most of the motion), that one.
    fn bone_lengths(&self, k: usize, pinned: &Pinned) -> [f64; NUM_JOINTS] {
        let frames = &self.joints[k][..self.lengths[k]];
        std::array::from_fn(|j| match (j, pinned.length(k, j, self.lengths[k])) {
            (0, _) => 0.0,
            (_, Some(l)) => l,
            _ => median(frames.iter().map(|p| distance(p[j], p[PARENTS[j] as usize])).collect()),
        })
    }

    /// The frame of `joint` in pose `p`.
    fn frame_at(p: &[V3; NUM_JOINTS], joint: usize) -> [V3; 3] {
        let (up, a, b) = frame_children(joint);
        frame(sub(p[up], p[joint]), sub(p[a], p[b]))
    }

    /// A framed joint's children's offsets in its frame: the direction of their mean over the
    /// motion, at the median length.
    fn local_offsets(&self, k: usize, lengths: &[f64; NUM_JOINTS]) -> [V3; NUM_JOINTS] {
        let frames = &self.joints[k][..self.lengths[k]];
        let mut out = [[0.0; 3]; NUM_JOINTS];
        for joint in FRAMED {
            for child in (1..NUM_JOINTS).filter(|c| PARENTS[*c] as usize == joint) {
                let mut mean = [0.0; 3];
                for p in frames {
                    let e = Self::frame_at(p, joint);
                    let d = sub(p[child], p[joint]);
                    (0..3).for_each(|i| mean[i] += dot(e[i], d));
                }
                out[child] = unit(mean).map(|v| v * lengths[child]);
            }
        }
        out
    }

    /// The parametrisation's start `[b, frames, 3 + 6 * 2 + 3 * swung]`: the decoded root, frame
    /// vectors and bone directions.
    fn start(&self) -> Vec<f32> {
        let swung = swung();
        let mut x = Vec::new();
        for sample in &self.joints {
            for p in sample {
                x.extend(p[0].map(|v| v as f32));
                for joint in FRAMED {
                    let (up, a, b) = frame_children(joint);
                    x.extend(sub(p[up], p[joint]).map(|v| v as f32));
                    x.extend(sub(p[a], p[b]).map(|v| v as f32));
                }
                for j in &swung {
                    x.extend(sub(p[*j], p[PARENTS[*j] as usize]).map(|v| v as f32));
                }
            }
        }
        x
    }

    /// Runs of `true` in `v` as `(start, end)` ranges.
    fn runs(v: &[bool]) -> Vec<(usize, usize)> {
        let mut out = vec![];
        let mut t = 0;
        while t < v.len() {
            if v[t] {
                let end = (t..v.len()).find(|u| !v[*u]).unwrap_or(v.len());
                out.push((t, end));
                t = end;
            } else {
                t += 1;
            }
        }
        out
    }

    /// Where the feet plant and where the toes swing (see [`Feet`]).
    fn feet(&self, contacts: &[f32], frames: usize) -> Feet {
        let b = self.joints.len();
        let mut feet = Feet {
            anchors: vec![0f32; b * frames * NUM_JOINTS * 3],
            planted: vec![0f32; b * frames * NUM_JOINTS],
            lift: vec![0f32; b * frames * NUM_JOINTS],
            lifted: vec![0f32; b * frames * NUM_JOINTS],
        };
        for (k, sample) in self.joints.iter().enumerate() {
            let len = self.lengths[k];
            for (c, (joint, kind)) in FEET.iter().enumerate() {
                // Horizontal speed (m/s) into the next frame (the last frame keeps the one before).
                let speed: Vec<f64> = (0..len)
                    .map(|t| {
                        let (a, z) = if t + 1 < len { (t, t + 1) } else { (t.saturating_sub(1), t) };
                        let d = sub(sample[z][*joint], sample[a][*joint]);
                        (d[0] * d[0] + d[2] * d[2]).sqrt() * FPS
                    })
                    .collect();
                let down: Vec<bool> = (0..len)
                    .map(|t| {
                        contacts[(k * frames + t) * 4 + c] > 0.5 && sample[t][*joint][1] < CONTACT_GATE[*kind] && speed[t] < PLANT_SPEED
                    })
                    .collect();
                let plants: Vec<(usize, usize)> = Self::runs(&down).into_iter().filter(|(s, e)| e - s >= 2).collect();
                for (s, e) in &plants {
                    let n = (e - s) as f64;
                    let mean: V3 = std::array::from_fn(|i| sample[*s..*e].iter().map(|p| p[*joint][i]).sum::<f64>() / n);
                    let anchor = [mean[0], mean[1].clamp(0.0, CONTACT_HEIGHT[*kind]), mean[2]];
                    for u in *s..*e {
                        let at = (k * frames + u) * NUM_JOINTS + joint;
                        feet.planted[at] = 1.0;
                        feet.anchors[at * 3..at * 3 + 3].copy_from_slice(&anchor.map(|v| v as f32));
                    }
                }
                // The toes' swings: the frames between two plants (or a plant and an end) over
                // which the toe travels a step, lifted over a half sine.
                if *kind != 1 {
                    continue;
                }
                let free: Vec<bool> = (0..len).map(|t| !plants.iter().any(|(s, e)| (*s..*e).contains(&t))).collect();
                for (s, e) in Self::runs(&free) {
                    let travel: f64 = speed[s..e].iter().sum::<f64>() / FPS;
                    if e - s < 3 || travel < STEP_LENGTH {
                        continue;
                    }
                    for u in s..e {
                        let phase = std::f64::consts::PI * (u - s + 1) as f64 / (e - s + 1) as f64;
                        let at = (k * frames + u) * NUM_JOINTS + joint;
                        feet.lift[at] = (SWING_HEIGHT * phase.sin()) as f32;
                        feet.lifted[at] = 1.0;
                    }
                }
            }
        }
        feet
    }
}

/// The targets on the host, for the bones they pin.
struct Pinned {
    positions: Vec<f32>,
    mask: Vec<bool>,
    frames: usize,
}

impl Pinned {
    fn new(targets: &ControlTargets) -> Self {
        let mask = host(targets.weights()).into_iter().map(|w| w > 0.5).collect();
        Pinned { positions: host(targets.positions.clone()), mask, frames: targets.frames() }
    }

    /// Bone `j`'s length in sample `k`'s targets (its first `len` frames): the median distance
    /// between the two ends where both are targeted, when they are on at least half the frames
    /// (a timeline's stitched motion, an edit's kept joints). Why: a rigid body meets targets
    /// that pin both ends of a bone only at the targets' length; a bone pinned at a frame or
    /// two keeps the motion's own (a request beyond a body should not stretch the skeleton).
    fn length(&self, k: usize, j: usize, len: usize) -> Option<f64> {
        if j == 0 {
            return None;
        }
        let parent = PARENTS[j] as usize;
        let at = |t: usize, joint: usize| (k * self.frames + t) * NUM_JOINTS + joint;
        let point = |t: usize, joint: usize| -> V3 { std::array::from_fn(|i| self.positions[at(t, joint) * 3 + i] as f64) };
        let both: Vec<f64> = (0..len)
            .filter(|&t| self.mask[at(t, j)] && self.mask[at(t, parent)])
            .map(|t| distance(point(t, j), point(t, parent)))
            .collect();
        (2 * both.len() >= len.max(1)).then(|| median(both))
    }
}

/// The feet's goals, on the host: flat `[b, frames, 22(, 3)]`.
struct Feet {
    /// Where a planted joint stands, and 1 where it is planted.
    anchors: Vec<f32>,
    planted: Vec<f32>,
    /// The least height of a swinging toe, and 1 where it swings.
    lift: Vec<f32>,
    lifted: Vec<f32>,
}

/// The rigid body's constants on a device: bone lengths, framed children's offsets, frame 0's
/// root.
struct RigidBody {
    /// `[b, 1, 22]`.
    lengths: Tensor<3>,
    /// `[b, 1, 22 * 3]`: the offsets of the framed joints' children in their frames.
    offsets: Tensor<3>,
    /// `[1, frames, 3]`: 0 on frame 0's horizontal coordinates, 1 elsewhere.
    free: Tensor<3>,
    /// `[b, frames, 3]`: the decoded root (frame 0 keeps its horizontal position).
    root: Tensor<3>,
}

fn normalize(v: Tensor<3>) -> Tensor<3> {
    let n = v.clone().square().sum_dim(2).clamp_min(1e-12).sqrt();
    v / n
}

fn cross_t(a: Tensor<3>, b: Tensor<3>) -> Tensor<3> {
    let c = |t: &Tensor<3>, i: usize| t.clone().narrow(2, i, 1);
    Tensor::cat(
        vec![
            c(&a, 1) * c(&b, 2) - c(&a, 2) * c(&b, 1),
            c(&a, 2) * c(&b, 0) - c(&a, 0) * c(&b, 2),
            c(&a, 0) * c(&b, 1) - c(&a, 1) * c(&b, 0),
        ],
        2,
    )
}

impl RigidBody {
    fn new(decoded: &Decoded, pinned: &Pinned, frames: usize, device: &Device) -> Self {
        let b = decoded.joints.len();
        let (mut lengths, mut offsets) = (Vec::new(), Vec::new());
        for k in 0..b {
            let l = decoded.bone_lengths(k, pinned);
            lengths.extend(l.map(|v| v as f32));
            offsets.extend(decoded.local_offsets(k, &l).iter().flatten().map(|v| *v as f32));
        }
        let free: Vec<f32> = (0..frames).flat_map(|t| if t == 0 { [0.0, 1.0, 0.0] } else { [1.0; 3] }).collect();
        let root: Vec<f32> = decoded.joints.iter().flat_map(|s| s.iter().flat_map(|p| p[0].map(|v| v as f32))).collect();
        RigidBody {
            lengths: Tensor::from_data(TensorData::new(lengths, [b, 1, NUM_JOINTS]), device),
            offsets: Tensor::from_data(TensorData::new(offsets, [b, 1, NUM_JOINTS * 3]), device),
            free: Tensor::from_data(TensorData::new(free, [1, frames, 3]), device),
            root: Tensor::from_data(TensorData::new(root, [b, frames, 3]), device),
        }
    }

    fn autodiff(&self) -> Self {
        RigidBody {
            lengths: self.lengths.clone().autodiff(),
            offsets: self.offsets.clone().autodiff(),
            free: self.free.clone().autodiff(),
            root: self.root.clone().autodiff(),
        }
    }

    /// The joints `[b, frames, 22, 3]` of the parametrisation `x` `[b, frames, 60]`: forward
    /// kinematics down the tree, every child at its bone's length from its parent.
    fn joints(&self, x: Tensor<3>) -> Tensor<4> {
        let part = |at: usize, n: usize| x.clone().narrow(2, at, n);
        let root = self.root.clone() + (part(0, 3) - self.root.clone()) * self.free.clone();
        let frames: Vec<[Tensor<3>; 3]> = (0..FRAMED.len())
            .map(|i| {
                let e1 = normalize(part(3 + 6 * i, 3));
                let e2 = normalize(cross_t(e1.clone(), part(6 + 6 * i, 3)));
                let e3 = cross_t(e2.clone(), e1.clone());
                [e1, e2, e3]
            })
            .collect();
        let swung = swung();
        let mut p: Vec<Tensor<3>> = Vec::with_capacity(NUM_JOINTS);
        p.push(root);
        for (j, parent) in PARENTS.iter().enumerate().skip(1) {
            let parent = *parent as usize;
            let bone = match FRAMED.iter().position(|f| *f == parent) {
                Some(i) => {
                    let o = |a: usize| self.offsets.clone().narrow(2, j * 3 + a, 1);
                    frames[i][0].clone() * o(0) + frames[i][1].clone() * o(1) + frames[i][2].clone() * o(2)
                }
                None => {
                    let s = swung.iter().position(|w| *w == j).expect("a swung joint");
                    normalize(part(15 + 3 * s, 3)) * self.lengths.clone().narrow(2, j, 1)
                }
            };
            p.push(p[parent].clone() + bone);
        }
        Tensor::stack(p, 2)
    }
}

/// Make `joints` `[b, frames, 22, 3]` (HumanML3D's canonical frame, as `recover_from_ric` gives
/// them) rigid and their feet planted where `contacts` `[b, frames, 4]` (the decoded foot-contact
/// features) put them down, keeping `objective` (see the module doc). Returns the new joints and
/// what the stage did; with the stage off, the joints unchanged.
pub fn settle_body(
    joints: Tensor<4>,
    contacts: Tensor<3>,
    objective: &Objective,
    settings: &BodySettings,
    config: &OptimizationConfig,
    progress: Progress,
) -> (Tensor<4>, StageReport) {
    let [b, frames, j, _] = joints.dims();
    assert_eq!(j, NUM_JOINTS, "joints [b, frames, 22, 3]");
    if !settings.is_on() {
        return (joints, StageReport::default());
    }
    let joints = joints.detach();
    let device = joints.device();
    let decoded = Decoded::new(&joints, &objective.lengths);
    let mut feet = decoded.feet(&host(contacts), frames);
    if !settings.foot_lock {
        [&mut feet.planted, &mut feet.lifted].into_iter().for_each(|w| w.iter_mut().for_each(|v| *v = 0.0));
    }
    let tape = |t: Tensor<4>| t.autodiff();
    let per_joint = |v: Vec<f32>| {
        tape(Tensor::<3>::from_data(TensorData::new(v, [b, frames, NUM_JOINTS]), &device).reshape([b, frames, NUM_JOINTS, 1]))
    };
    let anchors = tape(Tensor::from_data(TensorData::new(feet.anchors, [b, frames, NUM_JOINTS, 3]), &device));
    let (plant, lift, lifted) = (per_joint(feet.planted), per_joint(feet.lift), per_joint(feet.lifted));
    let count =
        |w: &Tensor<4>, per: f64| w.clone().reshape([b, frames * NUM_JOINTS]).sum_dim(1).reshape([b]).mul_scalar(per).clamp_min(1.0);
    let (plant_count, lift_count) = (count(&plant, 3.0), count(&lifted, 1.0));
    let valid = tape(objective.frame_weights(frames, &device).reshape([b, frames, 1, 1]));
    let valid_count = valid.clone().reshape([b, frames]).sum_dim(1).reshape([b]);
    let decoded_joints = tape(joints.clone());
    let decoded_bones = bone_lengths(&joints).autodiff();
    // The feet stay above the floor whatever the request says; the bones are the
    // parametrisation's (rigid) or kept at their decoded lengths.
    // The targeted joints: on their targets after Logits Optimization (which leaves them a few
    // millimetres off, up to centimetres under thousands of dense targets); with `--preset off`
    // where the regularizer or the text put them, so that the stage adds no control and `off`
    // still measures the regularizer alone.
    let held = match config.is_off() {
        true => ControlTargets::new(joints.clone(), objective.targets.mask.clone()),
        false => objective.targets.clone(),
    };
    let stage_objective = Objective {
        targets: held,
        floor: vec![true; b],
        weights: objective
            .weights
            .iter()
            .map(|w| Weights { bones: 0.0, floor: w.floor.max(1.0), targets: w.targets * TARGET_BOOST, ..*w })
            .collect(),
        ..objective.clone()
    };
    let rigid = RigidBody::new(&decoded, &Pinned::new(&objective.targets), frames, &device);
    let taped_rigid = rigid.autodiff();
    let to_joints = |x: Tensor<3>, body: &RigidBody| match settings.rigid {
        true => body.joints(x),
        false => x.reshape([b, frames, NUM_JOINTS, 3]),
    };
    let pass = |x: Tensor<3>| {
        let leaf = x.autodiff().require_grad();
        let p = to_joints(leaf.clone(), &taped_rigid);
        let evaluation = stage_objective.evaluate(p.clone());
        let per_sample = |t: Tensor<4>| {
            let [_, f, n, d] = t.dims();
            t.reshape([b, f * n * d]).sum_dim(1).reshape([b])
        };
        let planted = per_sample((p.clone() - anchors.clone()).square() * plant.clone()) / plant_count.clone();
        let height = p.clone().narrow(3, 1, 1);
        let swing = per_sample((lift.clone() - height).clamp_min(0.0).square() * lifted.clone()) / lift_count.clone();
        let feet = planted + swing;
        let change = p.clone() - decoded_joints.clone();
        let keep = per_sample(change.clone().square() * valid.clone()) / (valid_count.clone() * (NUM_JOINTS * 3) as f64).clamp_min(1.0);
        let accel = change.clone().narrow(1, 2, frames - 2) - change.clone().narrow(1, 1, frames - 2).mul_scalar(2.0)
            + change.narrow(1, 0, frames - 2);
        let smooth = per_sample(accel.square() * valid.clone().narrow(1, 2, frames - 2))
            / (valid_count.clone() * (NUM_JOINTS * 3) as f64).clamp_min(1.0);
        let mut loss = evaluation.loss + feet * FOOT_WEIGHT + keep * KEEP_WEIGHT + smooth * SMOOTH_WEIGHT;
        if settings.smoothness > 0.0 && frames > 3 {
            let jerk = third_difference(p.clone()).mul_scalar(FPS.powi(3));
            let jerk = per_sample(jerk.square() * valid.clone().narrow(1, 3, frames - 3))
                / (valid_count.clone() * (NUM_JOINTS * 3) as f64).clamp_min(1.0);
            loss = loss + jerk * (settings.smoothness * JERK_SCALE);
        }
        if !settings.rigid {
            let bone_weights: Vec<f32> = objective.weights.iter().map(|w| w.bones as f32).collect();
            let bone_weights = Tensor::<1>::from_data(TensorData::new(bone_weights, [b]), &device).autodiff();
            loss = loss + stage_objective.bone_deviation(&p, decoded_bones.clone()) * bone_weights;
        }
        let losses = host(loss.clone());
        let grads = loss.sum().backward();
        let gradient = leaf.grad(&grads).expect("the joints depend on the parametrisation");
        Evaluated { losses, terms: evaluation.terms, gradient }
    };
    let start = match settings.rigid {
        true => Tensor::<3>::from_data(TensorData::new(decoded.start(), [b, frames, 15 + 3 * swung().len()]), &device),
        false => joints.clone().reshape([b, frames, NUM_JOINTS * 3]),
    };
    let lbfgs = LbfgsSettings { first_step: 0.01, ..config.lbfgs.unwrap_or_default() };
    // Every pass runs: the plants and the smoothness have no tolerance to stop at.
    let run = OptimizationConfig { tolerance: None, ..*config };
    let (x, report) = minimize_lbfgs(start, settings.iters, &run, &lbfgs, &stage_objective, pass, progress);
    (to_joints(x, &rigid), report)
}

/// `x[t + 3] - 3 x[t + 2] + 3 x[t + 1] - x[t]` along the frames (dimension 1).
fn third_difference(x: Tensor<4>) -> Tensor<4> {
    let f = x.dims()[1];
    let at = |k: usize| x.clone().narrow(1, k, f - 3);
    at(3) - at(2).mul_scalar(3.0) + at(1).mul_scalar(3.0) - at(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Preset;

    /// A walk-like motion of `frames` frames: HumanML3D's rest pose moving forward 1 cm per
    /// frame, every other bone stretched by up to 6 % from frame to frame, the toes sliding
    /// 1 cm above the floor.
    fn stretchy(frames: usize) -> Vec<f32> {
        use maskcontrol_motion::skeleton::{HUMANML3D_BONE_LENGTHS, RAW_OFFSETS};
        let mut rest = [[0.0; 3]; NUM_JOINTS];
        for j in 1..NUM_JOINTS {
            let d = unit(RAW_OFFSETS[j]);
            rest[j] = std::array::from_fn(|i| rest[PARENTS[j] as usize][i] + d[i] * HUMANML3D_BONE_LENGTHS[j]);
        }
        let lift = 0.01 - rest[10][1].min(rest[11][1]);
        let mut v = Vec::new();
        for t in 0..frames {
            let stretch = 1.0 + 0.06 * ((t as f64) * 0.7).sin();
            let mut pose = [[0.0; 3]; NUM_JOINTS];
            pose[0] = [0.0, lift, 0.01 * t as f64];
            for j in 1..NUM_JOINTS {
                let p = PARENTS[j] as usize;
                let s = if j % 2 == 0 { stretch } else { 1.0 };
                pose[j] = std::array::from_fn(|i| pose[p][i] + (rest[j][i] - rest[p][i]) * s);
            }
            v.extend(pose.iter().flatten().map(|x| *x as f32));
        }
        v
    }

    fn range_of_bones(joints: &Tensor<4>) -> f32 {
        let l = bone_lengths(joints);
        (l.clone().max_dim(1) - l.min_dim(1)).max().into_scalar::<f32>()
    }

    #[test]
    fn the_body_comes_back_rigid_with_its_target_and_its_planted_foot() {
        let device = Device::flex();
        let frames = 30;
        let joints = Tensor::<4>::from_data(TensorData::new(stretchy(frames), [1, frames, NUM_JOINTS, 3]), &device);
        assert!(range_of_bones(&joints) > 0.02, "the input stretches");
        // The right wrist on a target at frame 15 (where the motion has it, as after Logits
        // Optimization); the left toe down over frames 5..20 (the contact feature on) while it
        // slides with the body.
        let mut p = vec![0f32; frames * NUM_JOINTS * 3];
        let mut m = vec![false; frames * NUM_JOINTS];
        let wrist = host(joints.clone().slice([0..1, 15..16, 21..22, 0..3]));
        let goal = [wrist[0], wrist[1], wrist[2]];
        p[(15 * NUM_JOINTS + 21) * 3..][..3].copy_from_slice(&goal);
        m[15 * NUM_JOINTS + 21] = true;
        let targets = ControlTargets::new(
            Tensor::from_data(TensorData::new(p, [1, frames, NUM_JOINTS, 3]), &device),
            Tensor::from_data(TensorData::new(m, [1, frames, NUM_JOINTS]), &device),
        );
        let objective = Objective::targets(targets, vec![frames]);
        let contacts: Vec<f32> = (0..frames).flat_map(|t| [0.0, if (5..20).contains(&t) { 1.0 } else { 0.0 }, 0.0, 0.0]).collect();
        let contacts = Tensor::<3>::from_data(TensorData::new(contacts, [1, frames, 4]), &device);
        let config = OptimizationConfig::preset(Preset::Accurate);
        let settings = BodySettings { iters: 400, ..BodySettings::default() };
        let (settled, report) = settle_body(joints.clone(), contacts, &objective, &settings, &config, &mut |_| {});
        assert!(range_of_bones(&settled) < 1e-4, "rigid: {}", range_of_bones(&settled));
        assert!(report.terms[0].worst_target_m < 0.01, "the target holds: {:?}", report.terms[0]);
        let held = host(settled.clone().slice([0..1, 15..16, 21..22, 0..3]));
        assert!((0..3).map(|i| (held[i] - goal[i]).powi(2)).sum::<f32>().sqrt() < 0.01, "{held:?} {goal:?}");
        let toe = host(settled.clone().slice([0..1, 5..20, 10..11, 0..3]));
        let drift = toe.chunks(3).map(|q| ((q[0] - toe[0]).powi(2) + (q[2] - toe[2]).powi(2)).sqrt()).fold(0f32, f32::max);
        assert!(drift < 0.01, "the planted toe holds its place: {drift} m");
        let before = host(joints.slice([0..1, 5..20, 10..11, 0..3]));
        let slid = ((before[42] - before[0]).powi(2) + (before[44] - before[2]).powi(2)).sqrt();
        assert!(slid > 0.12, "it slid {slid} m before");
        let first = host(settled.slice([0..1, 0..1, 0..1, 0..3]));
        assert!(first[0].abs() < 1e-6 && first[2].abs() < 1e-6, "frame 0's root kept: {first:?}");
    }

    #[test]
    fn off_is_the_identity() {
        let device = Device::flex();
        let joints = Tensor::<4>::from_data(TensorData::new(stretchy(8), [1, 8, NUM_JOINTS, 3]), &device);
        let objective = Objective::targets(
            ControlTargets::new(
                Tensor::zeros([1, 8, NUM_JOINTS, 3], &device),
                Tensor::<3>::zeros([1, 8, NUM_JOINTS], &device).equal_elem(1.0),
            ),
            vec![8],
        );
        let (same, _) = settle_body(
            joints.clone(),
            Tensor::zeros([1, 8, 4], &device),
            &objective,
            &BodySettings::off(),
            &OptimizationConfig::off(),
            &mut |_| {},
        );
        assert_eq!((same - joints).abs().max().into_scalar::<f32>(), 0.0);
    }

    #[test]
    fn smoothness_takes_the_shake_out() {
        let device = Device::flex();
        let frames = 24;
        // The walk-like motion with every joint shaking 1 cm from frame to frame.
        let v: Vec<f32> = stretchy(frames)
            .iter()
            .enumerate()
            .map(|(i, x)| x + if (i / (NUM_JOINTS * 3)).is_multiple_of(2) { 0.01 } else { -0.01 })
            .collect();
        let joints = Tensor::<4>::from_data(TensorData::new(v, [1, frames, NUM_JOINTS, 3]), &device);
        let objective = Objective::targets(
            ControlTargets::new(
                Tensor::zeros([1, frames, NUM_JOINTS, 3], &device),
                Tensor::<3>::zeros([1, frames, NUM_JOINTS], &device).equal_elem(1.0),
            ),
            vec![frames],
        );
        let jerk = |smoothness: f64| {
            let settings = BodySettings { iters: 60, smoothness, ..BodySettings::default() };
            let contacts = Tensor::zeros([1, frames, 4], &device);
            let (out, _) = settle_body(joints.clone(), contacts, &objective, &settings, &OptimizationConfig::off(), &mut |_| {});
            third_difference(out).abs().mean().into_scalar::<f32>()
        };
        let (rough, smooth) = (jerk(0.0), jerk(1.0));
        assert!(smooth < 0.3 * rough, "jerk {rough} -> {smooth}");
    }
}
