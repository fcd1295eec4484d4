use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::transformer::{TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput};
use burn::nn::{Dropout, DropoutConfig, Embedding, EmbeddingConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig, PaddingConfig1d};
use burn::prelude::*;
use burn::tensor::activation::{leaky_relu, log_softmax};

use crate::EvaluatorConfig;

const SLOPE: f64 = 0.2;

/// Guo et al.'s `MovementConvEncoder` (reference §7.3): frames -> frames / 4 at `width`.
#[derive(Module, Debug)]
struct MovementEncoder {
    conv1: Conv1d,
    conv2: Conv1d,
    dropout: Dropout,
    out: Linear,
}

impl MovementEncoder {
    fn new(c: &EvaluatorConfig, device: &Device) -> Self {
        let conv = |cin| Conv1dConfig::new(cin, c.width, 4).with_stride(2).with_padding(PaddingConfig1d::Explicit(1, 1)).init(device);
        Self {
            conv1: conv(c.motion_features),
            conv2: conv(c.width),
            dropout: DropoutConfig::new(c.dropout).init(),
            out: LinearConfig::new(c.width, c.width).init(device),
        }
    }

    /// `[b, frames, features]` -> `[b, frames / 4, width]`. The first convolution's output is
    /// zeroed beyond each motion's `lengths / 2`, as its own zero padding would be, so that a
    /// motion's embedding does not depend on how far its batch is padded.
    fn forward(&self, x: Tensor<3>, lengths: &[usize]) -> Tensor<3> {
        let x = x.swap_dims(1, 2);
        let x = leaky_relu(self.dropout.forward(self.conv1.forward(x)), SLOPE);
        let x = x.clone() * valid_mask(lengths, 2, x.dims()[2], &x.device()).unsqueeze_dim::<3>(1);
        let x = leaky_relu(self.dropout.forward(self.conv2.forward(x)), SLOPE);
        self.out.forward(x.swap_dims(1, 2))
    }
}

/// `[b, n]`: 1 at the positions `0..length / rate` of each sequence (at least one), 0 after.
fn valid_mask(lengths: &[usize], rate: usize, n: usize, device: &Device) -> Tensor<2> {
    let valid: Vec<f32> = lengths.iter().flat_map(|&l| (0..n).map(move |i| f32::from(u8::from(i < (l / rate).clamp(1, n))))).collect();
    Tensor::from_data(TensorData::new(valid, [lengths.len(), n]), device)
}

/// `Linear -> LayerNorm -> LeakyReLU -> Linear`, the output head of both of Guo et al.'s encoders.
#[derive(Module, Debug)]
struct Head {
    hidden: Linear,
    norm: LayerNorm,
    out: Linear,
}

impl Head {
    fn new(input: usize, hidden: usize, out: usize, device: &Device) -> Self {
        Self {
            hidden: LinearConfig::new(input, hidden).init(device),
            norm: LayerNormConfig::new(hidden).init(device),
            out: LinearConfig::new(hidden, out).init(device),
        }
    }

    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.out.forward(leaky_relu(self.norm.forward(self.hidden.forward(x)), SLOPE))
    }
}

/// Unit vectors along the last axis.
fn normalize(x: Tensor<2>) -> Tensor<2> {
    let norm = x.clone().powf_scalar(2.0).sum_dim(1).sqrt().clamp_min(1e-8);
    x / norm
}

/// The evaluator: a motion encoder and a text head into one embedding space.
#[derive(Module, Debug)]
pub struct TextMotionEvaluator {
    movement: MovementEncoder,
    positions: Embedding,
    sequence: TransformerEncoder,
    motion_head: Head,
    text_head: Head,
}

impl EvaluatorConfig {
    pub fn init(&self, device: &Device) -> TextMotionEvaluator {
        TextMotionEvaluator {
            movement: MovementEncoder::new(self, device),
            positions: EmbeddingConfig::new(self.tokens(self.max_frames), self.width).init(device),
            sequence: TransformerEncoderConfig::new(self.width, 2 * self.width, self.heads, self.layers)
                .with_dropout(self.dropout)
                .with_norm_first(true)
                .init(device),
            motion_head: Head::new(self.width, self.width, self.embedding_dim, device),
            text_head: Head::new(self.text_dim, self.width, self.embedding_dim, device),
        }
    }
}

impl TextMotionEvaluator {
    /// Unit embeddings `[b, embedding_dim]` of normalised motions `[b, frames, features]`
    /// (at least 4 frames, zero-padded beyond each of `lengths`).
    pub fn embed_motion(&self, motion: Tensor<3>, lengths: &[usize]) -> Tensor<2> {
        let device = motion.device();
        let h = self.movement.forward(motion, lengths);
        let [b, n, width] = h.dims();
        assert!(n <= self.positions.weight.dims()[0], "motions of at most {} frames", 4 * self.positions.weight.dims()[0]);
        let h = h + self.positions.weight.val().slice(0..n).unsqueeze_dim::<3>(0);
        let valid = valid_mask(lengths, 4, n, &device);
        let padding = valid.clone().equal_elem(0.0);
        let h = self.sequence.forward(TransformerEncoderInput::new(h).mask_pad(padding));
        let w = valid.unsqueeze_dim::<3>(2);
        let pooled = (h * w.clone()).sum_dim(1).reshape([b, width]) / w.sum_dim(1).reshape([b, 1]);
        normalize(self.motion_head.forward(pooled))
    }

