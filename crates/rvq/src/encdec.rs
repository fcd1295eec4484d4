//! The convolutional encoder and decoder (MoMask's `Encoder`, `Decoder`, `Resnet1D`).

use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::interpolate::{Interpolate1d, Interpolate1dConfig, InterpolateMode};
use burn::nn::{Dropout, DropoutConfig, PaddingConfig1d, Relu};
use burn::prelude::*;

use crate::{conv, RvqVaeConfig};

fn conv(cin: usize, cout: usize, kernel: usize, device: &Device) -> Conv1d {
    let pad = kernel / 2;
    Conv1dConfig::new(cin, cout, kernel).with_padding(PaddingConfig1d::Explicit(pad, pad)).init(device)
}

/// Pre-activation residual block: `x + Dropout(Conv_k1(ReLU(Conv_k3,dilated(ReLU(x)))))`.
#[derive(Module, Debug)]
pub struct ResConv1dBlock {
    conv1: Conv1d,
    conv2: Conv1d,
    dropout: Dropout,
    relu: Relu,
}

impl ResConv1dBlock {
    pub fn new(width: usize, dilation: usize, dropout: f64, device: &Device) -> Self {
        Self {
            conv1: Conv1dConfig::new(width, width, 3)
                .with_dilation(dilation)
                .with_padding(PaddingConfig1d::Explicit(dilation, dilation))
                .init(device),
            conv2: Conv1dConfig::new(width, width, 1).init(device),
            dropout: DropoutConfig::new(dropout).init(),
            relu: Relu::new(),
        }
    }

    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.forward_with(x, &mut |x| self.relu.forward(x))
    }

    /// [`Self::forward`] with `relu` for its ReLUs (the taped decoder records them).
    fn forward_with(&self, x: Tensor<3>, relu: &mut dyn FnMut(Tensor<3>) -> Tensor<3>) -> Tensor<3> {
        let h = conv::forward(&self.conv1, relu(x.clone()));
        let h = conv::forward(&self.conv2, relu(h));
        x + self.dropout.forward(h)
    }
}

/// A stack of residual blocks with shrinking dilations (9, 3, 1 for depth 3).
#[derive(Module, Debug)]
pub struct Resnet1d {
    blocks: Vec<ResConv1dBlock>,
}

impl Resnet1d {
    pub fn new(config: &RvqVaeConfig, device: &Device) -> Self {
        let blocks = config.dilations().into_iter().map(|d| ResConv1dBlock::new(config.width, d, config.dropout, device)).collect();
        Self { blocks }
    }

    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.blocks.iter().fold(x, |h, b| b.forward(h))
    }

    fn forward_with(&self, x: Tensor<3>, relu: &mut dyn FnMut(Tensor<3>) -> Tensor<3>) -> Tensor<3> {
        self.blocks.iter().fold(x, |h, b| b.forward_with(h, relu))
    }
}

/// One encoder stage: a stride-2 convolution (kernel 4) halves the time axis, then residual blocks.
#[derive(Module, Debug)]
pub struct DownStage {
    down: Conv1d,
    res: Resnet1d,
}

/// Features `[batch, frames, input_dim]` -> latents `[batch, frames / 4, code_dim]`.
#[derive(Module, Debug)]
pub struct Encoder {
    conv_in: Conv1d,
    stages: Vec<DownStage>,
    conv_out: Conv1d,
    relu: Relu,
}

