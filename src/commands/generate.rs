use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use maskcontrol_control::OptimizationConfig;
use maskcontrol_data::fsutil::write_text_atomic;
use maskcontrol_data::humanml3d::{write_features, write_joints, FPS};
use maskcontrol_data::viewer;
use maskcontrol_metrics::realism::Realism;
use maskcontrol_motion::{recover_from_ric, Features, Joints, JOINT_NAMES};
use maskcontrol_pipeline::control_file::ControlInput;
use maskcontrol_pipeline::report::markers;
use maskcontrol_pipeline::{ControlReport, Generator, Request};

use crate::backend::{self, Backend};
use crate::commands::sampling::{OptimizationArgs, SamplerArgs};

#[derive(Args)]
pub struct GenerateArgs {
    // Read by `long` (timelines and motions beyond a canvas) as well.
    /// Model folder (tokenizer, masked and residual transformers) [default:
    /// $MASKCONTROL_HOME/models/cpu, MASKCONTROL_HOME defaulting to the repository this was built from].
    #[arg(long)]
    pub(crate) model: Option<PathBuf>,
    /// What the person does [default: the control file's text]. Repeat it for a sequence of
    /// prompts over equal spans of --length ("walks forward", then "sits down", then "waves").
    #[arg(long, conflicts_with = "prompts", required_unless_present_any = ["prompts", "control", "timeline"])]
    pub(crate) text: Vec<String>,
    /// Length in frames at 20 fps (at least 40). Up to 196 frames is one canvas (a multiple of
    /// 4; others are rounded); longer motions are generated in overlapping windows, each pinned
    /// to the one before (Logits Optimization holds the pins, so not with --preset off)
    /// [default: the control file's length, else 120].
    #[arg(long)]
    pub(crate) length: Option<usize>,
    /// A body-part timeline (.json, see the README's "Timelines"): prompts on body parts over
    /// spans of frames, generated as MaskControl's appendix A.2 does (each prompt alone, the
    /// SINC heuristic, the stitched motion's joints as the final pass's targets). A --control
    /// file adds its targets on top (a pelvis path, a hand at a point).
    #[arg(long, conflicts_with_all = ["prompts", "text"])]
    pub(crate) timeline: Option<PathBuf>,
    /// With --timeline: the frames around a change of prompt on a body part are left
    /// uncontrolled (none, the paper's "No Control Pad") or keep targets on a cross-fade of the
    /// two neighbouring prompts' motions (merge, "Merge Control Pad"; the default, ahead on
    /// the val and test timelines: smoother changes of prompt, the same or better R@3).
    #[arg(long, value_enum, default_value_t = PadArg::Merge, requires = "timeline")]
    pub(crate) pad: PadArg,
    /// With --timeline: pad frames on either side of a change of prompt.
    #[arg(long, default_value_t = maskcontrol_pipeline::timeline::PAD_FRAMES, requires = "timeline")]
    pub(crate) pad_frames: usize,
    /// With --timeline: the joints whose targets carry each body part in the final pass: all
    /// of the part's joints (chosen on the val timelines), or key (MaskControl's: elbows and
    /// wrists, pelvis, knees and feet, head, upper spine; the others follow).
    #[arg(long, value_enum, default_value_t = PinsArg::All, requires = "timeline")]
    pub(crate) pins: PinsArg,
    /// With --timeline: the final pass's text: joined (every prompt, in the order they start,
    /// joined with "and"; chosen on the val timelines) or blank (the paper's: the targets alone
    /// steer).
    #[arg(long, value_enum, default_value_t = FinalTextArg::Joined, requires = "timeline")]
    pub(crate) final_text: FinalTextArg,
    /// With --timeline: shift each prompt's motion by up to the pad to line it up with its
    /// neighbours before stitching (true), or stitch them as generated (false).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set, requires = "timeline")]
    pub(crate) align: bool,
    /// A file of `caption#length` lines (a batch of prompts).
    #[arg(long, conflicts_with = "control")]
    pub(crate) prompts: Option<PathBuf>,
    /// Joint targets: a control file (.json, see the README's "Control") or a dense
    /// `[frames, 22, 3]` .npy with NaN for "not controlled". The model folder's Logits
    /// Regularizer steers the motion towards them and Logits Optimization (--preset) makes it
    /// hit them; report.json says how close each target came.
    #[arg(long)]
    pub(crate) control: Option<PathBuf>,
    /// With --control: generate without the Logits Regularizer, for comparison (Logits
    /// Optimization still runs unless --preset off).
    #[arg(long, requires = "control")]
    pub(crate) no_regularizer: bool,
    /// Motions per prompt.
    #[arg(long, default_value_t = 1)]
    pub(crate) repeats: usize,
    /// Seed of each prompt's first motion; repeat r uses seed + r. A motion depends only on its
    /// text, length and seed, not on the other prompts of the run.
    #[arg(long, default_value_t = 10107)]
    pub(crate) seed: u64,
    #[command(flatten)]
    pub(crate) sampler: SamplerArgs,
    /// With --control: Logits Optimization (the regularizer alone with --preset off).
    #[command(flatten)]
    pub(crate) optimization: OptimizationArgs,
    /// Sentence encoder folder [default: $MASKCONTROL_HOME/data/text-encoder/all-MiniLM-L6-v2].
    #[arg(long)]
    pub(crate) text_encoder: Option<PathBuf>,
    /// Also write motion.png: a still picture of the motion at six moments with its targets
    /// (coloured by their error) and obstacles.
    #[arg(long)]
    pub(crate) png: bool,
    /// Also write motion.bvh (the 22-joint SMPL-named skeleton, rotations solved from the
    /// joints; see `export bvh`).
    #[arg(long)]
    pub(crate) bvh: bool,
    /// Output folder: joints.npy, features.npy and motion.html per motion (and report.json and
    /// control.json with --control).
    #[arg(long)]
    pub(crate) out: PathBuf,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum PadArg {
    None,
    Merge,
}

impl From<PadArg> for maskcontrol_pipeline::timeline::Pad {
    fn from(p: PadArg) -> Self {
        match p {
            PadArg::None => Self::None,
            PadArg::Merge => Self::Merge,
        }
    }
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum PinsArg {
    Key,
    All,
}

impl From<PinsArg> for maskcontrol_pipeline::timeline::Pins {
    fn from(p: PinsArg) -> Self {
        match p {
            PinsArg::Key => Self::Key,
            PinsArg::All => Self::All,
        }
    }
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum FinalTextArg {
    Blank,
    Joined,
}

impl From<FinalTextArg> for maskcontrol_pipeline::timeline::FinalText {
    fn from(t: FinalTextArg) -> Self {
        match t {
            FinalTextArg::Blank => Self::Blank,
            FinalTextArg::Joined => Self::Joined,
        }
    }
}

fn read_prompts(path: &Path) -> Result<Vec<(String, usize)>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let mut prompts = Vec::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let (caption, length) =
            line.rsplit_once('#').with_context(|| format!("{} line {}: expected 'caption#length'", path.display(), i + 1))?;
        let length: usize = length
            .trim()
            .parse()
            .with_context(|| format!("{} line {}: '{}' is not a length in frames", path.display(), i + 1, length.trim()))?;
        if caption.trim().is_empty() {
            bail!("{} line {}: empty caption", path.display(), i + 1);
        }
        prompts.push((caption.trim().to_string(), length));
    }
    if prompts.is_empty() {
        bail!("{}: no prompts", path.display());
    }
    Ok(prompts)
}

pub fn run(a: GenerateArgs, backend: Option<Backend>) -> Result<()> {
    let model = super::model_dir(a.model.clone())?;
    let control = a.control.as_deref().map(ControlInput::read).transpose()?;
    let control_text = control.as_ref().and_then(|c| c.text.clone());
    let length = a.length.or(control.as_ref().and_then(|c| c.length)).unwrap_or(120);
    // A prompts file's lines carry their own lengths, each within a canvas.
    if a.timeline.is_some() || a.text.len() > 1 || (length > 196 && a.prompts.is_none()) {
        return super::long::run(&a, control, length, backend);
    }
    let prompts = match (a.text.first().cloned().or(control_text), &a.prompts) {
        (Some(t), _) if !t.trim().is_empty() => vec![(t.trim().to_string(), length)],
        (Some(_), _) => bail!("--text must not be empty"),
        (None, Some(p)) => read_prompts(p)?,
        (None, None) => bail!("give --text or --prompts (or a control file with a \"text\")"),
    };
    if a.repeats == 0 {
        bail!("--repeats must be at least 1");
    }
    let config = a.sampler.config()?;
    let optimization = a.optimization.config()?;
    let device = backend::device(backend.unwrap_or(Backend::Cpu))?;
    let encoder = super::text_encoder_dir(a.text_encoder.clone())?;
    let start = std::time::Instant::now();
    let generator = Generator::load(&model, &encoder, &device)?;
    let lengths = generator.lengths();
    let mut requests = Vec::with_capacity(prompts.len() * a.repeats);
    for (caption, frames) in &prompts {
        let legal = lengths.nearest(*frames);
        if legal != *frames {
            eprintln!(
                "warning: length {frames} for \"{caption}\" rounded to {legal} frames ({}..{}, a multiple of {})",
                lengths.min_frames, lengths.max_frames, lengths.multiple
            );
        }
        requests.extend((0..a.repeats as u64).map(|r| Request { text: caption.clone(), frames: legal, seed: a.seed + r }));
    }
    let motions: Vec<(Joints, Features, Option<ControlReport>)> = match &control {
        None => {
            let decoded = generator.generate(&requests, &config)?;
            match optimization.body.is_on() {
                true => {
                    let bar = super::progress_bar(requests.len().div_ceil(32) as u64 * optimization.body.iters as u64, "body passes");
                    let settled = generator.settle(&decoded, &optimization.body, &mut |t| bar.inc(t.iterations))?;
                    bar.finish_and_clear();
                    settled.into_iter().map(|(f, j)| (j, f, None)).collect()
                }
                false => decoded.into_iter().map(|f| (recover_from_ric(&f), f, None)).collect(),
            }
        }
        Some(c) => {
            let origin = a.control.as_ref().map(|p| p.display().to_string()).unwrap_or_default();
            c.check_length(requests[0].frames, &origin)?;
            warn_about_control(&generator, c, a.no_regularizer, &optimization);
            let chunks = requests.len().div_ceil(32) as u64;
            let bar = super::progress_bar(chunks * optimization.planned_iterations(config.steps), "optimisation iterations");
            let controls = vec![c.clone(); requests.len()];
            let out = generator
                .generate_controlled(&requests, &controls, &config, !a.no_regularizer, &optimization, &mut |t| bar.inc(t.iterations))?;
            bar.finish_and_clear();
            out.into_iter().map(|m| (m.joints, m.features, Some(m.report))).collect()
        }
    };
    let single = motions.len() == 1;
    for (i, ((joints, features, report), request)) in motions.iter().zip(&requests).enumerate() {
        let dir = if single { a.out.clone() } else { a.out.join(format!("{:03}-{}", i / a.repeats, i % a.repeats)) };
        write_features(&dir.join("features.npy"), features)?;
        write_joints(&dir.join("joints.npy"), joints)?;
        if a.bvh {
            let error = super::export::write_bvh_file(joints, &dir.join("motion.bvh"))?;
            if error > 0.01 {
                eprintln!("warning: {}: the BVH puts a joint {:.1} cm from the motion's", dir.join("motion.bvh").display(), error * 100.0);
            }
        }
        let markers = markers(control.as_ref(), report.as_ref());
        viewer::write(&dir.join("motion.html"), joints, &request.text, FPS, &markers)?;
        if a.png {
            maskcontrol_data::picture::write_png(&dir.join("motion.png"), joints, &markers)?;
        }
        write_text_atomic(&dir.join("prompt.txt"), &format!("{}#{}\n", request.text, features.len()))?;
        if let (Some(c), Some(report)) = (&control, report) {
            write_text_atomic(&dir.join("control.json"), &c.to_json())?;
            write_text_atomic(&dir.join("report.json"), &report.to_json())?;
            let m = &report.metrics;
            eprintln!(
                "{}: {} targets: mean error {:.2} cm, worst {:.2} cm; Traj. Err. {} Loc. Err. {:.3} (50 cm); {} optimisation iterations{}",
                dir.display(),
                c.targets.len(),
                m.avg_err_m * 100.0,
                m.max_err_m * 100.0,
                m.traj_err_50cm,
                m.loc_err_50cm,
                report.iterations.total,
                match report.iterations.polish {
                    0 => String::new(),
                    n => format!(" + {n} polish"),
                }
            );
            hint_more_passes(c, report, &optimization);
            if optimization.body.is_on() && !report.given_up.is_empty() && i == 0 {
                eprintln!(
                    "note: kept the body whole (rigid bones, feet above the floor) and came as close as it allows to {} target(s): {}",
                    report.given_up.len(),
                    report.given_up.join(", ")
                );
            }
        }
        print_realism(&dir, joints);
    }
    println!(
        "{} motion(s) in {:.1} s -> {} (open {} in a browser)",
        motions.len(),
        start.elapsed().as_secs_f64(),
        a.out.display(),
        if single { a.out.join("motion.html").display().to_string() } else { a.out.join("000-0/motion.html").display().to_string() }
    );
    Ok(())
}

/// Say what the regularizer and the optimisation will not do for this control input.
/// The realism figures beside the target errors (the data's for scale: docs/results/realism.md).
pub(crate) fn print_realism(dir: &Path, joints: &Joints) {
    let r = Realism::of(joints, FPS);
    eprintln!(
        "{}: foot skating {:.2}, bone-length range {:.1} cm mean / {:.1} cm worst ({}), {:.1} cm below the floor at worst, standing toes {:.1} cm up, jerk {:.0} m/s³",
        dir.display(),
        r.foot_skating_ratio,
        r.bone_range_mean_m * 100.0,
        r.bone_range_worst_m * 100.0,
        r.bone_range_worst,
        r.penetration_worst_m * 100.0,
        r.float_m * 100.0,
        r.jerk
    );
}

pub(crate) fn warn_about_control(generator: &Generator, control: &ControlInput, off: bool, optimization: &OptimizationConfig) {
    for problem in maskcontrol_pipeline::feasibility::beyond_a_body(control, FPS) {
        eprintln!("warning: beyond a body: {problem}");
    }
    let optimised = !optimization.is_off();
    if !optimised && (!control.obstacles.is_empty() || control.floor) {
        eprintln!("warning: --preset off: obstacles and the floor are only honoured by Logits Optimization");
    }
    match generator.regularizer_joints() {
        _ if off && !optimised => eprintln!("note: --no-regularizer and --preset off: the targets are drawn but not followed"),
        _ if off => {}
        None if !optimised => {
            eprintln!("warning: the model folder has no Logits Regularizer and --preset is off: the targets are drawn but not followed")
        }
        None => eprintln!("note: the model folder has no Logits Regularizer: Logits Optimization alone steers the motion"),
        Some(joints) => {
            let others: std::collections::BTreeSet<&str> =
                control.targets.iter().filter(|t| !joints.contains(&t.joint)).map(|t| JOINT_NAMES[t.joint]).collect();
            if !others.is_empty() {
                let how =
                    if optimised { "reach them through Logits Optimization only" } else { "are drawn but not steered (--preset off)" };
                eprintln!(
                    "note: the regularizer knows {} only; the targets on {} {how}",
                    joints.iter().map(|j| JOINT_NAMES[*j]).collect::<Vec<_>>().join(", "),
                    others.into_iter().collect::<Vec<_>>().join(", ")
                );
            }
        }
    }
}

/// Targets beyond 1 cm after the whole final budget: a request far from the text (a sharp turn,
/// a zigzag) can need more passes than the preset gives (docs/results/control.md, "L-BFGS on the final
/// latent"), so say how to give it more rather than leave the user guessing.
fn hint_more_passes(control: &ControlInput, report: &ControlReport, optimization: &OptimizationConfig) {
    const LOOSE_M: f64 = 0.01;
    let budget = optimization.final_iters;
    let loose = report.targets.iter().filter(|t| t.error_m > LOOSE_M).count();
    let (final_latent, polished) = (report.iterations.final_latent, report.iterations.polish);
    let latent_ran_out = budget > 0 && final_latent >= budget;
    let polish_ran_out = optimization.polish_iters > 0 && polished >= optimization.polish_iters;
    if loose > 0 && (latent_ran_out || polish_ran_out) {
        let polish = match optimization.polish_iters {
            0 => " and `--polish-iters 200` a decoder-free last touch".to_string(),
            n => format!(" (and `--polish-iters {}` the polish)", 2 * n),
        };
        eprintln!(
            "note: {loose} target(s) beyond 1 cm after {} final passes and {} polish iterations; `--final-iters {}` gives the optimisation more room{polish}{}",
            final_latent,
            polished,
            2 * budget,
            if control.weights.bones > 0.0 {
                ", and `\"weights\": {\"bones\": 0}` in the control file lets the bones stretch towards the targets"
            } else {
                ""
            }
        );
    }
}
