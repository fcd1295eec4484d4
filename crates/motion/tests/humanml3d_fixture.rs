//! Accuracy against real HumanML3D vectors (`../shared/data/humanml3d-samples`).

use std::path::PathBuf;

use burn::tensor::{Device, Tensor, TensorData};
use maskcontrol_motion::process::{process, Facing, ProcessOptions};
use maskcontrol_motion::retarget::bone_lengths;
use maskcontrol_motion::skeleton::HUMANML3D_BONE_LENGTHS;
use maskcontrol_motion::{recover_from_ric, tensor, Features, Joints, FEATURE_DIM, NUM_JOINTS};

fn samples() -> PathBuf {
    let shared = std::env::var_os("MASKCONTROL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared"));
    let dir = shared.join("data/humanml3d-samples");
    assert!(dir.is_dir(), "HumanML3D fixtures not found at {} (set MASKCONTROL_SHARED)", dir.display());
    dir
}

fn read_f32(name: &str) -> Vec<f32> {
    let bytes = std::fs::read(samples().join(name)).unwrap();
    npyz::NpyFile::new(&bytes[..]).unwrap().into_vec::<f32>().unwrap()
}

fn fixture_features() -> Features {
    Features::from_flat(&read_f32("012314_new_joint_vecs.npy")).unwrap()
}

fn fixture_joints() -> Joints {
    Joints::from_flat(&read_f32("012314_new_joints.npy")).unwrap()
}

fn max_joint_error(a: &Joints, b: &Joints) -> f64 {
    a.frames
        .iter()
        .zip(&b.frames)
        .flat_map(|(p, q)| p.iter().zip(q).flat_map(|(u, v)| (0..3).map(move |c| (u[c] - v[c]).abs())))
        .fold(0.0, f64::max)
}

#[test]
fn features_to_joints_reproduces_new_joints() {
    let features = fixture_features();
    let expected = fixture_joints();
    assert_eq!(features.len(), 170);
    let joints = recover_from_ric(&features);
    let err = max_joint_error(&joints, &expected);
    assert!(err <= 1e-5, "max abs error {err} m");
}

#[test]
fn tensor_recover_matches_the_array_version_and_has_gradients() {
    let features = fixture_features();
    let reference = recover_from_ric(&features);
    let device = Device::flex().autodiff();
    let n = features.len();
    // Two copies in a batch, the second one shorter-padded, to exercise batching.
    let mut flat = features.to_flat();
    flat.extend(features.to_flat());
    let x = Tensor::<3>::from_data(TensorData::new(flat, [2, n, FEATURE_DIM]), &device).require_grad();
    let joints = tensor::recover_from_ric(x.clone());
    assert_eq!(joints.dims(), [2, n, NUM_JOINTS, 3]);
    let values = joints.clone().into_data().try_into_vec::<f32>().unwrap();
    let batch_one = Joints::from_flat(&values[values.len() / 2..]).unwrap();
    let err = max_joint_error(&batch_one, &reference);
    eprintln!("tensor vs array: max error {err:.2e} m");
    assert!(err <= 1e-5, "tensor vs array: {err} m");
    let grads = joints.sum().backward();
    let g = x.grad(&grads).expect("gradient w.r.t. the features");
    let g = g.into_data().try_into_vec::<f32>().unwrap();
    assert!(g.iter().all(|v| v.is_finite()) && g.iter().any(|v| *v != 0.0));
}

#[test]
fn bone_lengths_match_the_humanml3d_skeleton() {
    let joints = fixture_joints();
    for pose in &joints.frames {
        let lengths = bone_lengths(pose);
        for j in 1..NUM_JOINTS {
            assert!((lengths[j] - HUMANML3D_BONE_LENGTHS[j]).abs() < 2e-6, "joint {j}");
        }
    }
}

#[test]
fn joints_to_features_reproduces_humanml3d_processing() {
    let expected = Features::from_flat(&read_f32("012314_reprocessed_new_joint_vecs.npy")).unwrap();
    let (features, _) = process(&fixture_joints(), &ProcessOptions::default()).unwrap();
    assert_eq!(features.len(), expected.len());
    let mut worst = (0.0f64, 0, 0);
    let mut contacts_equal = 0;
    for (t, (a, b)) in features.frames.iter().zip(&expected.frames).enumerate() {
        for i in 0..259 {
            let e = (a[i] - b[i]).abs();
            if e > worst.0 {
                worst = (e, t, i);
            }
        }
        contacts_equal += usize::from(a[259..] == b[259..]);
    }
    assert!(worst.0 <= 1e-4, "feature {} of frame {} is off by {}", worst.2, worst.1, worst.0);
    let ratio = contacts_equal as f64 / features.len() as f64;
    assert!(ratio >= 0.99, "foot contacts equal on {ratio} of frames");
}

#[test]
fn joints_features_joints_round_trip() {
    let joints = fixture_joints();
    for facing in [Facing::Smoothed, Facing::Exact] {
        let opts = ProcessOptions { facing, ..Default::default() };
        let (features, canonical) = process(&joints, &opts).unwrap();
        let back = recover_from_ric(&features);
        let canonical = Joints { frames: canonical.frames[..back.len()].to_vec() };
        let err = max_joint_error(&back, &canonical);
        assert!(err <= 1e-4, "{facing:?}: round trip error {err} m");
        // 012314 is already canonical, so the round trip also lands on the file's joints.
        let original = Joints { frames: joints.frames[..back.len()].to_vec() };
        assert!(max_joint_error(&back, &original) <= 1e-4);
    }
}
