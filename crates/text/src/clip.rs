//! CLIP's text transformer (Radford et al. 2021, <https://arxiv.org/abs/2103.00020>), the text
//! encoder MaskControl and MoMask were trained with (ViT-B/32: 12 layers, 512 wide, 8 heads,
//! 77 tokens). Loadable from a Hugging Face `CLIPTextModel` / `CLIPTextModelWithProjection`
//! safetensors folder ([`HF_KEY_MAP`]); the weights are not distributed with this project.
//!
//! Pre-LN layers with a causal mask and quick-GELU; the sentence vector is the final hidden
//! state at the end-of-text token, optionally through `text_projection` (what CLIP's
//! `encode_text` returns).

use burn::nn::attention::{generate_autoregressive_mask, MhaInput, MultiHeadAttention, MultiHeadAttentionConfig};
use burn::nn::{Embedding, EmbeddingConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{SentenceEncoder, TokenBatch};

/// The fields of a Hugging Face `CLIPTextConfig` (`config.json`, or its `text_config` part).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct ClipTextConfig {
    #[serde(default = "vocab")]
    pub vocab_size: usize,
    #[serde(default = "hidden")]
    pub hidden_size: usize,
    #[serde(default = "intermediate")]
    pub intermediate_size: usize,
    #[serde(default = "layers")]
    pub num_hidden_layers: usize,
    #[serde(default = "heads")]
    pub num_attention_heads: usize,
    #[serde(default = "positions")]
    pub max_position_embeddings: usize,
    #[serde(default = "eps")]
    pub layer_norm_eps: f64,
    #[serde(default = "quick_gelu")]
    pub hidden_act: String,
    /// Hugging Face's legacy configs say 2; then the end-of-text token is the largest id.
    #[serde(default = "eos")]
    pub eos_token_id: u32,
    /// Width of `text_projection` when the checkpoint has one.
    #[serde(default)]
    pub projection_dim: Option<usize>,
}

fn vocab() -> usize {
    49408
}
fn hidden() -> usize {
    512
}
fn intermediate() -> usize {
    2048
}
fn layers() -> usize {
    12
}
fn heads() -> usize {
    8
}
fn positions() -> usize {
    77
}
fn eps() -> f64 {
    1e-5
}
fn quick_gelu() -> String {
    "quick_gelu".into()
}
fn eos() -> u32 {
    2
}

/// Hugging Face CLIP text tensor names -> this module's paths (Linear weights transposed and
/// LayerNorm `weight`/`bias` renamed by `PyTorchToBurnAdapter`).
pub const HF_KEY_MAP: &[(&str, &str)] = &[
    // text_model.embeddings.{token,position}_embedding -> {token,position}_embedding
    (r"^text_model\.embeddings\.(token|position)_embedding\.(.+)$", "${1}_embedding.$2"),
    // self_attn.{q,k,v,out}_proj -> attn.{query,key,value,output}
    (r"^text_model\.encoder\.layers\.(\d+)\.self_attn\.q_proj\.(.+)$", "layers.$1.attn.query.$2"),
    (r"^text_model\.encoder\.layers\.(\d+)\.self_attn\.k_proj\.(.+)$", "layers.$1.attn.key.$2"),
    (r"^text_model\.encoder\.layers\.(\d+)\.self_attn\.v_proj\.(.+)$", "layers.$1.attn.value.$2"),
    (r"^text_model\.encoder\.layers\.(\d+)\.self_attn\.out_proj\.(.+)$", "layers.$1.attn.output.$2"),
    // layer_norm1/2 and mlp.fc1/fc2 keep their names
    (r"^text_model\.encoder\.layers\.(\d+)\.(layer_norm1|layer_norm2)\.(.+)$", "layers.$1.$2.$3"),
    (r"^text_model\.encoder\.layers\.(\d+)\.mlp\.(fc1|fc2)\.(.+)$", "layers.$1.$2.$3"),
    (r"^text_model\.final_layer_norm\.(.+)$", "final_layer_norm.$1"),
    (r"^text_projection\.(.+)$", "text_projection.$1"),
];

pub const HF_UNUSED: &[&str] = &["text_model.embeddings.position_ids"];

#[derive(Module, Debug)]
pub struct ClipLayer {
    attn: MultiHeadAttention,
    layer_norm1: LayerNorm,
    fc1: Linear,
    fc2: Linear,
    layer_norm2: LayerNorm,
}

