//! Batched, differentiable versions of the feature maths as Burn tensor ops. Later stages
//! (the regularizer's control loss, logits optimization) backpropagate through these.

use burn::tensor::{Tensor, TensorData};

use crate::features::{Normalizer, FEATURE_DIM};
use crate::skeleton::NUM_JOINTS;

/// `recover_from_ric` on raw features `[batch, frames, 263]`, giving global joint positions
/// `[batch, frames, 22, 3]`. Same maths as [`crate::features::recover_from_ric`]; the root
/// turn `(cos a, 0, sin a, 0)` is applied in closed form as a rotation by `2a` about +Y.
pub fn recover_from_ric(features: Tensor<3>) -> Tensor<4> {
    let [batch, frames, dim] = features.dims();
    assert_eq!(dim, FEATURE_DIM, "recover_from_ric expects 263 features, got {dim}");
    let device = features.device();

    // Exclusive cumulative sums over time: frame t integrates the velocities of frames < t.
    let shifted = |x: Tensor<3>| -> Tensor<3> {
        let c = x.dims()[2];
        if frames == 1 {
            return Tensor::zeros([batch, 1, c], &device);
        }
        Tensor::cat(vec![Tensor::zeros([batch, 1, c], &device), x.narrow(1, 0, frames - 1)], 1)
    };
    let (cos, sin) = root_facing(&features);

    // Un-rotate a field of (x, z) pairs by the root turn of each frame.
    let unrotate = |x: Tensor<3>, z: Tensor<3>| -> (Tensor<3>, Tensor<3>) {
        (x.clone() * cos.clone() - z.clone() * sin.clone(), x * sin.clone() + z * cos.clone())
    };

    let velocity = shifted(features.clone().narrow(2, 1, 2));
    let (vx, vz) = unrotate(velocity.clone().narrow(2, 0, 1), velocity.narrow(2, 1, 1));
    let (root_x, root_z) = (vx.cumsum(1), vz.cumsum(1)); // [b, t, 1]
    let root_y = features.clone().narrow(2, 3, 1);
    let root = Tensor::cat(vec![root_x.clone(), root_y, root_z.clone()], 2).reshape([batch, frames, 1, 3]);

    let ric = features.narrow(2, 4, (NUM_JOINTS - 1) * 3).reshape([batch, frames, NUM_JOINTS - 1, 3]);
    let column = |c: usize| ric.clone().narrow(3, c, 1).reshape([batch, frames, NUM_JOINTS - 1]);
    let (x, z) = unrotate(column(0), column(2));
    let joints = Tensor::stack::<4>(vec![x + root_x, column(1), z + root_z], 3);
    Tensor::cat(vec![root, joints], 2)
}

/// The root's facing per frame, `(cos 2a, sin 2a)` `[batch, frames, 1]`, where the half angle
/// `a` of frame t integrates the root's rotation velocities of frames < t: the turn
/// [`recover_from_ric`] rotates each frame's root velocity and joint positions by.
pub fn root_facing(features: &Tensor<3>) -> (Tensor<3>, Tensor<3>) {
    let [batch, frames, _] = features.dims();
    let rate = features.clone().narrow(2, 0, 1);
    let shifted = match frames {
        1 => Tensor::zeros([batch, 1, 1], &features.device()),
        _ => Tensor::cat(vec![Tensor::zeros([batch, 1, 1], &features.device()), rate.narrow(1, 0, frames - 1)], 1),
    };
    let angle = shifted.cumsum(1) * 2.0;
    (angle.clone().cos(), angle.sin())
}

/// The statistics of a [`Normalizer`] as `[1, 1, 263]` tensors, for `x * std + mean`.
#[derive(Clone, Debug)]
pub struct NormalizerTensors {
    pub mean: Tensor<3>,
    pub std: Tensor<3>,
}

impl NormalizerTensors {
    pub fn new(normalizer: &Normalizer, device: &burn::tensor::Device) -> Self {
        let t = |v: &[f32]| Tensor::<3>::from_data(TensorData::new(v.to_vec(), [1, 1, FEATURE_DIM]), device);
        Self { mean: t(&normalizer.mean), std: t(&normalizer.std) }
    }

    pub fn denormalize(&self, x: Tensor<3>) -> Tensor<3> {
        x * self.std.clone() + self.mean.clone()
    }

    pub fn normalize(&self, x: Tensor<3>) -> Tensor<3> {
        (x - self.mean.clone()) / self.std.clone()
    }
}
