//! What the optimisation minimises (reference §6.1 and §6.5): target positions, obstacles and
//! the floor, each a per-sample term with a weight.

use burn::prelude::*;
use burn::tensor::TensorData;
use maskcontrol_motion::skeleton::{HUMANML3D_BONE_LENGTHS, LEFT_FOOT_JOINTS, NUM_JOINTS, PARENTS, RIGHT_FOOT_JOINTS};
use maskcontrol_motion::ControlTargets;
use serde::{Deserialize, Serialize};

/// A tensor's values on the host.
pub(crate) fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.detach().into_data().convert::<f32>().try_to_vec::<f32>().expect("floats")
}

/// A sphere the chosen joints stay outside (reference §6.5's obstacles).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sphere {
    pub center: [f32; 3],
    pub radius: f32,
    /// HumanML3D joint indices.
    pub joints: Vec<usize>,
}

/// The length of each bone (joint to parent) `[b, frames, 21]` of joints `[b, frames, 22, 3]`.
pub(crate) fn bone_lengths(joints: &Tensor<4>) -> Tensor<3> {
    let [b, f, j, _] = joints.dims();
    let parents: Vec<i64> = PARENTS[1..].iter().map(|p| *p as i64).collect();
    let index = Tensor::<1, Int>::from_data(TensorData::new(parents, [j - 1]), &joints.device());
    let children = joints.clone().narrow(2, 1, j - 1);
    (children - joints.clone().select(2, index)).square().sum_dim(3).clamp_min(1e-12).sqrt().reshape([b, f, j - 1])
}

/// The weight of each term in the summed loss.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Weights {
    pub targets: f64,
    pub obstacles: f64,
    pub floor: f64,
    /// Keeps the bones at HumanML3D's lengths. The decoded skeleton is not rigid, and without
    /// this term the optimisation reaches a target partly by stretching the limbs towards it
    /// (the reference has no such term).
    pub bones: f64,
}

impl Default for Weights {
    fn default() -> Self {
        Self { targets: 1.0, obstacles: 1.0, floor: 1.0, bones: 1.0 }
    }
}

/// One batch's objective. Joints are `[b, frames, 22, 3]` on the generation canvas; frames at
/// or beyond a sample's length count for nothing.
#[derive(Clone, Debug)]
pub struct Objective {
    pub targets: ControlTargets,
    /// Per sample.
    pub obstacles: Vec<Vec<Sphere>>,
    /// Per sample: keep the feet (ankles and toes) at or above `y = 0`.
    pub floor: Vec<bool>,
    /// Per sample.
    pub weights: Vec<Weights>,
    /// Frames of each sample.
    pub lengths: Vec<usize>,
}

/// Each term's value per sample (metres² for the targets, metres for the others), and the
/// largest target distance.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TermValues {
    pub targets: f64,
    pub obstacles: f64,
    pub floor: f64,
    /// Mean squared deviation of the bone lengths from HumanML3D's (m²).
    pub bones: f64,
    /// The largest distance (m) between a target and its joint; 0 without targets.
    pub worst_target_m: f64,
    /// The mean distance (m) over the targets; 0 without targets.
    pub mean_target_m: f64,
}

/// The per-sample loss `[b]` and what it is made of.
pub struct Evaluation {
    pub loss: Tensor<1>,
    pub terms: Vec<TermValues>,
}

impl Objective {
    /// Targets only, unit weights, no obstacles or floor.
    pub fn targets(targets: ControlTargets, lengths: Vec<usize>) -> Self {
        let b = lengths.len();
        Self { targets, obstacles: vec![vec![]; b], floor: vec![false; b], weights: vec![Weights::default(); b], lengths }
    }

    pub fn batch(&self) -> usize {
        self.lengths.len()
    }

    /// Whether sample `k` has anything to optimise.
    pub fn is_active(&self, k: usize, has_targets: bool) -> bool {
        has_targets || !self.obstacles[k].is_empty() || self.floor[k]
    }

