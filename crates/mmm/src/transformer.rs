//! The masked transformer over base-layer tokens (MoMask's `MaskTransformer`).

use burn::nn::{Embedding, EmbeddingConfig, Initializer};
use burn::prelude::*;

use crate::nn::{guided, with_prefix, Injections, Trunk, TrunkSizes};
use crate::MaskTransformerConfig;

#[derive(Module, Debug)]
pub struct MaskTransformer {
    /// `[num_codes + 2, code_dim]`: codes, then the mask and pad tokens. Not the tokenizer's
    /// codebook: this is the transformer's own input space (reference §9 item 3).
    token_emb: Embedding,
    trunk: Trunk,
    num_codes: usize,
}

impl MaskTransformerConfig {
    /// The trunk's sizes (the regularizer copies its layers).
    pub fn trunk_sizes(&self) -> TrunkSizes {
        self.sizes.trunk(self.num_codes)
    }

    pub fn init(&self, device: &Device) -> MaskTransformer {
        let sizes = self.trunk_sizes();
        MaskTransformer {
            token_emb: EmbeddingConfig::new(self.num_codes + 2, self.code_dim)
                .with_initializer(Initializer::Normal { mean: 0.0, std: 0.02 })
                .init(device),
            trunk: Trunk::new(sizes, device),
            num_codes: self.num_codes,
        }
    }
}

impl MaskTransformer {
    pub fn num_codes(&self) -> usize {
        self.num_codes
    }

    pub fn mask_id(&self) -> usize {
        self.num_codes
    }

    pub fn pad_id(&self) -> usize {
        self.num_codes + 1
    }

    /// Input embeddings of token ids `[b, n]` -> `[b, n, code_dim]`.
    pub fn embed_ids(&self, ids: Tensor<2, Int>) -> Tensor<3> {
        self.token_emb.forward(ids)
    }

    /// The embedding table of the codes only, `[num_codes, code_dim]` (soft embeddings are
    /// `softmax(logits) @ code_table`).
    pub fn code_table(&self) -> Tensor<2> {
        self.token_emb.weight.val().narrow(0, 0, self.num_codes)
    }

    /// The embedding of one special token (`mask_id` or `pad_id`), `[code_dim]`.
    pub fn special_embedding(&self, id: usize) -> Tensor<1> {
        let d = self.token_emb.weight.dims()[1];
        self.token_emb.weight.val().narrow(0, id, 1).reshape([d])
    }

    pub fn trunk(&self) -> &Trunk {
        &self.trunk
    }

    /// The transformer's input sequence: the text token, then the projected token embeddings
    /// with sinusoidal positions. `[b, 1 + n, latent]`.
    pub fn input_sequence(&self, embeddings: Tensor<3>, text: Tensor<2>) -> Tensor<3> {
        self.trunk.input_sequence(embeddings, text, None)
    }

    /// The key-padding mask of [`Self::input_sequence`]: the text token is never padding.
    pub fn sequence_padding(padding: Tensor<2, Bool>) -> Tensor<2, Bool> {
        with_prefix(padding, 1)
    }

    /// Logits `[b, n, num_codes]` for input embeddings `[b, n, code_dim]`, text embeddings
    /// `[b, text_dim]` (zeros = unconditional) and a padding mask `[b, n]` (true = pad), with
    /// `injections` added to the sequence `[b, 1 + n, latent]` before and after the layers.
    pub fn forward_injected(&self, embeddings: Tensor<3>, text: Tensor<2>, padding: Tensor<2, Bool>, injections: &Injections) -> Tensor<3> {
        let x = self.input_sequence(embeddings, text);
        let h = self.trunk.encode(x, Self::sequence_padding(padding), injections);
        self.trunk.head(h, 1)
    }

    /// Logits `[b, n, num_codes]` without injections.
    pub fn forward_embeddings(&self, embeddings: Tensor<3>, text: Tensor<2>, padding: Tensor<2, Bool>) -> Tensor<3> {
        self.forward_injected(embeddings, text, padding, &Injections::none())
    }

    /// The unconditional logits: the null text (zeros, the text dropout's stand-in) for `text`.
    pub fn forward_null_text(&self, embeddings: Tensor<3>, text: &Tensor<2>, padding: Tensor<2, Bool>) -> Tensor<3> {
        self.forward_embeddings(embeddings, text.zeros_like(), padding)
    }

