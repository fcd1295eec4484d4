use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};
use maskcontrol_data::humanml3d::Dataset;
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_pipeline::{text_checks, Generator};

use crate::backend::{self, Backend};
use crate::commands::sampling::{planned_iterations, steps_suffix, OptimizationArgs, SamplerArgs};
use crate::commands::vq::SplitArg;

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
    #[arg(long, value_enum, default_value_t = SplitArg::Test)]
    split: SplitArg,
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
        #[arg(long, value_enum, default_value_t = SplitArg::Test)]
        split: SplitArg,
        /// Seeds per prompt.
        #[arg(long, default_value_t = 3)]
        seeds: u64,
        #[command(flatten)]
        sampler: SamplerArgs,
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
        #[arg(long, value_enum, default_value_t = SplitArg::Test)]
        split: SplitArg,
    },
    /// Median pelvis speed of generated walks against the ground-truth walks of the same
    /// captions (every straight-walk clip of the split, its first caption, its length).
    WalkSpeed {
        #[command(flatten)]
        io: EvalIo,
        #[arg(long, value_enum, default_value_t = SplitArg::Val)]
        split: SplitArg,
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
        Eval::TextMotion { io, split } => text_motion(io, split, backend),
        Eval::WalkSpeed { io, split, seeds, sampler } => walk_speed(io, split, seeds, sampler.config()?, backend),
        Eval::Table { reports, out } => table(&reports, &out),
    }
}

