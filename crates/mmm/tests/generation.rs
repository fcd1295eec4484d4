//! Generation is deterministic for a seed. Burn's Flex RNG is global to the process, so this
//! lives in a test binary of its own: no other test may draw random numbers meanwhile.

use burn::prelude::*;
use maskcontrol_mmm::generate::{generate_base, generate_residual, latent, GenerationConfig};
use maskcontrol_mmm::{MaskTransformerConfig, ResidualTransformerConfig};

fn host_ints<const D: usize>(t: Tensor<D, Int>) -> Vec<i64> {
    t.into_data().convert::<i64>().try_into_vec::<i64>().unwrap()
}

fn host_floats<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().unwrap()
}

#[test]
fn generation_is_seeded_and_respects_lengths() {
    let device = Device::flex();
    let base = MaskTransformerConfig::tiny().init(&device);
    let res = ResidualTransformerConfig::tiny().init(&device);
    let text = Tensor::<2>::ones([2, 384], &device);
    let lens = [10, 4];
    let run = || {
        device.seed(5);
        let out = generate_base(&base, text.clone(), &lens, &GenerationConfig::default(), &mut |_, l| l);
        let residual = generate_residual(&res, &out, text.clone(), &lens, &GenerationConfig::default());
        (host_ints(out.ids), residual.into_iter().map(host_ints).collect::<Vec<_>>())
    };
    // Burn initialises parameters lazily, drawing from the same RNG on first use: the first run
    // materialises them, the next two must then agree.
    run();
    let (a, ra) = run();
    let (b, rb) = run();
    assert_eq!(a, b);
    assert_eq!(ra, rb);
    assert_eq!(ra.len(), 2);
    // Sample 1 has 4 tokens: the rest is padding, everything else a code.
    assert!(a[..10].iter().all(|i| *i < 32));
    assert!(a[10..14].iter().all(|i| *i < 32) && a[14..].iter().all(|i| *i == 33));
    let codebooks = vec![Tensor::<2>::ones([32, 16], &device); 3];
    let out = generate_base(&base, text.clone(), &lens, &GenerationConfig::default(), &mut |_, l| l);
    let z = latent(&codebooks, &out, &[], &lens, &GenerationConfig::default());
    assert_eq!(z.dims(), [2, 10, 16]);
    let tail = host_floats(z.slice([1..2, 4..10, 0..16]));
    assert!(tail.iter().all(|v| *v == 0.0));
}
