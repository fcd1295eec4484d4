//! Building blocks shared by both transformers: the [`Trunk`] (input projection, text token,
//! sinusoidal positions, post-LN encoder layers, output head), classifier-free guidance, and
//! the additive [`Injections`] through which the Logits Regularizer steers the trunk.

use burn::nn::transformer::{TransformerEncoder, TransformerEncoderConfig, TransformerEncoderLayer};
use burn::nn::{Dropout, DropoutConfig, Gelu, Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;

/// `Linear` initialised as MoMask's `init_weights`: weight ~ N(0, 0.02), bias 0.
pub fn linear(d_in: usize, d_out: usize, device: &Device) -> Linear {
    let mut l = LinearConfig::new(d_in, d_out).with_initializer(Initializer::Normal { mean: 0.0, std: 0.02 }).init(device);
    l.bias = l.bias.map(|b| b.map(|t| t.zeros_like()));
    l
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

/// Sizes of a [`Trunk`].
#[derive(Clone, Copy, Debug)]
pub struct TrunkSizes {
    /// Width of the token embeddings fed in.
    pub code_dim: usize,
    pub latent_dim: usize,
    pub text_dim: usize,
    pub ff_size: usize,
    pub num_heads: usize,
    pub num_layers: usize,
    pub dropout: f64,
    /// Width of the output head.
    pub head_out: usize,
}

/// Tensors added to the trunk's sequence `[b, prefix + n, latent]`: `input` before the first
/// layer, `after_layer[k]` after layer k. The Logits Regularizer (reference §5.1) feeds the
/// frozen base its first zero-linear output and one zero-linear output per copied layer this way.
#[derive(Clone, Debug, Default)]
pub struct Injections {
    pub input: Option<Tensor<3>>,
    /// Empty, or one tensor per layer.
    pub after_layer: Vec<Tensor<3>>,
}

impl Injections {
    pub fn none() -> Self {
        Self::default()
    }

    /// The same injections twice over along the batch, for the batched guidance passes.
    pub fn repeat_batch(&self, times: usize) -> Self {
        let rep = |t: &Tensor<3>| Tensor::cat(vec![t.clone(); times], 0);
        Self { input: self.input.as_ref().map(rep), after_layer: self.after_layer.iter().map(rep).collect() }
    }
}

/// The encoder stack of a trunk: post-LN layers with GELU, N(0, 0.02) weights.
pub fn encoder_config(s: &TrunkSizes) -> TransformerEncoderConfig {
    TransformerEncoderConfig::new(s.latent_dim, s.ff_size, s.num_heads, s.num_layers)
        .with_dropout(s.dropout)
        .with_norm_first(false)
        .with_initializer(Initializer::Normal { mean: 0.0, std: 0.02 })
}

/// The part both of MoMask's transformers share (`input_process`, `cond_emb`, the positional
/// encoding with its dropout, `seqTransEncoder`, the output head; reference §3.1, §4): the
/// sequence is `[text token, extra prefix tokens..., projected embeddings + positions]`.
#[derive(Module, Debug)]
pub struct Trunk {
    input_process: Linear,
    cond_emb: Linear,
    pos_dropout: Dropout,
    /// Post-LN encoder layers with GELU (PyTorch's `TransformerEncoder` defaults, LayerNorm eps
    /// 1e-5, no final norm).
    encoder: TransformerEncoder,
    head: OutputHead,
    latent_dim: usize,
}

impl Trunk {
    pub fn new(s: TrunkSizes, device: &Device) -> Self {
        Self {
            input_process: linear(s.code_dim, s.latent_dim, device),
            cond_emb: linear(s.text_dim, s.latent_dim, device),
            pos_dropout: DropoutConfig::new(s.dropout).init(),
            encoder: encoder_config(&s).init(device),
            head: OutputHead::new(s.latent_dim, s.head_out, device),
            latent_dim: s.latent_dim,
        }
    }

    pub fn latent_dim(&self) -> usize {
        self.latent_dim
    }

    /// `[b, 1 + extra + n, latent]`: the text token `cond_emb(text)`, the `extra` prefix tokens,
    /// then `input_process(embeddings)` plus sinusoidal positions (with dropout), as MoMask's
    /// `trans_forward` builds it.
    pub fn input_sequence(&self, embeddings: Tensor<3>, text: Tensor<2>, extra: Option<Tensor<3>>) -> Tensor<3> {
        let [b, n, _] = embeddings.dims();
        let device = embeddings.device();
        let positions = sinusoidal_positions(n, self.latent_dim, &device).unsqueeze_dim::<3>(0);
        let tokens = self.pos_dropout.forward(self.input_process.forward(embeddings) + positions);
        let cond = self.cond_emb.forward(text).reshape([b, 1, self.latent_dim]);
        let mut parts = vec![cond];
        parts.extend(extra);
        parts.push(tokens);
        Tensor::cat(parts, 1)
    }

    /// `x`, an [`Self::input_sequence`], with its text token replaced by `cond_emb(text)`: the
    /// same sequence for another caption without running `input_process` again.
    pub fn with_text(&self, x: Tensor<3>, text: Tensor<2>) -> Tensor<3> {
        let [b, len, d] = x.dims();
        let cond = self.cond_emb.forward(text).reshape([b, 1, d]);
        Tensor::cat(vec![cond, x.slice([0..b, 1..len])], 1)
    }

    /// The encoder layers, in order (the regularizer copies them).
    pub fn layers(&self) -> &[TransformerEncoderLayer] {
        &self.encoder.layers
    }

    /// Run the layers over `x` with the key-padding mask `padding` (true = pad), adding the
    /// injections where they belong.
    pub fn encode(&self, x: Tensor<3>, padding: Tensor<2, Bool>, injections: &Injections) -> Tensor<3> {
        let layers = self.layers();
        assert!(
            injections.after_layer.is_empty() || injections.after_layer.len() == layers.len(),
            "{} layer injections for {} layers",
            injections.after_layer.len(),
            layers.len()
        );
        let mut h = match &injections.input {
            Some(c) => x + c.clone(),
            None => x,
        };
        for (k, layer) in layers.iter().enumerate() {
            h = layer.forward(h, Some(padding.clone()), None);
            if let Some(z) = injections.after_layer.get(k) {
                h = h + z.clone();
            }
        }
        h
    }

    /// The output head on the positions after the `prefix` tokens: `[b, n, head_out]`.
    pub fn head(&self, h: Tensor<3>, prefix: usize) -> Tensor<3> {
        let [b, len, d] = h.dims();
        self.head.forward(h.slice([0..b, prefix..len, 0..d]))
    }
}

/// The key-padding mask of a sequence with `prefix` leading tokens that are never padding.
pub fn with_prefix(padding: Tensor<2, Bool>, prefix: usize) -> Tensor<2, Bool> {
    let [b, _] = padding.dims();
    let head = Tensor::<2, Int>::zeros([b, prefix], &padding.device()).bool();
    Tensor::cat(vec![head, padding], 1)
}

/// Classifier-free guidance `l_u + s (l_c - l_u)`, with the conditional and unconditional passes
/// in one batch: `forward` gets the inputs `times` times over along the batch, the second copy
/// with zeroed text.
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