fn table(reports: &[PathBuf], out: &std::path::Path) -> Result<()> {
    let mut rows: Vec<Row> = Vec::new();
    for path in reports {
        let text = maskcontrol_data::fsutil::read_text(path)?;
        #[derive(serde::Deserialize)]
        struct Report {
            rows: Vec<Row>,
        }
        let report: Report =
            serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: not an `eval control --json` report ({e})", path.display()))?;
        for row in report.rows {
            if !rows.iter().any(|r| r.protocol == row.protocol && r.name == row.name && r.clips == row.clips) {
                rows.push(row);
            }
        }
    }
    let protocols = super::plot::protocols_in(rows.iter().map(|r| &r.protocol));
    let grouped: Vec<Row> = protocols.iter().flat_map(|p| rows.iter().filter(|r| &r.protocol == p).cloned().collect::<Vec<_>>()).collect();
    maskcontrol_data::fsutil::write_text_atomic(out, &markdown_table(&grouped))?;
    println!("{} rows from {} reports into {}", grouped.len(), reports.len(), out.display());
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
    use maskcontrol_pipeline::control_eval::{self, Summary};
    let protocols = protocols(&a.protocol)?;
    let densities = densities(&a.density)?;
    anyhow::ensure!(a.repeats >= 1 && a.clips >= 1, "--repeats and --clips must be at least 1");
    let config = a.optimization.config()?;
    let generation = a.sampler.config()?;
    anyhow::ensure!(
        a.plot.is_none() || config.final_iters > 0,
        "--plot draws the final-latent convergence curves, and this schedule has no final-latent iterations"
    );
    let (model, dataset, generator) = load(&io, backend)?;
    let regularize = generator.regularizer_joints().is_some() && !a.no_regularizer;
    if !regularize && config.is_off() {
        anyhow::bail!(
            "{}: no Logits Regularizer (the folder has none, or --no-regularizer) and --preset is off: nothing to evaluate",
            model.display()
        );
    }
    // Rows say what departs from the paper's sampler, so tables of several runs stay readable.
    let steps = steps_suffix(generation.steps);
    let control_name = match (regularize, config.is_off()) {
        (true, true) => "regularizer".to_string(),
        (true, false) => format!("regularizer + {}", a.optimization.name()),
        (false, _) => a.optimization.name().to_string(),
    } + &a.optimization.polish_suffix(&config)
        + &steps;
    let base_name = format!("base{steps}");
    let evaluator = maskcontrol_pipeline::text_motion_eval::Evaluator::load(&model, generator.device())?;
    if evaluator.is_none() {
        eprintln!("note: {} has no evaluator: the text-motion columns stay empty (train one: train evaluator)", model.display());
    }
    let (mut reports, mut rows) = (Vec::new(), Vec::new());
    println!(
        "{:<12} {:>5}  {:<22} {:>8} {:>7} {:>7} {:>8} {:>8} {:>7} {:>7} {:>7} {:>7} {:>8}",
        "protocol", "clips", "row", "avg err", "traj50", "loc50", "max err", "skating", "FID", "R@1", "R@3", "MM", "s/sample"
    );
    for p in protocols {
        // Row name -> its summary in each repeat, in the order the rows first appear.
        let mut by_row: Vec<(String, Vec<Summary>)> = Vec::new();
        let mut clips = 0;
        for r in 0..a.repeats {
            let seed = a.seed + 1000 * r;
            let cases = control_eval::cases(&dataset, a.split.into(), a.clips, p, &densities, seed, &generator)?;
            clips = cases.len();
            let runs = cases.len().div_ceil(32) as u64;
            let bar = super::progress_bar(runs * planned_iterations(&config, generation.steps), "optimisation iterations");
            let report = control_eval::run(
                &generator,
                p,
                cases,
                seed,
                &generation,
                &config,
                regularize,
                !a.no_base,
                evaluator.as_ref(),
                &mut |n| bar.inc(n),
            )?;
            bar.finish_and_clear();
            let label = |name: &str| if a.repeats > 1 { format!("{name} (repeat {r})") } else { name.to_string() };
            let mut add = |name: &str, s: &Summary| {
                print_row(p, clips, &label(name), s);
                match by_row.iter_mut().find(|(n, _)| n == name) {
                    Some((_, list)) => list.push(s.clone()),
                    None => by_row.push((name.to_string(), vec![s.clone()])),
                }
            };
            if let Some(g) = &report.ground_truth_summary {
                add("ground truth", g);
            }
            add(&control_name, &report.controlled_summary);
            if let Some(b) = &report.base_summary {
                add(&base_name, b);
            }
            if let Some(t) = &report.shuffled_ground_truth {
                let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
                println!(
                    "{:<12} {:>5}  {:<22} {:>63} {:>7} {:>7} {:>7}",
                    format!("{p:?}"),
                    clips,
                    label("shuffled captions"),
                    "(ground truth, captions one case along)",
                    fmt(t.r_precision_top1),
                    fmt(t.r_precision_top3),
                    fmt(t.matching_score)
                );
            }
            reports.push(report);
        }
        rows.extend(by_row.iter().map(|(name, list)| Row::new(p, clips, name, list)));
    }
    if let Some(path) = &a.markdown {
        maskcontrol_data::fsutil::write_text_atomic(path, &markdown_table(&rows))?;
    }
    let doc = serde_json::json!({ "rows": rows, "generation": generation, "reports": reports });
    if let Some(path) = &a.plot {
        super::plot::write_convergence(path, &super::plot::curves_of(path, &doc)?)?;
    }
    write_json(&io, &doc)
}

fn print_row(p: maskcontrol_pipeline::control_eval::Protocol, clips: usize, name: &str, s: &maskcontrol_pipeline::control_eval::Summary) {
    let t = s.text_motion;
    let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
    println!(
        "{:<12} {:>5}  {:<22} {:>7.3}m {:>7.3} {:>7.3} {:>7.3}m {:>8.3} {:>7} {:>7} {:>7} {:>7} {:>8.2}",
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
        s.seconds_per_sample
    );
}

