//! The residual stack: layer `i` quantizes what layers `0..i` left over (MoMask's `ResidualVQ`).

use burn::prelude::*;

use crate::quantizer::{EmaQuantizer, EmaStatistics};

#[derive(Module, Debug)]
pub struct ResidualVq {
    layers: Vec<EmaQuantizer>,
}

/// The training-time output of the residual stack.
#[derive(Debug)]
pub struct QuantizedTrain {
    /// Sum of the straight-through quantized vectors of the active layers, `[b, n, code_dim]`.
    pub quantized: Tensor<3>,
    /// Mean over active layers of `MSE(residual, sg(code))`.
    pub commit_loss: Tensor<1>,
    /// Code ids `[b, n, layers]`, `-1` for layers dropped this batch.
    pub ids: Tensor<3, Int>,
    /// EMA statistics of each active layer.
    pub stats: Vec<EmaStatistics>,
}

impl ResidualVq {
    pub fn new(num_layers: usize, num_codes: usize, code_dim: usize, device: &Device) -> Self {
        Self { layers: (0..num_layers).map(|_| EmaQuantizer::new(num_codes, code_dim, device)).collect() }
    }

    pub fn num_layers(&self) -> usize {
        self.layers.len()
    }

    pub fn layer(&self, i: usize) -> &EmaQuantizer {
        &self.layers[i]
    }

    pub fn is_initialized(&self) -> bool {
        self.layers.iter().all(EmaQuantizer::is_initialized)
    }

    /// Argmin codes of every layer for latents `[b, n, code_dim]` -> `[b, n, layers]`.
    pub fn quantize(&self, x: Tensor<3>) -> Tensor<3, Int> {
        let [b, n, d] = x.dims();
        let mut residual = x.reshape([b * n, d]);
        let mut ids = Vec::with_capacity(self.layers.len());
        for layer in &self.layers {
            let id = layer.assign(residual.clone(), None);
            residual = residual - layer.lookup(id.clone());
            ids.push(id.reshape([b, n, 1]));
        }
        Tensor::cat(ids, 2)
    }

    /// Sum of the code vectors of `ids` `[b, n, q]` (q <= layers); `-1` adds nothing.
    pub fn ids_to_latent(&self, ids: Tensor<3, Int>) -> Tensor<3> {
        let [b, n, q] = ids.dims();
        assert!(q <= self.layers.len(), "{q} code layers given, the model has {}", self.layers.len());
        let d = self.layers[0].code_dim();
        let mut latent = Tensor::<2>::zeros([b * n, d], &ids.device());
        for (i, layer) in self.layers.iter().take(q).enumerate() {
            let id = ids.clone().narrow(2, i, 1).reshape([b * n]);
            let keep = id.clone().greater_equal_elem(0).float().reshape([b * n, 1]);
            latent = latent + layer.lookup(id.clamp_min(0)) * keep;
        }
        latent.reshape([b, n, d])
    }

    /// Training pass with the first `active` layers, Gumbel-sampled assignment at `temperature`.
    pub fn forward_train(&self, x: Tensor<3>, active: usize, temperature: f64) -> QuantizedTrain {
        let [b, n, d] = x.dims();
        let device = x.device();
        let mut residual = x.reshape([b * n, d]);
        let mut quantized = Tensor::<2>::zeros([b * n, d], &device);
        let mut commit = Vec::with_capacity(active);
        let mut ids = Vec::with_capacity(self.layers.len());
        let mut stats = Vec::with_capacity(active);
        for (i, layer) in self.layers.iter().enumerate() {
            if i >= active {
                ids.push(Tensor::<2, Int>::full([b * n, 1], -1, &device));
                continue;
            }
            let id = layer.assign(residual.clone(), Some(temperature));
            let code = layer.lookup(id.clone()).detach();
            commit.push((residual.clone() - code.clone()).square().mean());
            // Straight-through: the value of the code, the gradient of the residual.
            quantized = quantized + residual.clone() + (code.clone() - residual.clone()).detach();
            stats.push(layer.statistics(residual.clone(), id.clone()));
            residual = residual - code;
            ids.push(id.reshape([b * n, 1]));
        }
        let commit_loss = Tensor::cat(commit, 0).mean();
        QuantizedTrain {
            quantized: quantized.reshape([b, n, d]),
            commit_loss,
            ids: Tensor::cat(ids, 1).reshape([b, n, self.layers.len()]),
            stats,
        }
    }

    /// Initialise every codebook from one batch of latents, layer by layer on the residuals.
    pub fn initialize(self, x: Tensor<3>) -> Self {
        let [b, n, d] = x.dims();
        let mut residual = x.reshape([b * n, d]).detach();
        let mut layers = Vec::with_capacity(self.layers.len());
        for layer in self.layers {
            let layer = layer.initialize(residual.clone());
            let id = layer.assign(residual.clone(), None);
            residual = residual - layer.lookup(id);
            layers.push(layer);
        }
        Self { layers }
    }

    /// Apply one EMA step per active layer (`stats[i]` belongs to layer `i`).
    pub fn apply_ema(self, stats: &[EmaStatistics], decay: f64, threshold: f64) -> Self {
        let layers = self
            .layers
            .into_iter()
            .enumerate()
            .map(|(i, layer)| match stats.get(i) {
                Some(s) => layer.apply_ema(s, decay, threshold),
                None => layer,
            })
            .collect();
        Self { layers }
    }
}
