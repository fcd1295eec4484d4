//! One codebook with EMA updates and dead-code reset (MoMask's `QuantizeEMAReset`).
//!
//! The codebook and its running statistics are parameters without gradients, so that they are
//! saved with the model and restored on resume, but the optimiser never touches them: the
//! training loop updates them with [`EmaQuantizer::apply_ema`] after each step.

use burn::module::Param;
use burn::prelude::*;
use burn::tensor::Distribution;

/// What one training batch says about one codebook, for its EMA update.
#[derive(Clone, Debug)]
pub struct EmaStatistics {
    /// Sum of the vectors assigned to each code, `[num_codes, code_dim]`.
    pub code_sum: Tensor<2>,
    /// Number of vectors assigned to each code, `[num_codes]`.
    pub code_count: Tensor<1>,
    /// Replacement vectors for dead codes: the batch's first `num_codes` vectors (tiled with
    /// small noise when the batch has fewer), `[num_codes, code_dim]`.
    pub candidates: Tensor<2>,
}

#[derive(Module, Debug)]
pub struct EmaQuantizer {
    codebook: Param<Tensor<2>>,
    code_sum: Param<Tensor<2>>,
    code_count: Param<Tensor<1>>,
    /// 1 once the codebook has been initialised from data, else 0.
    initialized: Param<Tensor<1>>,
    num_codes: usize,
    code_dim: usize,
}

fn constant<const D: usize>(t: Tensor<D>) -> Param<Tensor<D>> {
    Param::from_tensor(t).set_require_grad(false)
}

impl EmaQuantizer {
    pub fn new(num_codes: usize, code_dim: usize, device: &Device) -> Self {
        Self {
            codebook: constant(Tensor::zeros([num_codes, code_dim], device)),
            code_sum: constant(Tensor::zeros([num_codes, code_dim], device)),
            code_count: constant(Tensor::zeros([num_codes], device)),
            initialized: constant(Tensor::zeros([1], device)),
            num_codes,
            code_dim,
        }
    }

    pub fn codebook(&self) -> Tensor<2> {
        self.codebook.val()
    }

    /// EMA assignment counts, `[num_codes]`; a code under 1 is reset on the next training step.
    pub fn code_counts(&self) -> Tensor<1> {
        self.code_count.val()
    }

    pub fn is_initialized(&self) -> bool {
        self.initialized.val().into_scalar::<f32>() > 0.5
    }

    /// Squared distances `||x||^2 - 2 x.c + ||c||^2` from `x` `[n, code_dim]` to every code.
    fn distances(&self, x: Tensor<2>) -> Tensor<2> {
        let c = self.codebook.val();
        let x2 = x.clone().square().sum_dim(1); // [n, 1]
        let c2 = c.clone().square().sum_dim(1).swap_dims(0, 1); // [1, k]
        x2 - x.matmul(c.transpose()) * 2.0 + c2
    }

    /// Nearest code of each row of `x` (`[n, code_dim]`). With a temperature, a Gumbel-max sample
    /// of `softmax(-distance / temperature)` instead, as MoMask trains.
    pub fn assign(&self, x: Tensor<2>, temperature: Option<f64>) -> Tensor<1, Int> {
        let d = self.distances(x.detach());
        let [n, k] = d.dims();
        let ids = match temperature {
            Some(t) if t > 0.0 => {
                let u = Tensor::<2>::random([n, k], Distribution::Uniform(0.0, 1.0), &d.device());
                let gumbel = -((-(u.clamp_min(1e-20).log())).clamp_min(1e-20).log());
                (-d / t + gumbel).argmax(1)
            }
            _ => d.argmin(1),
        };
        ids.reshape([n])
    }

    /// Code vectors for ids `[n]`.
    pub fn lookup(&self, ids: Tensor<1, Int>) -> Tensor<2> {
        self.codebook.val().select(0, ids)
    }

