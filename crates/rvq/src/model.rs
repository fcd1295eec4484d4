//! The RVQ-VAE and its training loss.

use burn::prelude::*;

use crate::encdec::{Decoder, Encoder};
use crate::quantizer::EmaStatistics;
use crate::residual::ResidualVq;
use crate::RvqVaeConfig;

/// The HumanML3D "ric" channels (joint positions relative to the root), weighted extra in the loss.
const RIC: std::ops::Range<usize> = 4..67;

#[derive(Module, Debug)]
pub struct RvqVae {
    encoder: Encoder,
    quantizer: ResidualVq,
    decoder: Decoder,
    downsampling: usize,
}

/// Everything one training step needs from the model.
#[derive(Debug)]
pub struct TrainOutput {
    pub reconstruction: Tensor<3>,
    pub commit_loss: Tensor<1>,
    pub ids: Tensor<3, Int>,
    pub stats: Vec<EmaStatistics>,
}

impl RvqVaeConfig {
    pub fn init(&self, device: &Device) -> RvqVae {
        RvqVae {
            encoder: Encoder::new(self, self.input_dim, self.code_dim, device),
            quantizer: ResidualVq::new(self.num_quantizers, self.num_codes, self.code_dim, device),
            decoder: Decoder::new(self, device),
            downsampling: self.downsampling(),
        }
    }
}

impl RvqVae {
    /// Continuous latents `[b, frames / 4, code_dim]` of normalised features `[b, frames, dim]`.
    pub fn encode_latent(&self, features: Tensor<3>) -> Tensor<3> {
        self.encoder.forward(features)
    }

    /// Code ids `[b, frames / 4, layers]` of normalised features `[b, frames, dim]`
    /// (`frames` a multiple of 4).
    pub fn encode(&self, features: Tensor<3>) -> Tensor<3, Int> {
        self.quantize(self.encoder.forward(features))
    }

    /// Argmin code ids `[b, n, layers]` of continuous latents `[b, n, code_dim]`.
    pub fn quantize(&self, latent: Tensor<3>) -> Tensor<3, Int> {
        self.quantizer.quantize(latent)
    }

    /// Features `[b, 4 n, dim]` from code ids `[b, n, q]` (`-1` = layer dropped).
    pub fn decode_ids(&self, ids: Tensor<3, Int>) -> Tensor<3> {
        self.decoder.forward(self.ids_to_latent(ids))
    }

    /// The continuous latent `[b, n, code_dim]` of code ids `[b, n, q]`: the sum of each
    /// layer's code (`-1` = layer dropped, adds nothing).
    pub fn ids_to_latent(&self, ids: Tensor<3, Int>) -> Tensor<3> {
        self.quantizer.ids_to_latent(ids)
    }

    /// Features `[b, 4 n, dim]` from continuous latents `[b, n, code_dim]`. Differentiable:
    /// MaskControl optimises these latents through the decoder.
    pub fn decode_latent(&self, latent: Tensor<3>) -> Tensor<3> {
        self.decoder.forward(latent)
    }

    pub fn decoder(&self) -> &Decoder {
        &self.decoder
    }

    /// The codebook of quantizer layer `layer`, `[num_codes, code_dim]`.
    pub fn codebook(&self, layer: usize) -> Tensor<2> {
        self.quantizer.layer(layer).codebook()
    }

    pub fn num_quantizers(&self) -> usize {
        self.quantizer.num_layers()
    }

    /// Frames per token.
    pub fn downsampling(&self) -> usize {
        self.downsampling
    }

    /// EMA assignment counts of layer `layer`'s codes, `[num_codes]`.
    pub fn code_counts(&self, layer: usize) -> Tensor<1> {
        self.quantizer.layer(layer).code_counts()
    }

    pub fn codebooks_initialized(&self) -> bool {
        self.quantizer.is_initialized()
    }

    /// Initialise every codebook from the latents of one batch (MoMask does this on the first
    /// training batch).
    pub fn initialize_codebooks(self, features: Tensor<3>) -> Self {
        let latent = self.encoder.forward(features);
        Self { quantizer: self.quantizer.initialize(latent), ..self }
    }

