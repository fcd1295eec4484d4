//! Joint targets as tensors: what the Logits Regularizer reads and Logits Optimization
//! minimises the distance to (reference §5.2, §6.1).

use burn::prelude::*;

use crate::skeleton::NUM_JOINTS;

/// Target joint positions G `[b, frames, 22, 3]` (metres, HumanML3D's frame) and which of them
/// are controlled, M `[b, frames, 22]`. The mask is explicit: a target at the origin is a
/// target (the reference's "xyz sums to zero means no control" is §9 item 14's trap).
#[derive(Clone, Debug)]
pub struct ControlTargets {
    pub positions: Tensor<4>,
    pub mask: Tensor<3, Bool>,
}

impl ControlTargets {
    pub fn new(positions: Tensor<4>, mask: Tensor<3, Bool>) -> Self {
        let [b, f, j, _] = positions.dims();
        assert_eq!(mask.dims(), [b, f, j], "control mask shape");
        // Uncontrolled entries hold zero, so that nothing leaks through the products below.
        let positions = positions * mask.clone().float().unsqueeze_dim::<4>(3);
        Self { positions, mask }
    }

    /// No target anywhere, `[b, frames, 22]`.
    pub fn none(batch: usize, frames: usize, device: &Device) -> Self {
        Self::new(
            Tensor::zeros([batch, frames, NUM_JOINTS, 3], device),
            Tensor::<3, Int>::zeros([batch, frames, NUM_JOINTS], device).bool(),
        )
    }

    pub fn frames(&self) -> usize {
        self.positions.dims()[1]
    }

    /// The mask as `[b, frames, 22, 1]` floats.
    pub fn weights(&self) -> Tensor<4> {
        self.mask.clone().float().unsqueeze_dim::<4>(3)
    }

    /// Controlled entries in all.
    pub fn count(&self) -> usize {
        self.mask.clone().int().sum().into_scalar::<i64>() as usize
    }

    pub fn to_device(&self, device: &Device) -> Self {
        Self { positions: self.positions.clone().to_device(device), mask: self.mask.clone().to_device(device) }
    }
}
