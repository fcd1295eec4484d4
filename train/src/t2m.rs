//! Text-motion samples for the transformers: every (sub-)motion with its captions, tokenized
//! once by the frozen tokenizer, and the captions embedded once by the frozen text encoder.
//!
//! Samples follow HumanML3D's loader: a caption without time tags describes the whole motion;
//! a tagged one describes the sub-motion between its tags, which becomes a sample of its own.
//! Samples the length rule does not keep (HumanML3D: outside 40..=196 frames) are skipped. Training crops follow MoMask: the
//! length rounded down to whole tokens (2/3 of the time) or one token shorter (1/3), at a
//! random start. Cropping happens on the pre-computed tokens, a small approximation of
//! re-tokenizing every crop (the tokens at a crop's edges see a little context from outside it).

use std::collections::{BTreeSet, HashMap};
use std::path::Path;

use burn::prelude::*;
use burn::tensor::TensorData;
use maskcontrol_data::humanml3d::{Dataset, Split, FPS};
use maskcontrol_motion::{Features, Normalizer, FEATURE_DIM};
use maskcontrol_rvq::RvqVae;
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{Result, TrainError};
use maskcontrol_pipeline::tensors::ints;
use maskcontrol_pipeline::text::TextEncoder;
use maskcontrol_pipeline::LengthRule;

/// The shuffle behind `[data] train_share`: fixed, so that every training draws the same clips.
const SHARE_SEED: u64 = 20_261_224;

/// One training sample: a motion's tokens and the captions that describe it.
#[derive(Clone, Debug)]
pub struct Sample {
    pub id: String,
    /// `[tokens][layers]` code ids.
    pub tokens: Vec<Vec<i64>>,
    /// Indices into [`TextMotion::captions`].
    pub captions: Vec<usize>,
    /// Frames (a multiple of 4).
    pub frames: usize,
    /// Raw (de-normalised) features `[frames][263]`, flattened, when loaded with them (the
    /// regularizer's targets are the joints of each crop).
    pub features: Option<Vec<f32>>,
}

pub struct TextMotion {
    pub samples: Vec<Sample>,
    pub captions: Vec<String>,
    /// `[captions][dim]`, flattened.
    pub embeddings: Vec<f32>,
    pub dim: usize,
    pub layers: usize,
    /// The tokenizer's down-sampling (crops are in whole tokens).
    pub frames_per_token: usize,
}

/// A cropped, padded batch: ids `[b, n, layers]` (padding: -1), token counts, text embeddings.
pub struct Batch {
    pub ids: Vec<i64>,
    pub lens: Vec<usize>,
    pub n: usize,
    pub text: Vec<f32>,
    /// Raw features of each crop `[b, 4 n, 263]` (zero beyond each length), flattened, when
    /// the samples carry them.
    pub features: Option<Vec<f32>>,
}

impl TextMotion {
    #[allow(clippy::too_many_arguments)]
    pub fn load(
        dataset: &Dataset,
        split: Split,
        normalizer: &Normalizer,
        vq: &RvqVae,
        encoder: &TextEncoder,
        lengths: LengthRule,
        cache: Option<&Path>,
        keep_features: bool,
        device: &Device,
    ) -> Result<Self> {
        let vq = vq.valid();
        let mut samples = Vec::new();
        let mut caption_index: HashMap<String, usize> = HashMap::new();
        let mut captions: Vec<String> = Vec::new();
        let mut index_of = |text: &str| -> usize {
            *caption_index.entry(text.to_string()).or_insert_with(|| {
                captions.push(text.to_string());
                captions.len() - 1
            })
        };
        for id in dataset.ids(split)? {
            let features = dataset.features(&id)?;
            let mut add = |name: String, frames: &[[f64; FEATURE_DIM]], caps: Vec<usize>| -> Result<()> {
                let usable = lengths.whole_tokens(frames.len());
                if !lengths.keeps_clip(frames.len()) || usable == 0 || caps.is_empty() {
                    return Ok(());
                }
                let f = normalizer.normalize(&Features { frames: frames[..usable].to_vec() });
                let x = Tensor::<3>::from_data(TensorData::new(f.to_flat(), [1, usable, FEATURE_DIM]), device);
                let ids = ints(vq.encode(x))?;
                let layers = vq.num_quantizers();
                samples.push(Sample {
                    id: name,
                    tokens: ids.chunks(layers).map(<[i64]>::to_vec).collect(),
                    captions: caps,
                    frames: usable,
                    features: keep_features.then(|| frames[..usable].iter().flatten().map(|v| *v as f32).collect()),
                });
                Ok(())
            };
            for (name, range, caps) in captioned_parts(&id, features.len(), dataset.captions(&id)?, &mut index_of) {
                add(name, &features.frames[range], caps)?;
            }
        }
        if samples.is_empty() {
            return Err(no_captioned_motion(dataset, split, lengths));
        }
        let embeddings = embed_cached(encoder, &captions, cache, device)?;
        Ok(Self { samples, captions, embeddings, dim: encoder.dim(), layers: vq.num_quantizers(), frames_per_token: vq.downsampling() })
    }

