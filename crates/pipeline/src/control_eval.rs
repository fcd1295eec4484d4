//! How closely generated motion meets joint targets taken from real motions (the paper's
//! control protocols, reference §7.1-7.2, on a dataset split): each clip's own ground-truth
//! joints are the targets, at a density and on joints the protocol draws; the same clips and
//! seeds run with and without the Logits Regularizer.

use maskcontrol_data::humanml3d::{Dataset, Split};
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_motion::skeleton::CONTROL_JOINTS;
use maskcontrol_motion::{recover_from_ric, Joints};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::control_file::{ControlInput, Target};
use crate::generator::{Generator, Request};
use crate::Result;

/// Which joints a case controls.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Protocol {
    /// The pelvis.
    Pelvis,
    /// One of the six control joints, drawn per clip.
    RandomJoint,
    /// A random non-empty subset of the six control joints.
    Cross,
}

/// Controlled frames: 1, 2 or 5 frames, 25 % or all of them, cycling over the cases
/// (the protocol's mixed densities).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum Density {
    Frames(usize),
    Share(f64),
}

pub const DENSITIES: [Density; 5] = [Density::Frames(1), Density::Frames(2), Density::Frames(5), Density::Share(0.25), Density::Share(1.0)];

#[derive(Clone, Debug, Serialize)]
pub struct Case {
    pub clip: String,
    pub caption: String,
    pub frames: usize,
    pub density: Density,
    pub joints: Vec<usize>,
    #[serde(skip)]
    pub control: ControlInput,
}

/// Errors of one generated motion against its targets.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Errors {
    /// Mean distance (m) over the targets.
    pub mean: f64,
    /// The largest one.
    pub worst: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Mean over the cases of each case's mean control error (m).
    pub control_error: f64,
    /// Share of the cases with a target missed by more than 50 cm.
    pub missed_50cm: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub protocol: Protocol,
    pub seed: u64,
    pub cases: Vec<Case>,
    pub regularized: Vec<Errors>,
    pub base: Vec<Errors>,
    pub regularized_summary: Summary,
    pub base_summary: Summary,
}

/// `count` clips spread over `split` (the mirrored copies skipped), each with its first
/// caption, its length cut to what generation takes, and targets drawn with `seed`.
pub fn cases(dataset: &Dataset, split: Split, count: usize, protocol: Protocol, seed: u64, generator: &Generator) -> Result<Vec<Case>> {
    let lengths = generator.lengths();
    let ids: Vec<String> = dataset.ids(split)?.into_iter().filter(|id| !id.starts_with('M')).collect();
    let step = (ids.len() as f64 / count.max(1) as f64).max(1.0);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for k in 0..count.min(ids.len()) {
        let id = &ids[(k as f64 * step) as usize];
        let Some(caption) = dataset.captions(id)?.into_iter().next() else { continue };
        let truth = dataset.joints(id)?;
        let frames = (truth.len().min(lengths.max_frames) / lengths.multiple) * lengths.multiple;
        if frames < lengths.min_frames {
            continue;
        }
        let density = DENSITIES[k % DENSITIES.len()];
        let joints = match protocol {
            Protocol::Pelvis => vec![0],
            Protocol::RandomJoint => vec![CONTROL_JOINTS[rng.random_range(0..CONTROL_JOINTS.len())]],
            Protocol::Cross => loop {
                let pick: Vec<usize> = CONTROL_JOINTS.iter().copied().filter(|_| rng.random::<bool>()).collect();
                if !pick.is_empty() {
                    break pick;
                }
            },
        };
        let count = match density {
            Density::Frames(n) => n.min(frames),
            Density::Share(s) => ((s * frames as f64).round() as usize).clamp(1, frames),
        };
        let mut all: Vec<usize> = (0..frames).collect();
        for i in 0..count {
            let j = rng.random_range(i..frames);
            all.swap(i, j);
        }
        let mut chosen = all[..count].to_vec();
        chosen.sort_unstable();
        let targets = chosen
            .iter()
            .flat_map(|f| joints.iter().map(move |j| (*f, *j)))
            .map(|(frame, joint)| Target { frame, joint, position: truth.frames[frame][joint].map(|v| v as f32) })
            .collect();
        let control = ControlInput { length: Some(frames), text: Some(caption.text.clone()), targets };
        out.push(Case { clip: id.clone(), caption: caption.text, frames, density, joints, control });
    }
    Ok(out)
}

/// Distances between a motion and its targets.
pub fn errors(control: &ControlInput, joints: &Joints) -> Errors {
    let d: Vec<f64> = control
        .targets
        .iter()
        .map(|t| {
            let p = joints.frames[t.frame][t.joint];
            (0..3).map(|a| (p[a] - t.position[a] as f64).powi(2)).sum::<f64>().sqrt()
        })
        .collect();
    Errors { mean: d.iter().sum::<f64>() / d.len().max(1) as f64, worst: d.iter().copied().fold(0.0, f64::max) }
}

fn summary(errors: &[Errors]) -> Summary {
    let n = errors.len().max(1) as f64;
    Summary {
        control_error: errors.iter().map(|e| e.mean).sum::<f64>() / n,
        missed_50cm: errors.iter().filter(|e| e.worst > 0.5).count() as f64 / n,
    }
}

/// Generate every case with and without the regularizer, seed `seed + k` for case k.
pub fn run(generator: &Generator, protocol: Protocol, cases: Vec<Case>, seed: u64, config: &GenerationConfig) -> Result<Report> {
    let requests: Vec<Request> =
        cases.iter().enumerate().map(|(k, c)| Request { text: c.caption.clone(), frames: c.frames, seed: seed + k as u64 }).collect();
    let controls: Vec<ControlInput> = cases.iter().map(|c| c.control.clone()).collect();
    let measure = |regularize: bool| -> Result<Vec<Errors>> {
        let motions = generator.generate_controlled(&requests, &controls, config, regularize)?;
        Ok(motions.iter().zip(&controls).map(|(m, c)| errors(c, &recover_from_ric(m))).collect())
    };
    let regularized = measure(true)?;
    let base = measure(false)?;
    Ok(Report { protocol, seed, regularized_summary: summary(&regularized), base_summary: summary(&base), cases, regularized, base })
}
