use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use maskcontrol_control::OptimizationConfig;
use maskcontrol_data::humanml3d::{Dataset, Split};
use maskcontrol_harness::control::{Density, Protocol, Summary};
use maskcontrol_harness::table::{Event, Settings};
use maskcontrol_harness::text_motion::{self, Evaluator, TextMotionScores};
use maskcontrol_harness::{figures, table, text_checks};
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_pipeline::Generator;
use maskcontrol_regularizer::{ControlGuidance, RegularizerSettings};

use crate::backend::{self, Backend};
use crate::commands::sampling::{OptimizationArgs, SamplerArgs};

/// The settings of `eval control`.
#[derive(Args)]
pub struct ControlArgs {
    #[command(flatten)]
    optimization: OptimizationArgs,
    /// The sampler (`--steps 1..10` is the paper's Table 11 and, in the base row, Table 12).
    #[command(flatten)]
    sampler: SamplerArgs,
    /// Skip the base-alone reference row.
    #[arg(long)]
    no_base: bool,
    /// Leave the model folder's Logits Regularizer out of the controlled row (the ablation
    /// "regularizer off"; the base row never has it).
    #[arg(long)]
    no_regularizer: bool,
    #[arg(long, value_enum, default_value_t = Split::Test)]
    split: Split,
    /// Clips per protocol: the first N usable clips of a fixed shuffle of the split.
    #[arg(long, default_value_t = 200)]
    clips: usize,
    /// Comma-separated: pelvis, left-foot, right-foot, head, left-wrist, right-wrist, lower
    /// (pelvis and feet), all (the six control joints), random (one of the six per clip),
    /// cross (a random subset per clip); `joints` = the six single-joint protocols, `paper` =
    /// pelvis,random,cross.
    #[arg(long, default_value = "paper")]
    protocol: String,
    /// Controlled frames per clip: `mixed` (1, 2, 5 frames, 25 %, 100 % in turn, the paper's
    /// default), or a comma-separated list of frame counts and percentages (e.g. `1`, `25%`).
    #[arg(long, default_value = "mixed")]
    density: String,
    /// Seed of the target draws; clip k is generated with seed + k (repeat r adds 1000 r).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Repeats with other targets and seeds; the rows report the mean and the 95 % interval.
    #[arg(long, default_value_t = 1)]
    repeats: u64,
    /// Also write the rows as a Markdown table (the layout of the paper's appendix tables).
    #[arg(long)]
    markdown: Option<PathBuf>,
    /// Also draw the final-stage convergence curves as PNG (control error and share within 1 cm
    /// against updates, a panel per protocol; `plot convergence` draws several runs together).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Also write, per unmasking step, the mean target error of the joints decoded from that
    /// step's logits and their mean top probability, for the controlled row and the base (JSON;
    /// a decoder pass per step).
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Where classifier-free guidance puts the Logits Regularizer: in both passes (the
    /// reference's), in the conditional one only, or its conditional change added once
    /// [default: the model folder's (its `regularizer.json`), `both` if it names none].
    #[arg(long, value_enum)]
    control_guidance: Option<ControlGuidance>,
    /// Also a row with each clip's own base-layer codes under generated residual layers (no
    /// body stage): the closest any Logits Regularizer, which steers the base layer, can get.
    #[arg(long)]
    true_base: bool,
}

/// What every evaluation reads and writes.
#[derive(Args)]
pub struct EvalIo {
    /// Model folder [default: $MASKCONTROL_HOME/models/cpu].
    #[arg(long)]
    model: Option<PathBuf>,
    /// HumanML3D-layout dataset (Bandai-Namco clip names for text-checks and walk-speed).
    #[arg(long)]
    data: PathBuf,
    /// Sentence encoder folder [default: $MASKCONTROL_HOME/data/text-encoder/all-MiniLM-L6-v2].
    #[arg(long)]
    text_encoder: Option<PathBuf>,
    /// Write the full report as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Subcommand)]
pub enum Eval {
    /// Physical checks of text-following on prompts no training caption contains (walk, wave
    /// and raise a hand, each side), with pass marks from the train split's real clips of each
    /// label; beside them the same checks on the split's real clips, and two negative controls
    /// that must score lower: prompts shuffled across kinds, and generation without the text.
    TextChecks {
        #[command(flatten)]
        io: EvalIo,
        /// The split whose real clips are checked beside the prompts.
        #[arg(long, value_enum, default_value_t = Split::Test)]
        split: Split,
        /// Seeds per prompt.
        #[arg(long, default_value_t = 3)]
        seeds: u64,
        #[command(flatten)]
        sampler: SamplerArgs,
    },
    /// Body-part timelines, STMC's setting (MaskControl appendix A.2, Table 6): per-crop R@1 /
    /// R@3, FID of the crops and transition distance of ours (no and merge control pads) beside
    /// the ground-truth crops, one text joining the prompts and the naive stitching of the
    /// per-prompt motions. --write-benchmark draws the timelines from the split's clips first.
    Timeline {
        #[command(flatten)]
        io: EvalIo,
        /// The benchmark's timelines (JSON, written once by --write-benchmark).
        #[arg(long, default_value = "eval/harness/benchmarks/timelines-bandai-namco-test.json")]
        benchmark: PathBuf,
        /// Draw the benchmark from --data's split into --benchmark (refused if it exists) and stop.
        #[arg(long)]
        write_benchmark: bool,
        /// Timelines to draw with --write-benchmark.
        #[arg(long, default_value_t = 100)]
        timelines: usize,
        /// The split the benchmark's clips and captions come from.
        #[arg(long, value_enum, default_value_t = Split::Test)]
        split: Split,
        /// Only the first N timelines of the benchmark (a quick look; the table uses all).
        #[arg(long)]
        limit: Option<usize>,
        /// Pad frames on either side of a change of prompt.
        #[arg(long, default_value_t = maskcontrol_pipeline::timeline::PAD_FRAMES)]
        pad_frames: usize,
        /// The joints that carry each body part (as `generate --pins`).
        #[arg(long, value_enum, default_value_t = crate::commands::generate::PinsArg::All)]
        pins: crate::commands::generate::PinsArg,
        /// The final pass's text (as `generate --final-text`).
        #[arg(long, value_enum, default_value_t = crate::commands::generate::FinalTextArg::Joined)]
        final_text: crate::commands::generate::FinalTextArg,
        /// Align each prompt's clock to its neighbours' before stitching (as `generate --align`).
        #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
        align: bool,
        /// Seed of the first timeline's motions.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Also write the table as Markdown.
        #[arg(long)]
        markdown: Option<PathBuf>,
        #[command(flatten)]
        sampler: SamplerArgs,
        #[command(flatten)]
        optimization: OptimizationArgs,
    },
    /// A generated timeline (`generate --timeline`'s output folder) checked track by track:
    /// each track's crop by the physical text checks of its words (pass marks from --data's
    /// train split), every frame step's fastest joint against the train clips' 99.9th
    /// percentile, and the realism figures.
    TimelineCheck {
        /// The output folder (joints.npy, timeline.json).
        #[arg(long)]
        motion: PathBuf,
        /// HumanML3D-layout dataset with Bandai-Namco clip names (the pass marks).
        #[arg(long)]
        data: PathBuf,
        /// The pad frames the motion was generated with (where its prompts' own motions start).
        #[arg(long, default_value_t = maskcontrol_pipeline::timeline::PAD_FRAMES)]
        pad_frames: usize,
        /// Write the check as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// `edit` on a split's real clips, each under another clip's caption: the middle third
    /// regenerated, and the arms regenerated over kept legs, spine and head; how far the kept
    /// joints were before they were put back, the seams' speed against the train clips' 99.9th
    /// percentile, foot skating and bones.
    EditCheck {
        #[command(flatten)]
        io: EvalIo,
        #[arg(long, value_enum, default_value_t = Split::Test)]
        split: Split,
        #[arg(long, default_value_t = 50)]
        clips: usize,
        #[command(flatten)]
        sampler: SamplerArgs,
        #[command(flatten)]
        optimization: OptimizationArgs,
    },
    /// Control error against real motions' joints (the clips' own ground truth as targets): the
    /// model's control (its Logits Regularizer and Logits Optimization as --preset says) and the
    /// base alone, on the same clips and seeds.
    Control {
        #[command(flatten)]
        io: EvalIo,
        #[command(flatten)]
        args: Box<ControlArgs>,
    },
    /// The evaluator network on a split's ground truth: R-precision, matching score, diversity
    /// and FID of the clips against their own captions, beside two negative controls that must
    /// score lower (shuffled captions; the mean pose for every clip).
    TextMotion {
        #[command(flatten)]
        io: EvalIo,
        #[arg(long, value_enum, default_value_t = Split::Test)]
        split: Split,
    },
    /// Median pelvis speed of generated walks against the ground-truth walks of the same
    /// captions (every straight-walk clip of the split, its first caption, its length).
    WalkSpeed {
        #[command(flatten)]
        io: EvalIo,
        #[arg(long, value_enum, default_value_t = Split::Val)]
        split: Split,
        /// Seeds per caption (100, 101, ...).
        #[arg(long, default_value_t = 3)]
        seeds: u64,
        #[command(flatten)]
        sampler: SamplerArgs,
    },
    /// One Markdown table from several `eval control --json` reports: their rows grouped by
    /// protocol (in the order the protocols first appear), a row that several reports share
    /// (the ground truth) once.
    Table {
        /// `eval control --json` reports.
        #[arg(required = true)]
        reports: Vec<PathBuf>,
        /// The Markdown file to write.
        #[arg(long)]
        out: PathBuf,
    },
}

pub fn run(cmd: Eval, backend: Option<Backend>) -> Result<()> {
    match cmd {
        Eval::TextChecks { io, split, seeds, sampler } => text_checks(io, split, seeds, sampler.config()?, backend),
        Eval::Control { io, args } => control(io, &args, backend),
        Eval::EditCheck { io, split, clips, sampler, optimization } => {
            edit_check(io, split, clips, sampler.config()?, optimization.config()?, backend)
        }
        Eval::TimelineCheck { motion, data, pad_frames, json } => timeline_check(&motion, &data, pad_frames, json.as_deref()),
        Eval::Timeline {
            io,
            benchmark,
            write_benchmark,
            timelines,
            split,
            limit,
            pad_frames,
            pins,
            final_text,
            align,
            seed,
            markdown,
            sampler,
            optimization,
        } => {
            let settings =
                maskcontrol_harness::timeline::Settings { pad_frames, pins: pins.into(), final_text: final_text.into(), align, seed };
            let t = TimelineEval { benchmark, write_benchmark, timelines, split, limit, settings, markdown };
            timeline(io, t, sampler.config()?, optimization.config()?, backend)
        }
        Eval::TextMotion { io, split } => text_motion(io, split, backend),
        Eval::WalkSpeed { io, split, seeds, sampler } => walk_speed(io, split, seeds, sampler.config()?, backend),
        Eval::Table { reports, out } => table(&reports, &out),
    }
}

fn table(reports: &[PathBuf], out: &std::path::Path) -> Result<()> {
    let texts =
        reports.iter().map(|p| Ok((p.display().to_string(), maskcontrol_data::fsutil::read_text(p)?))).collect::<Result<Vec<_>>>()?;
    let rows = table::merge_reports(&texts)?;
    maskcontrol_data::fsutil::write_text_atomic(out, &table::markdown_table(&rows))?;
    println!("{} rows from {} reports into {}", rows.len(), reports.len(), out.display());
    Ok(())
}

/// The model folder, the dataset and a generator on the chosen backend.
fn load(io: &EvalIo, backend: Option<Backend>) -> Result<(PathBuf, Dataset, Generator)> {
    let device = backend::device(backend.unwrap_or(Backend::Cpu))?;
    let model = super::model_dir(io.model.clone())?;
    let dataset = Dataset::open(&io.data)?;
    let generator = Generator::load(&model, &super::text_encoder_dir(io.text_encoder.clone())?, &device)?;
    Ok((model, dataset, generator))
}

/// The full report as JSON, when asked for.
fn write_json<T: serde::Serialize>(io: &EvalIo, report: &T) -> Result<()> {
    if let Some(path) = &io.json {
        maskcontrol_data::fsutil::write_text_atomic(path, &serde_json::to_string_pretty(report)?)?;
    }
    Ok(())
}

fn control(io: EvalIo, a: &ControlArgs, backend: Option<Backend>) -> Result<()> {
    let protocols = Protocol::parse_list(&a.protocol).map_err(|e| anyhow::anyhow!("--protocol: {e}"))?;
    let densities = Density::parse_list(&a.density).map_err(|e| anyhow::anyhow!("--density: {e}"))?;
    anyhow::ensure!(a.repeats >= 1 && a.clips >= 1, "--repeats and --clips must be at least 1");
    let optimization = a.optimization.config()?;
    let generation = a.sampler.config()?;
    anyhow::ensure!(
        a.plot.is_none() || optimization.final_iters > 0,
        "--plot draws the final-latent convergence curves, and this schedule has no final-latent iterations"
    );
    let (model, dataset, generator) = load(&io, backend)?;
    let folder = generator.regularizer_settings();
    let settings = RegularizerSettings { guidance: a.control_guidance.unwrap_or(folder.guidance) };
    let generator = generator.with_step_trace(a.trace.is_some()).with_regularizer_settings(settings);
    let regularize = generator.regularizer_joints().is_some() && !a.no_regularizer;
    if !regularize && optimization.is_off() {
        anyhow::bail!(
            "{}: no Logits Regularizer (the folder has none, or --no-regularizer) and --preset is off: nothing to evaluate",
            model.display()
        );
    }
    let evaluator = Evaluator::load(&model, generator.device())?;
    if evaluator.is_none() {
        eprintln!("note: {} has no evaluator: the text-motion columns stay empty (train one: train evaluator)", model.display());
    }
    let settings = Settings {
        protocols,
        densities,
        split: a.split,
        clips: a.clips,
        seed: a.seed,
        repeats: a.repeats,
        generation,
        optimization,
        regularize,
        with_base: !a.no_base,
        true_base: a.true_base,
    };
    println!(
        "{:<12} {:>5}  {:<22} {:>8} {:>7} {:>7} {:>8} {:>8} {:>7} {:>7} {:>7} {:>7} {:>8} {:>8} {:>8} {:>8} {:>6}",
        "protocol",
        "clips",
        "row",
        "avg err",
        "traj50",
        "loc50",
        "max err",
        "skating",
        "FID",
        "R@1",
        "R@3",
        "MM",
        "s/sample",
        "bone cm",
        "worst cm",
        "float cm",
        "jerk"
    );
    let mut bar: Option<indicatif::ProgressBar> = None;
    let label = |name: &str, repeat: Option<u64>| repeat.map_or(name.to_string(), |r| format!("{name} (repeat {r})"));
    let evaluation = table::evaluate(&generator, &dataset, evaluator.as_ref(), &settings, &mut |event| match event {
        Event::Run { planned_iterations, .. } => bar = Some(super::progress_bar(planned_iterations, "optimisation iterations")),
        Event::Iterations(n) => bar.iter().for_each(|b| b.inc(n)),
        Event::Row { protocol, clips, name, repeat, summary } => {
            bar.take().iter().for_each(indicatif::ProgressBar::finish_and_clear);
            print_row(protocol, clips, &label(name, repeat), summary);
        }
        Event::ShuffledCaptions { protocol, clips, repeat, scores } => {
            let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
            println!(
                "{:<12} {:>5}  {:<22} {:>63} {:>7} {:>7} {:>7}",
                format!("{protocol:?}"),
                clips,
                label("shuffled captions", repeat),
                "(ground truth, captions one case along)",
                fmt(scores.r_precision_top1),
                fmt(scores.r_precision_top3),
                fmt(scores.matching_score)
            );
        }
    })?;
    if let Some(path) = &a.markdown {
        maskcontrol_data::fsutil::write_text_atomic(path, &table::markdown_table(&evaluation.rows))?;
    }
    if let Some(path) = &a.trace {
        write_trace(path, &evaluation)?;
    }
    let doc = serde_json::to_value(&evaluation)?;
    if let Some(path) = &a.plot {
        super::plot::write_convergence(path, &figures::curves_of(path, &doc)?)?;
    }
    write_json(&io, &doc)
}

/// `--trace`: each protocol's (and repeat's) per-step means, also printed.
fn write_trace(path: &std::path::Path, evaluation: &table::Evaluation) -> Result<()> {
    let mut runs = Vec::new();
    for r in &evaluation.reports {
        let Some(t) = &r.step_trace else { continue };
        println!("{:?} (seed {}), per unmasking step: mean target error (m) / mean top probability", r.protocol, r.seed);
        for (i, (e, p)) in t.controlled.mean_target_m.iter().zip(&t.controlled.top_probability).enumerate() {
            let base =
                t.base.as_ref().map_or(String::new(), |b| format!("   base {:.4} / {:.4}", b.mean_target_m[i], b.top_probability[i]));
            println!("  step {i:>2}: controlled {e:.4} / {p:.4}{base}");
        }
        runs.push(serde_json::json!({"protocol": r.protocol, "seed": r.seed, "controlled": t.controlled, "base": t.base}));
    }
    let doc = serde_json::json!({"generation": evaluation.generation, "runs": runs});
    maskcontrol_data::fsutil::write_text_atomic(path, &serde_json::to_string_pretty(&doc)?)?;
    Ok(())
}

fn print_row(p: Protocol, clips: usize, name: &str, s: &Summary) {
    let t = s.text_motion;
    let realism = |f: fn(&maskcontrol_metrics::realism::Realism) -> f64| s.realism.as_ref().map_or(f64::NAN, f);
    let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
    println!(
        "{:<12} {:>5}  {:<22} {:>7.3}m {:>7.3} {:>7.3} {:>7.3}m {:>8.3} {:>7} {:>7} {:>7} {:>7} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>6.0}",
        format!("{p:?}"),
        clips,
        name,
        s.avg_err_m,
        s.traj_err_50cm,
        s.loc_err_50cm,
        s.max_err_m,
        s.foot_skating_ratio,
        fmt(t.map(|t| t.fid)),
        fmt(t.and_then(|t| t.r_precision_top1)),
        fmt(t.and_then(|t| t.r_precision_top3)),
        fmt(t.and_then(|t| t.matching_score)),
        s.seconds_per_sample,
        realism(|r| r.bone_range_mean_m * 100.0),
        realism(|r| r.bone_range_worst_m * 100.0),
        realism(|r| r.float_m * 100.0),
        realism(|r| r.jerk),
    );
}

fn walk_speed(io: EvalIo, split: Split, seeds: u64, config: GenerationConfig, backend: Option<Backend>) -> Result<()> {
    let (_, dataset, generator) = load(&io, backend)?;
    let seeds: Vec<u64> = (0..seeds).map(|s| 100 + s).collect();
    let report = text_checks::walk_speeds(&generator, &dataset, split, &seeds, &config)?;
    if report.results.is_empty() {
        anyhow::bail!("{}: no straight-walk clips in that split", io.data.display());
    }
    println!("{:<48} {:>6} {:>8} {:>10}", "caption", "frames", "truth", "generated");
    for r in &report.results {
        let caption: String = r.caption.chars().take(48).collect();
        let g: Vec<String> = r.generated.iter().map(|v| format!("{v:.2}")).collect();
        println!("{caption:<48} {:>6} {:>8.2} {:>10}", r.frames, r.truth, g.join(" "));
    }
    println!(
        "median pelvis speed: generated {:.3} m/s, ground truth {:.3} m/s, ratio {:.3} ({} clips x {} seeds)",
        report.generated_median,
        report.truth_median,
        report.ratio,
        report.results.len(),
        seeds.len()
    );
    write_json(&io, &report)
}

fn text_motion(io: EvalIo, split: Split, backend: Option<Backend>) -> Result<()> {
    let (model, dataset, generator) = load(&io, backend)?;
    let Some(evaluator) = Evaluator::load(&model, generator.device())? else {
        anyhow::bail!("{}: the model folder has no evaluator (train one: maskcontrol train evaluator)", model.display());
    };
    let report = text_motion::ground_truth(&dataset, split, &evaluator, &generator)?;
    println!(
        "{} split, {} clips (R-precision in batches of 32; chance: top-1 {:.3}, top-3 {:.3})",
        report.split,
        report.motions,
        1.0 / 32.0,
        3.0 / 32.0
    );
    println!("{:<20} {:>8} {:>7} {:>7} {:>7} {:>9} {:>9}", "row", "FID", "R@1", "R@2", "R@3", "matching", "diversity");
    let row = |name: &str, t: &TextMotionScores| {
        let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
        println!(
            "{name:<20} {:>8.4} {:>7} {:>7} {:>7} {:>9} {:>9.3}",
            t.fid,
            f(t.r_precision_top1),
            f(t.r_precision_top2),
            f(t.r_precision_top3),
            f(t.matching_score),
            t.diversity
        )
    };
    row("ground truth", &report.ground_truth);
    row("shuffled captions", &report.shuffled_captions);
    row("mean motion", &report.mean_motion);
    write_json(&io, &report)
}

fn text_checks(io: EvalIo, split: Split, seeds: u64, config: GenerationConfig, backend: Option<Backend>) -> Result<()> {
    use text_checks::{kind_name, KINDS};
    let (_, dataset, generator) = load(&io, backend)?;
    let seeds: Vec<u64> = (0..seeds).map(|s| 1000 + s).collect();
    let report = text_checks::run(&generator, &dataset, split, &seeds, &config)?;
    let t = &report.thresholds;
    println!(
        "pass marks (half the median of the train split's real clips): walk travels >= {:.2} m/s (others below), \
         a waved wrist moves >= {:.2} m/s and more than the other, a raised hand ends >= {:.2} m above the other",
        t.travel_per_s, t.wave_activity, t.raise_lift
    );
    print!("{:<28}", "row");
    for kind in KINDS {
        print!(" {:>11}", kind_name(kind));
    }
    println!(" {:>8}", "all");
    let line = |name: &str, by_kind: &std::collections::BTreeMap<String, f64>, all: f64| {
        print!("{name:<28}");
        for kind in KINDS {
            print!(" {:>10.0}%", by_kind[kind_name(kind)] * 100.0);
        }
        println!(" {:>7.0}%", all * 100.0);
    };
    line(
        &format!("ground truth ({} clips)", report.ground_truth_clips),
        &report.ground_truth_pass_rate_by_kind,
        report.ground_truth_pass_rate,
    );
    for row in &report.rows {
        line(&row.name, &row.pass_rate_by_kind, row.pass_rate);
    }
    let seen: Vec<&str> = report.rows[0].results.iter().filter(|r| r.in_training_captions).map(|r| r.prompt.as_str()).collect();
    if !seen.is_empty() {
        eprintln!("warning: these prompts are training captions: {seen:?}");
    }
    println!(
        "({} prompts x {} seeds per row; ground truth: the {} split's clips of these labels)",
        report.rows[0].results.len(),
        seeds.len(),
        split
    );
    write_json(&io, &report)
}

/// `eval timeline`'s own arguments.
struct TimelineEval {
    benchmark: PathBuf,
    write_benchmark: bool,
    timelines: usize,
    split: Split,
    limit: Option<usize>,
    settings: maskcontrol_harness::timeline::Settings,
    markdown: Option<PathBuf>,
}

fn timeline(
    io: EvalIo,
    t: TimelineEval,
    config: GenerationConfig,
    optimization: OptimizationConfig,
    backend: Option<Backend>,
) -> Result<()> {
    use maskcontrol_harness::timeline::{make_benchmark, markdown, run, Benchmark};
    if t.write_benchmark {
        if t.benchmark.exists() {
            anyhow::bail!("{}: exists; the benchmark is written once (remove it to draw a new one)", t.benchmark.display());
        }
        let dataset = Dataset::open(&io.data)?;
        let source = format!(
            "captions and clips of {}'s {} split (Bandai-Namco-Research-Motiondataset, CC BY-NC 4.0, Bandai Namco Entertainment Inc.)",
            io.data.display(),
            t.split
        );
        let b = make_benchmark(&dataset, t.split, t.timelines, 2026, &source)?;
        maskcontrol_data::fsutil::write_text_atomic(&t.benchmark, &(serde_json::to_string_pretty(&b)? + "\n"))?;
        let tracks: usize = b.timelines.iter().map(|x| x.tracks.len()).sum();
        println!("{} timelines, {tracks} tracks -> {}", b.timelines.len(), t.benchmark.display());
        return Ok(());
    }
    let mut benchmark: Benchmark = serde_json::from_str(&maskcontrol_data::fsutil::read_text(&t.benchmark)?)
        .with_context(|| format!("{}: not a timeline benchmark", t.benchmark.display()))?;
    if let Some(n) = t.limit {
        benchmark.timelines.truncate(n);
    }
    let (model, dataset, generator) = load(&io, backend)?;
    let Some(evaluator) = Evaluator::load(&model, generator.device())? else {
        anyhow::bail!("{}: the model folder has no evaluator (train one with `train evaluator`)", model.display());
    };
    let windows: u64 = benchmark.timelines.iter().map(|x| x.length.div_ceil(156) as u64 + 1).sum();
    let bar = super::progress_bar(windows * 3 * optimization.planned_iterations(config.steps), "optimisation iterations");
    let report = run(
        &generator,
        &evaluator,
        &dataset,
        &benchmark,
        &t.benchmark.display().to_string(),
        t.settings,
        &config,
        &optimization,
        &mut |t| bar.inc(t.iterations),
    )?;
    bar.finish_and_clear();
    let table = markdown(&report);
    print!("{table}");
    if let Some(path) = &t.markdown {
        maskcontrol_data::fsutil::write_text_atomic(path, &table)?;
    }
    if let Some(path) = &io.json {
        maskcontrol_data::fsutil::write_text_atomic(path, &serde_json::to_string_pretty(&report)?)?;
    }
    Ok(())
}

fn timeline_check(motion: &std::path::Path, data: &std::path::Path, pad_frames: usize, json: Option<&std::path::Path>) -> Result<()> {
    let joints = maskcontrol_data::humanml3d::read_joints(&motion.join("joints.npy"))?;
    let timeline = maskcontrol_pipeline::timeline::Timeline::read(&motion.join("timeline.json"))?;
    let dataset = Dataset::open(data)?;
    let alone: Vec<_> = (0..timeline.tracks.len())
        .map(|k| motion.join(format!("prompt-{k}.npy")))
        .take_while(|p| p.is_file())
        .map(|p| maskcontrol_data::humanml3d::read_joints(&p))
        .collect::<std::result::Result<_, _>>()?;
    let check = maskcontrol_harness::timeline::check_motion(&dataset, &joints, &timeline, &alone, pad_frames, 196)?;
    let verdict = |p: Option<bool>| match p {
        Some(true) => "pass",
        Some(false) => "FAIL",
        None => "no check",
    };
    for t in &check.tracks {
        let alone = t.alone.as_ref().map_or(String::new(), |(_, p)| format!(" (the prompt's own motion: {})", verdict(*p)));
        println!("{:>5}..{:<5} {:<8} {}{alone}  {:?}", t.start, t.end, verdict(t.pass), t.text, t.measures);
    }
    println!(
        "{} frames: fastest joint {:.2} m/s, {} frame steps above the train clips' 99.9th percentile {:.2} m/s; foot skating {:.3}, worst bone range {:.2} cm",
        check.frames,
        check.fastest_m_per_s,
        check.steps_above,
        check.data_speed_p999_m_per_s,
        check.realism.foot_skating_ratio,
        check.realism.bone_range_worst_m * 100.0
    );
    if let Some(path) = json {
        maskcontrol_data::fsutil::write_text_atomic(path, &serde_json::to_string_pretty(&check)?)?;
    }
    Ok(())
}

fn edit_check(
    io: EvalIo,
    split: Split,
    clips: usize,
    config: GenerationConfig,
    optimization: OptimizationConfig,
    backend: Option<Backend>,
) -> Result<()> {
    let (_, dataset, generator) = load(&io, backend)?;
    let bar =
        super::progress_bar(2 * clips.div_ceil(32) as u64 * 2 * optimization.planned_iterations(config.steps), "optimisation iterations");
    let report =
        maskcontrol_harness::edit::edit_check(&generator, &dataset, split, clips, &config, &optimization, &mut |t| bar.inc(t.iterations))?;
    bar.finish_and_clear();
    println!("train clips' 99.9th percentile of the fastest joint's frame step: {:.2} m/s", report.data_speed_p999_m_per_s);
    println!("| Edit | clips | kept, optimised (median / worst, mm) | kept, returned (worst, mm) | seams above p99.9 | seam speed worst (m/s) | foot skating | worst bone range (cm) | s / clip |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for r in &report.rows {
        println!(
            "| {} | {} | {:.1} / {:.1} | {:.3} | {} of {} | {:.2} | {:.3} | {:.2} | {:.1} |",
            r.name,
            r.clips,
            r.optimised_kept_median_m * 1000.0,
            r.optimised_kept_worst_m * 1000.0,
            r.kept_worst_m * 1000.0,
            r.seams_above,
            r.seams,
            r.seam_speed_worst_m_per_s,
            r.foot_skating_ratio,
            r.bone_range_worst_m * 100.0,
            r.seconds_per_clip
        );
    }
    if let Some(path) = &io.json {
        maskcontrol_data::fsutil::write_text_atomic(path, &serde_json::to_string_pretty(&report)?)?;
    }
    Ok(())
}
