//! Frozen sentence encoders that turn captions into the conditioning vector of the transformers.
//!
//! MaskControl conditions on CLIP ViT-B/32's text embedding (512-d). CLIP's weights cannot be
//! downloaded here, so the default encoder is all-MiniLM-L6-v2 (Wang et al. 2020, a 6-layer
//! 384-wide BERT with mean pooling and L2 normalisation, as sentence-transformers runs it);
//! [`clip`] implements CLIP's text transformer for users who have its weights. Both implement
//! [`SentenceEncoder`]: tokens in, one unit-free vector per sentence out.
//!
//! Loading the files (weights, `tokenizer.json`, `config.json`) is the caller's job; this crate
//! only maps a loaded `tokenizers::Tokenizer` and Burn modules.

pub mod bert;
pub mod clip;

use burn::prelude::*;

/// Token ids and attention mask of a batch of sentences, padded to the longest.
#[derive(Clone, Debug, PartialEq)]
pub struct TokenBatch {
    /// `[batch][length]` token ids (padding included).
    pub ids: Vec<Vec<u32>>,
    /// `[batch][length]`, 1 for real tokens, 0 for padding.
    pub mask: Vec<Vec<u32>>,
}

impl TokenBatch {
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    pub fn width(&self) -> usize {
        self.ids.first().map_or(0, Vec::len)
    }

    pub fn ids_tensor(&self, device: &Device) -> Tensor<2, Int> {
        let flat: Vec<i64> = self.ids.iter().flatten().map(|i| *i as i64).collect();
        Tensor::from_data(burn::tensor::TensorData::new(flat, [self.len(), self.width()]), device)
    }

    pub fn mask_tensor(&self, device: &Device) -> Tensor<2> {
        let flat: Vec<f32> = self.mask.iter().flatten().map(|m| *m as f32).collect();
        Tensor::from_data(burn::tensor::TensorData::new(flat, [self.len(), self.width()]), device)
    }
}

/// Tokenise sentences with a Hugging Face tokenizer, padding to the longest and truncating to
/// `max_len` tokens (special tokens included).
pub fn tokenize(tokenizer: &tokenizers::Tokenizer, sentences: &[&str], max_len: usize, pad_id: u32) -> Result<TokenBatch, String> {
    let encodings = tokenizer.encode_batch(sentences.to_vec(), true).map_err(|e| format!("tokenizer: {e}"))?;
    let width = encodings.iter().map(|e| e.get_ids().len().min(max_len)).max().unwrap_or(0);
    let mut ids = Vec::with_capacity(encodings.len());
    let mut mask = Vec::with_capacity(encodings.len());
    for e in &encodings {
        let mut row: Vec<u32> = e.get_ids().iter().copied().take(max_len).collect();
        let n = row.len();
        row.resize(width, pad_id);
        ids.push(row);
        let mut m = vec![1u32; n];
        m.resize(width, 0);
        mask.push(m);
    }
    Ok(TokenBatch { ids, mask })
}

/// A frozen text encoder: sentences -> `[batch, dim]` embeddings.
pub trait SentenceEncoder {
    /// Width of the sentence embedding.
    fn dim(&self) -> usize;
    /// Longest token sequence the model takes.
    fn max_len(&self) -> usize;
    fn encode_tokens(&self, tokens: &TokenBatch, device: &Device) -> Tensor<2>;
}