    /// EMA statistics of one batch: vectors `x` `[n, code_dim]` and their codes `ids`.
    pub fn statistics(&self, x: Tensor<2>, ids: Tensor<1, Int>) -> EmaStatistics {
        let x = x.detach();
        let onehot = ids.one_hot::<2>(self.num_codes).float(); // [n, k]
        let code_sum = onehot.clone().transpose().matmul(x.clone());
        let code_count = onehot.sum_dim(0).reshape([self.num_codes]);
        EmaStatistics { code_sum, code_count, candidates: self.tile(x) }
    }

    /// The first `num_codes` rows of `x`, repeated with noise of std `0.01 / sqrt(code_dim)` when
    /// `x` has fewer rows (MoMask's `_tile`).
    fn tile(&self, x: Tensor<2>) -> Tensor<2> {
        let [n, d] = x.dims();
        if n >= self.num_codes {
            return x.narrow(0, 0, self.num_codes);
        }
        let repeats = self.num_codes.div_ceil(n);
        let std = 0.01 / (d as f64).sqrt();
        let noise = Tensor::<2>::random([n * repeats, d], Distribution::Normal(0.0, std), &x.device());
        (x.repeat_dim(0, repeats) + noise).narrow(0, 0, self.num_codes)
    }

    /// Initialise from the first batch: the codebook becomes its first vectors.
    pub fn initialize(self, x: Tensor<2>) -> Self {
        let codebook = self.tile(x.detach());
        let device = codebook.device();
        Self {
            code_sum: self.code_sum.map(|_| codebook.clone()),
            code_count: self.code_count.map(|_| Tensor::ones([self.num_codes], &device)),
            initialized: self.initialized.map(|_| Tensor::ones([1], &device)),
            codebook: self.codebook.map(|_| codebook),
            ..self
        }
    }

    /// One EMA step: `sum <- m sum + (1 - m) batch_sum`, `count <- m count + (1 - m) batch_count`,
    /// codes with `count >= threshold` become `sum / count`, the others are reset to batch vectors.
    pub fn apply_ema(self, stats: &EmaStatistics, decay: f64, threshold: f64) -> Self {
        let sum = self.code_sum.val() * decay + stats.code_sum.clone() * (1.0 - decay);
        let count = self.code_count.val() * decay + stats.code_count.clone() * (1.0 - decay);
        let alive = count.clone().greater_equal_elem(threshold).float().reshape([self.num_codes, 1]);
        let mean = sum.clone() / count.clone().clamp_min(1e-12).reshape([self.num_codes, 1]);
        let codebook = mean * alive.clone() + stats.candidates.clone() * (alive.neg() + 1.0);
        Self {
            codebook: self.codebook.map(|_| codebook.detach()),
            code_sum: self.code_sum.map(|_| sum.detach()),
            code_count: self.code_count.map(|_| count.detach()),
            ..self
        }
    }

    pub fn num_codes(&self) -> usize {
        self.num_codes
    }

    pub fn code_dim(&self) -> usize {
        self.code_dim
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_code_and_ema_reset() {
        let device = Device::flex();
        let q = EmaQuantizer::new(4, 2, &device);
        let data = Tensor::<2>::from_floats([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [5.0, 5.0]], &device);
        let q = q.initialize(data.clone());
        assert!(q.is_initialized());
        let x = Tensor::<2>::from_floats([[0.9, 0.1], [4.0, 4.0]], &device);
        let ids = q.assign(x.clone(), None).into_data().convert::<i64>().try_into_vec::<i64>().unwrap();
        assert_eq!(ids, vec![1, 3]);
        // With decay 0 the used codes move to their batch means and the unused ones (counts 0)
        // are reset to batch vectors.
        let assigned = q.assign(x.clone(), None);
        let stats = q.statistics(x.clone(), assigned);
        let q = q.apply_ema(&stats, 0.0, 1.0);
        let c = q.codebook().into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
        assert!((c[2] - 0.9).abs() < 1e-6 && (c[3] - 0.1).abs() < 1e-6, "{c:?}");
        assert!((c[6] - 4.0).abs() < 1e-6 && (c[7] - 4.0).abs() < 1e-6, "{c:?}");
    }
}