impl ClipLayer {
    fn forward(&self, x: Tensor<3>, causal: Tensor<3, Bool>) -> Tensor<3> {
        let h = self.attn.forward(MhaInput::self_attn(self.layer_norm1.forward(x.clone())).mask_attn(causal)).context;
        let x = x + h;
        let h = self.fc1.forward(self.layer_norm2.forward(x.clone()));
        // quick_gelu(x) = x * sigmoid(1.702 x)
        let h = h.clone() * burn::tensor::activation::sigmoid(h * 1.702);
        x + self.fc2.forward(h)
    }
}

#[derive(Module, Debug)]
pub struct ClipText {
    token_embedding: Embedding,
    position_embedding: Embedding,
    layers: Vec<ClipLayer>,
    final_layer_norm: LayerNorm,
    text_projection: Option<Linear>,
    eos_token_id: u32,
    max_len: usize,
    dim: usize,
}

impl ClipTextConfig {
    pub fn init(&self, device: &Device) -> Result<ClipText, String> {
        if self.hidden_act != "quick_gelu" {
            return Err(format!("hidden_act '{}' is not supported (only quick_gelu)", self.hidden_act));
        }
        if !self.hidden_size.is_multiple_of(self.num_attention_heads) {
            return Err(format!("hidden_size {} is not a multiple of {} heads", self.hidden_size, self.num_attention_heads));
        }
        let norm = LayerNormConfig::new(self.hidden_size).with_epsilon(self.layer_norm_eps);
        let layers = (0..self.num_hidden_layers)
            .map(|_| ClipLayer {
                attn: MultiHeadAttentionConfig::new(self.hidden_size, self.num_attention_heads).with_dropout(0.0).init(device),
                layer_norm1: norm.init(device),
                fc1: LinearConfig::new(self.hidden_size, self.intermediate_size).init(device),
                fc2: LinearConfig::new(self.intermediate_size, self.hidden_size).init(device),
                layer_norm2: norm.init(device),
            })
            .collect();
        Ok(ClipText {
            token_embedding: EmbeddingConfig::new(self.vocab_size, self.hidden_size).init(device),
            position_embedding: EmbeddingConfig::new(self.max_position_embeddings, self.hidden_size).init(device),
            layers,
            final_layer_norm: norm.init(device),
            text_projection: self.projection_dim.map(|p| LinearConfig::new(self.hidden_size, p).with_bias(false).init(device)),
            eos_token_id: self.eos_token_id,
            max_len: self.max_position_embeddings,
            dim: self.projection_dim.unwrap_or(self.hidden_size),
        })
    }
}

impl ClipText {
    /// Index of the end-of-text token in each row: the first `eos_token_id`, or with Hugging
    /// Face's legacy `eos_token_id = 2`, the largest id.
    fn eos_positions(&self, tokens: &TokenBatch) -> Vec<usize> {
        tokens
            .ids
            .iter()
            .map(|row| {
                let legacy = self.eos_token_id == 2;
                let found = if legacy { None } else { row.iter().position(|t| *t == self.eos_token_id) };
                found.unwrap_or_else(|| row.iter().enumerate().max_by_key(|(_, t)| **t).map_or(0, |(i, _)| i))
            })
            .collect()
    }

    pub fn embed(&self, tokens: &TokenBatch, device: &Device) -> Tensor<2> {
        let ids = tokens.ids_tensor(device);
        let [batch, length] = ids.dims();
        let positions = Tensor::<1, Int>::arange(0..length as i64, device).reshape([1, length]).repeat_dim(0, batch);
        let mut x = self.token_embedding.forward(ids) + self.position_embedding.forward(positions);
        let causal = generate_autoregressive_mask(batch, length, device);
        for layer in &self.layers {
            x = layer.forward(x, causal.clone());
        }
        let x = self.final_layer_norm.forward(x);
        let hidden = x.dims()[2];
        let index: Vec<i64> = self.eos_positions(tokens).iter().map(|p| *p as i64).collect();
        let index =
            Tensor::<1, Int>::from_data(burn::tensor::TensorData::new(index, [batch]), device).reshape([batch, 1, 1]).repeat_dim(2, hidden);
        let pooled = x.gather(1, index).reshape([batch, hidden]);
        match &self.text_projection {
            Some(p) => p.forward(pooled),
            None => pooled,
        }
    }
}

impl SentenceEncoder for ClipText {
    fn dim(&self) -> usize {
        self.dim
    }

    fn max_len(&self) -> usize {
        self.max_len
    }

    fn encode_tokens(&self, tokens: &TokenBatch, device: &Device) -> Tensor<2> {
        self.embed(tokens, device)
    }
}
