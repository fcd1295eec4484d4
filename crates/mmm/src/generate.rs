//! Text-to-motion generation: iterative unmasking of the base layer, then the residual layers.
//!
//! [`unmask`] follows MaskControl's version of MoMask's sampler (reference §3.3): every
//! position's input is the soft embedding `softmax(logits / t + g) @ table` of the previous step
//! (so logits, not sampled ids, carry the motion), sampled ids only drive the confidence-based
//! re-masking, and the last step's logits are returned for decoding. [`Sampling::Ids`] is
//! MoMask's own sampler: ids drawn from the top-k filtered softmax at the temperature, fed back
//! as hard embeddings.
//!
//! The loop is generic over the model ([`MaskedModel`]: the plain masked transformer, or the
//! regularized one) and lets a [`StepHook`] replace each step's logits (logits optimization).
//! It runs on a fixed canvas of `canvas` tokens whatever the lengths, with one random stream per
//! sample ([`SampleRngs`]), so that a prompt's motion does not depend on its batch.

use burn::prelude::*;
use burn::tensor::TensorData;

use crate::nn::Injections;
use crate::noise::{argmax, categorical, softmax, top_k, SampleRngs};
use crate::{MaskTransformer, ResidualTransformer};

/// How the unmasking loop turns logits into tokens. With the `clap` feature it is also the
/// command line's `--sampling` value (the doc comments are its help).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum Sampling {
    /// MaskControl's sampler: Gumbel-softmax soft embeddings, decode from the logits, argmax
    /// residual layers.
    #[cfg_attr(feature = "clap", value(name = "soft"))]
    SoftEmbedding,
    /// MoMask's: ids drawn from the top-k softmax at the temperature, decode from ids, residual
    /// layers drawn from their top-k.
    Ids,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GenerationConfig {
    /// Unmasking steps (cosine schedule).
    pub steps: usize,
    /// Classifier-free guidance scale of the base layer.
    pub cond_scale: f64,
    /// Classifier-free guidance scale of the residual layers.
    pub res_cond_scale: f64,
    /// Softmax temperature of the base-layer sampling.
    pub temperature: f64,
    /// Keep only the top `(1 - ratio)` share of the logits before sampling (MoMask: 0.9, i.e.
    /// the 10 % most likely codes). `None`: no filter (MaskControl).
    pub topk_ratio: Option<f64>,
    /// Soft sampling: add Gumbel noise to the logits before the softmax (MaskControl does).
    pub gumbel: bool,
    pub sampling: Sampling,
}

impl Default for GenerationConfig {
    fn default() -> Self {
        Self {
            steps: 10,
            cond_scale: 4.0,
            res_cond_scale: 5.0,
            temperature: 1.0,
            topk_ratio: None,
            gumbel: true,
            sampling: Sampling::SoftEmbedding,
        }
    }
}

impl GenerationConfig {
    /// MoMask's sampler with its defaults (top-k 0.9, temperature 1, no Gumbel noise).
    pub fn momask() -> Self {
        Self { topk_ratio: Some(0.9), gumbel: false, sampling: Sampling::Ids, ..Self::default() }
    }

    /// The defaults of `sampling`'s sampler.
    pub fn of(sampling: Sampling) -> Self {
        match sampling {
            Sampling::SoftEmbedding => Self::default(),
            Sampling::Ids => Self::momask(),
        }
    }
}

/// What the base layer produced.
#[derive(Clone, Debug)]
pub struct BaseOutput {
    /// Sampled ids `[b, n]` (pad id beyond each length).
    pub ids: Tensor<2, Int>,
    /// The last step's logits `[b, n, num_codes]` (after the hook).
    pub logits: Tensor<3>,
}

/// Padding mask `[b, n]` (true beyond each sample's token count).
pub fn padding_mask(token_lens: &[usize], n: usize, device: &Device) -> Tensor<2, Bool> {
    let flat: Vec<bool> = token_lens.iter().flat_map(|l| (0..n).map(move |p| p >= *l)).collect();
    Tensor::from_data(TensorData::new(flat, [token_lens.len(), n]), device)
}

/// What the model sees at one unmasking step.
pub struct StepInput<'a> {
    pub step: usize,
    /// Input embeddings `[b, n, code_dim]` in the transformer's own input space (masked
    /// positions hold the mask embedding).
    pub embeddings: &'a Tensor<3>,
    /// `[b, n]`, true beyond each sample's length.
    pub padding: &'a Tensor<2, Bool>,
    /// `[b, n]`, true where the position is masked at this step.
    pub is_mask: &'a Tensor<2, Bool>,
    /// The previous step's logits `[b, n, codes]` (after the hook); `None` at the first step.
    pub previous_logits: Option<&'a Tensor<3>>,
    /// Text embeddings `[b, text_dim]`.
    pub text: &'a Tensor<2>,
    pub cond_scale: f64,
}

