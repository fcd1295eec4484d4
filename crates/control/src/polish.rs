//! A last, decoder-free touch on the decoded features (ours; the reference stops at the final
//! latent, §6.3).
//!
//! Why: the decoder is a smooth map from 49 latent positions to 196 frames, and a request no
//! training motion performs (a 90° turn, a zigzag with a corner every 12 frames) leaves a tail
//! that the latent optimisation closes slowly: a few targets at 1-7 cm after 250 decoder passes
//! (docs/results/control.md, "The far requests at HEAD"). The joints are a cheap differentiable function of
//! the features' root and joint-position channels (`recover_from_ric`), so the residual can be
//! removed there, at about a hundredth of a decoder pass per iteration.
//!
//! What moves, all in metres so that one step size suits every coordinate: the root's
//! world-frame (x, z) offset, its height, and the 21 root-relative joint positions, each
//! smoothed along time by `K` (a Gaussian of σ [`SMOOTHING_FRAMES`], [`OWN_FRAME_SHARE`] kept on
//! the frame itself) so that a correction is spread over the neighbouring frames rather than
//! put on the target frame alone. The root offset
//! `d_t` enters the features as the velocity change that integrates to it
//! (`Δv_t = R_{t+1}^{-1} (d_{t+1} - d_t)`), so frame 0 stays at the origin and a correction
//! near one frame does not drag the rest of the path; correcting the velocities themselves is
//! ill-conditioned (a centimetre per frame moves the path a metre a hundred frames later). The
//! root's rotation, the joint rotations, local velocities and foot contacts stay the decoder's.
//! The objective is the latent's (targets, obstacles, floor), with the bones kept at their
//! decoded lengths rather than pulled towards HumanML3D's (the latent already weighed those; a
//! polish that starts away from its own optimum spends its iterations on every bone of every
//! frame instead of on the targets). By the same L-BFGS, from no correction; a sample stops as
//! soon as it meets the tolerance, so a motion that already meets its targets is returned
//! unchanged. (A term keeping the decoded feet's steps where the decoded contacts say planted
//! was tried: no less skating, slower convergence; docs/results/control.md.)

use burn::prelude::*;
use burn::tensor::TensorData;
use maskcontrol_motion::tensor::{recover_from_ric, root_facing};
use maskcontrol_motion::{FEATURE_DIM, NUM_JOINTS};

use crate::lbfgs::minimize_lbfgs;
use crate::objective::{bone_lengths, host, Objective};
use crate::stage::{Evaluated, Progress, StageReport};
use crate::{LbfgsSettings, OptimizationConfig, Weights};

/// The features `recover_from_ric` reads: root rotation velocity, root linear velocity (x, z),
/// root height, and the 21 root-relative joint positions.
pub const POSITION_CHANNELS: usize = 4 + (NUM_JOINTS - 1) * 3;

/// The correction's coordinates: the root's world (x, z) offset, then the height and the joint
/// positions (features 3..67).
const CORRECTION_CHANNELS: usize = 2 + POSITION_CHANNELS - 3;

/// Standard deviation (frames) of the temporal spread of a correction.
pub const SMOOTHING_FRAMES: f64 = 2.0;

/// The first step's largest change of a smoothed coordinate: a centimetre (or a centimetre per
/// frame), the scale of what is left to correct.
const FIRST_STEP: f32 = 0.01;

/// The share of a correction that stays on its own frame; the rest is spread by the Gaussian.
/// Targets on every frame need corrections that change from frame to frame, which a Gaussian
/// alone passes only faintly (on 40 validation clips of the cross protocol, 28 reached 1 mm
/// with none, 37 with 0.2, 38 with 0.5, measured before frame 0's root offset was pinned;
/// 39 with 0.2 after).
pub const OWN_FRAME_SHARE: f64 = 0.2;

/// `[frames, frames]`: `OWN_FRAME_SHARE` on the diagonal, the rest of each row a Gaussian of
/// σ `sigma` frames; each row sums to 1.
fn smoothing_kernel(frames: usize, sigma: f64, device: &Device) -> Tensor<2> {
    let mut k = vec![0f32; frames * frames];
    for i in 0..frames {
        let row: Vec<f64> = (0..frames).map(|j| (-((i as f64 - j as f64).powi(2)) / (2.0 * sigma * sigma)).exp()).collect();
        let sum: f64 = row.iter().sum();
        for (j, v) in row.into_iter().enumerate() {
            let own = if i == j { OWN_FRAME_SHARE } else { 0.0 };
            k[i * frames + j] = ((1.0 - OWN_FRAME_SHARE) * v / sum + own) as f32;
        }
    }
    Tensor::from_data(TensorData::new(k, [frames, frames]), device)
}