    /// Keep the samples of `share` of the clips (a learning curve's subset): the clips in a
    /// fixed shuffle, a mirror (`M` + a clip's id) counted with its original and a tagged
    /// sub-motion (`id#k`) with its clip, so a smaller share is a subset of a larger one.
    pub fn keep_share(&mut self, share: f64) {
        if share >= 1.0 {
            return;
        }
        let clip = |id: &str| id.split('#').next().unwrap_or(id).to_string();
        let ids: BTreeSet<String> = self.samples.iter().map(|s| clip(&s.id)).collect();
        let original = |id: &String| id.strip_prefix('M').filter(|o| ids.contains(*o)).map_or_else(|| id.clone(), str::to_string);
        let mut clips: Vec<String> = ids.iter().map(original).collect::<BTreeSet<_>>().into_iter().collect();
        clips.shuffle(&mut ChaCha8Rng::seed_from_u64(SHARE_SEED));
        let kept: BTreeSet<String> = clips.iter().take((share * clips.len() as f64).ceil() as usize).cloned().collect();
        self.samples.retain(|s| kept.contains(&original(&clip(&s.id))));
    }

    /// A random training batch: random samples, random captions, MoMask's random crops.
    pub fn random_batch(&self, rng: &mut ChaCha8Rng, batch: usize) -> Batch {
        let picks: Vec<(usize, usize, usize, usize)> = (0..batch)
            .map(|_| {
                let index = rng.random_range(0..self.samples.len());
                let s = &self.samples[index];
                let caption = s.captions[rng.random_range(0..s.captions.len())];
                let tokens = s.tokens.len();
                let len = if tokens > 1 && rng.random::<f64>() < 1.0 / 3.0 { tokens - 1 } else { tokens };
                let start = rng.random_range(0..=tokens - len);
                (index, caption, start, len)
            })
            .collect();
        self.assemble(&picks)
    }

    /// Every sample once, whole, with its first caption (validation), in batches.
    pub fn fixed_batches(&self, batch: usize) -> Vec<Batch> {
        let picks: Vec<(usize, usize, usize, usize)> =
            self.samples.iter().enumerate().map(|(i, s)| (i, s.captions[0], 0, s.tokens.len())).collect();
        picks.chunks(batch.max(1)).map(|c| self.assemble(c)).collect()
    }

    fn assemble(&self, picks: &[(usize, usize, usize, usize)]) -> Batch {
        let n = picks.iter().map(|p| p.3).max().unwrap_or(1);
        let layers = self.layers;
        let mut ids = vec![-1i64; picks.len() * n * layers];
        let mut text = Vec::with_capacity(picks.len() * self.dim);
        let with_features = self.samples.first().is_some_and(|s| s.features.is_some());
        let per_token = self.frames_per_token * FEATURE_DIM;
        let mut features = with_features.then(|| vec![0.0f32; picks.len() * n * per_token]);
        for (k, (sample, caption, start, len)) in picks.iter().enumerate() {
            for t in 0..*len {
                let token = &self.samples[*sample].tokens[start + t];
                ids[(k * n + t) * layers..(k * n + t + 1) * layers].copy_from_slice(token);
            }
            text.extend_from_slice(&self.embeddings[caption * self.dim..(caption + 1) * self.dim]);
            if let (Some(out), Some(src)) = (features.as_mut(), self.samples[*sample].features.as_ref()) {
                out[k * n * per_token..(k * n + len) * per_token].copy_from_slice(&src[start * per_token..(start + len) * per_token]);
            }
        }
        Batch { ids, lens: picks.iter().map(|p| p.3).collect(), n, text, features }
    }
}

impl Batch {
    pub fn size(&self) -> usize {
        self.lens.len()
    }

    /// Ids of one quantizer layer `[b * n]`, padding replaced by `pad`.
    pub fn layer(&self, layer: usize, layers: usize, pad: i64) -> Vec<i64> {
        self.ids.chunks(layers).map(|t| if t[layer] < 0 { pad } else { t[layer] }).collect()
    }

    pub fn text_tensor(&self, dim: usize, device: &Device) -> Tensor<2> {
        Tensor::from_data(TensorData::new(self.text.clone(), [self.size(), dim]), device)
    }
}

