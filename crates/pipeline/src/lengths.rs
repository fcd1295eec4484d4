//! The one rule for motion lengths: HumanML3D keeps clips of 40 to 196 frames (20 fps), and the
//! tokenizer needs whole tokens, a multiple of its down-sampling (4). Generation, the text
//! checks and the training data all ask this rule.

/// Legal lengths in frames: `min..=max`, multiples of `multiple`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LengthRule {
    pub min_frames: usize,
    pub max_frames: usize,
    /// Frames per token (the tokenizer's down-sampling).
    pub multiple: usize,
}

impl LengthRule {
    /// HumanML3D's range, 40..=196 frames, for a tokenizer with `multiple` frames per token.
    pub fn humanml3d(multiple: usize) -> Self {
        Self { min_frames: 40, max_frames: 196, multiple }
    }

    /// Tokens of the generation canvas: every motion is generated on `max_frames / multiple`
    /// tokens (49), whatever its own length, as the reference does.
    pub fn canvas_tokens(&self) -> usize {
        self.max_frames / self.multiple
    }

    pub fn is_legal(&self, frames: usize) -> bool {
        (self.min_frames..=self.max_frames).contains(&frames) && frames.is_multiple_of(self.multiple)
    }

    /// The legal length nearest to `frames` (ties round up).
    pub fn nearest(&self, frames: usize) -> usize {
        let m = self.multiple;
        ((frames + m / 2) / m * m).clamp(self.min_frames.div_ceil(m) * m, self.max_frames / m * m)
    }

    /// `frames` cut down to whole tokens (what the tokenizer encodes of a clip).
    pub fn whole_tokens(&self, frames: usize) -> usize {
        frames / self.multiple * self.multiple
    }

    /// Whether a clip of `frames` frames is used for training (HumanML3D: 40 <= frames, and at
    /// most the canvas).
    pub fn keeps_clip(&self, frames: usize) -> bool {
        (self.min_frames..=self.max_frames).contains(&frames)
    }

    /// Why a requested length is not legal, or `None`.
    pub fn problem(&self, frames: usize) -> Option<String> {
        (!self.is_legal(frames)).then(|| {
            format!(
                "a length of {frames} frames is not legal: {}..={} frames, a multiple of {}",
                self.min_frames, self.max_frames, self.multiple
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_humanml3d_rule() {
        let rule = LengthRule::humanml3d(4);
        assert_eq!(rule.canvas_tokens(), 49);
        assert!(rule.is_legal(40) && rule.is_legal(196) && !rule.is_legal(42) && !rule.is_legal(200) && !rule.is_legal(36));
        assert_eq!((rule.nearest(50), rule.nearest(49), rule.nearest(1), rule.nearest(500)), (52, 48, 40, 196));
        assert_eq!(rule.whole_tokens(171), 168);
        assert!(rule.problem(41).unwrap().contains("40..=196"));
    }
}
