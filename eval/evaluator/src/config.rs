use burn::config::Config;

use crate::MOTION_FEATURES;

/// Sizes of the evaluator.
#[derive(Config, Debug, PartialEq)]
pub struct EvaluatorConfig {
    /// Width of the sentence encoder's embedding (all-MiniLM-L6-v2: 384; CLIP ViT-B/32: 512).
    pub text_dim: usize,
    /// Width of the movement encoder and the transformer (Guo et al.: 512).
    pub width: usize,
    /// Width of the shared embedding space (Guo et al.: 512).
    pub embedding_dim: usize,
    #[config(default = 2)]
    pub layers: usize,
    #[config(default = 4)]
    pub heads: usize,
    /// Dropout after each convolution (Guo et al.: 0.2) and inside the transformer.
    #[config(default = 0.2)]
    pub dropout: f64,
    /// Longest motion in frames (HumanML3D: 196), for the learned positions.
    #[config(default = 196)]
    pub max_frames: usize,
    /// Input features per frame.
    #[config(default = "MOTION_FEATURES")]
    pub motion_features: usize,
}

impl EvaluatorConfig {
    /// Guo et al.'s widths over MiniLM sentence embeddings.
    pub fn paper() -> Self {
        Self::new(384, 512, 512)
    }

    /// What trains in minutes on two CPU cores.
    pub fn cpu() -> Self {
        Self::new(384, 128, 128)
    }

    /// For tests.
    pub fn tiny() -> Self {
        Self::new(8, 16, 8).with_layers(1).with_heads(2)
    }

    /// Motion tokens after the two stride-2 convolutions.
    pub fn tokens(&self, frames: usize) -> usize {
        (frames / 4).max(1)
    }
}