/// The error of a split without a usable captioned motion.
pub(crate) fn no_captioned_motion(dataset: &Dataset, split: Split, lengths: LengthRule) -> TrainError {
    TrainError::Config(format!(
        "the {split} split of {} has no captioned motion of {}..={} frames",
        dataset.root.display(),
        lengths.min_frames,
        lengths.max_frames
    ))
}

/// A motion's captioned parts, as `(name, frames, caption indices)`: the whole motion with its
/// untagged captions (none when it has none), then each time-tagged caption's sub-motion,
/// named `id#k` (HumanML3D cuts them at `int(tag * 20)`). `index_of` numbers caption texts.
pub(crate) fn captioned_parts(
    id: &str,
    frames: usize,
    captions: Vec<maskcontrol_data::humanml3d::Caption>,
    index_of: &mut dyn FnMut(&str) -> usize,
) -> Vec<(String, std::ops::Range<usize>, Vec<usize>)> {
    let mut whole = Vec::new();
    let mut parts = Vec::new();
    for caption in captions {
        if caption.is_whole_clip() {
            whole.push(index_of(&caption.text));
        } else {
            let (a, b) = ((caption.start * FPS) as usize, ((caption.end * FPS) as usize).min(frames));
            if b > a {
                parts.push((a..b, vec![index_of(&caption.text)]));
            }
        }
    }
    let named = parts.into_iter().enumerate().map(|(k, (range, caps))| (format!("{id}#{k}"), range, caps));
    std::iter::once((id.to_string(), 0..frames, whole)).chain(named).collect()
}

/// Caption embeddings, from `cache` (an .npy next to a captions list) when it holds exactly
/// these captions for this encoder, else computed and written there.
pub(crate) fn embed_cached(encoder: &TextEncoder, captions: &[String], cache: Option<&Path>, device: &Device) -> Result<Vec<f32>> {
    let key = format!("{}\n{}", encoder.name, captions.join("\n"));
    if let Some(dir) = cache {
        let (list, values) = (dir.join("captions.txt"), dir.join("embeddings.npy"));
        if std::fs::read_to_string(&list).ok().as_deref() == Some(key.as_str()) {
            if let Ok(a) = maskcontrol_data::npy::read(&values) {
                if a.shape == [captions.len(), encoder.dim()] {
                    return Ok(a.data);
                }
            }
        }
        let refs: Vec<&str> = captions.iter().map(String::as_str).collect();
        let flat: Vec<f32> = encoder.embed(&refs, 128, device)?.into_iter().flatten().collect();
        maskcontrol_data::npy::write_f32(&values, &[captions.len(), encoder.dim()], &flat)?;
        maskcontrol_data::fsutil::write_text_atomic(&list, &key)?;
        return Ok(flat);
    }
    let refs: Vec<&str> = captions.iter().map(String::as_str).collect();
    Ok(encoder.embed(&refs, 128, device)?.into_iter().flatten().collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples(ids: &[String]) -> TextMotion {
        let sample = |id: &String| Sample { id: id.clone(), tokens: vec![vec![0]], captions: vec![0], frames: 4, features: None };
        TextMotion {
            samples: ids.iter().map(sample).collect(),
            captions: vec![String::new()],
            embeddings: vec![],
            dim: 0,
            layers: 1,
            frames_per_token: 4,
        }
    }

    fn kept(data: &TextMotion) -> BTreeSet<String> {
        data.samples.iter().map(|s| s.id.clone()).collect()
    }

    #[test]
    fn a_share_keeps_whole_clips_and_nests() {
        // 40 clips, each with its mirror and a tagged part.
        let ids: Vec<String> = (0..40).flat_map(|k| [format!("clip{k}"), format!("Mclip{k}"), format!("clip{k}#0")]).collect();
        let share = |s: f64| {
            let mut data = samples(&ids);
            data.keep_share(s);
            kept(&data)
        };
        let (quarter, half, all) = (share(0.25), share(0.5), share(1.0));
        assert_eq!((quarter.len(), half.len(), all.len()), (30, 60, 120));
        assert!(quarter.is_subset(&half));
        for k in 0..40 {
            let group = [format!("clip{k}"), format!("Mclip{k}"), format!("clip{k}#0")];
            let inside = group.iter().filter(|id| half.contains(*id)).count();
            assert!(inside == 0 || inside == 3, "clip{k} split across the share: {inside} of 3");
        }
        assert_ne!(
            quarter,
            (0..10).flat_map(|k| [format!("clip{k}"), format!("Mclip{k}"), format!("clip{k}#0")]).collect(),
            "not shuffled"
        );
    }
}