/// What the correction of one batch needs besides `z`, computed once: the smoothing, the
/// root's facing (the polish leaves it as decoded) and which frames' root offsets are free.
struct Correction {
    kernel: Tensor<2>,
    /// `(cos, sin)` `[b, frames - 1, 1]` of frames 1.. (see `apply`).
    facing: (Tensor<3>, Tensor<3>),
    /// `[1, frames, 1]`: 0 at frame 0, 1 after.
    after_start: Tensor<3>,
}

impl Correction {
    fn new(raw: &Tensor<3>) -> Self {
        let frames = raw.dims()[1];
        let device = raw.device();
        let (cos, sin) = root_facing(raw);
        let after_start: Vec<f32> = (0..frames).map(|t| f32::from(t > 0)).collect();
        Correction {
            kernel: smoothing_kernel(frames, SMOOTHING_FRAMES, &device),
            facing: (cos.narrow(1, 1, frames - 1), sin.narrow(1, 1, frames - 1)),
            after_start: Tensor::<1>::from_data(TensorData::new(after_start, [frames]), &device).reshape([1, frames, 1]),
        }
    }

    /// The same on the autodiff device, for the optimisation's passes.
    fn autodiff(&self) -> Self {
        let (cos, sin) = &self.facing;
        Correction {
            kernel: self.kernel.clone().autodiff(),
            facing: (cos.clone().autodiff(), sin.clone().autodiff()),
            after_start: self.after_start.clone().autodiff(),
        }
    }

    /// `raw` `[b, frames, 263]` (de-normalised features) with the smoothed correction `z`
    /// `[b, frames, 66]` applied (see the module doc).
    fn apply(&self, raw: Tensor<3>, z: Tensor<3>) -> Tensor<3> {
        let [b, frames, _] = raw.dims();
        let device = z.device();
        let smooth = self.kernel.clone().unsqueeze::<3>().expand([b, frames, frames]).matmul(z);
        // Root offsets -> the local velocities that integrate to them: frame t's velocity moves
        // frame t + 1, turned by frame t + 1's facing. Frame 0's offset is held at zero: the
        // path moves by `d_t - d_0`, and a free `d_0` would shift every frame after it.
        let offset = smooth.clone().narrow(2, 0, 2) * self.after_start.clone();
        let step = offset.clone().narrow(1, 1, frames - 1) - offset.narrow(1, 0, frames - 1);
        let (cos, sin) = self.facing.clone();
        let (dx, dz) = (step.clone().narrow(2, 0, 1), step.narrow(2, 1, 1));
        let velocity = Tensor::cat(vec![dx.clone() * cos.clone() + dz.clone() * sin.clone(), dz * cos - dx * sin], 2);
        let velocity = Tensor::cat(vec![velocity, Tensor::zeros([b, 1, 2], &device)], 1);
        let delta = Tensor::cat(
            vec![
                Tensor::zeros([b, frames, 1], &device),
                velocity,
                smooth.narrow(2, 2, CORRECTION_CHANNELS - 2),
                Tensor::zeros([b, frames, FEATURE_DIM - POSITION_CHANNELS], &device),
            ],
            2,
        );
        raw + delta
    }
}

