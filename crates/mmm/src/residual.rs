//! The residual transformer (MoMask's `ResidualTransformer` with `--share_weight`): predicts the
//! codes of quantizer layer `q` from the summed embeddings of layers `0..q`.

use burn::module::Param;
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::Distribution;

use crate::nn::{guided, linear, with_prefix, Injections, Trunk};
use crate::ResidualTransformerConfig;

#[derive(Module, Debug)]
pub struct ResidualTransformer {
    /// Input table of layer 0's codes, `[1, num_codes + 1, code_dim]` (last row: pad).
    token_embed_first: Param<Tensor<3>>,
    /// Tables shared by the input embedding of layer j and the classifier of layer j, for
    /// j = 1..layers-2: `[layers - 2, num_codes + 1, code_dim]`.
    shared: Param<Tensor<3>>,
    /// Classifier of the last layer, `[1, num_codes + 1, code_dim]`.
    output_last: Param<Tensor<3>>,
    quant_emb: Linear,
    trunk: Trunk,
    num_codes: usize,
    num_quantizers: usize,
}

impl ResidualTransformerConfig {
    pub fn init(&self, device: &Device) -> ResidualTransformer {
        assert!(self.num_quantizers >= 3, "the residual transformer needs at least 3 quantizer layers");
        let table =
            |n: usize| Param::from_tensor(Tensor::random([n, self.num_codes + 1, self.code_dim], Distribution::Normal(0.0, 0.02), device));
        // The head's output is matched against the layer's classifier table (code_dim wide).
        let sizes = self.sizes.trunk(self.code_dim);
        ResidualTransformer {
            token_embed_first: table(1),
            shared: table(self.num_quantizers - 2),
            output_last: table(1),
            quant_emb: linear(self.num_quantizers, self.latent_dim, device),
            trunk: Trunk::new(sizes, device),
            num_codes: self.num_codes,
            num_quantizers: self.num_quantizers,
        }
    }
}

impl ResidualTransformer {
    pub fn num_quantizers(&self) -> usize {
        self.num_quantizers
    }

    pub fn pad_id(&self) -> usize {
        self.num_codes
    }

    /// The input table of codes of layer `j` (0..layers-1), `[num_codes + 1, code_dim]`.
    pub fn input_table(&self, j: usize) -> Tensor<2> {
        let t = if j == 0 { self.token_embed_first.val() } else { self.shared.val().narrow(0, j - 1, 1) };
        let [_, v, d] = t.dims();
        t.reshape([v, d])
    }

    /// The classifier of layer `i` (1..layers), `[num_codes + 1, code_dim]`.
    pub fn output_table(&self, i: usize) -> Tensor<2> {
        let t = if i == self.num_quantizers - 1 { self.output_last.val() } else { self.shared.val().narrow(0, i - 1, 1) };
        let [_, v, d] = t.dims();
        t.reshape([v, d])
    }

    /// Embeddings of ids `[b, n]` (`pad_id` allowed) with layer `j`'s table.
    pub fn embed(&self, j: usize, ids: Tensor<2, Int>) -> Tensor<3> {
        let [b, n] = ids.dims();
        let table = self.input_table(j);
        let d = table.dims()[1];
        table.select(0, ids.reshape([b * n])).reshape([b, n, d])
    }

    /// Encoded features `[b, n, code_dim]` for the history `[b, n, code_dim]` of layers below
    /// `layers[k]` (per sample, 1..num_quantizers-1). The sequence is `[text, layer token,
    /// tokens...]`, the layer token `quant_emb(one_hot(q))`.
    fn features(&self, history: Tensor<3>, layers: &[usize], text: Tensor<2>, padding: Tensor<2, Bool>) -> Tensor<3> {
        let b = history.dims()[0];
        let device = history.device();
        let onehot: Vec<f32> = layers.iter().flat_map(|q| (0..self.num_quantizers).map(move |k| if k == *q { 1.0 } else { 0.0 })).collect();
        let onehot = Tensor::<2>::from_data(burn::tensor::TensorData::new(onehot, [b, self.num_quantizers]), &device);
        let quant = self.quant_emb.forward(onehot).reshape([b, 1, self.trunk.latent_dim()]);
        let x = self.trunk.input_sequence(history, text, Some(quant));
        let h = self.trunk.encode(x, with_prefix(padding, 2), &Injections::none());
        self.trunk.head(h, 2)
    }

    /// Logits `[b, n, num_codes + 1]` of layer `layers[k]` for each sample `k`.
    pub fn forward(&self, history: Tensor<3>, layers: &[usize], text: Tensor<2>, padding: Tensor<2, Bool>) -> Tensor<3> {
        let f = self.features(history, layers, text, padding);
        let tables: Vec<Tensor<3>> = layers.iter().map(|q| self.output_table(*q).transpose().unsqueeze_dim::<3>(0)).collect();
        f.matmul(Tensor::cat(tables, 0))
    }

    /// Classifier-free guidance for one layer `q` for the whole batch, both passes batched.
    pub fn forward_guided(&self, history: Tensor<3>, q: usize, text: Tensor<2>, padding: Tensor<2, Bool>, scale: f64) -> Tensor<3> {
        let b = history.dims()[0];
        guided(text, scale, |text, times| {
            self.forward(
                Tensor::cat(vec![history.clone(); times], 0),
                &vec![q; b * times],
                text,
                Tensor::cat(vec![padding.clone(); times], 0),
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_are_shared_between_layers() {
        let device = Device::flex();
        let config = ResidualTransformerConfig::tiny();
        let model = config.init(&device);
        // 3 quantizers: input tables for layers 0, 1; classifiers for layers 1, 2; layer 1 shared.
        let a = model.input_table(1).into_data();
        let b = model.output_table(1).into_data();
        assert_eq!(a, b);
        assert_ne!(model.input_table(0).into_data(), model.output_table(2).into_data());
        let ids = Tensor::<2, Int>::from_ints([[1, 2, 32], [3, 4, 5]], &device);
        let history = model.embed(0, ids);
        let pad = Tensor::<2, Int>::from_ints([[0, 0, 1], [0, 0, 0]], &device).bool();
        let logits = model.forward(history, &[1, 2], Tensor::zeros([2, config.text_dim], &device), pad);
        assert_eq!(logits.dims(), [2, 3, config.num_codes + 1]);
    }
}