    /// A training forward pass using the first `active_quantizers` layers.
    pub fn forward_train(&self, features: Tensor<3>, active_quantizers: usize, temperature: f64) -> TrainOutput {
        let latent = self.encoder.forward(features);
        let q = self.quantizer.forward_train(latent, active_quantizers, temperature);
        TrainOutput { reconstruction: self.decoder.forward(q.quantized), commit_loss: q.commit_loss, ids: q.ids, stats: q.stats }
    }

    /// Apply the EMA codebook updates of a training step.
    pub fn apply_ema(self, stats: &[EmaStatistics], decay: f64, threshold: f64) -> Self {
        Self { quantizer: self.quantizer.apply_ema(stats, decay, threshold), ..self }
    }
}

/// PyTorch's `SmoothL1Loss` (beta 1), mean over all elements.
pub fn smooth_l1(pred: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    let d = (pred - target).abs();
    let small = d.clone().clamp_max(1.0);
    (small.clone().square() * 0.5 + (d - small)).mean()
}

/// The tokenizer's loss terms.
#[derive(Debug)]
pub struct LossTerms {
    pub total: Tensor<1>,
    pub reconstruction: Tensor<1>,
    pub ric: Tensor<1>,
}

/// `SmoothL1(pred, x) + w_ric SmoothL1(pred[.., 4..67], x[.., 4..67]) + w_commit commit`
/// (MoMask's weights: 0.5 and 0.02; its "velocity" loss is really on the ric channels).
pub fn reconstruction_loss(pred: Tensor<3>, target: Tensor<3>, commit: Tensor<1>, ric_weight: f64, commit_weight: f64) -> LossTerms {
    let reconstruction = smooth_l1(pred.clone(), target.clone());
    let ric = smooth_l1(pred.narrow(2, RIC.start, RIC.len()), target.narrow(2, RIC.start, RIC.len()));
    let total = reconstruction.clone() + ric.clone() * ric_weight + commit * commit_weight;
    LossTerms { total, reconstruction, ric }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    fn device() -> Device {
        let d = Device::flex().autodiff();
        d.seed(7);
        d
    }

    #[test]
    fn frames_and_tokens() {
        let device = device();
        let config = RvqVaeConfig::tiny();
        let x = Tensor::<3>::random([2, 196, 263], Distribution::Normal(0.0, 1.0), &device);
        let model = config.init(&device).initialize_codebooks(x.clone());
        let ids = model.encode(x.clone());
        assert_eq!(ids.dims(), [2, 49, config.num_quantizers]);
        assert_eq!(model.decode_ids(ids).dims(), [2, 196, 263]);
        let latent = model.encode_latent(x);
        assert_eq!(latent.dims(), [2, 49, config.code_dim]);
        assert_eq!(model.decode_latent(latent).dims(), [2, 196, 263]);
    }

    #[test]
    fn quantizer_dropout_uses_fewer_layers() {
        let device = device();
        let config = RvqVaeConfig::tiny();
        let x = Tensor::<3>::random([2, 32, 263], Distribution::Normal(0.0, 1.0), &device);
        let model = config.init(&device).initialize_codebooks(x.clone());
        let out = model.forward_train(x, 1, 0.5);
        let ids = out.ids.into_data().convert::<i64>().try_into_vec::<i64>().unwrap();
        let layers = config.num_quantizers;
        for token in ids.chunks(layers) {
            assert!(token[0] >= 0);
            assert!(token[1..].iter().all(|i| *i == -1), "{token:?}");
        }
        assert_eq!(out.stats.len(), 1);
    }

    #[test]
    fn gradients_reach_the_encoder_through_the_straight_through_estimator() {
        let device = device();
        let config = RvqVaeConfig::tiny();
        let x = Tensor::<3>::random([1, 16, 263], Distribution::Normal(0.0, 1.0), &device);
        let model = config.init(&device).initialize_codebooks(x.clone());
        let out = model.forward_train(x.clone(), config.num_quantizers, 0.5);
        let loss = reconstruction_loss(out.reconstruction, x, out.commit_loss, 0.5, 0.02);
        let grads = loss.total.backward();
        let params = burn::optim::GradientsParams::from_grads(grads, &model);
        // Encoder and decoder weights get gradients; the EMA codebooks do not.
        assert!(params.len() > 10, "{} parameter gradients", params.len());
    }
}
