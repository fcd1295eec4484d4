use burn::config::Config;

/// Sizes and training constants of the RVQ-VAE.
#[derive(Config, Debug, PartialEq)]
pub struct RvqVaeConfig {
    /// Feature width of a motion frame (263 for HumanML3D's 22 joints).
    #[config(default = 263)]
    pub input_dim: usize,
    /// Channels of the convolutional trunk.
    #[config(default = 512)]
    pub width: usize,
    /// Width of a latent and of every code.
    #[config(default = 512)]
    pub code_dim: usize,
    /// Codes per codebook.
    #[config(default = 512)]
    pub num_codes: usize,
    /// Residual quantizer layers (separate codebooks).
    #[config(default = 6)]
    pub num_quantizers: usize,
    /// Stride-2 down-sampling stages: time shrinks by `2^down_t`.
    #[config(default = 2)]
    pub down_t: usize,
    /// Residual blocks per stage (dilations `growth^(depth-1) .. 1`).
    #[config(default = 3)]
    pub depth: usize,
    #[config(default = 3)]
    pub dilation_growth: usize,
    /// Dropout inside every residual block.
    #[config(default = 0.2)]
    pub dropout: f64,
    /// Probability, per batch, of training with only the first `k` quantizers (k random).
    #[config(default = 0.2)]
    pub quantize_dropout_prob: f64,
    /// EMA decay of the codebook statistics.
    #[config(default = 0.99)]
    pub ema_decay: f64,
    /// Temperature of the Gumbel-sampled code assignment during training.
    #[config(default = 0.5)]
    pub gumbel_temperature: f64,
    /// A code whose EMA assignment count falls below this is reset to a batch vector (MoMask:
    /// 1.0). The count of a code in uniform use settles at (vectors per batch) / codes, 8 for
    /// MoMask's batch of 256 x 16 tokens; smaller batches need a proportionally smaller
    /// threshold, or every code looks dead and the codebooks thrash.
    #[config(default = 1.0)]
    pub reset_threshold: f64,
}

impl RvqVaeConfig {
    /// MoMask's released tokenizer (`rvq_nq6_dc512_nc512`): width 512, code dim 512, 512 codes,
    /// 6 quantizers, depth 3.
    pub fn paper() -> Self {
        Self::new()
    }

    /// Sized to train on a 2-core CPU in well under an hour (see `configs/cpu/vq.toml` for the
    /// measurements behind the choice).
    pub fn cpu() -> Self {
        Self::new().with_width(256).with_code_dim(256)
    }

    /// For tests: a few thousand parameters.
    pub fn tiny() -> Self {
        Self::new().with_width(32).with_code_dim(16).with_num_codes(32).with_num_quantizers(3).with_depth(2)
    }

    /// Frames per token.
    pub fn downsampling(&self) -> usize {
        1 << self.down_t
    }

    /// Dilations of a residual stack, in the order they are applied (largest first, as MoMask's
    /// `reverse_dilation`).
    pub fn dilations(&self) -> Vec<usize> {
        (0..self.depth).rev().map(|i| self.dilation_growth.pow(i as u32)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_sizes() {
        let c = RvqVaeConfig::paper();
        assert_eq!((c.width, c.code_dim, c.num_codes, c.num_quantizers, c.depth), (512, 512, 512, 6, 3));
        assert_eq!(c.dilations(), vec![9, 3, 1]);
        assert_eq!(c.downsampling(), 4);
    }
}
