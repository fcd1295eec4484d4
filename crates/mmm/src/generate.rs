//! Text-to-motion generation: iterative unmasking of the base layer, then the residual layers.
//!
//! [`generate_base`] follows MaskControl's version of MoMask's sampler: every position's input
//! is the soft embedding `softmax(logits / t + g) @ table` of the previous step (so logits, not
//! sampled ids, carry the motion), sampled ids only drive the confidence-based re-masking, and
//! the last step's logits are returned for decoding. [`Sampling::Ids`] is MoMask's original
//! sampler (hard ids, top-k filtered).

use burn::prelude::*;
use burn::tensor::activation::softmax;
use burn::tensor::Distribution;

use crate::{MaskTransformer, ResidualTransformer};

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sampling {
    /// MaskControl: soft embeddings of Gumbel-softmax probabilities; decode from logits.
    SoftEmbedding,
    /// MoMask: hard sampled ids; decode from ids.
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
    /// Add Gumbel noise before sampling.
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

/// What the base layer produced.
#[derive(Clone, Debug)]
pub struct BaseOutput {
    /// Sampled ids `[b, n]` (pad id beyond each length).
    pub ids: Tensor<2, Int>,
    /// The last step's logits `[b, n, num_codes]`.
    pub logits: Tensor<3>,
}

/// Padding mask `[b, n]` (true beyond each sample's token count).
pub fn padding_mask(token_lens: &[usize], n: usize, device: &Device) -> Tensor<2, Bool> {
    let flat: Vec<i64> = token_lens.iter().flat_map(|l| (0..n).map(move |p| i64::from(p >= *l))).collect();
    Tensor::<2, Int>::from_data(burn::tensor::TensorData::new(flat, [token_lens.len(), n]), device).bool()
}

fn gumbel_like(x: &Tensor<3>) -> Tensor<3> {
    let u = Tensor::<3>::random(x.dims(), Distribution::Uniform(0.0, 1.0), &x.device());
    -((-(u.clamp_min(1e-20).log())).clamp_min(1e-20).log())
}

/// Keep the largest `ceil((1 - ratio) c)` logits of each position, the rest become -inf.
fn top_k(logits: Tensor<3>, ratio: f64) -> Tensor<3> {
    let c = logits.dims()[2];
    let k = (((1.0 - ratio) * c as f64).ceil() as usize).clamp(1, c);
    let kth = logits.clone().sort_descending(2).narrow(2, k - 1, 1);
    let below = logits.clone().lower(kth.repeat_dim(2, c));
    logits.mask_fill(below, f32::NEG_INFINITY)
}

fn host_floats<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().expect("float tensor")
}

fn host_ints<const D: usize>(t: Tensor<D, Int>) -> Vec<i64> {
    t.into_data().convert::<i64>().try_into_vec::<i64>().expect("int tensor")
}

/// Iterative unmasking of the base layer. `text` `[b, text_dim]`; `token_lens` tokens per
/// sample; `on_step(step, logits)` may change each step's guided logits (logits optimisation
/// hooks in here) and returns the logits to sample from.
pub fn generate_base(
    model: &MaskTransformer,
    text: Tensor<2>,
    token_lens: &[usize],
    config: &GenerationConfig,
    on_step: &mut dyn FnMut(usize, Tensor<3>) -> Tensor<3>,
) -> BaseOutput {
    let device = text.device();
    let b = token_lens.len();
    let n = token_lens.iter().copied().max().unwrap_or(1).max(1);
    let c = model.num_codes();
    let (mask_id, pad_id) = (model.mask_id() as i64, model.pad_id() as i64);
    let padding = padding_mask(token_lens, n, &device);
    let pad_f = padding.clone().float().reshape([b, n, 1]);
    let mut ids: Vec<i64> = token_lens.iter().flat_map(|l| (0..n).map(move |p| if p < *l { mask_id } else { pad_id })).collect();
    let mut scores: Vec<f32> = token_lens.iter().flat_map(|l| (0..n).map(move |p| if p < *l { 0.0 } else { 1e5 })).collect();
    let to_ids = |v: &[i64]| Tensor::<2, Int>::from_data(burn::tensor::TensorData::new(v.to_vec(), [b, n]), &device);
    let mut embeddings = model.embed_ids(to_ids(&ids));
    let d = embeddings.dims()[2];
    let mask_emb = model.special_embedding(model.mask_id()).reshape([1, 1, d]);
    let pad_emb = model.special_embedding(model.pad_id()).reshape([1, 1, d]);
    let mut logits = Tensor::<3>::zeros([b, n, c], &device);
    for step in 0..config.steps {
        let t = if config.steps > 1 { step as f64 / (config.steps - 1) as f64 } else { 0.0 };
        let ratio = (std::f64::consts::FRAC_PI_2 * t).cos();
        // Re-mask the least confident positions of each sample.
        let mut is_mask = vec![0.0f32; b * n];
        for (k, len) in token_lens.iter().enumerate() {
            let count = ((ratio * *len as f64).round() as usize).max(1).min(*len);
            let mut order: Vec<usize> = (0..n).collect();
            order.sort_by(|x, y| scores[k * n + x].total_cmp(&scores[k * n + y]).then(x.cmp(y)));
            for &p in order.iter().take(count) {
                if p < *len {
                    is_mask[k * n + p] = 1.0;
                }
            }
        }
        let mask_t = Tensor::<2>::from_data(burn::tensor::TensorData::new(is_mask.clone(), [b, n]), &device).reshape([b, n, 1]);
        if config.sampling == Sampling::Ids {
            embeddings = model.embed_ids(to_ids(&ids));
        }
        embeddings = embeddings.clone() * (mask_t.clone().neg() + 1.0) + mask_emb.clone() * mask_t.clone();
        let raw = model.forward_guided(embeddings.clone(), text.clone(), padding.clone(), config.cond_scale);
        logits = on_step(step, raw);
        let filtered = match config.topk_ratio {
            Some(r) => top_k(logits.clone(), r),
            None => logits.clone(),
        };
        let mut z = filtered / config.temperature.max(1e-8);
        if config.gumbel {
            z = z.clone() + gumbel_like(&z);
        }
        let probs = softmax(z, 2);
        if config.sampling == Sampling::SoftEmbedding {
            let soft = probs.clone().reshape([b * n, c]).matmul(model.code_table()).reshape([b, n, d]);
            embeddings = soft * (pad_f.clone().neg() + 1.0) + pad_emb.clone() * pad_f.clone();
        }
        let sampled = host_ints(probs.reshape([b * n, c]).categorical(1));
        let confidence = host_floats(
            softmax(logits.clone(), 2)
                .reshape([b * n, c])
                .gather(1, Tensor::<2, Int>::from_data(burn::tensor::TensorData::new(sampled.clone(), [b * n, 1]), &device)),
        );
        for i in 0..b * n {
            if is_mask[i] > 0.5 {
                ids[i] = sampled[i];
                scores[i] = confidence[i];
            } else {
                scores[i] = 1e5;
            }
        }
    }
    BaseOutput { ids: to_ids(&ids), logits }
}

