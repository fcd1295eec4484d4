//! Differentiable Expectation Sampling (MaskControl, Pinyoanuntapong et al., ICCV 2025,
//! <https://arxiv.org/abs/2410.10780>, §3.2; reference §6): the map from base-layer logits to
//! joint positions that logits optimization and the regularizer's control loss differentiate.
//!
//! ```text
//! e   = softmax(logits / t + g) @ C_0  +  sum_i C_i[ids_i]      (g: optional Gumbel noise)
//! e   = 0 at padding positions
//! x   = Decoder(e) * Std + Mean                                  (raw HumanML3D features)
//! P   = recover_from_ric(x)                                      (joints [b, frames, 22, 3])
//! ```
//!
//! The tokenizer is frozen (`freeze()`: no weight gradients, dropout off; `no_grad()` alone
//! would leave the decoder's dropout on), so on an autodiff device gradients reach only the
//! logits or the latent. The same code decodes plain generation, so training, control and
//! generation share one decode path.

use std::sync::{Arc, OnceLock};

use burn::prelude::*;
use burn::tensor::activation::softmax;
use maskcontrol_motion::tensor::{recover_from_ric, NormalizerTensors};
use maskcontrol_motion::Normalizer;

use crate::encdec::{DecoderBackward, DecoderTape};
use crate::RvqVae;

/// The frozen tokenizer's decode path from logits or latents to joints.
#[derive(Clone, Debug)]
pub struct DifferentiableExpectation {
    vq: RvqVae,
    stats: NormalizerTensors,
    /// Built on the first [`Self::latent_gradient`]: the transposed decoder kernels.
    backward: Arc<OnceLock<DecoderBackward>>,
}

/// Joints decoded for a gradient with respect to the latent ([`DifferentiableExpectation::taped_joints`]).
pub struct TapedJoints {
    /// `[b, frames, 22, 3]`, tracked by autodiff from the decoded features on.
    pub joints: Tensor<4>,
    features: Tensor<3>,
    tape: DecoderTape,
}

impl DifferentiableExpectation {
    /// Freezes `vq`; `normalizer` holds the statistics its features were normalised with.
    pub fn new(vq: RvqVae, normalizer: &Normalizer, device: &Device) -> Self {
        Self { vq: vq.freeze(), stats: NormalizerTensors::new(normalizer, device), backward: Arc::default() }
    }

    /// [`Self::joints`] of `latent` for [`Self::latent_gradient`]: the decoder runs without
    /// autodiff and keeps a tape for its hand-written backward (`DecoderBackward`), and autodiff
    /// takes over from the features (de-normalisation, `recover_from_ric`, the loss).
    pub fn taped_joints(&self, latent: Tensor<3>) -> TapedJoints {
        let (features, tape) = self.vq.decoder().forward_taped(latent);
        let features = features.autodiff().require_grad();
        let joints = recover_from_ric(self.stats.denormalize(features.clone()));
        TapedJoints { joints, features, tape }
    }

    /// The gradient `[b, n, code_dim]` (inner device) of `loss`, a scalar of `taped.joints`,
    /// with respect to the latent it was decoded from. The same as autodiff through
    /// [`Self::joints`] to float rounding (tested), at about the cost of one more forward.
    pub fn latent_gradient(&self, taped: TapedJoints, loss: Tensor<1>) -> Tensor<3> {
        let grads = loss.backward();
        let grad = taped.features.grad(&grads).expect("the loss depends on the decoded joints");
        let backward = self.backward.get_or_init(|| {
            DecoderBackward::new(self.vq.decoder()).expect("the tokenizer's decoder convolutions are stride-1 and explicitly padded")
        });
        backward.input_gradient(&taped.tape, grad)
    }

    /// The frozen tokenizer.
    pub fn tokenizer(&self) -> &RvqVae {
        &self.vq
    }

    pub fn num_codes(&self) -> usize {
        self.vq.codebook(0).dims()[0]
    }

    /// Frames per token.
    pub fn downsampling(&self) -> usize {
        self.vq.downsampling()
    }

