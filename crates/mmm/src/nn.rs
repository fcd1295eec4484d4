//! Building blocks shared by both transformers.

use burn::nn::transformer::{TransformerEncoder, TransformerEncoderConfig};
use burn::nn::{Gelu, Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;

/// `Linear` initialised as MoMask's `init_weights`: weight ~ N(0, 0.02), bias 0.
pub fn linear(d_in: usize, d_out: usize, device: &Device) -> Linear {
    let mut l = LinearConfig::new(d_in, d_out).with_initializer(Initializer::Normal { mean: 0.0, std: 0.02 }).init(device);
    l.bias = l.bias.map(|b| b.map(|t| t.zeros_like()));
    l
}

/// The transformer trunk: post-LN encoder layers with GELU (PyTorch's `TransformerEncoder`
/// defaults, LayerNorm eps 1e-5, no final norm).
pub fn trunk(d_model: usize, ff: usize, heads: usize, layers: usize, dropout: f64, device: &Device) -> TransformerEncoder {
    TransformerEncoderConfig::new(d_model, ff, heads, layers)
        .with_dropout(dropout)
        .with_norm_first(false)
        .with_initializer(Initializer::Normal { mean: 0.0, std: 0.02 })
        .init(device)
}

/// Sinusoidal positions `[n, d]`: `pe[p, 2i] = sin(p w_i)`, `pe[p, 2i+1] = cos(p w_i)`,
/// `w_i = 10000^(-2i/d)`.
pub fn sinusoidal_positions(n: usize, d: usize, device: &Device) -> Tensor<2> {
    let mut pe = vec![0.0f32; n * d];
    for p in 0..n {
        for i in (0..d).step_by(2) {
            let w = (-(i as f64) * (10000f64.ln() / d as f64)).exp();
            pe[p * d + i] = (p as f64 * w).sin() as f32;
            if i + 1 < d {
                pe[p * d + i + 1] = (p as f64 * w).cos() as f32;
            }
        }
    }
    Tensor::from_data(burn::tensor::TensorData::new(pe, [n, d]), device)
}

/// MoMask's output head: `Linear -> GELU -> LayerNorm(1e-12) -> Linear`.
#[derive(Module, Debug)]
pub struct OutputHead {
    dense: Linear,
    norm: LayerNorm,
    out: Linear,
    gelu: Gelu,
}

impl OutputHead {
    pub fn new(d_model: usize, d_out: usize, device: &Device) -> Self {
        Self {
            dense: linear(d_model, d_model, device),
            norm: LayerNormConfig::new(d_model).with_epsilon(1e-12).init(device),
            out: linear(d_model, d_out, device),
            gelu: Gelu::new(),
        }
    }

    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.out.forward(self.norm.forward(self.gelu.forward(self.dense.forward(x))))
    }
}

/// Classifier-free guidance `l_u + s (l_c - l_u)`, with the conditional and unconditional passes
/// in one batch: `forward` gets the inputs twice over, the second half with zeroed text.
pub fn guided(text: Tensor<2>, scale: f64, forward: impl Fn(Tensor<2>, usize) -> Tensor<3>) -> Tensor<3> {
    let b = text.dims()[0];
    if scale == 1.0 {
        return forward(text, 1);
    }
    let both = forward(Tensor::cat(vec![text.clone(), text.zeros_like()], 0), 2);
    let [_, n, c] = both.dims();
    let cond = both.clone().slice([0..b, 0..n, 0..c]);
    let uncond = both.slice([b..2 * b, 0..n, 0..c]);
    uncond.clone() + (cond - uncond) * scale
}
