//! Which joints and frames a training sample controls (reference §5.3).

use serde::{Deserialize, Serialize};

/// How a training batch's control masks are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlMode {
    /// The pelvis at `K ~ round(U * max_frames)` random frames.
    Trajectory,
    /// One of the control joints, drawn per sample, at `K` random frames as above.
    Random,
    /// `K ~ round(U * frames * joints)` random (frame, joint) pairs: any joint, any frame.
    Cross,
}

/// How many frames (`trajectory`, `random`) or (frame, joint) cells (`cross`) a sample controls,
/// out of at most `n`: `round(U n)`, the reference's, clamped to `1..=n`. (So 5 pelvis frames
/// or fewer in under 3 % of the samples; a log-uniform count, issue 37's hypothesis 3, did not
/// pay and was retired: docs/results/regularizer.md.)
fn control_count(n: usize, u: f64) -> usize {
    let n = n.max(1);
    ((u * n as f64).round() as usize).clamp(1, n)
}

/// `count` distinct indices of `0..total` (all of them when `count >= total`), by a partial
/// Fisher-Yates shuffle.
fn subset(total: usize, count: usize, uniform: &mut dyn FnMut() -> f64) -> Vec<usize> {
    let mut all: Vec<usize> = (0..total).collect();
    let count = count.min(total);
    for i in 0..count {
        let j = i + ((uniform() * (total - i) as f64) as usize).min(total - i - 1);
        all.swap(i, j);
    }
    all.truncate(count);
    all
}

/// Control masks `[b][frames][22]` (flattened) for samples of `lengths` frames on a canvas of
/// `frames`, over the control `joints`. `max_frames` is the longest motion (196): the frame
/// count of `trajectory` and `random` is drawn up to it, so short motions are often fully
/// controlled, as in the reference.
pub fn sample_masks(
    mode: ControlMode,
    lengths: &[usize],
    frames: usize,
    joints: &[usize],
    max_frames: usize,
    uniform: &mut dyn FnMut() -> f64,
) -> Vec<bool> {
    let mut mask = vec![false; lengths.len() * frames * 22];
    for (k, len) in lengths.iter().enumerate() {
        let len = (*len).min(frames);
        let mut set = |t: usize, j: usize| mask[(k * frames + t) * 22 + j] = true;
        match mode {
            ControlMode::Trajectory | ControlMode::Random => {
                let count = control_count(max_frames, uniform());
                let joint = if mode == ControlMode::Trajectory {
                    0
                } else {
                    joints[((uniform() * joints.len() as f64) as usize).min(joints.len() - 1)]
                };
                for t in subset(len, count, uniform) {
                    set(t, joint);
                }
            }
            ControlMode::Cross => {
                let cells = len * joints.len();
                let count = control_count(cells, uniform());
                for cell in subset(cells, count, uniform) {
                    set(cell / joints.len(), joints[cell % joints.len()]);
                }
            }
        }
    }
    mask
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::CONTROL_JOINTS;

    /// Uniform numbers from the sampler's own per-sample stream.
    fn uniform(seed: u64) -> impl FnMut() -> f64 {
        let mut rngs = maskcontrol_mmm::SampleRngs::new(&[seed]);
        move || rngs.uniform(0)
    }

    #[test]
    fn masks_stay_inside_each_length_and_on_the_right_joints() {
        let lengths = [40, 196, 1, 100];
        let mut u = uniform(7);
        for mode in [ControlMode::Trajectory, ControlMode::Random, ControlMode::Cross] {
            for _ in 0..50 {
                let m = sample_masks(mode, &lengths, 196, &CONTROL_JOINTS, 196, &mut u);
                for (k, len) in lengths.iter().enumerate() {
                    let mut joints_used = std::collections::BTreeSet::new();
                    let mut count = 0;
                    for t in 0..196 {
                        for j in 0..22 {
                            if m[(k * 196 + t) * 22 + j] {
                                assert!(t < *len, "{mode:?}: frame {t} beyond length {len}");
                                assert!(CONTROL_JOINTS.contains(&j), "{mode:?}: joint {j}");
                                joints_used.insert(j);
                                count += 1;
                            }
                        }
                    }
                    assert!(count >= 1, "{mode:?}: every sample controls something");
                    match mode {
                        ControlMode::Trajectory => assert_eq!(joints_used.into_iter().collect::<Vec<_>>(), vec![0]),
                        ControlMode::Random => assert_eq!(joints_used.len(), 1),
                        ControlMode::Cross => {}
                    }
                }
            }
        }
    }

    #[test]
    fn densities_span_sparse_to_dense() {
        // Over many draws, the controlled share of a full-length sample covers (0, 1].
        let mut u = uniform(11);
        let shares: Vec<f64> = (0..400)
            .map(|_| {
                sample_masks(ControlMode::Cross, &[196], 196, &CONTROL_JOINTS, 196, &mut u).iter().filter(|x| **x).count() as f64
                    / (196.0 * 6.0)
            })
            .collect();
        let mean = shares.iter().sum::<f64>() / shares.len() as f64;
        assert!((0.4..0.6).contains(&mean), "mean density {mean}");
        assert!(shares.iter().any(|s| *s < 0.05) && shares.iter().any(|s| *s > 0.95));
    }

    #[test]
    fn counts_stay_within_one_and_all() {
        assert_eq!(control_count(196, 0.0), 1);
        assert_eq!(control_count(196, 0.999_999), 196);
        assert_eq!(control_count(0, 0.5), 1);
    }
}