    /// The soft embedding `softmax(logits / temperature + gumbel) @ C_0`, `[b, n, code_dim]`, of
    /// base-layer logits `[b, n, codes]` (reference §6.2: the temperature divides the logits,
    /// the noise is added after).
    pub fn expectation_embedding(&self, logits: Tensor<3>, temperature: f64, gumbel: Option<Tensor<3>>) -> Tensor<3> {
        let [b, n, c] = logits.dims();
        let z = logits / temperature.max(1e-8);
        let z = match gumbel {
            Some(g) => z + g.detach(),
            None => z,
        };
        let codebook = self.vq.codebook(0);
        let d = codebook.dims()[1];
        softmax(z, 2).reshape([b * n, c]).matmul(codebook).reshape([b, n, d])
    }

    /// `sum_l C_l[ids_l]` over the given layers' ids `[b, n]` (`layers[0]` of quantizer
    /// `first`), `[b, n, code_dim]`. Ids outside the codebook (padding) are clamped: padding
    /// positions are zeroed later anyway.
    pub fn code_latent(&self, ids: &[Tensor<2, Int>], first: usize) -> Tensor<3> {
        assert!(!ids.is_empty(), "no code layers given");
        let [b, n] = ids[0].dims();
        let c = self.num_codes() as i64;
        ids.iter()
            .enumerate()
            .map(|(l, layer)| {
                let table = self.vq.codebook(first + l);
                let d = table.dims()[1];
                table.select(0, layer.clone().clamp(0, c - 1).reshape([b * n])).reshape([b, n, d])
            })
            .reduce(|a, z| a + z)
            .expect("at least one layer")
    }

    /// The continuous latent `[b, n, code_dim]` to decode: the expectation embedding of `logits`
    /// plus `residual` (the residual layers' codes, from [`Self::code_latent`]), zero where
    /// `padding` `[b, n]` is true.
    pub fn latent(
        &self,
        logits: Tensor<3>,
        residual: Option<&Tensor<3>>,
        padding: &Tensor<2, Bool>,
        temperature: f64,
        gumbel: Option<Tensor<3>>,
    ) -> Tensor<3> {
        let e = self.expectation_embedding(logits, temperature, gumbel);
        let e = match residual {
            Some(r) => e + r.clone(),
            None => e,
        };
        zero_padding(e, padding)
    }

    /// The latent `[b, n, code_dim]` of one hard code per position, the Gumbel-max sample of
    /// `logits + gumbel` (a draw from `softmax(logits)`, the code the sampler commits), with
    /// the gradient of the Gumbel softmax `softmax((logits + gumbel) / temperature)`: the
    /// straight-through estimator. Zero where `padding` is true.
    pub fn straight_through_latent(&self, logits: Tensor<3>, padding: &Tensor<2, Bool>, temperature: f64, gumbel: Tensor<3>) -> Tensor<3> {
        let [b, n, c] = logits.dims();
        let soft = softmax((logits + gumbel.detach()) / temperature.max(1e-8), 2);
        let hard = soft.clone().equal(soft.clone().max_dim(2).expand([b, n, c])).float().detach();
        let sample = hard - soft.clone().detach() + soft;
        let codebook = self.vq.codebook(0);
        let d = codebook.dims()[1];
        zero_padding(sample.reshape([b * n, c]).matmul(codebook).reshape([b, n, d]), padding)
    }

    /// Normalised features `[b, 4 n, 263]` of a latent `[b, n, code_dim]` (the decoder alone).
    pub fn features(&self, latent: Tensor<3>) -> Tensor<3> {
        self.vq.decode_latent(latent)
    }

    /// Normalised features of raw ones `[b, frames, 263]` (the tokenizer's input).
    pub fn normalize(&self, raw: Tensor<3>) -> Tensor<3> {
        self.stats.normalize(raw)
    }

    /// Raw (de-normalised) features `[b, 4 n, 263]` of a latent.
    pub fn raw_features(&self, latent: Tensor<3>) -> Tensor<3> {
        self.stats.denormalize(self.features(latent))
    }

    /// Global joint positions `[b, 4 n, 22, 3]` (metres) of a latent.
    pub fn joints(&self, latent: Tensor<3>) -> Tensor<4> {
        recover_from_ric(self.raw_features(latent))
    }

    /// Joint positions of base-layer logits: [`Self::latent`] then [`Self::joints`].
    pub fn joints_of_logits(
        &self,
        logits: Tensor<3>,
        residual: Option<&Tensor<3>>,
        padding: &Tensor<2, Bool>,
        temperature: f64,
        gumbel: Option<Tensor<3>>,
    ) -> Tensor<4> {
        self.joints(self.latent(logits, residual, padding, temperature, gumbel))
    }
}