/// `--density`: `mixed`, or frame counts and percentages.
fn densities(list: &str) -> Result<Vec<maskcontrol_pipeline::control_eval::Density>> {
    use maskcontrol_pipeline::control_eval::{Density, DENSITIES};
    if list.trim() == "mixed" {
        return Ok(DENSITIES.to_vec());
    }
    list.split(',')
        .map(str::trim)
        .map(|d| {
            let bad = || anyhow::anyhow!("--density: '{d}' is not `mixed`, a frame count (1, 2, 5) or a percentage (25%, 100%)");
            match d.strip_suffix('%') {
                Some(p) => p.parse::<f64>().ok().filter(|p| *p > 0.0 && *p <= 100.0).map(|p| Density::Share(p / 100.0)).ok_or_else(bad),
                None => d.parse::<usize>().ok().filter(|n| *n > 0).map(Density::Frames).ok_or_else(bad),
            }
        })
        .collect()
}

/// `--protocol`: a comma-separated list of protocol names, `joints` for the six single-joint
/// ones, `paper` for pelvis, random and cross.
fn protocols(list: &str) -> Result<Vec<maskcontrol_pipeline::control_eval::Protocol>> {
    use maskcontrol_pipeline::control_eval::Protocol::*;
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
            other => anyhow::bail!(
                "--protocol: unknown protocol '{other}' (pelvis, left-foot, right-foot, head, left-wrist, right-wrist, lower, all, random, cross; joints = the six single joints, paper = pelvis,random,cross)"
            ),
        }
    }
    Ok(out)
}

/// One row of the results table: the keys scripts read (means over the repeats), and with
/// several repeats the 95 % interval of each (`ci95`).
#[derive(serde::Serialize, serde::Deserialize, Clone)]
struct Row {
    name: String,
    protocol: String,
    clips: usize,
    repeats: usize,
    fid: Option<f64>,
    r_precision_top1: Option<f64>,
    r_precision_top3: Option<f64>,
    matching_score: Option<f64>,
    diversity: Option<f64>,
    foot_skating_ratio: f64,
    traj_err_50cm: f64,
    loc_err_50cm: f64,
    avg_err_m: f64,
    seconds_per_sample: f64,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    ci95: Option<serde_json::Value>,
}

impl Row {
    fn new(
        protocol: maskcontrol_pipeline::control_eval::Protocol,
        clips: usize,
        name: &str,
        list: &[maskcontrol_pipeline::control_eval::Summary],
    ) -> Self {
        use maskcontrol_eval::text_motion::MeanInterval;
        let of =
            |f: &dyn Fn(&maskcontrol_pipeline::control_eval::Summary) -> f64| MeanInterval::of(&list.iter().map(f).collect::<Vec<_>>());
        let text = |f: &dyn Fn(&maskcontrol_pipeline::text_motion_eval::TextMotionScores) -> Option<f64>| {
            list.iter().map(|s| s.text_motion.as_ref().and_then(f)).collect::<Option<Vec<f64>>>().map(|v| MeanInterval::of(&v))
        };
        let (fid, r1, r3) = (text(&|t| Some(t.fid)), text(&|t| t.r_precision_top1), text(&|t| t.r_precision_top3));
        let (matching, diversity) = (text(&|t| t.matching_score), text(&|t| Some(t.diversity)));
        let (skating, traj, loc) = (of(&|s| s.foot_skating_ratio), of(&|s| s.traj_err_50cm), of(&|s| s.loc_err_50cm));
        let (avg, seconds) = (of(&|s| s.avg_err_m), of(&|s| s.seconds_per_sample));
        let interval = |m: Option<MeanInterval>| m.map(|m| m.ci95);
        let ci95 = (list.len() > 1).then(|| {
            serde_json::json!({
                "fid": interval(fid), "r_precision_top1": interval(r1), "r_precision_top3": interval(r3),
                "matching_score": interval(matching), "diversity": interval(diversity),
                "foot_skating_ratio": skating.ci95, "traj_err_50cm": traj.ci95, "loc_err_50cm": loc.ci95,
                "avg_err_m": avg.ci95, "seconds_per_sample": seconds.ci95,
            })
        });
        let mean = |m: Option<MeanInterval>| m.map(|m| m.mean);
        Self {
            name: name.to_string(),
            protocol: serde_json::to_value(protocol).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default(),
            clips,
            repeats: list.len(),
            fid: mean(fid),
            r_precision_top1: mean(r1),
            r_precision_top3: mean(r3),
            matching_score: mean(matching),
            diversity: mean(diversity),
            foot_skating_ratio: skating.mean,
            traj_err_50cm: traj.mean,
            loc_err_50cm: loc.mean,
            avg_err_m: avg.mean,
            seconds_per_sample: seconds.mean,
            ci95,
        }
    }

