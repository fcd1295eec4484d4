//! BERT as sentence-transformers' all-MiniLM-L6-v2 uses it: word + position + token-type
//! embeddings, post-LN encoder layers with GELU, mean pooling over real tokens, L2 norm.
//!
//! The layers are Burn's `TransformerEncoderLayer` (post-LN), whose parts map one-to-one onto
//! Hugging Face's `BertLayer`; see [`HF_KEY_MAP`].

use burn::nn::transformer::{TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput};
use burn::nn::{Embedding, EmbeddingConfig, LayerNorm, LayerNormConfig};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{SentenceEncoder, TokenBatch};

/// The fields of a Hugging Face BERT `config.json` that the model needs.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct BertConfig {
    pub vocab_size: usize,
    pub hidden_size: usize,
    pub num_hidden_layers: usize,
    pub num_attention_heads: usize,
    pub intermediate_size: usize,
    pub max_position_embeddings: usize,
    #[serde(default = "two")]
    pub type_vocab_size: usize,
    #[serde(default = "eps")]
    pub layer_norm_eps: f64,
    #[serde(default)]
    pub pad_token_id: u32,
    #[serde(default = "gelu")]
    pub hidden_act: String,
}

fn two() -> usize {
    2
}

fn eps() -> f64 {
    1e-12
}

fn gelu() -> String {
    "gelu".into()
}

/// Hugging Face `BertModel` tensor names -> this module's paths, in the order they are applied.
/// Linear weights are transposed and LayerNorm `weight`/`bias` become `gamma`/`beta` by
/// `burn::store::PyTorchToBurnAdapter`.
pub const HF_KEY_MAP: &[(&str, &str)] = &[
    // embeddings.LayerNorm -> embeddings.layer_norm
    (r"^embeddings\.LayerNorm\.(.+)$", "embeddings.layer_norm.$1"),
    // encoder.layer.N.attention.self.{query,key,value} -> encoder.layers.N.mha.{query,key,value}
    (r"^encoder\.layer\.(\d+)\.attention\.self\.(query|key|value)\.(.+)$", "encoder.layers.$1.mha.$2.$3"),
    // encoder.layer.N.attention.output.dense -> encoder.layers.N.mha.output
    (r"^encoder\.layer\.(\d+)\.attention\.output\.dense\.(.+)$", "encoder.layers.$1.mha.output.$2"),
    // encoder.layer.N.attention.output.LayerNorm -> encoder.layers.N.norm_1 (after attention)
    (r"^encoder\.layer\.(\d+)\.attention\.output\.LayerNorm\.(.+)$", "encoder.layers.$1.norm_1.$2"),
    // encoder.layer.N.intermediate.dense -> encoder.layers.N.pwff.linear_inner
    (r"^encoder\.layer\.(\d+)\.intermediate\.dense\.(.+)$", "encoder.layers.$1.pwff.linear_inner.$2"),
    // encoder.layer.N.output.dense -> encoder.layers.N.pwff.linear_outer
    (r"^encoder\.layer\.(\d+)\.output\.dense\.(.+)$", "encoder.layers.$1.pwff.linear_outer.$2"),
    // encoder.layer.N.output.LayerNorm -> encoder.layers.N.norm_2 (after the feed-forward)
    (r"^encoder\.layer\.(\d+)\.output\.LayerNorm\.(.+)$", "encoder.layers.$1.norm_2.$2"),
];

/// Tensors of a `BertModel` checkpoint that a sentence encoder does not use.
pub const HF_UNUSED: &[&str] = &["embeddings.position_ids", "pooler.dense.weight", "pooler.dense.bias"];

#[derive(Module, Debug)]
pub struct BertEmbeddings {
    word_embeddings: Embedding,
    position_embeddings: Embedding,
    token_type_embeddings: Embedding,
    layer_norm: LayerNorm,
}

/// A BERT encoder with mean pooling and L2 normalisation (a sentence-transformers model).
#[derive(Module, Debug)]
pub struct SentenceBert {
    embeddings: BertEmbeddings,
    encoder: TransformerEncoder,
    hidden: usize,
    max_len: usize,
}

impl BertConfig {
    pub fn init(&self, device: &Device) -> Result<SentenceBert, String> {
        if self.hidden_act != "gelu" {
            return Err(format!("hidden_act '{}' is not supported (only gelu)", self.hidden_act));
        }
        if !self.hidden_size.is_multiple_of(self.num_attention_heads) {
            return Err(format!("hidden_size {} is not a multiple of {} heads", self.hidden_size, self.num_attention_heads));
        }
        let norm = LayerNormConfig::new(self.hidden_size).with_epsilon(self.layer_norm_eps);
        Ok(SentenceBert {
            embeddings: BertEmbeddings {
                word_embeddings: EmbeddingConfig::new(self.vocab_size, self.hidden_size).init(device),
                position_embeddings: EmbeddingConfig::new(self.max_position_embeddings, self.hidden_size).init(device),
                token_type_embeddings: EmbeddingConfig::new(self.type_vocab_size, self.hidden_size).init(device),
                layer_norm: norm.init(device),
            },
            encoder: TransformerEncoderConfig::new(
                self.hidden_size,
                self.intermediate_size,
                self.num_attention_heads,
                self.num_hidden_layers,
            )
            .with_dropout(0.0)
            .with_norm_first(false)
            .with_layer_norm_eps(self.layer_norm_eps)
            .init(device),
            hidden: self.hidden_size,
            max_len: self.max_position_embeddings,
        })
    }
}

impl SentenceBert {
    /// Last hidden states `[batch, length, hidden]`.
    pub fn hidden_states(&self, ids: Tensor<2, Int>, mask: Tensor<2>) -> Tensor<3> {
        let [batch, length] = ids.dims();
        let device = ids.device();
        let positions = Tensor::<1, Int>::arange(0..length as i64, &device).reshape([1, length]).repeat_dim(0, batch);
        let types = Tensor::<2, Int>::zeros([batch, length], &device);
        let e = &self.embeddings;
        let x = e.word_embeddings.forward(ids) + e.position_embeddings.forward(positions) + e.token_type_embeddings.forward(types);
        let x = e.layer_norm.forward(x);
        let padding = mask.lower_elem(0.5);
        self.encoder.forward(TransformerEncoderInput::new(x).mask_pad(padding))
    }

    /// Mean of the real tokens' hidden states, L2-normalised: `[batch, hidden]`.
    pub fn embed(&self, ids: Tensor<2, Int>, mask: Tensor<2>) -> Tensor<2> {
        let [batch, length] = ids.dims();
        let h = self.hidden_states(ids, mask.clone());
        let m = mask.reshape([batch, length, 1]);
        let sum = (h * m.clone()).sum_dim(1).reshape([batch, self.hidden]);
        let count = m.sum_dim(1).reshape([batch, 1]).clamp_min(1e-9);
        let mean = sum / count;
        let norm = mean.clone().square().sum_dim(1).sqrt().clamp_min(1e-12);
        mean / norm
    }
}

impl SentenceEncoder for SentenceBert {
    fn dim(&self) -> usize {
        self.hidden
    }

    fn max_len(&self) -> usize {
        self.max_len
    }

    fn encode_tokens(&self, tokens: &TokenBatch, device: &Device) -> Tensor<2> {
        self.embed(tokens.ids_tensor(device), tokens.mask_tensor(device))
    }
}
