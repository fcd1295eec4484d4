//! Differentiable Expectation Sampling's gradients, checked against central finite differences
//! in f64 on a tiny tokenizer. The device is configured for f64 before any tensor exists, so
//! this lives in a test binary of its own.

use std::sync::OnceLock;

use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::tensor::{Distribution, FloatDType, TensorData};
use maskcontrol_motion::{Normalizer, FEATURE_DIM};
use maskcontrol_rvq::{DifferentiableExpectation, RvqVaeConfig};
use rand::{RngExt, SeedableRng};

fn device() -> Device {
    static DEVICE: OnceLock<Device> = OnceLock::new();
    DEVICE
        .get_or_init(|| {
            let mut device = Device::flex();
            device.configure(FloatDType::F64).expect("f64 on Flex");
            device.autodiff()
        })
        .clone()
}

/// A tiny tokenizer with initialised codebooks and dropout in its config (frozen: must be off).
fn des() -> DifferentiableExpectation {
    let device = device();
    device.seed(11);
    let config = RvqVaeConfig::tiny().with_dropout(0.5);
    let x = Tensor::<3>::random([2, 32, FEATURE_DIM], Distribution::Normal(0.0, 1.0), &device);
    let vq = config.init(&device).initialize_codebooks(x);
    // Feature scales of HumanML3D's statistics: tiny root velocities, larger positions.
    let std: Vec<f32> = (0..FEATURE_DIM)
        .map(|i| {
            if i < 3 {
                6e-4
            } else if i < 67 {
                0.12
            } else {
                0.3
            }
        })
        .collect();
    let normalizer = Normalizer::new(vec![0.0; FEATURE_DIM], std).unwrap();
    DifferentiableExpectation::new(vq, &normalizer, &device)
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f64> {
    t.into_data().convert::<f64>().try_into_vec::<f64>().unwrap()
}

fn tensor3(v: Vec<f64>, dims: [usize; 3]) -> Tensor<3> {
    Tensor::from_data(TensorData::new(v, dims), &device())
}

/// A fixed random weighting of the joints, so every joint coordinate matters to the loss.
fn weights(frames: usize) -> Tensor<4> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let w: Vec<f64> = (0..frames * 22 * 3).map(|_| rng.random::<f64>() - 0.5).collect();
    Tensor::from_data(TensorData::new(w, [1, frames, 22, 3]), &device())
}

/// Analytic gradient of `loss` at `x` against central differences on a sample of entries: the
/// 8 largest and 12 random ones.
fn check_gradient(x: Vec<f64>, dims: [usize; 3], loss: impl Fn(Tensor<3>) -> Tensor<1>) {
    let leaf = tensor3(x.clone(), dims).require_grad();
    assert_eq!(leaf.dtype(), burn::tensor::DType::F64, "the check runs in f64");
    let grads = loss(leaf.clone()).backward();
    let analytic = values(leaf.grad(&grads).expect("a gradient reaches the input"));
    let mut order: Vec<usize> = (0..x.len()).collect();
    order.sort_by(|a, b| analytic[*b].abs().total_cmp(&analytic[*a].abs()));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut sample: Vec<usize> = order[..8].to_vec();
    sample.extend((0..12).map(|_| rng.random_range(0..x.len())));
    let h = 1e-5;
    let at = |i: usize, delta: f64| {
        let mut y = x.clone();
        y[i] += delta;
        values(loss(tensor3(y, dims).detach()))[0]
    };
    let scale = analytic.iter().fold(0.0f64, |m, g| m.max(g.abs()));
    for i in sample {
        let numeric = (at(i, h) - at(i, -h)) / (2.0 * h);
        let error = (analytic[i] - numeric).abs() / analytic[i].abs().max(numeric.abs()).max(1e-3 * scale);
        assert!(error <= 1e-2, "entry {i}: analytic {} vs numeric {numeric} (relative error {error})", analytic[i]);
    }
}

#[test]
fn gradients_match_finite_differences_and_never_reach_the_tokenizer() {
    let des = des();
    let device = device();
    let (b, n, c) = (1, 6, 32);
    let padding = Tensor::<2, Bool>::from_data(TensorData::new((0..n).map(|p| p >= 5).collect::<Vec<bool>>(), [b, n]), &device);
    let residual_ids =
        vec![Tensor::<2, Int>::from_ints([[1, 5, 9, 2, 30, 0]], &device), Tensor::<2, Int>::from_ints([[7, 7, 3, 1, 0, 0]], &device)];
    let residual = des.code_latent(&residual_ids, 1);
    let w = weights(4 * n);
    let gumbel = Tensor::<3>::random([b, n, c], Distribution::Normal(0.0, 1.0), &device);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let logits: Vec<f64> = (0..b * n * c).map(|_| 3.0 * (rng.random::<f64>() - 0.5)).collect();

    let of_logits = |l: Tensor<3>| (des.joints_of_logits(l, Some(&residual), &padding, 1.0, Some(gumbel.clone())) * w.clone()).sum();
    check_gradient(logits.clone(), [b, n, c], of_logits);

    let latent = values(des.latent(tensor3(logits.clone(), [b, n, c]), Some(&residual), &padding, 1.0, None));
    let d = latent.len() / n;
    let of_latent = |z: Tensor<3>| (des.joints(z) * w.clone()).sum();
    check_gradient(latent, [b, n, d], of_latent);

    // Frozen: dropout off (two passes agree) and no weight gets a gradient.
    let leaf = tensor3(logits, [b, n, c]).require_grad();
    let first = des.joints_of_logits(leaf.clone(), Some(&residual), &padding, 1.0, None);
    let second = des.joints_of_logits(leaf.clone(), Some(&residual), &padding, 1.0, None);
    assert_eq!(values(first.clone()), values(second));
    let grads = (first * w).sum().backward();
    assert!(leaf.grad(&grads).is_some());
    assert_eq!(GradientsParams::from_grads(grads, des.tokenizer()).len(), 0, "a tokenizer weight received a gradient");
}
