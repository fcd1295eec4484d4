use std::ops::{Deref, DerefMut};

use serde::{Deserialize, Serialize};

use crate::nn::TrunkSizes;

/// The sizes both of MoMask's transformers share (reference §3.1, §4): the code table they
/// read, the trunk and its text input. A config file holds them flat beside the fields of its
/// own transformer.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TransformerSizes {
    /// Codes per tokenizer layer. The masked transformer's ids `num_codes` and `num_codes + 1`
    /// are mask and pad; the residual transformer's `num_codes` is pad.
    pub num_codes: usize,
    /// Width of the token embedding table (MoMask: the tokenizer's code width, 512).
    pub code_dim: usize,
    /// Transformer width.
    pub latent_dim: usize,
    pub num_layers: usize,
    pub num_heads: usize,
    pub ff_size: usize,
    pub dropout: f64,
    /// Width of the sentence embedding (CLIP ViT-B/32: 512; all-MiniLM-L6-v2: 384).
    pub text_dim: usize,
}

impl TransformerSizes {
    /// MaskControl's (and MoMask's): width 384, 8 layers, 6 heads, feed-forward 1024, CLIP text.
    pub fn paper() -> Self {
        Self { num_codes: 512, code_dim: 512, latent_dim: 384, num_layers: 8, num_heads: 6, ff_size: 1024, dropout: 0.2, text_dim: 512 }
    }

    /// Sized for a 2-core CPU (see `configs/cpu/mmm.toml` for the measurements), MiniLM text.
    pub fn cpu() -> Self {
        Self { code_dim: 256, latent_dim: 256, num_layers: 4, num_heads: 4, ff_size: 512, text_dim: 384, ..Self::paper() }
    }

    /// For tests.
    pub fn tiny() -> Self {
        Self { num_codes: 32, code_dim: 16, latent_dim: 32, num_layers: 2, num_heads: 2, ff_size: 64, text_dim: 384, ..Self::paper() }
    }

    /// The trunk of these sizes with an output head `head_out` wide.
    pub fn trunk(&self, head_out: usize) -> TrunkSizes {
        TrunkSizes {
            code_dim: self.code_dim,
            latent_dim: self.latent_dim,
            text_dim: self.text_dim,
            ff_size: self.ff_size,
            num_heads: self.num_heads,
            num_layers: self.num_layers,
            dropout: self.dropout,
            head_out,
        }
    }
}

/// Sizes of the masked (base-layer) transformer. Its shared sizes read as its own fields
/// (`config.num_codes`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MaskTransformerConfig {
    #[serde(flatten)]
    pub sizes: TransformerSizes,
    /// Probability of dropping the text during training (for classifier-free guidance).
    pub cond_drop_prob: f64,
}

impl MaskTransformerConfig {
    /// MaskControl's base model.
    pub fn paper() -> Self {
        Self::of(TransformerSizes::paper())
    }

    pub fn cpu() -> Self {
        Self::of(TransformerSizes::cpu())
    }

    /// For tests.
    pub fn tiny() -> Self {
        Self::of(TransformerSizes::tiny())
    }

    /// `sizes` with MaskControl's 10 % text dropout.
    pub fn of(sizes: TransformerSizes) -> Self {
        Self { sizes, cond_drop_prob: 0.1 }
    }

    pub fn mask_id(&self) -> usize {
        self.num_codes
    }

    pub fn pad_id(&self) -> usize {
        self.num_codes + 1
    }
}

/// Sizes of the residual transformer. Its shared sizes read as its own fields.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResidualTransformerConfig {
    #[serde(flatten)]
    pub sizes: TransformerSizes,
    pub cond_drop_prob: f64,
    /// Quantizer layers of the tokenizer (layer 0 comes from the masked transformer).
    pub num_quantizers: usize,
}

impl ResidualTransformerConfig {
    /// MoMask's `tres_nlayer8_ld384_ff1024_rvq6ns_cdp0.2_sw`.
    pub fn paper() -> Self {
        Self::of(TransformerSizes::paper())
    }

    pub fn cpu() -> Self {
        Self::of(TransformerSizes::cpu())
    }

    /// For tests: three quantizer layers.
    pub fn tiny() -> Self {
        Self { num_quantizers: 3, ..Self::of(TransformerSizes::tiny()) }
    }

    /// `sizes` with MoMask's 20 % text dropout and six quantizer layers.
    pub fn of(sizes: TransformerSizes) -> Self {
        Self { sizes, cond_drop_prob: 0.2, num_quantizers: 6 }
    }

    pub fn pad_id(&self) -> usize {
        self.num_codes
    }
}

macro_rules! sizes_as_fields {
    ($config:ty) => {
        impl Deref for $config {
            type Target = TransformerSizes;
            fn deref(&self) -> &TransformerSizes {
                &self.sizes
            }
        }

        impl DerefMut for $config {
            fn deref_mut(&mut self) -> &mut TransformerSizes {
                &mut self.sizes
            }
        }
    };
}

sizes_as_fields!(MaskTransformerConfig);
sizes_as_fields!(ResidualTransformerConfig);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_files_keep_their_flat_layout() {
        let json = serde_json::to_value(ResidualTransformerConfig::cpu()).unwrap();
        let keys: Vec<&str> = json.as_object().unwrap().keys().map(String::as_str).collect();
        for key in [
            "num_codes",
            "code_dim",
            "latent_dim",
            "num_layers",
            "num_heads",
            "ff_size",
            "dropout",
            "text_dim",
            "cond_drop_prob",
            "num_quantizers",
        ] {
            assert!(keys.contains(&key), "{key} in {keys:?}");
        }
        let committed = include_str!("../../../models/cpu/mmm.json");
        let mmm: MaskTransformerConfig = serde_json::from_str(committed).unwrap();
        assert_eq!(mmm, MaskTransformerConfig::cpu());
        let residual: ResidualTransformerConfig = serde_json::from_str(include_str!("../../../models/cpu/residual.json")).unwrap();
        assert_eq!(residual, ResidualTransformerConfig::cpu());
    }
}