/// A model the unmasking loop can run: the base's tables, and guided logits for a step.
pub trait MaskedModel {
    /// The masked transformer whose embedding tables the loop uses.
    fn base(&self) -> &MaskTransformer;
    /// Classifier-free-guided logits `[b, n, codes]` for one step.
    fn guided_logits(&self, input: &StepInput) -> Tensor<3>;
}

impl MaskedModel for MaskTransformer {
    fn base(&self) -> &MaskTransformer {
        self
    }

    fn guided_logits(&self, input: &StepInput) -> Tensor<3> {
        self.forward_guided(input.embeddings.clone(), input.text.clone(), input.padding.clone(), input.cond_scale, &Injections::none())
    }
}

/// Where the loop is when it hands a step's logits to the hook.
pub struct StepState<'a> {
    pub step: usize,
    pub steps: usize,
    pub token_lens: &'a [usize],
    /// `[b, n]`, true where the position was masked at this step.
    pub is_mask: &'a Tensor<2, Bool>,
}

/// Sees every step's guided logits and may replace them (logits optimization goes here).
pub trait StepHook {
    fn on_step(&mut self, state: &StepState, logits: Tensor<3>) -> Tensor<3>;
}

/// The hook that changes nothing.
pub struct NoHook;

impl StepHook for NoHook {
    fn on_step(&mut self, _state: &StepState, logits: Tensor<3>) -> Tensor<3> {
        logits
    }
}

fn host_floats<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().expect("float tensor")
}

/// Which positions of each sample to mask at a step: the `max(1, round(ratio len))` least
/// confident ones (a stable sort, so ties go to the earlier position).
fn remask(scores: &[f32], token_lens: &[usize], n: usize, ratio: f64) -> Vec<bool> {
    let mut is_mask = vec![false; token_lens.len() * n];
    for (k, len) in token_lens.iter().enumerate() {
        let count = ((ratio * *len as f64).round() as usize).clamp(1, *len);
        let mut order: Vec<usize> = (0..*len).collect();
        order.sort_by(|x, y| scores[k * n + x].total_cmp(&scores[k * n + y]));
        for &p in order.iter().take(count) {
            is_mask[k * n + p] = true;
        }
    }
    is_mask
}

/// Iterative unmasking of the base layer on a canvas of `canvas` tokens. `text` `[b, text_dim]`;
/// `token_lens` tokens per sample (1..=canvas); `rngs` one stream per sample.
#[allow(clippy::too_many_arguments)]
pub fn unmask<M: MaskedModel + ?Sized>(
    model: &M,
    text: Tensor<2>,
    token_lens: &[usize],
    canvas: usize,
    config: &GenerationConfig,
    rngs: &mut SampleRngs,
    hook: &mut dyn StepHook,
) -> BaseOutput {
    let base = model.base();
    let device = text.device();
    let (b, n, c) = (token_lens.len(), canvas, base.num_codes());
    assert!(token_lens.iter().all(|l| (1..=n).contains(l)), "token lengths {token_lens:?} must be in 1..={n}");
    assert_eq!(rngs.len(), b, "one random stream per sample");
    let (mask_id, pad_id) = (base.mask_id() as i64, base.pad_id() as i64);
    let padding = padding_mask(token_lens, n, &device);
    let mut ids: Vec<i64> = token_lens.iter().flat_map(|l| (0..n).map(move |p| if p < *l { mask_id } else { pad_id })).collect();
    let mut scores: Vec<f32> = vec![0.0; b * n];
    let to_ids = |v: &[i64]| Tensor::<2, Int>::from_data(TensorData::new(v.to_vec(), [b, n]), &device);
    let mut embeddings = base.embed_ids(to_ids(&ids));
    let d = embeddings.dims()[2];
    let mask_emb = base.special_embedding(base.mask_id()).reshape([1, 1, d]).expand([b, n, d]);
    let pad_emb = base.special_embedding(base.pad_id()).reshape([1, 1, d]).expand([b, n, d]);
    let pad_3d = padding.clone().reshape([b, n, 1]).expand([b, n, d]);
    let mut logits: Option<Tensor<3>> = None;
    for step in 0..config.steps {
        let t = if config.steps > 1 { step as f64 / (config.steps - 1) as f64 } else { 0.0 };
        let is_mask = remask(&scores, token_lens, n, (std::f64::consts::FRAC_PI_2 * t).cos());
        let mask_2d = Tensor::<2, Bool>::from_data(TensorData::new(is_mask.clone(), [b, n]), &device);
        if config.sampling == Sampling::Ids {
            embeddings = base.embed_ids(to_ids(&ids));
        }
        embeddings = embeddings.mask_where(mask_2d.clone().reshape([b, n, 1]).expand([b, n, d]), mask_emb.clone());
        let input = StepInput {
            step,
            embeddings: &embeddings,
            padding: &padding,
            is_mask: &mask_2d,
            previous_logits: logits.as_ref(),
            text: &text,
            cond_scale: config.cond_scale,
        };
        let raw = model.guided_logits(&input);
        let state = StepState { step, steps: config.steps, token_lens, is_mask: &mask_2d };
        let step_logits = hook.on_step(&state, raw);
        let host = host_floats(step_logits.clone());
        let gumbel = (config.sampling == Sampling::SoftEmbedding && config.gumbel).then(|| rngs.gumbel(n * c));
        let inv_t = 1.0 / config.temperature.max(1e-8);
        let mut probs = vec![0.0f32; b * n * c];
        for (k, len) in token_lens.iter().enumerate() {
            for p in 0..n {
                let i = k * n + p;
                let row = &host[i * c..(i + 1) * c];
                let filtered = match config.topk_ratio {
                    Some(r) => top_k(row, r),
                    None => row.to_vec(),
                };
                // MaskControl samples from softmax(l / t + g); MoMask from softmax(topk(l) / t).
                let z: Vec<f32> = match &gumbel {
                    Some(g) => filtered.iter().zip(&g[i * c..(i + 1) * c]).map(|(l, g)| (*l as f64 * inv_t) as f32 + g).collect(),
                    None => filtered.iter().map(|l| (*l as f64 * inv_t) as f32).collect(),
                };
                let q = softmax(&z, 1.0);
                let sampled = categorical(&q, rngs.uniform(k));
                for (dst, v) in probs[i * c..(i + 1) * c].iter_mut().zip(&q) {
                    *dst = *v as f32;
                }
                if p >= *len {
                    continue;
                }
                if is_mask[i] {
                    ids[i] = sampled as i64;
                    scores[i] = softmax(row, 1.0)[sampled] as f32;
                } else {
                    scores[i] = 1e5;
                }
            }
        }
        if config.sampling == Sampling::SoftEmbedding {
            let probs = Tensor::<3>::from_data(TensorData::new(probs, [b, n, c]), &device);
            let soft = probs.reshape([b * n, c]).matmul(base.code_table()).reshape([b, n, d]);
            embeddings = soft.mask_where(pad_3d.clone(), pad_emb.clone());
        }
        logits = Some(step_logits);
    }
    let logits = logits.unwrap_or_else(|| Tensor::zeros([b, n, c], &device));
    BaseOutput { ids: to_ids(&ids), logits }
}

