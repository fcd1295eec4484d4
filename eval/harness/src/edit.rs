//! `maskcontrol edit` measured on a split's real clips (issue 39): each clip under another
//! clip's caption, the middle third regenerated (temporal inpainting) and the arms regenerated
//! over kept legs, spine and head; beside each, a naive baseline that generates the same text
//! without the kept joints as targets and pastes them in. Figures: how far the kept joints were
//! before they were put back, the seams' fastest joint against the train clips' 99.9th
//! percentile, foot skating and bone ranges.

use maskcontrol_control::OptimizationConfig;
use maskcontrol_data::humanml3d::{Dataset, Split, FPS};
use maskcontrol_metrics::realism::{max_joint_speed, quantile, Realism};
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_motion::NUM_JOINTS;
use maskcontrol_pipeline::edit::{edit_request, kept_error, restore, Keep};
use maskcontrol_pipeline::long::LongRequest;
use maskcontrol_pipeline::timeline::BodyPart;
use maskcontrol_pipeline::{Generator, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// One kind of edit over the clips: what it kept and how the results came out.
#[derive(Clone, Debug, Serialize)]
pub struct EditRow {
    pub name: String,
    pub clips: usize,
    /// The farthest a kept joint was from the clip after the optimisation, before it was put
    /// back (metres): median and worst over the clips.
    pub optimised_kept_median_m: f64,
    pub optimised_kept_worst_m: f64,
    /// After [`maskcontrol_pipeline::edit::restore`] (metres, worst over the clips).
    pub kept_worst_m: f64,
    /// The fastest joint's speed at the seams (m/s): worst over the clips, and how many seams
    /// are above the train clips' 99.9th percentile.
    pub seam_speed_worst_m_per_s: f64,
    pub seams: usize,
    pub seams_above: usize,
    pub foot_skating_ratio: f64,
    pub bone_range_worst_m: f64,
    pub seconds_per_clip: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct EditReport {
    pub data_speed_p999_m_per_s: f64,
    pub preset: &'static str,
    pub rows: Vec<EditRow>,
}

/// `maskcontrol edit` on `clips` of `split`'s real clips (80 frames or more, the first ones of a
/// fixed shuffle), each under the caption of another clip: the middle third regenerated (kept
/// `0:a, b:end`), and every frame's arms regenerated over kept legs, spine and head.
pub fn edit_check(
    generator: &Generator,
    dataset: &Dataset,
    split: Split,
    clips: usize,
    config: &GenerationConfig,
    optimization: &OptimizationConfig,
    progress: maskcontrol_control::Progress<'_>,
) -> Result<EditReport> {
    let p999 = crate::timeline::train_speed_p999(dataset)?;
    let mut ids: Vec<String> = dataset.ids(split)?.into_iter().filter(|id| !id.starts_with('M')).collect();
    rand::seq::SliceRandom::shuffle(ids.as_mut_slice(), &mut ChaCha8Rng::seed_from_u64(39));
    let mut cases = Vec::new();
    for id in &ids {
        let mut joints = dataset.joints(id)?;
        if joints.len() < 80 {
            continue;
        }
        joints.frames.truncate(generator.lengths().max_frames * 2);
        cases.push((id.clone(), joints));
        if cases.len() == clips {
            break;
        }
    }
    let captions: Vec<String> =
        cases.iter().map(|(id, _)| Ok(dataset.captions(id)?.first().map(|c| c.text.clone()).unwrap_or_default())).collect::<Result<_>>()?;
    type KeepOf = fn(usize) -> Keep;
    let kinds: [(&str, KeepOf); 2] = [
        ("temporal: the middle third regenerated", |n| Keep { frames: vec![0..n / 3, 2 * n / 3..n], parts: vec![] }),
        ("body parts: the arms regenerated over kept legs, spine and head", |_| Keep {
            frames: vec![],
            parts: vec![BodyPart::Legs, BodyPart::Spine, BodyPart::Head],
        }),
    ];
    let mut rows = Vec::new();
    for (name, keep_of) in kinds {
        let keeps: Vec<Keep> = cases.iter().map(|(_, j)| keep_of(j.len())).collect();
        // Each clip under the next clip's caption: a change the kept frames did not do.
        let requests = cases
            .iter()
            .zip(&keeps)
            .enumerate()
            .map(|(k, ((id, j), keep))| edit_request(j, keep, &captions[(k + 1) % captions.len()], k as u64, id))
            .collect::<Result<Vec<_>>>()?;
        for naive in [false, true] {
            // The naive baseline: the same text without the kept joints as targets, the kept ones
            // pasted in as they are.
            let requests: Vec<LongRequest> = match naive {
                false => requests.clone(),
                true => requests.iter().map(|r| LongRequest { control: Default::default(), ..r.clone() }).collect(),
            };
            let clock = std::time::Instant::now();
            let out = generator.generate_long(&requests, config, true, optimization, &mut *progress)?;
            let seconds = clock.elapsed().as_secs_f64() / cases.len().max(1) as f64;
            let (mut optimised, mut kept, mut seam_speeds, mut realism) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            for (((_, original), keep), m) in cases.iter().zip(&keeps).zip(out) {
                let mut joints = m.joints;
                optimised.push(kept_error(original, &joints, keep));
                match naive {
                    false => restore(original, &mut joints, keep),
                    true => {
                        for (t, pose) in joints.frames.iter_mut().enumerate() {
                            (0..NUM_JOINTS).filter(|j| keep.keeps(t, *j)).for_each(|j| pose[j] = original.frames[t][j]);
                        }
                    }
                }
                kept.push(kept_error(original, &joints, keep));
                let speeds = max_joint_speed(&joints, FPS);
                seam_speeds.extend(keep.seams(joints.len()).into_iter().map(|t| speeds[t - 1]));
                realism.push(Realism::of(&joints, FPS));
            }
            let mean = |v: Vec<f64>| v.iter().sum::<f64>() / v.len().max(1) as f64;
            rows.push(EditRow {
                name: if naive { format!("{name}; naive: generated without the kept joints, pasted in") } else { name.into() },
                clips: cases.len(),
                optimised_kept_median_m: quantile(&optimised, 0.5).unwrap_or(0.0),
                optimised_kept_worst_m: optimised.iter().copied().fold(0.0, f64::max),
                kept_worst_m: kept.iter().copied().fold(0.0, f64::max),
                seam_speed_worst_m_per_s: seam_speeds.iter().copied().fold(0.0, f64::max),
                seams: seam_speeds.len(),
                seams_above: seam_speeds.iter().filter(|v| **v > p999).count(),
                foot_skating_ratio: mean(realism.iter().map(|r| r.foot_skating_ratio).collect()),
                bone_range_worst_m: mean(realism.iter().map(|r| r.bone_range_worst_m).collect()),
                seconds_per_clip: seconds,
            });
        }
    }
    Ok(EditReport { data_speed_p999_m_per_s: p999, preset: optimization.preset.name(), rows })
}
