//! How closely generated motion meets joint targets taken from real motions (the paper's
//! control protocols, reference §7.1-7.2, on a dataset split): each clip's own ground-truth
//! joints are the targets, at a density and on joints the protocol draws; the same clips and
//! seeds run with the model's control (Logits Regularizer, Logits Optimization as configured)
//! and, as the reference row, with the base alone. With an evaluator network in the model
//! folder, every row also gets the text-motion figures (FID against the same clips' ground
//! truth, R-precision, matching score, diversity), and the ground truth itself is a row, with
//! a negative control: the ground truth against shuffled captions.

use maskcontrol_control::{ErrorTrace, OptimizationConfig, StepTrace};
use maskcontrol_data::humanml3d::{Dataset, Split};
use maskcontrol_metrics::control::{control_errors, Averaging, ControlErrors};
use maskcontrol_metrics::realism::{mean_realism, Realism};
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_motion::skeleton::CONTROL_JOINTS;
use maskcontrol_motion::{recover_from_ric, Features, Joints};
use maskcontrol_pipeline::control_file::{ControlInput, Target};
use maskcontrol_pipeline::report::joint_targets;
use maskcontrol_pipeline::{Generator, Request, Result};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::text_motion::{scores, shuffled_captions, Evaluator, TextMotionScores};

/// Which joints a case controls (reference §7.1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Protocol {
    /// The pelvis (the paper's "trajectory").
    Pelvis,
    LeftFoot,
    RightFoot,
    Head,
    LeftWrist,
    RightWrist,
    /// Pelvis and both feet, at the same frames.
    Lower,
    /// All six control joints, at the same frames.
    All,
    /// One of the six control joints, drawn per clip.
    RandomJoint,
    /// A random non-empty subset of the six control joints, drawn per clip (OmniControl's
    /// per-sample cross; the reference draws one of the 63 per batch of 256).
    Cross,
}

impl Protocol {
    /// The name reports and tables give it (as serialised).
    pub fn name(self) -> &'static str {
        match self {
            Protocol::Pelvis => "pelvis",
            Protocol::LeftFoot => "left_foot",
            Protocol::RightFoot => "right_foot",
            Protocol::Head => "head",
            Protocol::LeftWrist => "left_wrist",
            Protocol::RightWrist => "right_wrist",
            Protocol::Lower => "lower",
            Protocol::All => "all",
            Protocol::RandomJoint => "random_joint",
            Protocol::Cross => "cross",
        }
    }

    /// A comma-separated list as the command line takes it: pelvis, left-foot, right-foot,
    /// head, left-wrist, right-wrist, lower, all, random, cross; `joints` for the six single
    /// joints, `paper` for pelvis, random and cross.
    pub fn parse_list(list: &str) -> Result<Vec<Self>, String> {
        use Protocol::*;
        let mut out = Vec::new();
        for name in list.split(',').map(str::trim) {
            match name {
                "pelvis" => out.push(Pelvis),
                "left-foot" => out.push(LeftFoot),
                "right-foot" => out.push(RightFoot),
                "head" => out.push(Head),
                "left-wrist" => out.push(LeftWrist),
                "right-wrist" => out.push(RightWrist),
                "lower" => out.push(Lower),
                "all" => out.push(All),
                "random" | "random-joint" => out.push(RandomJoint),
                "cross" => out.push(Cross),
                "joints" => out.extend([Pelvis, LeftFoot, RightFoot, Head, LeftWrist, RightWrist]),
                "paper" => out.extend([Pelvis, RandomJoint, Cross]),
                other => return Err(format!(
                    "unknown protocol '{other}' (pelvis, left-foot, right-foot, head, left-wrist, right-wrist, lower, all, random, cross; joints = the six single joints, paper = pelvis,random,cross)"
                )),
            }
        }
        Ok(out)
    }

    /// The joints of the fixed protocols; `None` for those drawn per clip.
    pub fn fixed_joints(self) -> Option<Vec<usize>> {
        Some(match self {
            Protocol::Pelvis => vec![0],
            Protocol::LeftFoot => vec![10],
            Protocol::RightFoot => vec![11],
            Protocol::Head => vec![15],
            Protocol::LeftWrist => vec![20],
            Protocol::RightWrist => vec![21],
            Protocol::Lower => vec![0, 10, 11],
            Protocol::All => CONTROL_JOINTS.to_vec(),
            Protocol::RandomJoint | Protocol::Cross => return None,
        })
    }
}