/// The residual layers: layer `i` (1..) sees the summed embeddings of the codes of the layers
/// below it. MaskControl conditions on the argmax of the base logits and takes each layer's
/// argmax; MoMask ([`Sampling::Ids`]) on the sampled base ids, drawing each layer from its
/// top-k (0.9 unless the config names another) at temperature 1. The pad column is never a
/// candidate. Returns the ids `[b, n]` of layers `1..num_quantizers`.
pub fn generate_residual(
    model: &ResidualTransformer,
    base: &BaseOutput,
    text: Tensor<2>,
    token_lens: &[usize],
    config: &GenerationConfig,
    rngs: &mut SampleRngs,
) -> Vec<Tensor<2, Int>> {
    let [b, n, c] = base.logits.dims();
    let device = base.logits.device();
    let padding = padding_mask(token_lens, n, &device);
    let pad_ids = Tensor::<2, Int>::full([b, n], model.pad_id() as i64, &device);
    let with_pad = |ids: Tensor<2, Int>| ids.mask_where(padding.clone(), pad_ids.clone());
    let to_ids = |v: Vec<i64>| Tensor::<2, Int>::from_data(TensorData::new(v, [b, n]), &device);
    let mut previous = match config.sampling {
        Sampling::SoftEmbedding => to_ids(host_floats(base.logits.clone()).chunks(c).map(|row| argmax(row) as i64).collect()),
        Sampling::Ids => base.ids.clone(),
    };
    let mut history = Tensor::<3>::zeros([b, n, model.input_table(0).dims()[1]], &device);
    let mut out = Vec::new();
    for layer in 1..model.num_quantizers() {
        history = history + model.embed(layer - 1, with_pad(previous.clone()));
        let logits = model.forward_guided(history.clone(), layer, text.clone(), padding.clone(), config.res_cond_scale);
        let width = logits.dims()[2];
        let host = host_floats(logits);
        let mut ids = Vec::with_capacity(b * n);
        for (i, row) in host.chunks(width).enumerate() {
            let codes = &row[..c];
            ids.push(match config.sampling {
                Sampling::SoftEmbedding => argmax(codes) as i64,
                Sampling::Ids => {
                    let filtered = top_k(codes, config.topk_ratio.unwrap_or(0.9));
                    categorical(&softmax(&filtered, 1.0), rngs.uniform(i / n)) as i64
                }
            });
        }
        let ids = to_ids(ids);
        out.push(ids.clone());
        previous = ids;
    }
    out
}
