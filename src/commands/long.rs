//! `generate` beyond one canvas: a body-part timeline (`--timeline`), a sequence of prompts
//! (`--text` repeated) or any motion longer than 196 frames, in overlapping windows.

use anyhow::{bail, Result};
use maskcontrol_data::fsutil::write_text_atomic;
use maskcontrol_data::humanml3d::{write_features, write_joints, FPS};
use maskcontrol_data::viewer;
use maskcontrol_pipeline::control_file::ControlInput;
use maskcontrol_pipeline::long::{equal_segments, LongMotion, LongRequest, OVERLAP};
use maskcontrol_pipeline::timeline::{Timeline, TimelineRequest};
use maskcontrol_pipeline::Generator;

use crate::backend::{self, Backend};
use crate::commands::generate::{print_realism, warn_about_control, GenerateArgs};
use maskcontrol_pipeline::report::markers;

pub fn run(a: &GenerateArgs, control: Option<ControlInput>, length: usize, backend: Option<Backend>) -> Result<()> {
    if a.repeats == 0 {
        bail!("--repeats must be at least 1");
    }
    let timeline = a.timeline.as_deref().map(Timeline::read).transpose()?;
    let config = a.sampler.config()?;
    let optimization = a.optimization.config()?;
    let length = match (&timeline, a.length) {
        (Some(t), Some(l)) if l != t.length => bail!("--length {l}: the timeline is {} frames long (its \"length\")", t.length),
        (Some(t), _) => t.length,
        (None, _) => length,
    };
    if let Some(c) = &control {
        c.check_length(length, &a.control.as_ref().map(|p| p.display().to_string()).unwrap_or_default())?;
    }
    let texts: Vec<String> = match (&timeline, a.text.is_empty(), control.as_ref().and_then(|c| c.text.clone())) {
        (Some(t), _, _) => t.tracks.iter().map(|t| t.text.clone()).collect(),
        (None, false, _) => a.text.iter().map(|t| t.trim().to_string()).collect(),
        (None, true, Some(t)) => vec![t],
        (None, true, None) => bail!("give --text (or a control file with a \"text\")"),
    };
    if texts.iter().any(String::is_empty) {
        bail!("--text must not be empty");
    }
    let device = backend::device(backend.unwrap_or(Backend::Cpu))?;
    let encoder = super::text_encoder_dir(a.text_encoder.clone())?;
    let start = std::time::Instant::now();
    let generator = Generator::load(&super::model_dir(a.model.clone())?, &encoder, &device)?;
    if let Some(c) = &control {
        warn_about_control(&generator, c, a.no_regularizer, &optimization);
    }
    let windows = maskcontrol_pipeline::long::plan_windows(length, &[], &generator.lengths(), OVERLAP).len() as u64;
    let per_window = optimization.planned_iterations(config.steps);
    let seeds: Vec<u64> = (0..a.repeats as u64).map(|r| a.seed + r).collect();
    let mut own: Vec<Vec<maskcontrol_motion::Joints>> = vec![];
    // Where each prompt's step-1 motion sits on the timeline: its span and its clock's shift.
    let mut placed: Vec<serde_json::Value> = vec![];
    let (motions, stitched): (Vec<LongMotion>, Vec<Option<maskcontrol_motion::Joints>>) = match &timeline {
        Some(t) => {
            let requests: Vec<TimelineRequest> = seeds
                .iter()
                .map(|s| TimelineRequest {
                    timeline: t.clone(),
                    control: control.clone(),
                    seed: *s,
                    pad: a.pad_frames,
                    mode: a.pad.into(),
                    pins: a.pins.into(),
                    final_text: a.final_text.into(),
                    align: a.align,
                })
                .collect();
            let bar = super::progress_bar(windows * per_window * 2, "optimisation iterations");
            let out = generator.generate_timelines(&requests, &config, !a.no_regularizer, &optimization, &mut |t| bar.inc(t.iterations))?;
            bar.finish_and_clear();
            own = out.iter().map(|m| m.prompts.iter().map(maskcontrol_motion::recover_from_ric).collect()).collect();
            placed = out
                .iter()
                .map(|m| {
                    let tracks = m.spans.iter().zip(&m.shifts).enumerate();
                    serde_json::json!(tracks
                        .map(|(k, (span, shift))| serde_json::json!({"track": k, "file": format!("prompt-{k}.npy"), "span": [span.start, span.end], "shift": shift}))
                        .collect::<Vec<_>>())
                })
                .collect();
            out.into_iter().map(|m| (m.motion, Some(m.stitched))).unzip()
        }
        None => {
            let requests: Vec<LongRequest> = seeds
                .iter()
                .map(|s| LongRequest {
                    frames: length,
                    segments: equal_segments(&texts, length),
                    control: control.clone().unwrap_or_default(),
                    seed: *s,
                })
                .collect();
            let bar = super::progress_bar(windows * per_window, "optimisation iterations");
            let out = generator.generate_long(&requests, &config, !a.no_regularizer, &optimization, &mut |t| bar.inc(t.iterations))?;
            bar.finish_and_clear();
            let n = out.len();
            (out, vec![None; n])
        }
    };
    let single = motions.len() == 1;
    let title = texts.join(" / ");
    for (i, (m, stitched)) in motions.iter().zip(&stitched).enumerate() {
        let dir = if single { a.out.clone() } else { a.out.join(format!("000-{i}")) };
        write_features(&dir.join("features.npy"), &m.features)?;
        write_joints(&dir.join("joints.npy"), &m.joints)?;
        if let Some(s) = stitched {
            // Step 2's motion, the naive stitching the final pass was steered towards.
            write_joints(&dir.join("stitched.npy"), s)?;
        }
        // Step 1's motion of each prompt alone, over its span and the pads around it.
        for (k, j) in own.get(i).into_iter().flatten().enumerate() {
            write_joints(&dir.join(format!("prompt-{k}.npy")), j)?;
        }
        if let Some(p) = placed.get(i) {
            // Frame t of the timeline shows frame t + shift - span[0] of prompt-K.npy.
            write_text_atomic(&dir.join("prompts.json"), &serde_json::to_string_pretty(p)?)?;
        }
        if a.bvh {
            super::export::write_bvh_file(&m.joints, &dir.join("motion.bvh"))?;
        }
        let report = control.as_ref().map(|_| &m.report);
        // The tracks (or the prompts' spans) as bars, the windows' joins as seams.
        let bands: Vec<viewer::Band> = match &timeline {
            Some(t) => t
                .tracks
                .iter()
                .map(|x| viewer::Band {
                    label: format!("{} ({})", x.text, x.parts.iter().map(|p| p.name()).collect::<Vec<_>>().join(", ")),
                    start: x.start,
                    end: x.end,
                })
                .collect(),
            None => {
                equal_segments(&texts, length).into_iter().map(|s| viewer::Band { label: s.text, start: s.start, end: s.end }).collect()
            }
        };
        let seams: Vec<usize> = m.windows.iter().skip(1).map(|w| w.start).collect();
        viewer::write_with(&dir.join("motion.html"), &m.joints, &title, FPS, &markers(control.as_ref(), report), &bands, &seams)?;
        if a.png {
            maskcontrol_data::picture::write_png(&dir.join("motion.png"), &m.joints, &markers(control.as_ref(), report))?;
        }
        if let (Some(path), Some(_)) = (&a.timeline, &timeline) {
            write_text_atomic(&dir.join("timeline.json"), &std::fs::read_to_string(path)?)?;
        }
        let windows: Vec<[usize; 2]> = m.windows.iter().map(|w| [w.start, w.end]).collect();
        write_text_atomic(&dir.join("windows.json"), &serde_json::to_string(&windows)?)?;
        write_text_atomic(&dir.join("report.json"), &m.report.to_json())?;
        if let Some(c) = &control {
            let r = &m.report.metrics;
            eprintln!(
                "{}: {} targets: mean error {:.2} cm, worst {:.2} cm",
                dir.display(),
                c.targets.len(),
                r.avg_err_m * 100.0,
                r.max_err_m * 100.0
            );
        }
        let pins: Vec<f64> = m.window_reports.iter().skip(1).map(|r| r.metrics.max_err_m * 100.0).collect();
        if !pins.is_empty() {
            eprintln!(
                "{}: {} windows; worst target of each later window (its pins over the {OVERLAP}-frame overlap included): {} cm",
                dir.display(),
                m.windows.len(),
                pins.iter().map(|e| format!("{e:.2}")).collect::<Vec<_>>().join(", ")
            );
        }
        print_realism(&dir, &m.joints);
    }
    println!(
        "{} motion(s) of {length} frames in {:.1} s -> {} (open {} in a browser)",
        motions.len(),
        start.elapsed().as_secs_f64(),
        a.out.display(),
        if single { a.out.join("motion.html").display().to_string() } else { a.out.join("000-0/motion.html").display().to_string() }
    );
    Ok(())
}