/// Controlled frames: 1, 2 or 5 frames, 25 % or all of them, cycling over the cases
/// (the protocol's mixed densities).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum Density {
    Frames(usize),
    Share(f64),
}

pub const DENSITIES: [Density; 5] = [Density::Frames(1), Density::Frames(2), Density::Frames(5), Density::Share(0.25), Density::Share(1.0)];

impl Density {
    /// As the command line and the tables write it: `1`, `25%`.
    pub fn label(self) -> String {
        match self {
            Density::Frames(n) => n.to_string(),
            Density::Share(s) => format!("{}%", (s * 100.0).round()),
        }
    }

    /// `mixed` ([`DENSITIES`]), or a comma-separated list of frame counts and percentages
    /// (`1`, `25%`).
    pub fn parse_list(list: &str) -> Result<Vec<Self>, String> {
        if list.trim() == "mixed" {
            return Ok(DENSITIES.to_vec());
        }
        list.split(',')
            .map(str::trim)
            .map(|d| {
                let bad = || format!("'{d}' is not `mixed`, a frame count (1, 2, 5) or a percentage (25%, 100%)");
                match d.strip_suffix('%') {
                    Some(p) => p.parse::<f64>().ok().filter(|p| *p > 0.0 && *p <= 100.0).map(|p| Density::Share(p / 100.0)).ok_or_else(bad),
                    None => d.parse::<usize>().ok().filter(|n| *n > 0).map(Density::Frames).ok_or_else(bad),
                }
            })
            .collect()
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct Case {
    pub clip: String,
    pub caption: String,
    pub frames: usize,
    pub density: Density,
    pub joints: Vec<usize>,
    #[serde(skip)]
    pub control: ControlInput,
    /// The clip's raw features, cut to `frames`.
    #[serde(skip)]
    pub truth: Features,
}

/// Errors of one generated motion against its targets.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Errors {
    /// Mean distance (m) over the targets.
    pub mean: f64,
    /// The largest one.
    pub worst: f64,
    /// The paper's metrics at 50 cm (MaskControl's per-frame averaging).
    pub metrics_50cm: ControlErrors,
    pub foot_skating_ratio: f64,
    /// Bone lengths, floor, standing feet, jerk (ours).
    pub realism: Realism,
    /// Optimisation iterations run (per-step ones summed, then the final ones).
    pub iterations: usize,
    pub seconds: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Mean over the cases of each case's mean control error (m).
    pub control_error: f64,
    /// Share of the cases with a target missed by more than 50 cm (= Traj. Err. per entry).
    pub missed_50cm: f64,
    pub traj_err_50cm: f64,
    pub loc_err_50cm: f64,
    pub avg_err_m: f64,
    /// Mean over the cases of each case's largest error.
    pub max_err_m: f64,
    pub foot_skating_ratio: f64,
    /// The mean of each realism figure over the cases.
    pub realism: Option<Realism>,
    pub seconds_per_sample: f64,
    /// With an evaluator in the model folder.
    pub text_motion: Option<TextMotionScores>,
    /// The control errors of the cases at each density, in the order the densities first appear.
    pub per_density: Vec<DensityErrors>,
}

/// The cases of one density in a [`Summary`].
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct DensityErrors {
    /// `1`, `2`, `5`, `25%`, `100%` ([`Density::label`]).
    pub density: String,
    pub cases: usize,
    /// Mean over the cases of each case's mean control error (m).
    pub control_error: f64,
    /// The paper's Avg. Err. (per-frame averaging), as [`Summary::avg_err_m`].
    pub avg_err_m: f64,
}

/// The mean per unmasking step over the cases of each [`StepTrace`] field, for one row.
#[derive(Clone, Debug, Serialize)]
pub struct StepTraceMeans {
    pub mean_target_m: Vec<f64>,
    pub top_probability: Vec<f64>,
}

impl StepTraceMeans {
    fn of(traces: &[StepTrace]) -> Option<Self> {
        let steps = traces.first()?.mean_target_m.len();
        let n = traces.len() as f64;
        let mean =
            |f: &dyn Fn(&StepTrace) -> &Vec<f32>| (0..steps).map(|i| traces.iter().map(|t| f64::from(f(t)[i])).sum::<f64>() / n).collect();
        (steps > 0).then(|| Self { mean_target_m: mean(&|t| &t.mean_target_m), top_probability: mean(&|t| &t.top_probability) })
    }
}

/// The controlled row's target errors against the number of final-latent updates, read off
/// each motion's trace (a motion that met the tolerance keeps its values from then on): what
/// the same schedule with a smaller budget reaches.
#[derive(Clone, Debug, Serialize)]
pub struct Convergence {
    pub updates: Vec<usize>,
    /// Mean over the cases of each case's mean target distance (m).
    pub control_error: Vec<f64>,
    /// Share of the cases with a target beyond 50 cm (Traj. Err. per entry).
    pub missed_50cm: Vec<f64>,
    /// Share of the cases with every target within 1 cm.
    pub within_1cm: Vec<f64>,
}

impl Convergence {
    /// `None` without traces (no final optimisation).
    pub fn of(traces: &[ErrorTrace], budget: usize) -> Option<Self> {
        if budget == 0 || traces.iter().all(|t| t.mean_m.is_empty()) {
            return None;
        }
        let n = traces.len() as f64;
        let updates: Vec<usize> = (0..=budget).collect();
        let share = |u: usize, f: &dyn Fn(f32, f32) -> bool| {
            traces.iter().filter(|t| t.at(u).is_some_and(|(mean, worst)| f(mean, worst))).count() as f64 / n
        };
        Some(Self {
            control_error: updates
                .iter()
                .map(|u| traces.iter().filter_map(|t| t.at(*u)).map(|(m, _)| f64::from(m)).sum::<f64>() / n)
                .collect(),
            missed_50cm: updates.iter().map(|u| share(*u, &|_, worst| worst > 0.5)).collect(),
            within_1cm: updates.iter().map(|u| share(*u, &|_, worst| worst <= 0.01)).collect(),
            updates,
        })
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub protocol: Protocol,
    pub seed: u64,
    pub optimization: OptimizationConfig,
    pub cases: Vec<Case>,
    /// With the model's control: the regularizer when the folder has one, and the optimisation.
    pub controlled: Vec<Errors>,
    pub controlled_summary: Summary,
    /// The controlled row's motions as decoded, before the body stage (when it ran): the
    /// paper's method on the same generations.
    pub decoded_summary: Option<Summary>,
    /// The controlled row's errors against final-latent updates (with a final optimisation).
    pub convergence: Option<Convergence>,
    /// The base alone (no regularizer, no optimisation, the controlled row's body stage), when
    /// asked for.
    pub base: Option<Vec<Errors>>,
    pub base_summary: Option<Summary>,
    /// The base's motions as decoded, before the body stage.
    pub base_decoded_summary: Option<Summary>,
    /// With `true_base`: the clips' own base-layer codes under generated residual layers, no
    /// body stage ([`Generator::generate_on_true_base`]): the floor of any regularizer.
    pub true_base: Option<Vec<Errors>>,
    pub true_base_summary: Option<Summary>,
    /// The clips' own motions (control errors 0 up to rounding), with an evaluator.
    pub ground_truth_summary: Option<Summary>,
    /// The clips' own motions against the captions shifted by one case (a negative control:
    /// R-precision at chance).
    pub shuffled_ground_truth: Option<TextMotionScores>,
    /// Per unmasking step, with `--trace`: the controlled row's and the base's.
    pub step_trace: Option<StepTraceRows>,
}

/// [`Report::step_trace`].
#[derive(Clone, Debug, Serialize)]
pub struct StepTraceRows {
    pub controlled: StepTraceMeans,
    pub base: Option<StepTraceMeans>,
}

/// `count` clips of `split` (the mirrored copies skipped, and those shorter than generation
/// takes), in an order shuffled once and for all so that every protocol and seed sees the same
/// clips, each with its first caption, its length cut to what generation takes, and targets
/// drawn with `seed`, clip k at `densities[k % len]` (`DENSITIES`: the protocol's mix).
pub fn cases(
    dataset: &Dataset,
    split: Split,
    count: usize,
    protocol: Protocol,
    densities: &[Density],
    seed: u64,
    generator: &Generator,
) -> Result<Vec<Case>> {
    assert!(!densities.is_empty(), "at least one density");
    let lengths = generator.lengths();
    let mut ids: Vec<String> = dataset.ids(split)?.into_iter().filter(|id| !id.starts_with('M')).collect();
    ids.sort();
    rand::seq::SliceRandom::shuffle(ids.as_mut_slice(), &mut ChaCha8Rng::seed_from_u64(0x00c0_ffee));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for id in &ids {
        if out.len() == count {
            break;
        }
        let k = out.len();
        let Some(caption) = dataset.captions(id)?.into_iter().next() else { continue };
        let truth = dataset.joints(id)?;
        let features = dataset.features(id)?;
        let frames = (truth.len().min(lengths.max_frames) / lengths.multiple) * lengths.multiple;
        if frames < lengths.min_frames {
            continue;
        }
        let density = densities[k % densities.len()];
        let joints = match (protocol.fixed_joints(), protocol) {
            (Some(joints), _) => joints,
            (None, Protocol::RandomJoint) => vec![CONTROL_JOINTS[rng.random_range(0..CONTROL_JOINTS.len())]],
            (None, _) => loop {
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
        let control = ControlInput { length: Some(frames), text: Some(caption.text.clone()), targets, ..Default::default() };
        let truth = Features { frames: features.frames[..frames].to_vec() };
        out.push(Case { clip: id.clone(), caption: caption.text, frames, density, joints, control, truth });
    }
    Ok(out)
}

/// Distances between a motion and its targets, and the paper's metrics.
pub fn errors(control: &ControlInput, joints: &Joints) -> Errors {
    // Realism includes the skating ratio: computed once.
    let realism = Realism::of(joints, maskcontrol_data::humanml3d::FPS);
    let targets = joint_targets(control);
    let per_entry = control_errors(joints, &targets, 0.5, Averaging::PerEntry);
    Errors {
        mean: per_entry.avg_err_m,
        worst: per_entry.max_err_m,
        metrics_50cm: control_errors(joints, &targets, 0.5, Averaging::PerFrame),
        foot_skating_ratio: realism.foot_skating_ratio,
        realism,
        iterations: 0,
        seconds: 0.0,
    }
}

fn summary(cases: &[Case], errors: &[Errors], text_motion: Option<TextMotionScores>) -> Summary {
    let n = errors.len().max(1) as f64;
    let mean = |f: &dyn Fn(&Errors) -> f64| errors.iter().map(f).sum::<f64>() / n;
    let mut densities: Vec<Density> = Vec::new();
    for c in cases {
        if !densities.contains(&c.density) {
            densities.push(c.density);
        }
    }
    let per_density = densities
        .into_iter()
        .map(|d| {
            let of: Vec<&Errors> = cases.iter().zip(errors).filter(|(c, _)| c.density == d).map(|(_, e)| e).collect();
            let mean = |f: &dyn Fn(&Errors) -> f64| of.iter().map(|e| f(e)).sum::<f64>() / of.len() as f64;
            DensityErrors {
                density: d.label(),
                cases: of.len(),
                control_error: mean(&|e| e.mean),
                avg_err_m: mean(&|e| e.metrics_50cm.avg_err_m),
            }
        })
        .collect();
    Summary {
        per_density,
        control_error: mean(&|e| e.mean),
        missed_50cm: mean(&|e| f64::from(u8::from(e.worst > 0.5))),
        traj_err_50cm: mean(&|e| e.metrics_50cm.traj_err),
        loc_err_50cm: mean(&|e| e.metrics_50cm.loc_err),
        avg_err_m: mean(&|e| e.metrics_50cm.avg_err_m),
        max_err_m: mean(&|e| e.worst),
        foot_skating_ratio: mean(&|e| e.foot_skating_ratio),
        realism: mean_realism(&errors.iter().map(|e| e.realism).collect::<Vec<_>>()),
        seconds_per_sample: mean(&|e| e.seconds),
        text_motion,
    }
}

/// The evaluator's embeddings of the cases' ground truth and of their captions.
struct Reference<'a> {
    evaluator: &'a Evaluator,
    truth: Vec<Vec<f64>>,
    text: Vec<Vec<f64>>,
}

impl Reference<'_> {
    fn scores(&self, motions: &[Features]) -> TextMotionScores {
        scores(&self.truth, &self.text, &self.evaluator.motions(motions))
    }
}

/// Generate every case (seed `seed + k` for case k) with `optimization`, through the model's
/// regularizer when `regularize` (and it has one), and with the base alone when `with_base`.
#[allow(clippy::too_many_arguments)]
pub fn run(
    generator: &Generator,
    protocol: Protocol,
    cases: Vec<Case>,
    seed: u64,
    config: &GenerationConfig,
    optimization: &OptimizationConfig,
    regularize: bool,
    with_base: bool,
    true_base: bool,
    evaluator: Option<&Evaluator>,
    progress: maskcontrol_control::Progress<'_>,
) -> Result<Report> {
    let requests: Vec<Request> =
        cases.iter().enumerate().map(|(k, c)| Request { text: c.caption.clone(), frames: c.frames, seed: seed + k as u64 }).collect();
    let controls: Vec<ControlInput> = cases.iter().map(|c| c.control.clone()).collect();
    let reference = match evaluator {
        Some(evaluator) => {
            let captions: Vec<&str> = cases.iter().map(|c| c.caption.as_str()).collect();
            let truth: Vec<Features> = cases.iter().map(|c| c.truth.clone()).collect();
            Some(Reference { evaluator, truth: evaluator.motions(&truth), text: evaluator.texts(generator.embed(&captions)?) })
        }
        None => None,
    };
    type Measured = (Summary, Vec<Errors>, Vec<ErrorTrace>, Option<StepTraceMeans>, Option<Summary>);
    let mut measure = |regularize: bool, optimization: &OptimizationConfig| -> Result<Measured> {
        let motions = generator.generate_controlled(&requests, &controls, config, regularize, optimization, &mut *progress)?;
        // The same motions as decoded, before the body stage (when it ran).
        let decoded: Option<Vec<(&(Features, Joints), f64)>> =
            motions.iter().map(|m| m.decoded.as_ref().map(|d| (d, m.report.seconds.total - m.report.seconds.body))).collect();
        let decoded_summary = decoded.map(|d| {
            let per_case: Vec<Errors> = d
                .iter()
                .zip(&motions)
                .zip(&controls)
                .map(|(((d, seconds), m), c)| Errors { iterations: m.report.iterations.total, seconds: *seconds, ..errors(c, &d.1) })
                .collect();
            let features: Vec<Features> = d.iter().map(|(d, _)| d.0.clone()).collect();
            summary(&cases, &per_case, reference.as_ref().map(|r| r.scores(&features)))
        });
        let traces = motions.iter().map(|m| m.final_trace.clone()).collect();
        let steps: Vec<StepTrace> = motions.iter().map(|m| m.step_trace.clone()).collect();
        let features: Vec<Features> = motions.iter().map(|m| m.features.clone()).collect();
        let per_case: Vec<Errors> = motions
            .iter()
            .zip(&controls)
            .map(|(m, c)| Errors { iterations: m.report.iterations.total, seconds: m.report.seconds.total, ..errors(c, &m.joints) })
            .collect();
        let scores = reference.as_ref().map(|r| r.scores(&features));
        Ok((summary(&cases, &per_case, scores), per_case, traces, StepTraceMeans::of(&steps), decoded_summary))
    };
    let (controlled_summary, controlled, traces, controlled_steps, decoded_summary) = measure(regularize, optimization)?;
    let convergence = Convergence::of(&traces, optimization.final_iters);
    let (base_summary, base, base_steps, base_decoded_summary) = match with_base {
        // No control, but the same body stage as the controlled row.
        true => measure(false, &OptimizationConfig { body: optimization.body, ..OptimizationConfig::off() })
            .map(|(s, e, _, t, d)| (Some(s), Some(e), t, d))?,
        false => (None, None, None, None),
    };
    let (true_base_summary, true_base) = match true_base {
        true => {
            let truth: Vec<Features> = cases.iter().map(|c| c.truth.clone()).collect();
            let motions = generator.generate_on_true_base(&requests, &truth, config)?;
            let per_case: Vec<Errors> = motions.iter().zip(&controls).map(|(m, c)| errors(c, &recover_from_ric(m))).collect();
            (Some(summary(&cases, &per_case, reference.as_ref().map(|r| r.scores(&motions)))), Some(per_case))
        }
        false => (None, None),
    };
    let step_trace = controlled_steps.map(|controlled| StepTraceRows { controlled, base: base_steps });
    let (ground_truth_summary, shuffled_ground_truth) = match &reference {
        Some(r) => {
            // The ground truth's embeddings are the reference's own: no second evaluator pass.
            let per_case: Vec<Errors> = cases.iter().map(|c| errors(&c.control, &recover_from_ric(&c.truth))).collect();
            (Some(summary(&cases, &per_case, Some(scores(&r.truth, &r.text, &r.truth)))), Some(shuffled_captions(&r.truth, &r.text)))
        }
        None => (None, None),
    };
    Ok(Report {
        protocol,
        seed,
        optimization: *optimization,
        controlled_summary,
        decoded_summary,
        convergence,
        base_summary,
        base_decoded_summary,
        true_base,
        true_base_summary,
        ground_truth_summary,
        shuffled_ground_truth,
        step_trace,
        cases,
        controlled,
        base,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use maskcontrol_metrics::control::ControlErrors;

    fn case(density: Density) -> Case {
        Case {
            clip: String::new(),
            caption: String::new(),
            frames: 40,
            density,
            joints: vec![0],
            control: ControlInput::default(),
            truth: Features { frames: vec![] },
        }
    }

    fn errors(mean: f64) -> Errors {
        let metrics_50cm = ControlErrors { traj_err: 0.0, loc_err: 0.0, avg_err_m: mean, max_err_m: mean };
        let realism = Realism::of(&maskcontrol_motion::Joints { frames: vec![] }, 20.0);
        Errors { mean, worst: mean, metrics_50cm, foot_skating_ratio: 0.0, realism, iterations: 0, seconds: 0.0 }
    }

    #[test]
    fn a_summary_breaks_the_errors_down_by_density() {
        let cases: Vec<Case> = [Density::Frames(1), Density::Share(0.25), Density::Frames(1)].into_iter().map(case).collect();
        let s = summary(&cases, &[errors(0.1), errors(0.4), errors(0.3)], None);
        assert!((s.avg_err_m - 0.8 / 3.0).abs() < 1e-12);
        let rows: Vec<(&str, usize, f64)> = s.per_density.iter().map(|d| (d.density.as_str(), d.cases, d.avg_err_m)).collect();
        assert_eq!(rows.len(), 2);
        assert_eq!((rows[0].0, rows[0].1), ("1", 2));
        assert!((rows[0].2 - 0.2).abs() < 1e-12);
        assert_eq!((rows[1].0, rows[1].1, rows[1].2), ("25%", 1, 0.4));
    }

    #[test]
    fn step_trace_means_average_the_cases_at_each_step() {
        let t = |e: [f32; 2], p: [f32; 2]| StepTrace { mean_target_m: e.to_vec(), top_probability: p.to_vec() };
        let m = StepTraceMeans::of(&[t([1.0, 0.5], [0.2, 0.4]), t([3.0, 0.5], [0.4, 0.8])]).unwrap();
        assert_eq!(m.mean_target_m, vec![2.0, 0.5]);
        assert!((m.top_probability[0] - 0.3).abs() < 1e-6 && (m.top_probability[1] - 0.6).abs() < 1e-6);
        assert!(StepTraceMeans::of(&[StepTrace::default()]).is_none(), "no steps traced: no means");
    }
}
