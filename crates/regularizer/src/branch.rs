//! The trainable branch of the Logits Regularizer (reference §5.1).

use burn::module::{ModuleMapper, Param, ParamId};
use burn::nn::transformer::TransformerEncoderLayer;
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::prelude::*;
use maskcontrol_mmm::nn::encoder_config;
use maskcontrol_mmm::{Injections, MaskTransformer};
use maskcontrol_rvq::encdec::Encoder;

use crate::LogitsRegularizerConfig;

/// `Linear` with weight and bias zero: ControlNet's zero layer.
fn zero_linear(d: usize, device: &Device) -> Linear {
    LinearConfig::new(d, d).with_initializer(Initializer::Zeros).init(device)
}

/// Gives every parameter a new id: a copy must not share ids with the frozen base, or an
/// optimiser keyed by id could update both (Burn's `clone()` keeps ids).
struct FreshIds;

impl ModuleMapper for FreshIds {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (_, value, mapper) = param.consume();
        Param::from_mapped_value(ParamId::new(), value, mapper)
    }
}

/// The control encoder, the zero linears and the trainable copy of the base's layers.
#[derive(Module, Debug)]
pub struct ControlBranch {
    /// Control signal `[b, frames, channels]` -> `[b, tokens, latent]`: the tokenizer
    /// encoder's architecture (reference §5.1 `encoder_control`), normally initialised.
    pub(crate) encoder: Encoder,
    /// On the encoded signal, before it joins the sequence (`first_zero_linear`).
    pub(crate) first_zero: Linear,
    /// The copy of the base's encoder layers (`seqTransEncoder_control`).
    pub(crate) layers: Vec<TransformerEncoderLayer>,
    /// One after each copied layer (`mid_zero_linear`).
    pub(crate) mid_zero: Vec<Linear>,
    /// [`LogitsRegularizerConfig::branch_text`].
    pub(crate) branch_text: bool,
}

impl LogitsRegularizerConfig {
    /// A branch with freshly initialised copy layers (loading a trained branch replaces them;
    /// to train one, start from [`ControlBranch::from_base`]).
    pub fn init(&self, device: &Device) -> ControlBranch {
        let sizes = self.base.trunk_sizes();
        let d = sizes.latent_dim;
        ControlBranch {
            encoder: Encoder::new(&self.encoder_sizes(), self.channels(), d, device),
            first_zero: zero_linear(d, device),
            layers: encoder_config(&sizes).init(device).layers,
            mid_zero: (0..sizes.num_layers).map(|_| zero_linear(d, device)).collect(),
            branch_text: self.branch_text,
        }
    }
}

impl ControlBranch {
    /// A branch whose copy starts from `base`'s trained layers, with parameter ids of its own,
    /// trainable and with dropout on whatever state `base` is in.
    pub fn from_base(base: &MaskTransformer, config: &LogitsRegularizerConfig, device: &Device) -> Self {
        let mut branch = config.init(device);
        assert_eq!(base.trunk().layers().len(), branch.layers.len(), "the config's base has another layer count than the base");
        branch.layers = base.trunk().layers().iter().map(|l| l.clone().map(&mut FreshIds).unfreeze()).collect();
        branch
    }

    pub fn num_layers(&self) -> usize {
        self.layers.len()
    }

    /// The injections into the base (reference §5.1 steps 2-4): `[0 ; c]` on the input
    /// sequence `x` `[b, 1 + n, latent]` and each copied layer's output through its zero
    /// linear. `signal` `[b, 4 n, channels]`; `seq_padding` `[b, 1 + n]` (the text token first).
    /// `copy_input` is what the copy reads instead of `x` (`x` with the null text), if given.
    pub fn injections(&self, x: Tensor<3>, copy_input: Option<Tensor<3>>, seq_padding: Tensor<2, Bool>, signal: Tensor<3>) -> Injections {
        let [b, len, d] = x.dims();
        let c = self.first_zero.forward(self.encoder.forward(signal));
        assert_eq!(c.dims()[1], len - 1, "the control signal has {} tokens' worth of frames for {} tokens", c.dims()[1], len - 1);
        let input = Tensor::cat(vec![Tensor::zeros([b, 1, d], &x.device()), c], 1);
        let mut h = copy_input.unwrap_or(x) + input.clone();
        let after_layer = self
            .layers
            .iter()
            .zip(&self.mid_zero)
            .map(|(layer, zero)| {
                h = layer.forward(h.clone(), Some(seq_padding.clone()), None);
                zero.forward(h.clone())
            })
            .collect();
        Injections { input: Some(input), after_layer }
    }

    /// Regularized logits `[b, n, codes]`: `base`'s forward with this branch's injections, for
    /// input embeddings `[b, n, code_dim]`, text `[b, text_dim]`, padding `[b, n]` and the
    /// control signal `[b, 4 n, channels]`.
    pub fn logits(
        &self,
        base: &MaskTransformer,
        embeddings: Tensor<3>,
        text: Tensor<2>,
        padding: Tensor<2, Bool>,
        signal: Tensor<3>,
    ) -> Tensor<3> {
        let (x, seq_padding, injections) = self.inject(base, embeddings, text, padding, signal);
        base.trunk().head(base.trunk().encode(x, seq_padding, &injections), 1)
    }

    /// The base's input sequence, its padding and this branch's injections into it; the copy
    /// reads the null text instead of `text` unless the config's `branch_text`.
    pub fn inject(
        &self,
        base: &MaskTransformer,
        embeddings: Tensor<3>,
        text: Tensor<2>,
        padding: Tensor<2, Bool>,
        signal: Tensor<3>,
    ) -> (Tensor<3>, Tensor<2, Bool>, Injections) {
        let null_text = (!self.branch_text).then(|| text.zeros_like());
        let x = base.input_sequence(embeddings, text);
        let copy_input = null_text.map(|null| base.trunk().with_text(x.clone(), null));
        let seq_padding = MaskTransformer::sequence_padding(padding);
        let injections = self.injections(x.clone(), copy_input, seq_padding.clone(), signal);
        (x, seq_padding, injections)
    }
}