    /// Which samples have at least one target.
    pub fn has_targets(&self) -> Vec<bool> {
        let [b, f, j] = self.targets.mask.dims();
        let counts = self.targets.mask.clone().int().reshape([b, f * j]).sum_dim(1);
        counts.into_data().convert::<i64>().try_to_vec::<i64>().expect("ints").into_iter().map(|c| c > 0).collect()
    }

    /// `[b, frames]` 1 inside each sample's length.
    pub(crate) fn frame_weights(&self, frames: usize, device: &Device) -> Tensor<2> {
        let v: Vec<f32> = self.lengths.iter().flat_map(|l| (0..frames).map(move |f| if f < *l { 1.0 } else { 0.0 })).collect();
        Tensor::from_data(TensorData::new(v, [self.batch(), frames]), device)
    }

    /// `L_b = sum M (P - G)^2 / max(1, 3 sum M)` per sample (reference §6.1), and the largest
    /// and the mean target distance per sample.
    fn target_term(&self, joints: &Tensor<4>) -> (Tensor<1>, Tensor<1>, Tensor<1>) {
        let [b, f, j, _] = joints.dims();
        let device = joints.device();
        let targets = self.targets.to_device(&device);
        let w = targets.weights();
        let sq = (joints.clone() - targets.positions.clone()).square() * w.clone();
        let count = w.clone().detach().reshape([b, f * j]).sum_dim(1).reshape([b]);
        let loss = sq.clone().reshape([b, f * j * 3]).sum_dim(1).reshape([b]) / (count.clone() * 3.0).clamp_min(1.0);
        let distance = sq.detach().sum_dim(3).sqrt().reshape([b, f * j]);
        let mean = distance.clone().sum_dim(1).reshape([b]) / count.clamp_min(1.0);
        (loss, distance.max_dim(1).reshape([b]), mean)
    }

    /// Mean over (valid frame, listed joint, obstacle) of `max(0, r - |p - c|)` per sample
    /// (reference §6.5's penalty, summed over the sample's spheres).
    fn obstacle_term(&self, joints: &Tensor<4>) -> Tensor<1> {
        let [b, f, j, _] = joints.dims();
        let device = joints.device();
        let k = self.obstacles.iter().map(Vec::len).max().unwrap_or(0);
        if k == 0 {
            return Tensor::zeros([b], &device);
        }
        let (mut centers, mut radii, mut listed) = (vec![0f32; b * k * 3], vec![0f32; b * k], vec![0f32; b * k * j]);
        for (s, spheres) in self.obstacles.iter().enumerate() {
            for (o, sphere) in spheres.iter().enumerate() {
                centers[(s * k + o) * 3..(s * k + o + 1) * 3].copy_from_slice(&sphere.center);
                radii[s * k + o] = sphere.radius;
                for joint in &sphere.joints {
                    listed[(s * k + o) * j + joint] = 1.0;
                }
            }
        }
        let centers = Tensor::<5>::from_data(TensorData::new(centers, [b, 1, k, 1, 3]), &device);
        let radii = Tensor::<4>::from_data(TensorData::new(radii, [b, 1, k, 1]), &device);
        let listed = Tensor::<4>::from_data(TensorData::new(listed, [b, 1, k, j]), &device);
        let p = joints.clone().unsqueeze_dim::<5>(2); // [b, f, 1, j, 3]
        let distance = (p - centers).square().sum_dim(4).reshape([b, f, k, j]).clamp_min(1e-12).sqrt();
        let penalty = (radii - distance).clamp_min(0.0);
        let w = listed * self.frame_weights(f, &device).reshape([b, f, 1, 1]);
        let count = w.clone().reshape([b, f * k * j]).sum_dim(1).reshape([b]).clamp_min(1.0);
        (penalty * w).reshape([b, f * k * j]).sum_dim(1).reshape([b]) / count
    }