/// Move the raw features `[b, frames, 263]` so that their joints meet `objective`, by at most
/// `config.polish_iters` L-BFGS iterations (each a `recover_from_ric` forward and backward, no
/// decoder). Returns the corrected features and what the stage did.
pub fn polish_features(raw: Tensor<3>, objective: &Objective, config: &OptimizationConfig, progress: Progress) -> (Tensor<3>, StageReport) {
    let [b, frames, dim] = raw.dims();
    assert_eq!(dim, FEATURE_DIM, "raw features [b, frames, 263]");
    let raw = raw.detach();
    let device = raw.device();
    let correction = Correction::new(&raw);
    let (taped_raw, taped_correction) = (raw.clone().autodiff(), correction.autodiff());
    let settings = LbfgsSettings { first_step: FIRST_STEP, ..config.lbfgs.unwrap_or_default() };
    // The bones keep their decoded lengths (see the module doc).
    let decoded_bones = bone_lengths(&recover_from_ric(raw.clone())).autodiff();
    let bone_weights =
        Tensor::<1>::from_data(TensorData::new(objective.weights.iter().map(|w| w.bones as f32).collect::<Vec<_>>(), [b]), &device)
            .autodiff();
    let without_bones =
        Objective { weights: objective.weights.iter().map(|w| Weights { bones: 0.0, ..*w }).collect(), ..objective.clone() };
    let pass = |z: Tensor<3>| {
        let leaf = z.autodiff().require_grad();
        let joints = recover_from_ric(taped_correction.apply(taped_raw.clone(), leaf.clone()));
        let evaluation = without_bones.evaluate(joints.clone());
        let bones = without_bones.bone_deviation(&joints, decoded_bones.clone()) * bone_weights.clone();
        let loss = evaluation.loss + bones;
        let losses = host(loss.clone());
        let grads = loss.sum().backward();
        let gradient = leaf.grad(&grads).expect("the joints depend on the correction");
        Evaluated { losses, terms: evaluation.terms, gradient }
    };
    let start = Tensor::zeros([b, frames, CORRECTION_CHANNELS], &device);
    let (z, report) = minimize_lbfgs(start, config.polish_iters, config, &settings, objective, pass, progress);
    (correction.apply(raw, z), report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Preset;
    use maskcontrol_motion::ControlTargets;

    /// A motion turning on the spot at `turn` (radians per frame, the feature's half angle):
    /// the pelvis at 0.9 m, the other joints 0.5 m above it.
    fn standing(b: usize, frames: usize, turn: f32, device: &Device) -> Tensor<3> {
        let mut x = vec![0f32; b * frames * FEATURE_DIM];
        for row in x.chunks_mut(FEATURE_DIM) {
            row[0] = turn;
            row[3] = 0.9;
            for j in 0..NUM_JOINTS - 1 {
                row[4 + j * 3 + 1] = 0.5;
            }
        }
        Tensor::from_data(TensorData::new(x, [b, frames, FEATURE_DIM]), device)
    }

    fn pelvis_target(frames: usize, frame: usize, position: [f32; 3], device: &Device) -> Objective {
        let (mut p, mut m) = (vec![0f32; frames * 22 * 3], vec![false; frames * 22]);
        m[frame * 22] = true;
        p[frame * 22 * 3..frame * 22 * 3 + 3].copy_from_slice(&position);
        let targets = ControlTargets::new(
            Tensor::from_data(TensorData::new(p, [1, frames, 22, 3]), device),
            Tensor::from_data(TensorData::new(m, [1, frames, 22]), device),
        );
        Objective { weights: vec![Weights { bones: 0.0, ..Weights::default() }], ..Objective::targets(targets, vec![frames]) }
    }

    fn pelvis(raw: Tensor<3>, frame: usize) -> [f32; 3] {
        let v = host(recover_from_ric(raw).slice([0..1, frame..frame + 1, 0..1, 0..3]));
        [v[0], v[1], v[2]]
    }

    #[test]
    fn the_polish_reaches_a_target_the_motion_missed_and_spreads_the_correction() {
        let device = Device::flex();
        let frames = 40;
        let raw = standing(1, frames, 0.05, &device);
        let goal = [0.3, 0.8, 0.2];
        let objective = pelvis_target(frames, 20, goal, &device);
        let config = OptimizationConfig { polish_iters: 100, ..OptimizationConfig::preset(Preset::Accurate) };
        let (polished, report) = polish_features(raw.clone(), &objective, &config, &mut |_| {});
        let reached = pelvis(polished.clone(), 20);
        let error = (0..3).map(|i| (reached[i] - goal[i]).powi(2)).sum::<f32>().sqrt();
        assert!(error <= 1e-3 + 1e-5, "within the 1 mm tolerance: {error} m");
        assert!(report.iterations[0] < 100, "stopped at the tolerance: {:?}", report.iterations);
        // The height is a channel of its own: frame 20 moved 10 cm, its neighbours part of it,
        // frames far away nothing; and the channels recover_from_ric does not read did not move.
        let height = host(polished.clone().slice([0..1, 0..frames, 3..4]));
        assert!((height[20] - 0.8).abs() < 2e-3 && height[18] < 0.89 && height[18] > 0.8, "{:?}", &height[16..25]);
        assert!((height[5] - 0.9).abs() < 1e-4 && (height[35] - 0.9).abs() < 1e-4, "far frames kept: {} {}", height[5], height[35]);
        // On the ground too, although the root turns: the path goes back to the spot after
        // the target frame, and frame 0 stays at the origin.
        for frame in [0, 35] {
            let p = pelvis(polished.clone(), frame);
            assert!(p[0].abs() < 1e-4 && p[2].abs() < 1e-4, "frame {frame}'s pelvis kept: {p:?}");
        }
        let untouched = |range: std::ops::Range<usize>| {
            (polished.clone().slice([0..1, 0..frames, range.clone()]) - raw.clone().slice([0..1, 0..frames, range]))
                .abs()
                .max()
                .into_scalar::<f32>()
        };
        assert_eq!(untouched(0..1), 0.0, "the facing is the decoder's");
        assert_eq!(untouched(POSITION_CHANNELS..FEATURE_DIM), 0.0, "so are the channels recover_from_ric does not read");
    }

    #[test]
    fn a_motion_that_meets_its_targets_comes_back_unchanged() {
        let device = Device::flex();
        let frames = 40;
        let raw = standing(1, frames, 0.0, &device);
        let objective = pelvis_target(frames, 10, [0.0, 0.9, 0.0], &device);
        let config = OptimizationConfig { polish_iters: 50, ..OptimizationConfig::preset(Preset::Accurate) };
        let (polished, report) = polish_features(raw.clone(), &objective, &config, &mut |_| {});
        assert_eq!(report.iterations, vec![1], "only the start was evaluated");
        assert_eq!((polished - raw).abs().max().into_scalar::<f32>(), 0.0);
    }
}