/// The residual layers: layer `i` (1..) sees the summed embeddings of the argmax codes of layers
/// below it. Returns the ids `[b, n]` of layers `1..num_quantizers`.
pub fn generate_residual(
    model: &ResidualTransformer,
    base: &BaseOutput,
    text: Tensor<2>,
    token_lens: &[usize],
    config: &GenerationConfig,
) -> Vec<Tensor<2, Int>> {
    let [b, n, _] = base.logits.dims();
    let device = base.logits.device();
    let padding = padding_mask(token_lens, n, &device);
    let pad_ids = Tensor::<2, Int>::full([b, n], model.pad_id() as i64, &device);
    let with_pad = |ids: Tensor<2, Int>| ids.mask_where(padding.clone(), pad_ids.clone());
    let mut previous = match config.sampling {
        // MaskControl conditions the residual layers on the argmax of the base logits.
        Sampling::SoftEmbedding => base.logits.clone().argmax(2).reshape([b, n]),
        Sampling::Ids => base.ids.clone(),
    };
    let mut history = Tensor::<3>::zeros([b, n, model.input_table(0).dims()[1]], &device);
    let mut out = Vec::new();
    for layer in 1..model.num_quantizers() {
        history = history + model.embed(layer - 1, with_pad(previous.clone()));
        let logits = model.forward_guided(history.clone(), layer, text.clone(), padding.clone(), config.res_cond_scale);
        // Argmax over the codes only: the pad column must never win.
        let c = logits.dims()[2] - 1;
        let ids = logits.narrow(2, 0, c).argmax(2).reshape([b, n]);
        out.push(ids.clone());
        previous = ids;
    }
    out
}

/// The continuous latent `[b, n, code_dim]` to decode: layer 0 as the expectation
/// `softmax(logits / temperature) @ C_0` (MaskControl) or its ids' codes (MoMask), plus the
/// residual layers' codes; padding positions are zero.
pub fn latent(
    codebooks: &[Tensor<2>],
    base: &BaseOutput,
    residual: &[Tensor<2, Int>],
    token_lens: &[usize],
    config: &GenerationConfig,
) -> Tensor<3> {
    let [b, n, c] = base.logits.dims();
    let device = base.logits.device();
    let d = codebooks[0].dims()[1];
    let lookup =
        |table: &Tensor<2>, ids: Tensor<2, Int>| table.clone().select(0, ids.clamp(0, c as i64 - 1).reshape([b * n])).reshape([b, n, d]);
    let mut z = match config.sampling {
        Sampling::SoftEmbedding => softmax(base.logits.clone() / config.temperature.max(1e-8), 2)
            .reshape([b * n, c])
            .matmul(codebooks[0].clone())
            .reshape([b, n, d]),
        Sampling::Ids => lookup(&codebooks[0], base.ids.clone()),
    };
    for (ids, table) in residual.iter().zip(&codebooks[1..]) {
        z = z + lookup(table, ids.clone());
    }
    let keep = padding_mask(token_lens, n, &device).bool_not().float().reshape([b, n, 1]);
    z * keep
}
