//! Result tables: `eval control`'s evaluation of every protocol over repeats ([`evaluate`]),
//! its rows (a protocol, a method, its figures averaged over the repeats with their 95 %
//! intervals) and their Markdown layout, that of the paper's appendix tables 7, 10 and 11.

use maskcontrol_control::OptimizationConfig;
use maskcontrol_data::humanml3d::{Dataset, Split};
use maskcontrol_metrics::text_motion::MeanInterval;
use maskcontrol_mmm::generate::GenerationConfig;
use maskcontrol_pipeline::Generator;
use serde::{Deserialize, Serialize};

use crate::control::{cases, run, Density, DensityErrors, Protocol, Report, Summary};
use crate::text_motion::{Evaluator, TextMotionScores};
use crate::{HarnessError, Result};

/// One row of the results table: the keys scripts read (means over the repeats), and with
/// several repeats the 95 % interval of each (`ci95`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    pub name: String,
    pub protocol: String,
    pub clips: usize,
    pub repeats: usize,
    pub fid: Option<f64>,
    pub r_precision_top1: Option<f64>,
    pub r_precision_top3: Option<f64>,
    pub matching_score: Option<f64>,
    pub diversity: Option<f64>,
    pub foot_skating_ratio: f64,
    pub traj_err_50cm: f64,
    pub loc_err_50cm: f64,
    pub avg_err_m: f64,
    pub seconds_per_sample: f64,
    /// The realism figures (ours; means over the repeats): `None` in reports from before them.
    #[serde(default)]
    pub realism: Option<RealismColumns>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub ci95: Option<serde_json::Value>,
    /// The control errors at each density, means over the repeats.
    #[serde(skip_serializing_if = "Vec::is_empty", default)]
    pub per_density: Vec<DensityErrors>,
}

/// The realism columns of a row (means over the repeats of [`maskcontrol_metrics::realism::Realism`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RealismColumns {
    pub bone_range_mean_m: f64,
    pub bone_range_worst_m: f64,
    pub penetration_worst_m: f64,
    pub float_m: f64,
    pub jerk: f64,
}

impl RealismColumns {
    fn of(list: &[Summary]) -> Option<Self> {
        let all: Vec<_> = list.iter().map(|s| s.realism).collect::<Option<Vec<_>>>()?;
        let n = all.len() as f64;
        let avg = |f: fn(&maskcontrol_metrics::realism::Realism) -> f64| all.iter().map(f).sum::<f64>() / n;
        (!all.is_empty()).then(|| Self {
            bone_range_mean_m: avg(|r| r.bone_range_mean_m),
            bone_range_worst_m: avg(|r| r.bone_range_worst_m),
            penetration_worst_m: avg(|r| r.penetration_worst_m),
            float_m: avg(|r| r.float_m),
            jerk: avg(|r| r.jerk),
        })
    }
}

