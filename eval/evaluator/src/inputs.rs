//! What the evaluator network reads and gives, as plain vectors: its input from normalised
//! features, and embeddings in batches.

use burn::prelude::*;
use burn::tensor::TensorData;
use maskcontrol_motion::Features;

use crate::{TextMotionEvaluator, MOTION_FEATURES};

/// Motions per evaluator pass.
const CHUNK: usize = 32;

/// The evaluator's input: normalised features without the 4 foot contacts at the end.
pub fn evaluator_input(normalized: &Features) -> Vec<f32> {
    normalized.frames.iter().flat_map(|f| f[..MOTION_FEATURES].iter().map(|v| *v as f32)).collect()
}

/// The rows of a `[n, d]` tensor.
pub fn embedding_rows(t: Tensor<2>) -> Vec<Vec<f64>> {
    let [_, d] = t.dims();
    let flat = t.into_data().convert::<f32>().try_to_vec::<f32>().expect("floats");
    flat.chunks(d).map(|r| r.iter().map(|v| f64::from(*v)).collect()).collect()
}

/// Embeddings of motions given as evaluator inputs (`[frames][MOTION_FEATURES]` flattened, at
/// least 4 frames each), in zero-padded batches.
pub fn embed_inputs(model: &TextMotionEvaluator, inputs: &[Vec<f32>], device: &Device) -> Vec<Vec<f64>> {
    let mut out = Vec::with_capacity(inputs.len());
    for chunk in inputs.chunks(CHUNK) {
        let lengths: Vec<usize> = chunk.iter().map(|m| m.len() / MOTION_FEATURES).collect();
        let frames = lengths.iter().copied().max().unwrap_or(0);
        let mut flat = vec![0.0; chunk.len() * frames * MOTION_FEATURES];
        for (k, m) in chunk.iter().enumerate() {
            flat[k * frames * MOTION_FEATURES..][..m.len()].copy_from_slice(m);
        }
        let x = Tensor::<3>::from_data(TensorData::new(flat, [chunk.len(), frames, MOTION_FEATURES]), device);
        out.extend(embedding_rows(model.embed_motion(x, &lengths)));
    }
    out
}