/// `x` with the rows where `padding` `[b, n]` is true set to zero.
pub fn zero_padding(x: Tensor<3>, padding: &Tensor<2, Bool>) -> Tensor<3> {
    let [b, n, d] = x.dims();
    x.mask_fill(padding.clone().reshape([b, n, 1]).expand([b, n, d]), 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RvqVaeConfig;
    use burn::tensor::{Distribution, TensorData};
    use maskcontrol_motion::{Features, FEATURE_DIM};

    /// HumanML3D-like statistics: MaskControl's group-constant std (reference §1.4).
    fn normalizer() -> Normalizer {
        let std: Vec<f32> = (0..FEATURE_DIM)
            .map(|i| match i {
                0 => 5.1e-4,
                1..=2 => 6.8e-4,
                3 => 6.1e-3,
                4..=66 => 0.1226,
                67..=192 => 0.3004,
                193..=258 => 0.0195,
                _ => 0.0141,
            })
            .collect();
        let mean: Vec<f32> = (0..FEATURE_DIM).map(|i| if i == 3 { 0.95 } else { 0.01 * ((i % 7) as f32 - 3.0) }).collect();
        Normalizer::new(mean, std).unwrap()
    }

    #[test]
    fn decodes_what_the_tokenizer_and_the_host_maths_decode() {
        let device = Device::flex();
        device.seed(3);
        let config = RvqVaeConfig::tiny();
        let x = Tensor::<3>::random([2, 32, 263], Distribution::Normal(0.0, 1.0), &device);
        let vq = config.init(&device).initialize_codebooks(x).valid();
        let des = DifferentiableExpectation::new(vq.clone(), &normalizer(), &device);
        let (b, n, c) = (2, 8, config.num_codes);
        let logits = Tensor::<3>::random([b, n, c], Distribution::Normal(0.0, 2.0), &device);
        let residual_ids: Vec<Tensor<2, Int>> =
            (0..2).map(|_| Tensor::<2>::random([b, n], Distribution::Uniform(0.0, c as f64), &device).int()).collect();
        let padding = Tensor::<2, Bool>::from_data(TensorData::new((0..b * n).map(|i| i >= n + 6).collect::<Vec<bool>>(), [b, n]), &device);
        let residual = des.code_latent(&residual_ids, 1);
        let joints = des.joints_of_logits(logits.clone(), Some(&residual), &padding, 1.0, None);
        assert_eq!(joints.dims(), [b, 4 * n, 22, 3]);
        // The same latent assembled by hand, decoded by the tokenizer, recovered on the host.
        let soft = softmax(logits, 2).reshape([b * n, c]).matmul(vq.codebook(0)).reshape([b, n, config.code_dim]);
        let codes = vq.ids_to_latent(Tensor::stack::<3>(residual_ids, 2).pad_layer0());
        let latent = zero_padding(soft + codes, &padding);
        let decoded = vq.decode_latent(latent).into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
        let ours = joints.into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
        let frames = 4 * n;
        let mut worst = 0.0f64;
        for k in 0..b {
            let f = Features::from_flat(&decoded[k * frames * FEATURE_DIM..(k + 1) * frames * FEATURE_DIM]).unwrap();
            let host = maskcontrol_motion::recover_from_ric(&normalizer().denormalize(&f));
            for (t, pose) in host.frames.iter().enumerate() {
                for (j, p) in pose.iter().enumerate() {
                    for (a, v) in p.iter().enumerate() {
                        let o = ours[((k * frames + t) * 22 + j) * 3 + a] as f64;
                        worst = worst.max((o - v).abs());
                    }
                }
            }
        }
        assert!(worst < 1e-5, "joints differ by {worst} m");
    }

    /// The hand-written decoder backward against autodiff through the same decode, on the
    /// tiny tokenizer and on the `cpu` one (dilations 9, 3, 1; both up-sampling stages), at a
    /// batch of two with a weighted loss on every joint coordinate.
    #[test]
    fn the_taped_latent_gradient_equals_autodiffs() {
        let device = Device::flex();
        device.seed(12);
        for config in [RvqVaeConfig::tiny(), RvqVaeConfig::cpu()] {
            let x = Tensor::<3>::random([2, 32, 263], Distribution::Normal(0.0, 1.0), &device);
            let vq = config.init(&device).initialize_codebooks(x).valid();
            let des = DifferentiableExpectation::new(vq, &normalizer(), &device);
            let (b, n) = (2, 6);
            let latent = Tensor::<3>::random([b, n, config.code_dim], Distribution::Normal(0.0, 1.0), &device);
            let weights = Tensor::<4>::random([b, 4 * n, 22, 3], Distribution::Normal(0.0, 1.0), &device);
            let loss = |j: Tensor<4>| (j * weights.clone().autodiff()).square().sum();

            let leaf = latent.clone().autodiff().require_grad();
            let reference_joints = des.joints(leaf.clone());
            let reference = leaf.grad(&loss(reference_joints.clone()).backward()).unwrap();
            let taped = des.taped_joints(latent);
            let diff = (taped.joints.clone().inner() - reference_joints.inner()).abs().max().into_scalar::<f32>();
            assert!(diff < 1e-5, "the taped forward decodes the same joints ({diff})");
            let l = loss(taped.joints.clone());
            let ours = des.latent_gradient(taped, l);
            let scale = reference.clone().abs().max().into_scalar::<f32>();
            let diff = (ours - reference).abs().max().into_scalar::<f32>();
            assert!(scale > 0.0 && diff <= 1e-4 * scale, "width {}: gradients differ by {diff} (largest {scale})", config.width);
        }
    }

    #[test]
    fn the_straight_through_latent_is_the_sampled_code_with_the_soft_gradient() {
        let device = Device::flex();
        device.seed(5);
        let config = RvqVaeConfig::tiny();
        let x = Tensor::<3>::random([2, 32, 263], Distribution::Normal(0.0, 1.0), &device);
        let vq = config.init(&device).initialize_codebooks(x).valid();
        let des = DifferentiableExpectation::new(vq.clone(), &normalizer(), &device);
        let (b, n, c, d) = (2, 5, config.num_codes, config.code_dim);
        let logits = Tensor::<3>::random([b, n, c], Distribution::Normal(0.0, 2.0), &device);
        let gumbel = Tensor::<3>::random([b, n, c], Distribution::Normal(0.0, 1.0), &device);
        let padding = Tensor::<2, Bool>::from_data(TensorData::new(vec![false; b * n], [b, n]), &device);
        let weights = Tensor::<3>::random([b, n, d], Distribution::Normal(0.0, 1.0), &device).autodiff();

        let leaf = logits.clone().autodiff().require_grad();
        let latent = des.straight_through_latent(leaf.clone(), &padding, 0.5, gumbel.clone().autodiff());
        let sampled = (logits.clone() + gumbel.clone()).argmax(2).reshape([b, n]);
        let diff = (latent.clone().inner() - des.code_latent(&[sampled], 0)).abs().max().into_scalar::<f32>();
        assert!(diff < 1e-6, "forward: the Gumbel-max code's vector ({diff})");
        let ours = leaf.grad(&(latent * weights.clone()).sum().backward()).unwrap();

        let leaf = logits.autodiff().require_grad();
        let soft = softmax((leaf.clone() + gumbel.autodiff()) / 0.5, 2).reshape([b * n, c]).matmul(vq.codebook(0)).reshape([b, n, d]);
        let reference = leaf.grad(&(soft * weights).sum().backward()).unwrap();
        let scale = reference.clone().abs().max().into_scalar::<f32>();
        let diff = (ours - reference).abs().max().into_scalar::<f32>();
        assert!(scale > 0.0 && diff <= 1e-5 * scale.max(1.0), "backward: the Gumbel softmax's gradient ({diff}, largest {scale})");
    }

    /// `ids` `[b, n, q]` as layers 1..=q of a stack whose layer 0 is dropped (-1).
    trait PadLayer0 {
        fn pad_layer0(self) -> Tensor<3, Int>;
    }

    impl PadLayer0 for Tensor<3, Int> {
        fn pad_layer0(self) -> Tensor<3, Int> {
            let [b, n, _] = self.dims();
            Tensor::cat(vec![Tensor::<3, Int>::full([b, n, 1], -1, &self.device()), self], 2)
        }
    }
}