impl Encoder {
    /// `input_dim -> width`: the tokenizer's encoder; the regularizer reuses the same
    /// architecture on control signals with other channel counts.
    pub fn new(config: &RvqVaeConfig, input_dim: usize, output_dim: usize, device: &Device) -> Self {
        let stages = (0..config.down_t)
            .map(|_| DownStage {
                down: Conv1dConfig::new(config.width, config.width, 4)
                    .with_stride(2)
                    .with_padding(PaddingConfig1d::Explicit(1, 1))
                    .init(device),
                res: Resnet1d::new(config, device),
            })
            .collect();
        Self {
            conv_in: conv(input_dim, config.width, 3, device),
            stages,
            conv_out: conv(config.width, output_dim, 3, device),
            relu: Relu::new(),
        }
    }

    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let h = self.relu.forward(conv::forward(&self.conv_in, x.swap_dims(1, 2)));
        let h = self.stages.iter().fold(h, |h, s| s.res.forward(s.down.forward(h)));
        conv::forward(&self.conv_out, h).swap_dims(1, 2)
    }
}

/// One decoder stage: residual blocks, nearest up-sampling x2, a convolution.
#[derive(Module, Debug)]
pub struct UpStage {
    res: Resnet1d,
    up: Interpolate1d,
    conv: Conv1d,
}

/// Latents `[batch, tokens, code_dim]` -> features `[batch, 4 tokens, input_dim]`.
#[derive(Module, Debug)]
pub struct Decoder {
    conv_in: Conv1d,
    stages: Vec<UpStage>,
    conv_mid: Conv1d,
    conv_out: Conv1d,
    relu: Relu,
}

impl Decoder {
    pub fn new(config: &RvqVaeConfig, device: &Device) -> Self {
        let stages = (0..config.down_t)
            .map(|_| UpStage {
                res: Resnet1d::new(config, device),
                up: Interpolate1dConfig::new()
                    .with_scale_factor(Some(2.0))
                    .with_mode(InterpolateMode::Nearest)
                    .with_align_corners(false)
                    .init(),
                conv: conv(config.width, config.width, 3, device),
            })
            .collect();
        Self {
            conv_in: conv(config.code_dim, config.width, 3, device),
            stages,
            conv_mid: conv(config.width, config.width, 3, device),
            conv_out: conv(config.width, config.input_dim, 3, device),
            relu: Relu::new(),
        }
    }

    pub fn forward(&self, latent: Tensor<3>) -> Tensor<3> {
        self.forward_with(latent, &mut |x| self.relu.forward(x))
    }

    fn forward_with(&self, latent: Tensor<3>, relu: &mut dyn FnMut(Tensor<3>) -> Tensor<3>) -> Tensor<3> {
        let h = relu(conv::forward(&self.conv_in, latent.swap_dims(1, 2)));
        let h = self.stages.iter().fold(h, |h, s| conv::forward(&s.conv, s.up.forward(s.res.forward_with(h, relu))));
        let h = relu(conv::forward(&self.conv_mid, h));
        conv::forward(&self.conv_out, h).swap_dims(1, 2)
    }
}

/// Where each ReLU of a decoder forward was cut (`true` where its input was <= 0), in the order
/// of the forward: what the hand-written backward ([`DecoderBackward`]) needs of it.
#[derive(Clone, Debug)]
pub struct DecoderTape {
    relu_off: Vec<Tensor<3, Bool>>,
}

impl DecoderTape {
    fn relu(&mut self, x: Tensor<3>) -> Tensor<3> {
        let off = x.clone().lower_equal_elem(0.0);
        self.relu_off.push(off.clone());
        x.mask_fill(off, 0.0)
    }
}

impl Decoder {
    /// [`Self::forward`] on the inner (non-autodiff) device, keeping what
    /// [`DecoderBackward::input_gradient`] needs. Dropout is off there (it acts only under
    /// autodiff), as in any frozen or inference use.
    pub fn forward_taped(&self, latent: Tensor<3>) -> (Tensor<3>, DecoderTape) {
        let mut tape = DecoderTape { relu_off: Vec::with_capacity(16) };
        let features = self.forward_with(latent.inner(), &mut |x| tape.relu(x));
        (features, tape)
    }
}

