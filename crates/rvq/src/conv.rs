//! Stride-1 1D convolutions as one matrix product (im2col), the lowering PyTorch's CPU backend
//! uses for these shapes.
//!
//! Why: Burn 0.22's Flex runs the tokenizer decoder's convolutions at about 40 % of what its
//! own gemm reaches on the same products at batch 1 (BENCHMARKS.md, "Convolutions as matrix
//! products"), and every logits-optimisation iteration is a decoder forward and backward. With
//! the batch folded into the product's columns the lowering is as fast as Flex's convolution
//! at batch 32 too, so it is used at every batch.

use burn::nn::conv::Conv1d;
use burn::nn::PaddingConfig1d;
use burn::prelude::*;

/// `conv.forward(x)`, lowered to a matrix product where the convolution allows it (stride 1,
/// one group, explicit padding); the same function of `x` and the weights either way, to float
/// rounding, with gradients for both.
pub fn forward(conv: &Conv1d, x: Tensor<3>) -> Tensor<3> {
    match lowered_padding(conv) {
        Some(pad) => as_matmul(conv, pad, x),
        None => conv.forward(x),
    }
}

/// The explicit `(left, right)` padding of a convolution the lowering handles (stride 1, one
/// group); `None` for the others. `Same` is left to Burn, whose rule for it depends on the
/// input length.
fn lowered_padding(conv: &Conv1d) -> Option<(usize, usize)> {
    if conv.stride != 1 || conv.groups != 1 {
        return None;
    }
    match conv.padding {
        PaddingConfig1d::Explicit(left, right) => Some((left, right)),
        PaddingConfig1d::Valid => Some((0, 0)),
        PaddingConfig1d::Same => None,
    }
}

/// `y[b, o, t] = bias[o] + sum_{c, j} W[o, c, j] x_pad[b, c, t + j d]` as one product
/// `W [out, in k] @ cols [in k, batch t]`: the rows of `cols` in `(c, j)` order so that `W`
/// needs only a reshape, and the batch folded into the columns so that any batch is one gemm.
fn as_matmul(conv: &Conv1d, pad: (usize, usize), x: Tensor<3>) -> Tensor<3> {
    let [cout, cin, k] = conv.weight.dims();
    let weight = conv.weight.val().reshape([cout, cin * k]);
    lowered(weight, k, conv.bias.as_ref().map(|b| b.val()), conv.dilation, pad, x)
}

/// The lowered convolution of `x` `[b, in, t]` with the kernel `weight` `[out, in k]` (`(c, j)`
/// order, see [`as_matmul`]).
fn lowered(weight: Tensor<2>, k: usize, bias: Option<Tensor<1>>, d: usize, (left, right): (usize, usize), x: Tensor<3>) -> Tensor<3> {
    let [b, cin, length] = x.dims();
    let cout = weight.dims()[0];
    let out_len = length + left + right - d * (k - 1);
    // [in, batch, time]: a view for batch 1, one copy otherwise.
    let x = x.swap_dims(0, 1);
    let cols = if k == 1 && left == 0 && right == 0 {
        x.reshape([cin, b * out_len])
    } else {
        let device = x.device();
        let mut parts = Vec::with_capacity(3);
        if left > 0 {
            parts.push(Tensor::zeros([cin, b, left], &device));
        }
        parts.push(x);
        if right > 0 {
            parts.push(Tensor::zeros([cin, b, right], &device));
        }
        let padded = Tensor::cat(parts, 2);
        let taps: Vec<Tensor<3>> = (0..k).map(|j| padded.clone().slice([0..cin, 0..b, j * d..j * d + out_len])).collect();
        Tensor::stack::<4>(taps, 1).reshape([cin * k, b * out_len])
    };
    let y = weight.matmul(cols);
    let y = match bias {
        Some(bias) => y + bias.reshape([cout, 1]),
        None => y,
    };
    y.reshape([cout, b, out_len]).swap_dims(0, 1)
}

