//! The control signal of the Logits Regularizer (reference §5.2, the paper's A.11 "relative +
//! absolute" input).

use burn::prelude::*;
use burn::tensor::activation::softmax;
use maskcontrol_motion::ControlTargets;
use maskcontrol_rvq::DifferentiableExpectation;

/// MaskControl's control joints (HumanML3D indices): pelvis, left foot, right foot, head, left
/// wrist, right wrist.
pub use maskcontrol_motion::skeleton::CONTROL_JOINTS;

/// `s = [(G - P) M for j in joints] ++ [G M for j in joints]`, `[b, frames, 6 J]`, joint-major
/// and xyz-minor in each half. `current` is P `[b, frames, 22, 3]`, the joints decoded from
/// the current token state (detached: the signal is an input, not a path for gradients).
pub fn control_signal(targets: &ControlTargets, current: Tensor<4>, joints: &[usize]) -> Tensor<3> {
    let [b, f, _, _] = targets.positions.dims();
    assert_eq!(current.dims()[1], f, "the current estimate has {} frames, the targets {f}", current.dims()[1]);
    let device = targets.positions.device();
    let index = Tensor::<1, Int>::from_data(
        burn::tensor::TensorData::new(joints.iter().map(|j| *j as i64).collect::<Vec<_>>(), [joints.len()]),
        &device,
    );
    let w = targets.weights();
    let rel = (targets.positions.clone() - current.detach()) * w;
    let pick = |t: Tensor<4>| t.select(2, index.clone()).reshape([b, f, 3 * joints.len()]);
    Tensor::cat(vec![pick(rel), pick(targets.positions.clone())], 2)
}

/// The codebook mean `C_0.mean(0)` `[code_dim]`: the tokenizer-space stand-in for a masked
/// token (`mask_emb_vq`; not the transformer's own mask embedding, reference §9 item 3).
pub fn masked_latent(des: &DifferentiableExpectation) -> Tensor<1> {
    let codebook = des.tokenizer().codebook(0);
    let d = codebook.dims()[1];
    codebook.mean_dim(0).reshape([d])
}

/// `latent` `[b, n, d]` with the rows where `where_` `[b, n]` is true replaced by the codebook mean.
fn with_masked_latent(des: &DifferentiableExpectation, latent: Tensor<3>, where_: Tensor<2, Bool>) -> Tensor<3> {
    let [b, n, d] = latent.dims();
    let mean = masked_latent(des).reshape([1, 1, d]).expand([b, n, d]);
    latent.mask_where(where_.reshape([b, n, 1]).expand([b, n, d]), mean)
}

/// P at an unmasking step (reference §5.2, inference): `softmax(previous / t) @ C_0` with the
/// masked positions set to the codebook mean; every position is the mean before the first step
/// (`previous` `None`). `is_mask` `[b, n]`. Joints `[b, 4 n, 22, 3]`, detached.
pub fn current_from_logits(
    des: &DifferentiableExpectation,
    previous: Option<&Tensor<3>>,
    is_mask: &Tensor<2, Bool>,
    temperature: f64,
) -> Tensor<4> {
    let [b, n] = is_mask.dims();
    let latent = match previous {
        Some(logits) => {
            let c = logits.dims()[2];
            let p = softmax(logits.clone().detach() / temperature.max(1e-8), 2);
            let codebook = des.tokenizer().codebook(0);
            let d = codebook.dims()[1];
            with_masked_latent(des, p.reshape([b * n, c]).matmul(codebook).reshape([b, n, d]), is_mask.clone())
        }
        None => {
            let d = des.tokenizer().codebook(0).dims()[1];
            masked_latent(des).reshape([1, 1, d]).expand([b, n, d])
        }
    };
    des.joints(latent).detach()
}

/// P in training (reference §5.2, §9 item 18): the codebook vectors `C_0[ids]` of the corrupted
/// input ids `[b, n]` (BERT-random codes included); mask and pad ids (`>= codes`) take the
/// codebook mean. Joints `[b, 4 n, 22, 3]`, detached.
pub fn current_from_ids(des: &DifferentiableExpectation, ids: Tensor<2, Int>) -> Tensor<4> {
    let c = des.num_codes() as i64;
    let special = ids.clone().greater_equal_elem(c);
    let latent = des.code_latent(&[ids.clamp(0, c - 1)], 0);
    des.joints(with_masked_latent(des, latent, special)).detach()
}