/// The frozen decoder's gradient with respect to its input latent, written out by hand: each
/// convolution's input gradient is one lowered convolution ([`conv::InputGradient`]), each
/// ReLU a mask, each up-sampling a sum over the frame pairs it repeated. Autodiff records and
/// replays about 200 small operations for the same (the im2col copies, their slice-and-pad
/// backward, the ReLU masks); this is the logits optimisation's inner loop.
/// `RvqVae::decode_latent` under autodiff stays the reference it is tested against.
#[derive(Clone, Debug)]
pub struct DecoderBackward {
    conv_in: conv::InputGradient,
    /// Per stage: its blocks' `(conv1, conv2)`, then its convolution.
    stages: Vec<(Vec<(conv::InputGradient, conv::InputGradient)>, conv::InputGradient)>,
    conv_mid: conv::InputGradient,
    conv_out: conv::InputGradient,
}

impl DecoderBackward {
    /// `None` when a convolution is not of the stride-1, explicitly padded kind the lowering
    /// handles (every decoder this crate builds is).
    pub fn new(decoder: &Decoder) -> Option<Self> {
        let of = conv::InputGradient::of;
        let stages = decoder
            .stages
            .iter()
            .map(|s| Some((s.res.blocks.iter().map(|b| Some((of(&b.conv1)?, of(&b.conv2)?))).collect::<Option<Vec<_>>>()?, of(&s.conv)?)))
            .collect::<Option<Vec<_>>>()?;
        Some(Self { conv_in: of(&decoder.conv_in)?, stages, conv_mid: of(&decoder.conv_mid)?, conv_out: of(&decoder.conv_out)? })
    }

    /// `dL/dlatent` `[b, n, code_dim]` of `dL/dfeatures` `[b, 4 n, features]`, through the
    /// forward that left `tape`.
    pub fn input_gradient(&self, tape: &DecoderTape, grad: Tensor<3>) -> Tensor<3> {
        let mut off = tape.relu_off.iter().rev();
        let mut relu = |g: Tensor<3>| g.mask_fill(off.next().expect("one mask per ReLU").clone(), 0.0);
        let g = self.conv_out.apply(grad.inner().swap_dims(1, 2));
        let mut g = self.conv_mid.apply(relu(g));
        for (blocks, conv) in self.stages.iter().rev() {
            g = pair_sum(conv.apply(g));
            for (conv1, conv2) in blocks.iter().rev() {
                let inner = conv1.apply(relu(conv2.apply(g.clone())));
                g = g + relu(inner);
            }
        }
        self.conv_in.apply(relu(g)).swap_dims(1, 2)
    }
}

/// The gradient of nearest x2 up-sampling, which repeated each frame: the sum of each pair.
fn pair_sum(g: Tensor<3>) -> Tensor<3> {
    let [b, c, t] = g.dims();
    g.reshape([b, c, t / 2, 2]).sum_dim(3).reshape([b, c, t / 2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_upsampling_repeats_each_frame() {
        // PyTorch's Upsample(scale_factor=2, mode="nearest"): [a, b, c] -> [a, a, b, b, c, c].
        let device = Device::flex();
        let up =
            Interpolate1dConfig::new().with_scale_factor(Some(2.0)).with_mode(InterpolateMode::Nearest).with_align_corners(false).init();
        let x = Tensor::<3>::from_floats([[[1.0, 2.0, 3.0]]], &device);
        let y = up.forward(x).into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
        assert_eq!(y, vec![1.0, 1.0, 2.0, 2.0, 3.0, 3.0]);
    }

    #[test]
    fn encoder_and_decoder_shapes() {
        let device = Device::flex();
        let config = RvqVaeConfig::tiny();
        let enc = Encoder::new(&config, 263, config.code_dim, &device);
        let dec = Decoder::new(&config, &device);
        let z = enc.forward(Tensor::zeros([2, 64, 263], &device));
        assert_eq!(z.dims(), [2, 16, config.code_dim]);
        assert_eq!(dec.forward(z).dims(), [2, 64, 263]);
    }
}