/// The gradient of a stride-1 convolution with respect to its input, as a convolution of its
/// own: `dL/dx[c, s] = sum_{o, j} W[o, c, j] dL/dy[o, s + left - j d]` is the lowered
/// convolution of `dL/dy` with the kernel transposed (`in` and `out` swapped) and reversed in
/// time, padded by `(k - 1) d` less the forward's padding on each side. So the backward of a
/// frozen convolution costs one gemm of the forward's size and no weight gradient.
#[derive(Clone, Debug)]
pub(crate) struct InputGradient {
    /// `[in, out k]`: the kernel transposed and reversed along `k`, laid out afresh (a strided
    /// view would be copied on every use).
    weight: Tensor<2>,
    kernel: usize,
    dilation: usize,
    pad: (usize, usize),
}

impl InputGradient {
    /// `None` where [`forward`] leaves the convolution to Burn (strides, groups, `Same`).
    pub(crate) fn of(conv: &Conv1d) -> Option<Self> {
        let (left, right) = lowered_padding(conv)?;
        let reach = conv.dilation * (conv.kernel_size - 1);
        if left > reach || right > reach {
            return None;
        }
        let [cout, cin, k] = conv.weight.dims();
        let weight = conv.weight.val().inner();
        let device = weight.device();
        let transposed = weight.swap_dims(0, 1).flip([2]).into_data();
        Some(Self {
            weight: Tensor::<3>::from_data(transposed, &device).reshape([cin, cout * k]),
            kernel: k,
            dilation: conv.dilation,
            pad: (reach - left, reach - right),
        })
    }

    /// `dL/dx` `[b, in, t]` of `dL/dy` `[b, out, t']`.
    pub(crate) fn apply(&self, grad: Tensor<3>) -> Tensor<3> {
        lowered(self.weight.clone(), self.kernel, None, self.dilation, self.pad, grad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::conv::Conv1dConfig;
    use burn::tensor::Distribution;

    fn max_diff(a: Tensor<3>, b: Tensor<3>) -> f32 {
        (a - b).abs().max().into_scalar::<f32>()
    }

    /// Burn's own convolution is the reference, for the decoder's shapes and odd ones.
    #[test]
    fn the_matmul_lowering_equals_burns_convolution_and_its_gradients() {
        let device = Device::flex().autodiff();
        device.seed(11);
        for (cin, cout, k, d, pad, b, len) in
            [(16, 8, 3, 1, (1, 1), 1, 12), (16, 8, 3, 9, (9, 9), 2, 20), (8, 5, 1, 1, (0, 0), 3, 7), (6, 4, 3, 2, (0, 3), 1, 9)]
        {
            let conv = Conv1dConfig::new(cin, cout, k).with_dilation(d).with_padding(PaddingConfig1d::Explicit(pad.0, pad.1)).init(&device);
            let x = Tensor::<3>::random([b, cin, len], Distribution::Normal(0.0, 1.0), &device).require_grad();
            let reference = conv.forward(x.clone());
            let lowered = as_matmul(&conv, pad, x.clone());
            assert_eq!(reference.dims(), lowered.dims());
            assert!(max_diff(reference.clone(), lowered.clone()) < 1e-5);
            let weights = Tensor::<3>::random(reference.dims(), Distribution::Normal(0.0, 1.0), &device.clone().inner());
            let grads_ref = (reference * weights.clone().autodiff()).sum().backward();
            let grads_low = (lowered * weights.autodiff()).sum().backward();
            assert!(max_diff(x.grad(&grads_ref).unwrap(), x.grad(&grads_low).unwrap()) < 1e-4);
            let w_ref = conv.weight.grad(&grads_ref).unwrap();
            let w_low = conv.weight.grad(&grads_low).unwrap();
            assert!(max_diff(w_ref, w_low) < 1e-4, "weight gradients for cin {cin} k {k} d {d}");
        }
    }
}
