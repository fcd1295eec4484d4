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
    /// How generation applies this branch under classifier-free guidance, chosen on the
    /// validation split for the trained branch (docs/results/regularizer.md, "Issue 37");
    /// `None` (folders without the field) is the reference's `both`. An option, as burn's
    /// `Config` gives a missing field no default when it reads a file.
    pub guidance: Option<ControlGuidance>,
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

/// Where classifier-free guidance puts the branch (issue 37, hypothesis 4). With the signal in
/// both passes the guided change is `s Δc - (s - 1) Δu`: for a copy that reads the null text in
/// both passes (`branch_text = false`) about one Δ, while the text's change is taken `s` times,
/// and for one that reads the caption, `Δu` is never trained.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum ControlGuidance {
    /// The reference's: the signal in both passes, `u_r + s (c_r - u_r)`.
    #[default]
    Both,
    /// The branch in the conditional pass only: `u + s (c_r - u)`.
    Conditional,
    /// The base's guided logits plus the branch's change of the conditional pass, taken once:
    /// `u + s (c - u) + (c_r - c)`.
    Once,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_without_guidance_reads_the_references_and_one_with_it_keeps_it() {
        let config = LogitsRegularizerConfig::cpu();
        let mut json: serde_json::Value = serde_json::from_str(&serde_json::to_string(&config).unwrap()).unwrap();
        json.as_object_mut().unwrap().remove("guidance");
        let old: LogitsRegularizerConfig = serde_json::from_value(json.clone()).unwrap();
        assert_eq!(old.guidance.unwrap_or_default(), ControlGuidance::Both);
        json["guidance"] = "once".into();
        let chosen: LogitsRegularizerConfig = serde_json::from_value(json).unwrap();
        assert_eq!(chosen.guidance, Some(ControlGuidance::Once));
    }
}
