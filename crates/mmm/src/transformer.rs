//! The masked transformer over base-layer tokens (MoMask's `MaskTransformer`).

use burn::nn::transformer::{TransformerEncoder, TransformerEncoderInput};
use burn::nn::{Dropout, DropoutConfig, Embedding, EmbeddingConfig, Initializer, Linear};
use burn::prelude::*;

use crate::nn::{guided, linear, sinusoidal_positions, trunk, OutputHead};
use crate::MaskTransformerConfig;

#[derive(Module, Debug)]
pub struct MaskTransformer {
    /// `[num_codes + 2, code_dim]`: codes, then the mask and pad tokens. Not the tokenizer's
    /// codebook: this is the transformer's own input space.
    token_emb: Embedding,
    input_process: Linear,
    cond_emb: Linear,
    pos_dropout: Dropout,
    encoder: TransformerEncoder,
    head: OutputHead,
    num_codes: usize,
    latent_dim: usize,
}

impl MaskTransformerConfig {
    pub fn init(&self, device: &Device) -> MaskTransformer {
        MaskTransformer {
            token_emb: EmbeddingConfig::new(self.num_codes + 2, self.code_dim)
                .with_initializer(Initializer::Normal { mean: 0.0, std: 0.02 })
                .init(device),
            input_process: linear(self.code_dim, self.latent_dim, device),
            cond_emb: linear(self.text_dim, self.latent_dim, device),
            pos_dropout: DropoutConfig::new(self.dropout).init(),
            encoder: trunk(self.latent_dim, self.ff_size, self.num_heads, self.num_layers, self.dropout, device),
            head: OutputHead::new(self.latent_dim, self.num_codes, device),
            num_codes: self.num_codes,
            latent_dim: self.latent_dim,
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

    /// The transformer's input sequence: the text token, then the projected token embeddings
    /// with sinusoidal positions. `[b, 1 + n, latent]`.
    pub fn input_sequence(&self, embeddings: Tensor<3>, text: Tensor<2>) -> Tensor<3> {
        let [b, n, _] = embeddings.dims();
        let device = embeddings.device();
        let h = self.input_process.forward(embeddings) + sinusoidal_positions(n, self.latent_dim, &device).unsqueeze_dim::<3>(0);
        let h = self.pos_dropout.forward(h);
        let cond = self.cond_emb.forward(text).reshape([b, 1, self.latent_dim]);
        Tensor::cat(vec![cond, h], 1)
    }

    /// The key-padding mask of [`Self::input_sequence`]: the text token is never padding.
    pub fn sequence_padding(padding: Tensor<2, Bool>) -> Tensor<2, Bool> {
        let [b, _] = padding.dims();
        let cond = Tensor::<2, Int>::zeros([b, 1], &padding.device()).bool();
        Tensor::cat(vec![cond, padding], 1)
    }

    /// The encoder layers (the regularizer runs them one at a time).
    pub fn encoder(&self) -> &TransformerEncoder {
        &self.encoder
    }

    /// Logits `[b, n, num_codes]` from an encoded sequence `[b, 1 + n, latent]` (position 0,
    /// the text token, is dropped).
    pub fn logits_from_sequence(&self, h: Tensor<3>) -> Tensor<3> {
        let [b, n1, d] = h.dims();
        self.head.forward(h.slice([0..b, 1..n1, 0..d]))
    }

    /// Logits `[b, n, num_codes]` for input embeddings `[b, n, code_dim]`, text embeddings
    /// `[b, text_dim]` (zeros = unconditional) and a padding mask `[b, n]` (true = pad).
    pub fn forward_embeddings(&self, embeddings: Tensor<3>, text: Tensor<2>, padding: Tensor<2, Bool>) -> Tensor<3> {
        let x = self.input_sequence(embeddings, text);
        let h = self.encoder.forward(TransformerEncoderInput::new(x).mask_pad(Self::sequence_padding(padding)));
        self.logits_from_sequence(h)
    }

    pub fn forward_ids(&self, ids: Tensor<2, Int>, text: Tensor<2>, padding: Tensor<2, Bool>) -> Tensor<3> {
        self.forward_embeddings(self.embed_ids(ids), text, padding)
    }

    /// Classifier-free guidance: `l_u + s (l_c - l_u)`, both passes in one batch.
    pub fn forward_guided(&self, embeddings: Tensor<3>, text: Tensor<2>, padding: Tensor<2, Bool>, scale: f64) -> Tensor<3> {
        guided(text, scale, |text, times| {
            self.forward_embeddings(Tensor::cat(vec![embeddings.clone(); times], 0), text, Tensor::cat(vec![padding.clone(); times], 0))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_and_padding_independence() {
        let device = Device::flex();
        let config = MaskTransformerConfig::tiny().with_dropout(0.0);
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
        let g = model.forward_guided(model.embed_ids(ids.clone()), text.clone(), pad.clone(), 1.0);
        let c = model.forward_ids(ids, text, pad);
        let diff = (g - c).abs().max().into_scalar::<f32>();
        assert!(diff < 1e-6);
    }
}