impl Row {
    /// The row of `name` on `protocol` from its summary in each repeat.
    pub fn new(protocol: Protocol, clips: usize, name: &str, list: &[Summary]) -> Self {
        let of = |f: &dyn Fn(&Summary) -> f64| MeanInterval::of(&list.iter().map(f).collect::<Vec<_>>());
        let text = |f: &dyn Fn(&TextMotionScores) -> Option<f64>| {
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
        let per_density = list
            .first()
            .map(|first| {
                first
                    .per_density
                    .iter()
                    .map(|d| {
                        let same: Vec<&DensityErrors> =
                            list.iter().filter_map(|s| s.per_density.iter().find(|e| e.density == d.density)).collect();
                        let k = same.len() as f64;
                        DensityErrors {
                            density: d.density.clone(),
                            cases: same.iter().map(|e| e.cases).sum::<usize>() / same.len(),
                            control_error: same.iter().map(|e| e.control_error).sum::<f64>() / k,
                            avg_err_m: same.iter().map(|e| e.avg_err_m).sum::<f64>() / k,
                        }
                    })
                    .collect()
            })
            .unwrap_or_default();
        Self {
            per_density,
            name: name.to_string(),
            protocol: protocol.name().to_string(),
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
            realism: RealismColumns::of(list),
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
pub fn markdown_table(rows: &[Row]) -> String {
    let mut out = String::from(
        "| Protocol | Method | Clips | FID | R-prec. top-1 | R-prec. top-3 | Matching | Diversity | Foot skating | Traj. Err. (50 cm) | Loc. Err. (50 cm) | Avg. Err. (m) | s / sample | Bone range mean / worst (cm) | Below floor (cm) | Standing toes (cm) | Jerk (m/s³) |\n",
    );
    out.push_str("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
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
        let realism = match r.realism {
            Some(m) => format!(
                "{:.2} / {:.2} | {:.2} | {:.2} | {:.0}",
                m.bone_range_mean_m * 100.0,
                m.bone_range_worst_m * 100.0,
                m.penetration_worst_m * 100.0,
                m.float_m * 100.0,
                m.jerk
            ),
            None => "- | - | - | -".to_string(),
        };
        out.push_str(&format!("| {} | {} | {} | {} | {realism} |\n", r.protocol, r.name, r.clips, cells.join(" | ")));
    }
    out + &density_table(rows)
}

/// Avg. Err. (m) of each row at each density, when the rows have them (empty otherwise): the
/// protocol's mixed densities hide which ones a method handles.
fn density_table(rows: &[Row]) -> String {
    let labels = distinct(rows.iter().flat_map(|r| r.per_density.iter().map(|d| &d.density)));
    if labels.len() < 2 {
        return String::new();
    }
    let mut out = format!("\nAvg. Err. (m) by controlled frames per clip:\n\n| Protocol | Method | {} |\n", labels.join(" | "));
    out.push_str(&format!("|---|---|{}\n", "---:|".repeat(labels.len())));
    for r in rows {
        let cells: Vec<String> = labels
            .iter()
            .map(|l| r.per_density.iter().find(|d| &d.density == l).map_or("-".to_string(), |d| format!("{:.4}", d.avg_err_m)))
            .collect();
        out.push_str(&format!("| {} | {} | {} |\n", r.protocol, r.name, cells.join(" | ")));
    }
    out
}

/// The rows of several `eval control --json` reports (`(name, text)` each, the name for
/// errors), grouped by protocol in the order the protocols first appear; a row that several
/// reports share (the ground truth) once.
pub fn merge_reports(reports: &[(String, String)]) -> Result<Vec<Row>> {
    #[derive(Deserialize)]
    struct Report {
        rows: Vec<Row>,
    }
    let mut rows: Vec<Row> = Vec::new();
    for (name, text) in reports {
        let report: Report =
            serde_json::from_str(text).map_err(|e| HarnessError::Report(format!("{name}: not an `eval control --json` report ({e})")))?;
        for row in report.rows {
            if !rows.iter().any(|r| r.protocol == row.protocol && r.name == row.name && r.clips == row.clips) {
                rows.push(row);
            }
        }
    }
    let protocols = distinct(rows.iter().map(|r| &r.protocol));
    Ok(protocols.iter().flat_map(|p| rows.iter().filter(|r| &r.protocol == p).cloned().collect::<Vec<_>>()).collect())
}

/// The distinct names, in the order they first appear.
pub fn distinct<'a>(names: impl Iterator<Item = &'a String>) -> Vec<String> {
    let mut seen: Vec<String> = Vec::new();
    for n in names {
        if !seen.contains(n) {
            seen.push(n.clone());
        }
    }
    seen
}

/// What a row or curve name adds for a number of unmasking steps other than the sampler's
/// default (`, 1 step`, `, 4 steps`), so tables of several runs stay readable.
pub fn steps_suffix(steps: usize) -> String {
    match steps {
        n if n == GenerationConfig::default().steps => String::new(),
        1 => ", 1 step".to_string(),
        n => format!(", {n} steps"),
    }
}

/// What a row name adds when `config`'s polish departs from its preset's (`, no polish`,
/// `, polish 200`), so tables of both stay readable.
pub fn polish_suffix(config: &OptimizationConfig) -> String {
    let preset = OptimizationConfig::preset(config.preset);
    match (config.polish_iters, config.handover) {
        (n, h) if n == preset.polish_iters && h == preset.handover => String::new(),
        (0, _) => ", no polish".to_string(),
        (n, Some(h)) => format!(", polish {n} from {:.1} cm", h * 100.0),
        (n, None) => format!(", polish {n}"),
    }
}

/// The controlled row's name: what steered the motion (`regularizer`, `regularizer + fast`,
/// `accurate`), then what departs from the preset and the sampler.
pub fn control_row_name(regularized: bool, config: &OptimizationConfig, steps: usize) -> String {
    let preset = config.preset.name();
    let what = match (regularized, config.is_off()) {
        (true, true) => "regularizer".to_string(),
        (true, false) => format!("regularizer + {preset}"),
        (false, _) => preset.to_string(),
    };
    what + &polish_suffix(config) + &steps_suffix(steps)
}

/// What `eval control` runs: every protocol, `repeats` times, on the same clips of a split.
#[derive(Clone, Debug)]
pub struct Settings {
    pub protocols: Vec<Protocol>,
    pub densities: Vec<Density>,
    pub split: Split,
    /// Clips per protocol: the first usable ones of a fixed shuffle of the split.
    pub clips: usize,
    /// Seed of the target draws; clip k is generated with seed + k, repeat r adds 1000 r.
    pub seed: u64,
    pub repeats: u64,
    pub generation: GenerationConfig,
    pub optimization: OptimizationConfig,
    /// Through the model folder's Logits Regularizer (when it has one).
    pub regularize: bool,
    /// Also the base alone, as the reference row.
    pub with_base: bool,
    /// Also the regularizer's floor: the clips' own base-layer codes under generated residual
    /// layers ([`crate::control::Report::true_base`]).
    pub true_base: bool,
}

/// What an evaluation tells its caller as it goes, for progress bars and printed rows.
pub enum Event<'a> {
    /// A protocol's repeat begins: at most this many optimisation iterations follow.
    Run { protocol: Protocol, repeat: u64, planned_iterations: u64 },
    /// Optimisation iterations just ran.
    Iterations(u64),
    /// A row of a repeat (`repeat` is `None` when there is only one).
    Row { protocol: Protocol, clips: usize, name: &'a str, repeat: Option<u64>, summary: &'a Summary },
    /// The ground truth against shifted captions (a negative control).
    ShuffledCaptions { protocol: Protocol, clips: usize, repeat: Option<u64>, scores: &'a TextMotionScores },
}

/// The rows of every protocol (means over the repeats) and the full report of each run, as
/// `eval control --json` writes them.
#[derive(Clone, Debug, Serialize)]
pub struct Evaluation {
    pub rows: Vec<Row>,
    pub generation: GenerationConfig,
    pub reports: Vec<Report>,
}

/// Run `settings` with `generator` on `dataset`: per protocol and repeat, the model's control
/// (the controlled row), the base alone and, with an evaluator, the ground truth.
pub fn evaluate(
    generator: &Generator,
    dataset: &Dataset,
    evaluator: Option<&Evaluator>,
    settings: &Settings,
    observe: &mut dyn FnMut(Event),
) -> Result<Evaluation> {
    let control_name = control_row_name(settings.regularize, &settings.optimization, settings.generation.steps);
    let base_name = format!("base{}", steps_suffix(settings.generation.steps));
    let (mut reports, mut rows) = (Vec::new(), Vec::new());
    for &protocol in &settings.protocols {
        // Row name -> its summary in each repeat, in the order the rows first appear.
        let mut by_row: Vec<(String, Vec<Summary>)> = Vec::new();
        let mut clips = 0;
        for r in 0..settings.repeats {
            let seed = settings.seed + 1000 * r;
            let cases = cases(dataset, settings.split, settings.clips, protocol, &settings.densities, seed, generator)?;
            clips = cases.len();
            let batches = cases.len().div_ceil(32) as u64;
            let planned_iterations = batches * settings.optimization.planned_iterations(settings.generation.steps);
            observe(Event::Run { protocol, repeat: r, planned_iterations });
            let report = run(
                generator,
                protocol,
                cases,
                seed,
                &settings.generation,
                &settings.optimization,
                settings.regularize,
                settings.with_base,
                settings.true_base,
                evaluator,
                &mut |t| observe(Event::Iterations(t.iterations)),
            )?;
            let repeat = (settings.repeats > 1).then_some(r);
            let decoded_name = format!("{control_name}, no body stage");
            let base_decoded_name = format!("{base_name}, no body stage");
            let named = [
                ("ground truth", report.ground_truth_summary.as_ref()),
                (control_name.as_str(), Some(&report.controlled_summary)),
                (decoded_name.as_str(), report.decoded_summary.as_ref()),
                (base_name.as_str(), report.base_summary.as_ref()),
                (base_decoded_name.as_str(), report.base_decoded_summary.as_ref()),
                ("true base codes, no body stage", report.true_base_summary.as_ref()),
            ];
            for (name, summary) in named.into_iter().filter_map(|(n, s)| s.map(|s| (n, s))) {
                observe(Event::Row { protocol, clips, name, repeat, summary });
                match by_row.iter_mut().find(|(n, _)| n == name) {
                    Some((_, list)) => list.push(summary.clone()),
                    None => by_row.push((name.to_string(), vec![summary.clone()])),
                }
            }
            if let Some(scores) = &report.shuffled_ground_truth {
                observe(Event::ShuffledCaptions { protocol, clips, repeat, scores });
            }
            reports.push(report);
        }
        rows.extend(by_row.iter().map(|(name, list)| Row::new(protocol, clips, name, list)));
    }
    Ok(Evaluation { rows, generation: settings.generation.clone(), reports })
}

#[cfg(test)]
mod tests {
    use maskcontrol_control::Preset;

    use super::*;

    #[test]
    fn row_names_say_what_departs_from_the_preset() {
        let accurate = OptimizationConfig::preset(Preset::Accurate);
        assert_eq!(control_row_name(true, &accurate, 10), "regularizer + accurate");
        assert_eq!(control_row_name(false, &OptimizationConfig { polish_iters: 0, ..accurate }, 10), "accurate, no polish");
        assert_eq!(control_row_name(true, &OptimizationConfig::off(), 1), "regularizer, 1 step");
        let fast = OptimizationConfig::preset(Preset::Fast);
        assert_eq!(
            control_row_name(false, &OptimizationConfig { polish_iters: 50, handover: Some(0.02), ..fast }, 4),
            "fast, polish 50 from 2.0 cm, 4 steps"
        );
    }

    #[test]
    fn merged_reports_keep_shared_rows_once_and_name_a_bad_file() {
        let row = |name: &str, protocol: &str| {
            serde_json::json!({"name": name, "protocol": protocol, "clips": 2, "repeats": 1, "fid": null,
                "r_precision_top1": null, "r_precision_top3": null, "matching_score": null, "diversity": null,
                "foot_skating_ratio": 0.1, "traj_err_50cm": 0.0, "loc_err_50cm": 0.0, "avg_err_m": 0.01, "seconds_per_sample": 1.0})
        };
        let a = serde_json::json!({"rows": [row("ground truth", "pelvis"), row("fast", "pelvis"), row("fast", "cross")]});
        let b = serde_json::json!({"rows": [row("ground truth", "pelvis"), row("accurate", "pelvis")]});
        let rows = merge_reports(&[("a".into(), a.to_string()), ("b".into(), b.to_string())]).unwrap();
        let names: Vec<(&str, &str)> = rows.iter().map(|r| (r.protocol.as_str(), r.name.as_str())).collect();
        assert_eq!(names, [("pelvis", "ground truth"), ("pelvis", "fast"), ("pelvis", "accurate"), ("cross", "fast")]);
        assert!(markdown_table(&rows).lines().count() == 6);
        let e = merge_reports(&[("odd.json".into(), "{}".into())]).unwrap_err().to_string();
        assert!(e.contains("odd.json") && e.contains("eval control"), "{e}");
    }
}
