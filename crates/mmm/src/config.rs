use burn::config::Config;

/// Sizes of the masked (base-layer) transformer.
#[derive(Config, Debug, PartialEq)]
pub struct MaskTransformerConfig {
    /// Codes of the tokenizer's base layer; ids `num_codes` and `num_codes + 1` are mask and pad.
    #[config(default = 512)]
    pub num_codes: usize,
    /// Width of the token embedding table (MoMask: the tokenizer's code width, 512).
    #[config(default = 512)]
    pub code_dim: usize,
    /// Transformer width.
    #[config(default = 384)]
    pub latent_dim: usize,
    #[config(default = 8)]
    pub num_layers: usize,
    #[config(default = 6)]
    pub num_heads: usize,
    #[config(default = 1024)]
    pub ff_size: usize,
    #[config(default = 0.2)]
    pub dropout: f64,
    /// Width of the sentence embedding (CLIP ViT-B/32: 512; all-MiniLM-L6-v2: 384).
    #[config(default = 512)]
    pub text_dim: usize,
    /// Probability of dropping the text during training (for classifier-free guidance).
    #[config(default = 0.1)]
    pub cond_drop_prob: f64,
}

impl MaskTransformerConfig {
    /// MaskControl's base model: width 384, 8 layers, 6 heads, feed-forward 1024, CLIP text.
    pub fn paper() -> Self {
        Self::new()
    }

    /// Sized for a 2-core CPU (see `configs/cpu/mmm.toml` for the measurements).
    pub fn cpu() -> Self {
        Self::new().with_code_dim(256).with_latent_dim(256).with_num_layers(4).with_num_heads(4).with_ff_size(512).with_text_dim(384)
    }

    /// For tests.
    pub fn tiny() -> Self {
        Self::new()
            .with_num_codes(32)
            .with_code_dim(16)
            .with_latent_dim(32)
            .with_num_layers(2)
            .with_num_heads(2)
            .with_ff_size(64)
            .with_text_dim(384)
    }

    pub fn mask_id(&self) -> usize {
        self.num_codes
    }

    pub fn pad_id(&self) -> usize {
        self.num_codes + 1
    }
}

/// Sizes of the residual transformer.
#[derive(Config, Debug, PartialEq)]
pub struct ResidualTransformerConfig {
    #[config(default = 512)]
    pub num_codes: usize,
    #[config(default = 512)]
    pub code_dim: usize,
    #[config(default = 384)]
    pub latent_dim: usize,
    #[config(default = 8)]
    pub num_layers: usize,
    #[config(default = 6)]
    pub num_heads: usize,
    #[config(default = 1024)]
    pub ff_size: usize,
    #[config(default = 0.2)]
    pub dropout: f64,
    #[config(default = 512)]
    pub text_dim: usize,
    #[config(default = 0.2)]
    pub cond_drop_prob: f64,
    /// Quantizer layers of the tokenizer (layer 0 comes from the masked transformer).
    #[config(default = 6)]
    pub num_quantizers: usize,
}

impl ResidualTransformerConfig {
    /// MoMask's `tres_nlayer8_ld384_ff1024_rvq6ns_cdp0.2_sw`.
    pub fn paper() -> Self {
        Self::new()
    }

    pub fn cpu() -> Self {
        Self::new().with_code_dim(256).with_latent_dim(256).with_num_layers(4).with_num_heads(4).with_ff_size(512).with_text_dim(384)
    }

    pub fn tiny() -> Self {
        Self::new()
            .with_num_codes(32)
            .with_code_dim(16)
            .with_latent_dim(32)
            .with_num_layers(2)
            .with_num_heads(2)
            .with_ff_size(64)
            .with_text_dim(384)
            .with_num_quantizers(3)
    }

    pub fn pad_id(&self) -> usize {
        self.num_codes
    }
}