    /// Mean over valid frames and the four foot joints of `max(0, -y)` per sample, for the
    /// samples that ask for it.
    fn floor_term(&self, joints: &Tensor<4>) -> Tensor<1> {
        let [b, f, _, _] = joints.dims();
        let device = joints.device();
        let feet: Vec<i64> = LEFT_FOOT_JOINTS.iter().chain(&RIGHT_FOOT_JOINTS).map(|j| *j as i64).collect();
        let index = Tensor::<1, Int>::from_data(TensorData::new(feet.clone(), [feet.len()]), &device);
        let y = joints.clone().select(2, index).narrow(3, 1, 1).reshape([b, f, feet.len()]);
        let on: Vec<f32> = self.floor.iter().map(|x| if *x { 1.0 } else { 0.0 }).collect();
        let w = self.frame_weights(f, &device).reshape([b, f, 1])
            * Tensor::<1>::from_data(TensorData::new(on, [b]), &device).reshape([b, 1, 1]);
        let count = (w.clone().reshape([b, f]).sum_dim(1).reshape([b]) * feet.len() as f64).clamp_min(1.0);
        ((-y).clamp_min(0.0) * w).reshape([b, f * feet.len()]).sum_dim(1).reshape([b]) / count
    }

    /// Mean over valid frames and the 21 bones of `(length - HumanML3D's length)^2` per sample.
    fn bone_term(&self, joints: &Tensor<4>) -> Tensor<1> {
        let j = joints.dims()[2];
        let reference: Vec<f32> = HUMANML3D_BONE_LENGTHS[1..].iter().map(|l| *l as f32).collect();
        let reference = Tensor::<1>::from_data(TensorData::new(reference, [j - 1]), &joints.device()).reshape([1, 1, j - 1]);
        self.bone_deviation(joints, reference)
    }

    /// Mean over valid frames and the 21 bones of `(length - reference)^2` per sample, the
    /// reference `[1 or b, 1 or frames, 21]`.
    pub(crate) fn bone_deviation(&self, joints: &Tensor<4>, reference: Tensor<3>) -> Tensor<1> {
        let [b, f, j, _] = joints.dims();
        let w = self.frame_weights(f, &joints.device()).reshape([b, f, 1]);
        let count = (w.clone().reshape([b, f]).sum_dim(1).reshape([b]) * (j - 1) as f64).clamp_min(1.0);
        ((bone_lengths(joints) - reference).square() * w).reshape([b, f * (j - 1)]).sum_dim(1).reshape([b]) / count
    }

    /// The weighted per-sample loss `[b]` of `joints` `[b, frames, 22, 3]`, and its terms.
    pub fn evaluate(&self, joints: Tensor<4>) -> Evaluation {
        assert_eq!(joints.dims()[2], NUM_JOINTS, "joints [b, frames, 22, 3]");
        let b = self.batch();
        let device = joints.device();
        let weight = |f: fn(&Weights) -> f64| {
            let w: Vec<f32> = self.weights.iter().map(|x| f(x) as f32).collect();
            Tensor::<1>::from_data(TensorData::new(w, [b]), &device)
        };
        let (targets, worst, mean) = self.target_term(&joints);
        let obstacles = self.obstacle_term(&joints);
        let floor = self.floor_term(&joints);
        let bones = self.bone_term(&joints);
        let loss = targets.clone() * weight(|w| w.targets)
            + obstacles.clone() * weight(|w| w.obstacles)
            + floor.clone() * weight(|w| w.floor)
            + bones.clone() * weight(|w| w.bones);
        let (t, o, fl, bo) = (host(targets), host(obstacles), host(floor), host(bones));
        let (w, m) = (host(worst), host(mean));
        let terms = (0..b)
            .map(|k| TermValues {
                targets: t[k] as f64,
                obstacles: o[k] as f64,
                floor: fl[k] as f64,
                bones: bo[k] as f64,
                worst_target_m: w[k] as f64,
                mean_target_m: m[k] as f64,
            })
            .collect();
        Evaluation { loss, terms }
    }
}
