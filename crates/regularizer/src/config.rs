use burn::config::Config;
use maskcontrol_mmm::MaskTransformerConfig;
use maskcontrol_rvq::RvqVaeConfig;

use crate::CONTROL_JOINTS;

/// Sizes of the Logits Regularizer's branch.
#[derive(Config, Debug, PartialEq)]
pub struct LogitsRegularizerConfig {
    /// The base masked transformer's sizes: the copy has its layers.
    pub base: MaskTransformerConfig,
    /// HumanML3D joint indices the control signal carries: the six control joints, or the
    /// pelvis alone for a trajectory-only model.
    pub joints: Vec<usize>,
    /// Channels of the control encoder's convolutional trunk (reference: 512).
    #[config(default = 512)]
    pub encoder_width: usize,
    /// Residual blocks per encoder stage.
    #[config(default = 3)]
    pub encoder_depth: usize,
    #[config(default = 3)]
    pub encoder_dilation_growth: usize,
    /// Dropout inside the encoder's residual blocks (on while training, as the reference).
    #[config(default = 0.2)]
    pub encoder_dropout: f64,
    /// Stride-2 stages: frames per token is `2^down_t` (the tokenizer's 4).
    #[config(default = 2)]
    pub down_t: usize,
    /// Whether the trainable copy reads the caption (reference: yes). Without it the copy sees
    /// the null text that guidance's unconditional pass uses, while the frozen base still reads
    /// the caption: on a small dataset a (caption, path) pair nearly names its training clip,
    /// and a copy that reads the caption learns to recall clips instead of following paths
    /// (docs/results/regularizer.md, "The regularizer recalls its training clips").
    #[config(default = true)]
    pub branch_text: bool,
}

impl LogitsRegularizerConfig {
    /// MaskControl's all-joint regularizer: the paper base, six joints, encoder width 512.
    pub fn paper() -> Self {
        Self::new(MaskTransformerConfig::paper(), CONTROL_JOINTS.to_vec())
    }

    /// MaskControl's pelvis-only ("trajectory") regularizer.
    pub fn paper_trajectory() -> Self {
        Self::new(MaskTransformerConfig::paper(), vec![0])
    }

    /// On the `cpu` base: six joints, encoder width 128.
    pub fn cpu() -> Self {
        Self::new(MaskTransformerConfig::cpu(), CONTROL_JOINTS.to_vec()).with_encoder_width(128)
    }

    /// For tests.
    pub fn tiny() -> Self {
        Self::new(MaskTransformerConfig::tiny(), CONTROL_JOINTS.to_vec()).with_encoder_width(16).with_encoder_depth(1)
    }

    /// Channels of the control signal: relative and absolute xyz per joint.
    pub fn channels(&self) -> usize {
        6 * self.joints.len()
    }

    /// The control encoder's conv sizes, in the tokenizer's config type (same architecture).
    pub fn encoder_sizes(&self) -> RvqVaeConfig {
        RvqVaeConfig::new()
            .with_width(self.encoder_width)
            .with_depth(self.encoder_depth)
            .with_dilation_growth(self.encoder_dilation_growth)
            .with_dropout(self.encoder_dropout)
            .with_down_t(self.down_t)
    }
}
