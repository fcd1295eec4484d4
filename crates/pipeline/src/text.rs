//! Loading a frozen sentence encoder from a Hugging Face folder, and embedding captions.
//!
//! A folder holds `config.json`, `model.safetensors` and `tokenizer.json`. `model_type` "bert"
//! loads all-MiniLM-L6-v2 (the default, installed by `scripts/setup-text-encoder.sh`);
//! "clip_text_model" / "clip" loads CLIP's text transformer.

use std::path::Path;

use burn::store::{ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};
use burn::tensor::Device;
use maskcontrol_text::bert::{self, BertConfig, SentenceBert};
use maskcontrol_text::clip::{self, ClipText, ClipTextConfig};
use maskcontrol_text::{tokenize, SentenceEncoder, TokenBatch};

use crate::tensors::floats;
use crate::{PipelineError, Result};

/// Where the setup script installs all-MiniLM-L6-v2, relative to the project folder.
pub const DEFAULT_DIR: &str = "data/text-encoder/all-MiniLM-L6-v2";

enum Model {
    Bert(SentenceBert),
    Clip(ClipText),
}

/// A loaded encoder with its tokenizer.
pub struct TextEncoder {
    model: Model,
    tokenizer: tokenizers::Tokenizer,
    max_len: usize,
    pad_id: u32,
    pub name: String,
}

fn text_error(path: &Path, problem: impl std::fmt::Display) -> PipelineError {
    PipelineError::Model(format!("{}: {problem}", path.display()))
}

fn load_hf<M: ModuleSnapshot>(mut model: M, path: &Path, key_map: &[(&str, &str)], unused_ok: &[&str]) -> Result<M> {
    if !path.is_file() {
        return Err(text_error(path, "weight file not found (run scripts/setup-text-encoder.sh, or pass another encoder folder)"));
    }
    let mut store = SafetensorsStore::from_file(path).with_from_adapter(PyTorchToBurnAdapter).validate(false).allow_partial(true);
    for (from, to) in key_map {
        store = store.with_key_remapping(*from, *to);
    }
    let result = model.load_from(&mut store).map_err(|e| text_error(path, format!("not a readable safetensors file ({e})")))?;
    let mut problems: Vec<String> = result.errors.iter().map(|e| format!("{e:?}")).collect();
    problems.extend(result.missing.iter().map(|(p, _)| format!("'{p}' is missing")));
    problems.extend(result.unused.iter().filter(|u| !unused_ok.contains(&u.as_str())).map(|u| format!("'{u}' is not part of the model")));
    if !problems.is_empty() {
        let shown: Vec<&str> = problems.iter().take(5).map(String::as_str).collect();
        return Err(text_error(path, format!("does not match the encoder config: {}", shown.join("; "))));
    }
    Ok(model)
}

impl TextEncoder {
    pub fn load(dir: &Path, device: &Device) -> Result<Self> {
        if !dir.is_dir() {
            return Err(text_error(dir, "text encoder folder not found (run scripts/setup-text-encoder.sh)"));
        }
        let config_path = dir.join("config.json");
        let config_text = std::fs::read_to_string(&config_path).map_err(|e| text_error(&config_path, format!("cannot read: {e}")))?;
        let config: serde_json::Value =
            serde_json::from_str(&config_text).map_err(|e| text_error(&config_path, format!("not JSON: {e}")))?;
        let tokenizer_path = dir.join("tokenizer.json");
        let mut tokenizer =
            tokenizers::Tokenizer::from_file(&tokenizer_path).map_err(|e| text_error(&tokenizer_path, format!("not a tokenizer: {e}")))?;
        tokenizer.with_padding(None);
        tokenizer.with_truncation(None).map_err(|e| text_error(&tokenizer_path, e))?;
        let weights = dir.join("model.safetensors");
        let kind = config["model_type"].as_str().unwrap_or_default().to_string();
        let (model, max_len, pad_id) = match kind.as_str() {
            "bert" => {
                let c: BertConfig =
                    serde_json::from_value(config.clone()).map_err(|e| text_error(&config_path, format!("not a BERT config: {e}")))?;
                let model = c.init(device).map_err(|e| text_error(&config_path, e))?;
                let model = load_hf(model, &weights, bert::HF_KEY_MAP, bert::HF_UNUSED)?;
                // sentence-transformers truncates at its own max_seq_length.
                let max_len = std::fs::read_to_string(dir.join("sentence_bert_config.json"))
                    .ok()
                    .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                    .and_then(|v| v["max_seq_length"].as_u64())
                    .map_or(c.max_position_embeddings, |m| m as usize);
                (Model::Bert(model), max_len, c.pad_token_id)
            }
            "clip_text_model" | "clip" => {
                let section = if kind == "clip" { config["text_config"].clone() } else { config.clone() };
                let mut c: ClipTextConfig =
                    serde_json::from_value(section).map_err(|e| text_error(&config_path, format!("not a CLIP text config: {e}")))?;
                // The projection exists only in CLIPTextModelWithProjection / CLIPModel checkpoints.
                if c.projection_dim.is_none() {
                    c.projection_dim = config["projection_dim"].as_u64().map(|p| p as usize);
                }
                let has_projection = safetensors_has(&weights, "text_projection.weight");
                if !has_projection {
                    c.projection_dim = None;
                }
                let model = c.init(device).map_err(|e| text_error(&config_path, e))?;
                let model = load_hf(model, &weights, clip::HF_KEY_MAP, clip::HF_UNUSED)?;
                let pad = tokenizer.get_padding().map_or(0, |p| p.pad_id);
                (Model::Clip(model), c.max_position_embeddings, pad)
            }
            other => return Err(text_error(&config_path, format!("model_type '{other}' is not supported (bert, clip_text_model)"))),
        };
        let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        Ok(Self { model, tokenizer, max_len, pad_id, name })
    }

    fn encoder(&self) -> &dyn SentenceEncoder {
        match &self.model {
            Model::Bert(m) => m,
            Model::Clip(m) => m,
        }
    }

    pub fn dim(&self) -> usize {
        self.encoder().dim()
    }

    pub fn tokenize(&self, sentences: &[&str]) -> Result<TokenBatch> {
        tokenize(&self.tokenizer, sentences, self.max_len, self.pad_id).map_err(PipelineError::Input)
    }

    /// `[n][dim]` embeddings, in batches of `batch` sentences.
    pub fn embed(&self, sentences: &[&str], batch: usize, device: &Device) -> Result<Vec<Vec<f32>>> {
        let mut out = Vec::with_capacity(sentences.len());
        for chunk in sentences.chunks(batch.max(1)) {
            let tokens = self.tokenize(chunk)?;
            let e = self.encoder().encode_tokens(&tokens, device);
            let values = floats(e)?;
            out.extend(values.chunks(self.dim()).map(<[f32]>::to_vec));
        }
        Ok(out)
    }
}

/// Whether a safetensors file has a tensor of that name (header only).
fn safetensors_has(path: &Path, name: &str) -> bool {
    use std::io::Read;
    let Ok(mut f) = std::fs::File::open(path) else { return false };
    let mut len = [0u8; 8];
    if f.read_exact(&mut len).is_err() {
        return false;
    }
    let n = u64::from_le_bytes(len) as usize;
    let mut header = vec![0u8; n.min(100_000_000)];
    f.read_exact(&mut header).is_ok() && String::from_utf8_lossy(&header).contains(&format!("\"{name}\""))
}