    /// `mean` or `mean ± interval` for the table.
    fn cell(&self, key: &str, value: Option<f64>, digits: usize) -> String {
        let Some(v) = value else { return "-".to_string() };
        match self.ci95.as_ref().and_then(|c| c[key].as_f64()) {
            Some(ci) => format!("{v:.digits$} ± {ci:.digits$}"),
            None => format!("{v:.digits$}"),
        }
    }
}

/// The rows as a Markdown table laid out like the paper's appendix tables 7, 10 and 11.
fn markdown_table(rows: &[Row]) -> String {
    let mut out = String::from(
        "| Protocol | Method | Clips | FID | R-prec. top-1 | R-prec. top-3 | Matching | Diversity | Foot skating | Traj. Err. (50 cm) | Loc. Err. (50 cm) | Avg. Err. (m) | s / sample |\n",
    );
    out.push_str("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in rows {
        let cells = [
            r.cell("fid", r.fid, 3),
            r.cell("r_precision_top1", r.r_precision_top1, 3),
            r.cell("r_precision_top3", r.r_precision_top3, 3),
            r.cell("matching_score", r.matching_score, 3),
            r.cell("diversity", r.diversity, 3),
            r.cell("foot_skating_ratio", Some(r.foot_skating_ratio), 3),
            r.cell("traj_err_50cm", Some(r.traj_err_50cm), 3),
            r.cell("loc_err_50cm", Some(r.loc_err_50cm), 3),
            r.cell("avg_err_m", Some(r.avg_err_m), 4),
            r.cell("seconds_per_sample", Some(r.seconds_per_sample), 2),
        ];
        out.push_str(&format!("| {} | {} | {} | {} |\n", r.protocol, r.name, r.clips, cells.join(" | ")));
    }
    out
}

fn walk_speed(io: EvalIo, split: SplitArg, seeds: u64, config: GenerationConfig, backend: Option<Backend>) -> Result<()> {
    let (_, dataset, generator) = load(&io, backend)?;
    let seeds: Vec<u64> = (0..seeds).map(|s| 100 + s).collect();
    let report = text_checks::walk_speeds(&generator, &dataset, split.into(), &seeds, &config)?;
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

fn text_motion(io: EvalIo, split: SplitArg, backend: Option<Backend>) -> Result<()> {
    use maskcontrol_pipeline::text_motion_eval::{self, Evaluator, TextMotionScores};
    let (model, dataset, generator) = load(&io, backend)?;
    let Some(evaluator) = Evaluator::load(&model, generator.device())? else {
        anyhow::bail!("{}: the model folder has no evaluator (train one: maskcontrol train evaluator)", model.display());
    };
    let report = text_motion_eval::ground_truth(&dataset, split.into(), &evaluator, &generator)?;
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

fn text_checks(io: EvalIo, split: SplitArg, seeds: u64, config: GenerationConfig, backend: Option<Backend>) -> Result<()> {
    use maskcontrol_pipeline::text_checks::{kind_name, KINDS};
    let (_, dataset, generator) = load(&io, backend)?;
    let seeds: Vec<u64> = (0..seeds).map(|s| 1000 + s).collect();
    let report = text_checks::run(&generator, &dataset, split.into(), &seeds, &config)?;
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
        report_split(split)
    );
    write_json(&io, &report)
}

fn report_split(split: SplitArg) -> String {
    maskcontrol_data::humanml3d::Split::from(split).to_string()
}
