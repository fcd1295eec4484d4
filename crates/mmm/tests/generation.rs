//! Generation is a function of each sample's seed alone: the same seed gives the same tokens,
//! whatever ran before and whichever samples share the batch.

use burn::prelude::*;
use maskcontrol_mmm::generate::{generate_residual, unmask, BaseOutput, GenerationConfig, NoHook, StepHook, StepState};
use maskcontrol_mmm::{MaskTransformer, MaskTransformerConfig, ResidualTransformer, ResidualTransformerConfig, SampleRngs};

fn host_ints<const D: usize>(t: Tensor<D, Int>) -> Vec<i64> {
    t.into_data().convert::<i64>().try_into_vec::<i64>().unwrap()
}

fn host_floats<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().unwrap()
}

const CANVAS: usize = 12;

fn models(device: &Device) -> (MaskTransformer, ResidualTransformer) {
    (MaskTransformerConfig::tiny().init(device).valid(), ResidualTransformerConfig::tiny().init(device).valid())
}

/// Text embeddings that differ per sample.
fn text(rows: &[f32], device: &Device) -> Tensor<2> {
    let values: Vec<f32> = rows.iter().flat_map(|r| (0..384).map(move |i| ((i as f32) * 0.37 + r).sin())).collect();
    Tensor::from_data(burn::tensor::TensorData::new(values, [rows.len(), 384]), device)
}

fn run(
    models: &(MaskTransformer, ResidualTransformer),
    text: Tensor<2>,
    lens: &[usize],
    seeds: &[u64],
    config: &GenerationConfig,
) -> (BaseOutput, Vec<Vec<i64>>) {
    let mut rngs = SampleRngs::new(seeds);
    let out = unmask(&models.0, text.clone(), lens, CANVAS, config, &mut rngs, &mut NoHook);
    let residual = generate_residual(&models.1, &out, text, lens, config, &mut rngs);
    let residual = residual.into_iter().map(host_ints).collect();
    (out, residual)
}

#[test]
fn generation_depends_on_each_samples_seed_only() {
    let device = Device::flex();
    let m = models(&device);
    for config in [GenerationConfig::default(), GenerationConfig::momask()] {
        let batch = run(&m, text(&[0.0, 1.0, 2.0], &device), &[10, 4, 12], &[5, 6, 7], &config);
        // Other draws from the device's global generator in between change nothing.
        let _ = Tensor::<2>::random([64, 64], burn::tensor::Distribution::Default, &device);
        let again = run(&m, text(&[0.0, 1.0, 2.0], &device), &[10, 4, 12], &[5, 6, 7], &config);
        assert_eq!(host_ints(batch.0.ids.clone()), host_ints(again.0.ids.clone()), "{config:?}");
        assert_eq!(batch.1, again.1);
        // Sample 1 alone (seed 6) draws what it drew in the batch.
        let alone = run(&m, text(&[1.0], &device), &[4], &[6], &config);
        let ids = host_ints(batch.0.ids.clone());
        assert_eq!(&ids[CANVAS..2 * CANVAS], &host_ints(alone.0.ids.clone())[..], "{config:?}");
        let logits = host_floats(batch.0.logits.clone().slice([1..2, 0..CANVAS, 0..32]));
        let alone_logits = host_floats(alone.0.logits.clone());
        let diff = logits.iter().zip(&alone_logits).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(diff < 1e-4, "logits differ by {diff}");
        for (layer_batch, layer_alone) in batch.1.iter().zip(&alone.1) {
            assert_eq!(&layer_batch[CANVAS..CANVAS + 4], &layer_alone[..4]);
        }
        // Every real position is a code, every one beyond the length the pad id.
        assert!(ids[..10].iter().all(|i| *i < 32) && ids[10..CANVAS].iter().all(|i| *i == 33));
        assert!(ids[CANVAS..CANVAS + 4].iter().all(|i| *i < 32) && ids[CANVAS + 4..2 * CANVAS].iter().all(|i| *i == 33));
        // Another seed gives another motion.
        let other = run(&m, text(&[1.0], &device), &[4], &[60], &config);
        assert_ne!(host_floats(other.0.logits), alone_logits);
    }
}

/// Records what the loop hands to the hook and replaces the logits.
struct Recorder {
    steps: Vec<(usize, usize)>,
}

impl StepHook for Recorder {
    fn on_step(&mut self, state: &StepState, logits: Tensor<3>) -> Tensor<3> {
        let masked = host_ints(state.is_mask.clone().int()).iter().sum::<i64>() as usize;
        self.steps.push((state.step, masked));
        // Push every position towards code 3.
        let [b, n, c] = logits.dims();
        let bias: Vec<f32> = (0..b * n * c).map(|i| if i % c == 3 { 100.0 } else { 0.0 }).collect();
        logits + Tensor::from_data(burn::tensor::TensorData::new(bias, [b, n, c]), &Device::flex())
    }
}

#[test]
fn the_hook_sees_every_step_and_its_logits_are_used() {
    let device = Device::flex();
    let m = models(&device);
    let mut hook = Recorder { steps: Vec::new() };
    let mut rngs = SampleRngs::new(&[1]);
    let out = unmask(&m.0, text(&[0.5], &device), &[8], CANVAS, &GenerationConfig::default(), &mut rngs, &mut hook);
    assert_eq!(hook.steps.len(), 10);
    // The cosine schedule masks all 8 positions first, then fewer, at least one at the end.
    assert_eq!(hook.steps[0], (0, 8));
    assert!(hook.steps.windows(2).all(|w| w[1].1 <= w[0].1) && hook.steps[9].1 == 1, "{:?}", hook.steps);
    assert!(host_ints(out.ids)[..8].iter().all(|i| *i == 3));
}