    pub fn forward_ids(&self, ids: Tensor<2, Int>, text: Tensor<2>, padding: Tensor<2, Bool>) -> Tensor<3> {
        self.forward_embeddings(self.embed_ids(ids), text, padding)
    }

    /// Classifier-free guidance: `l_u + s (l_c - l_u)`, both passes in one batch, the same
    /// injections in both (the regularizer steers the unconditional pass too, reference §5.1).
    pub fn forward_guided(
        &self,
        embeddings: Tensor<3>,
        text: Tensor<2>,
        padding: Tensor<2, Bool>,
        scale: f64,
        injections: &Injections,
    ) -> Tensor<3> {
        guided(text, scale, |text, times| {
            let repeat = |t: &Tensor<3>| Tensor::cat(vec![t.clone(); times], 0);
            self.forward_injected(repeat(&embeddings), text, Tensor::cat(vec![padding.clone(); times], 0), &injections.repeat_batch(times))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Injections;

    #[test]
    fn shapes_and_padding_independence() {
        let device = Device::flex();
        let mut config = MaskTransformerConfig::tiny();
        config.dropout = 0.0;
        let model = config.init(&device);
        let ids = Tensor::<2, Int>::from_ints([[1, 2, 3, 33], [4, 5, 6, 7]], &device);
        let pad = Tensor::<2, Int>::from_ints([[0, 0, 0, 1], [0, 0, 0, 0]], &device).bool();
        let text = Tensor::<2>::ones([2, config.text_dim], &device);
        let logits = model.forward_ids(ids.clone(), text.clone(), pad.clone());
        assert_eq!(logits.dims(), [2, 4, config.num_codes]);
        // What sits in a padded position does not change the other positions.
        let other = Tensor::<2, Int>::from_ints([[1, 2, 3, 9], [4, 5, 6, 7]], &device);
        let again = model.forward_ids(other, text.clone(), pad.clone());
        let a = logits.slice([0..1, 0..3, 0..config.num_codes]).into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
        let b = again.slice([0..1, 0..3, 0..config.num_codes]).into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
        assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-5));
        // Guidance with scale 1 is the conditional pass.
        let g = model.forward_guided(model.embed_ids(ids.clone()), text.clone(), pad.clone(), 1.0, &Injections::none());
        let c = model.forward_ids(ids, text, pad);
        let diff = (g - c).abs().max().into_scalar::<f32>();
        assert!(diff < 1e-6);
    }

    #[test]
    fn injections_add_where_they_should() {
        let device = Device::flex();
        let mut config = MaskTransformerConfig::tiny();
        config.dropout = 0.0;
        let model = config.init(&device);
        let ids = Tensor::<2, Int>::from_ints([[1, 2, 3, 4]], &device);
        let pad = Tensor::<2, Int>::from_ints([[0, 0, 0, 1]], &device).bool();
        let text = Tensor::<2>::ones([1, config.text_dim], &device);
        let emb = model.embed_ids(ids);
        let plain = model.forward_embeddings(emb.clone(), text.clone(), pad.clone());
        let zeros = Tensor::<3>::zeros([1, 5, config.latent_dim], &device);
        let zero = Injections { input: Some(zeros.clone()), after_layer: vec![zeros.clone(); config.num_layers] };
        let same = model.forward_injected(emb.clone(), text.clone(), pad.clone(), &zero);
        assert!((plain.clone() - same).abs().max().into_scalar::<f32>() < 1e-6, "zero injections change nothing");
        // The layers one by one give what Burn's own encoder stack gives.
        let x = model.input_sequence(emb.clone(), text.clone());
        let stack = model.trunk().layers().iter().fold(x, |h, l| l.forward(h, Some(MaskTransformer::sequence_padding(pad.clone())), None));
        assert!((model.trunk().head(stack, 1) - plain.clone()).abs().max().into_scalar::<f32>() < 1e-6);
        for injections in [
            Injections { input: Some(zeros.clone() + 0.5), after_layer: vec![] },
            Injections { input: None, after_layer: vec![zeros.clone(), zeros.clone() + 0.5] },
        ] {
            let moved = model.forward_injected(emb.clone(), text.clone(), pad.clone(), &injections);
            assert!((plain.clone() - moved).abs().max().into_scalar::<f32>() > 1e-3, "an injection moves the logits");
        }
    }
}