    /// Unit embeddings `[b, embedding_dim]` of sentence embeddings `[b, text_dim]`.
    pub fn embed_text(&self, sentence: Tensor<2>) -> Tensor<2> {
        normalize(self.text_head.forward(sentence))
    }
}

/// Symmetric InfoNCE between matched unit embeddings `text[i]`, `motion[i]` at `temperature`:
/// each text must pick its own motion among the batch's motions and each motion its own text.
/// `excluded[i][j]` (i != j) marks pairs that are not negatives (captions of the same label).
pub fn contrastive_loss(text: Tensor<2>, motion: Tensor<2>, excluded: Tensor<2, Bool>, temperature: f64) -> Tensor<1> {
    let [b, _] = text.dims();
    let device = text.device();
    let similarity = text.matmul(motion.transpose()) / temperature;
    let similarity = similarity.mask_fill(excluded, -1e9);
    let eye = Tensor::<2>::eye(b, &device);
    let rows = (log_softmax(similarity.clone(), 1) * eye.clone()).sum();
    let columns = (log_softmax(similarity, 0) * eye).sum();
    -(rows + columns) / (2.0 * b as f64)
}

#[cfg(test)]
mod tests {
    use burn::optim::{AdamConfig, GradientsParams};

    use super::*;

    fn device() -> Device {
        Device::flex().autodiff()
    }

    #[test]
    fn padding_does_not_change_a_motion_embedding() {
        let device: Device = Device::flex();
        let model = EvaluatorConfig::tiny().with_dropout(0.0).init(&device);
        let motion = Tensor::<3>::random([1, 40, 259], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
        let alone = model.embed_motion(motion.clone(), &[40]);
        let padded = Tensor::cat(vec![motion, Tensor::zeros([1, 24, 259], &device)], 1);
        let with_padding = model.embed_motion(padded, &[40]);
        let diff = (alone.clone() - with_padding).abs().max().into_scalar::<f32>();
        assert!(diff < 1e-5, "{diff}");
        let norm = alone.powf_scalar(2.0).sum().into_scalar::<f32>();
        assert!((norm - 1.0).abs() < 1e-4, "unit embeddings: {norm}");
    }

    #[test]
    fn contrastive_training_matches_texts_to_their_motions() {
        // Four motion classes, each with its own sentence vector: after a little training each
        // text is nearest its own motion, which an untrained model does not manage.
        let device = device();
        let config = EvaluatorConfig::tiny().with_dropout(0.0);
        let mut model = config.init(&device);
        let motion = Tensor::<3>::random([4, 16, 259], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
        let text = Tensor::<2>::random([4, 8], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
        let excluded = Tensor::<2, Bool>::from_data(TensorData::new(vec![false; 16], [4, 4]), &device);
        let mut optim = AdamConfig::new().init();
        let loss_of = |m: &TextMotionEvaluator| {
            contrastive_loss(m.embed_text(text.clone()), m.embed_motion(motion.clone(), &[16; 4]), excluded.clone(), 0.1)
        };
        let first = loss_of(&model).into_scalar::<f32>();
        for _ in 0..60 {
            let loss = loss_of(&model);
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(1e-2, model, grads);
        }
        let last = loss_of(&model).into_scalar::<f32>();
        assert!(last < 0.1 && last < first / 5.0, "loss {first} -> {last}");
        let similarity = model.embed_text(text).matmul(model.embed_motion(motion, &[16; 4]).transpose());
        let best = similarity.argmax(1).into_data().convert::<i64>().try_to_vec::<i64>().unwrap();
        assert_eq!(best, vec![0, 1, 2, 3]);
    }

    #[test]
    fn excluded_pairs_are_not_negatives() {
        // Two identical texts for two different motions: excluding the pair removes the
        // confusion it adds to the loss.
        let device: Device = Device::flex();
        let text = Tensor::<2>::from_data([[1.0f32, 0.0], [1.0, 0.0]], &device);
        let motion = Tensor::<2>::from_data([[1.0f32, 0.0], [1.0, 0.0]], &device);
        let none = Tensor::<2, Bool>::from_data([[false, false], [false, false]], &device);
        let pair = Tensor::<2, Bool>::from_data([[false, true], [true, false]], &device);
        let confused = contrastive_loss(text.clone(), motion.clone(), none, 0.1).into_scalar::<f32>();
        let excluded = contrastive_loss(text, motion, pair, 0.1).into_scalar::<f32>();
        assert!((confused - 2f32.ln()).abs() < 1e-5, "{confused}");
        assert!(excluded.abs() < 1e-5, "{excluded}");
    }
}
