//! Structure-aware fuzzing of the parsers that read user files: `.npy` arrays, BVH motion
//! capture (through the joint map to 22 joints and HumanML3D features), joint-map TOML,
//! training TOML, model manifests, safetensors weights and control files (JSON and dense npy).
//!
//! Inputs are real files from `../shared` and the repository, mutated the ways real files go
//! wrong: bit flips, truncation, deleted and repeated byte ranges, deleted and duplicated lines
//! (missing and repeated sections), numbers replaced by extreme ones (huge counts, NaN, -1),
//! and, in binary headers, length fields overwritten with huge values. Input `i` of a target is
//! a function of `(seed, target, i)` alone, so any finding can be replayed.
//!
//! A target may return errors (that is its job); it must never panic, abort, hang or allocate
//! without bound. [`run_in_process`] catches panics (the short version in the default tests);
//! the `maskcontrol-fuzz` command runs the targets in worker processes under a memory limit and
//! a per-input time limit, so aborts and hangs are found too.

use std::path::{Path, PathBuf};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A parser's entry point: reads the bytes, and may return an error but never panic.
type Parse = Box<dyn Fn(&[u8]) + Send + Sync>;

/// One parser under test.
pub struct Target {
    pub name: &'static str,
    /// Real, valid inputs that mutations start from.
    pub seeds: Vec<Vec<u8>>,
    /// Whether inputs are text (line and number mutations apply) or binary.
    pub text: bool,
    run: Parse,
    /// Keeps the target's scratch folder alive.
    _scratch: Option<tempfile::TempDir>,
}

impl Target {
    pub fn run(&self, input: &[u8]) {
        (self.run)(input)
    }

    /// Input `index` for `seed`: a seed file with 1 to 4 mutations.
    pub fn input(&self, seed: u64, index: u64) -> Vec<u8> {
        let salt = maskcontrol_data::captions::stable_hash(self.name);
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ salt ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        let mut bytes = self.seeds[rng.random_range(0..self.seeds.len())].clone();
        for _ in 0..rng.random_range(1..=4) {
            mutate(&mut bytes, self.text, &mut rng);
        }
        bytes
    }
}

/// Numbers that break parsers: counts too large for memory or for `usize`, negative, not finite.
const EXTREMES: [&str; 12] = [
    "0",
    "-1",
    "1000000000",
    "4294967295",
    "18446744073709551615",
    "99999999999999999999",
    "1e308",
    "-1e308",
    "NaN",
    "inf",
    "-0",
    "0.0000001",
];

fn mutate(bytes: &mut Vec<u8>, text: bool, rng: &mut ChaCha8Rng) {
    if bytes.is_empty() {
        bytes.extend_from_slice(b"0");
    }
    let n = bytes.len();
    let choices = if text { 10 } else { 6 };
    match rng.random_range(0..choices) {
        0 => {
            let i = rng.random_range(0..n);
            bytes[i] ^= 1 << rng.random_range(0..8);
        }
        1 => bytes.truncate(rng.random_range(0..n)),
        2 => {
            let (a, b) = range(n, rng);
            bytes.drain(a..b);
        }
        3 => {
            let (a, b) = range(n, rng);
            let copy = bytes[a..b].to_vec();
            let at = rng.random_range(0..=bytes.len());
            bytes.splice(at..at, copy);
        }
        4 => {
            let at = rng.random_range(0..=n);
            let junk: Vec<u8> = (0..rng.random_range(1..16)).map(|_| rng.random::<u8>()).collect();
            bytes.splice(at..at, junk);
        }
        5 => {
            // A length or count field in a binary header: one of the first 64 bytes onwards
            // overwritten by a huge little-endian integer.
            let at = rng.random_range(0..n.min(64));
            let value: u64 = [u64::MAX, u32::MAX as u64, 1 << 40, 1 << 31, 0][rng.random_range(0..5)];
            let width = [2, 4, 8][rng.random_range(0..3)];
            for (k, b) in value.to_le_bytes()[..width].iter().enumerate() {
                if let Some(slot) = bytes.get_mut(at + k) {
                    *slot = *b;
                }
            }
        }
        6 => replace_number(bytes, false, rng),
        9 => replace_number(bytes, true, rng),
        7 => {
            // A whole line repeated (a duplicated section or key) ...
            let lines = line_spans(bytes);
            let (a, b) = lines[rng.random_range(0..lines.len())];
            let copy = bytes[a..b].to_vec();
            bytes.splice(b..b, copy);
        }
        _ => {
            // ... or deleted (a missing one).
            let lines = line_spans(bytes);
            let (a, b) = lines[rng.random_range(0..lines.len())];
            bytes.drain(a..b);
        }
    }
}

fn range(n: usize, rng: &mut ChaCha8Rng) -> (usize, usize) {
    let a = rng.random_range(0..n);
    // Mostly short ranges, sometimes long ones.
    let scale = 1usize << rng.random_range(0..12);
    let len = rng.random_range(1..=(n - a).min(scale));
    (a, a + len)
}

/// `[start, end)` of every line, its newline included.
fn line_spans(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut start = 0;
    for (i, b) in bytes.iter().enumerate() {
        if *b == b'\n' {
            spans.push((start, i + 1));
            start = i + 1;
        }
    }
    if start < bytes.len() || spans.is_empty() {
        spans.push((start, bytes.len()));
    }
    spans
}

/// One of the numbers in the text replaced by an extreme one; with `keyed`, one on a line that
/// starts with a word (a count or setting: `Frames: 12`, `CHANNELS 6`, `batch_size = 32`),
/// where a wrong value does the most harm.
fn replace_number(bytes: &mut Vec<u8>, keyed: bool, rng: &mut ChaCha8Rng) {
    let keyed_lines: Vec<(usize, usize)> = line_spans(bytes)
        .into_iter()
        .filter(|(a, b)| bytes[*a..*b].iter().find(|c| !c.is_ascii_whitespace()).is_some_and(|c| c.is_ascii_alphabetic()))
        .collect();
    let on_keyed_line = |i: usize| keyed_lines.iter().any(|(a, b)| (*a..*b).contains(&i));
    let numbers: Vec<(usize, usize)> = {
        let mut spans = Vec::new();
        let mut i = 0;
        while i < bytes.len() {
            if bytes[i].is_ascii_digit() && (!keyed || on_keyed_line(i)) {
                let start = i;
                while i < bytes.len() && (bytes[i].is_ascii_digit() || bytes[i] == b'.') {
                    i += 1;
                }
                spans.push((start, i));
            } else {
                i += 1;
            }
        }
        spans
    };
    if numbers.is_empty() {
        return;
    }
    // Early numbers (counts in headers) matter most: pick among the first ones more often.
    let pick = if rng.random::<bool>() { rng.random_range(0..numbers.len().min(64)) } else { rng.random_range(0..numbers.len()) };
    let (a, b) = numbers[pick];
    let value = EXTREMES[rng.random_range(0..EXTREMES.len())];
    bytes.splice(a..b, value.bytes());
}

/// Where the seed files come from.
pub struct Sources {
    /// The repository (configs, committed models).
    pub repo: PathBuf,
    /// `../shared` (HumanML3D vectors, Bandai-Namco archives unpacked into `data/`).
    pub shared: PathBuf,
    /// The unpacked Bandai-Namco clips (`scripts/unpack-bandai.sh`).
    pub bandai: PathBuf,
}

impl Sources {
    /// The defaults beside this checkout.
    pub fn beside(repo: &Path) -> Self {
        Self { repo: repo.to_path_buf(), shared: repo.join("../shared"), bandai: repo.join("data/bandai-namco") }
    }
}

fn read(path: &Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| anyhow::anyhow!("{}: cannot read fuzz seed: {e}", path.display()))
}

/// The first `frames` frame lines of a BVH file (and the header), so that one input is quick.
fn short_bvh(text: &str, frames: usize) -> Vec<u8> {
    let mut out = String::new();
    let mut in_motion = false;
    let mut kept = 0;
    for line in text.lines() {
        if line.trim_start().starts_with("Frames:") {
            out.push_str(&format!("Frames: {frames}\n"));
            in_motion = true;
            continue;
        }
        if in_motion && !line.trim_start().starts_with("Frame Time") {
            if kept == frames {
                break;
            }
            kept += 1;
        }
        out.push_str(line);
        out.push('\n');
    }
    out.into_bytes()
}

fn files_under(dir: &Path, ext: &str, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            files_under(&p, ext, out);
        } else if p.extension().is_some_and(|x| x == ext) {
            out.push(p);
        }
    }
}

/// Every `.ext` file under `dirs`, in a fixed order (so that input indices replay).
fn sorted_files(dirs: &[PathBuf], ext: &str) -> Vec<PathBuf> {
    let mut paths = Vec::new();
    for dir in dirs {
        files_under(dir, ext, &mut paths);
    }
    paths.sort();
    paths
}

/// The contents of every `.ext` file under `dirs`, as seeds.
fn seeds_under(dirs: &[PathBuf], ext: &str) -> anyhow::Result<Vec<Vec<u8>>> {
    sorted_files(dirs, ext).iter().map(|p| read(p)).collect()
}

/// Every target, with its seeds. Some build a tiny model folder in a scratch directory.
pub fn targets(sources: &Sources) -> anyhow::Result<Vec<Target>> {
    Ok(vec![
        npy(sources)?,
        bvh(sources)?,
        joint_map(sources)?,
        training_toml(sources)?,
        manifest(sources)?,
        safetensors(sources)?,
        control(sources)?,
    ])
}

/// The targets named `name` (`all` for every one).
pub fn select(sources: &Sources, name: &str) -> anyhow::Result<Vec<Target>> {
    let all = targets(sources)?;
    if name == "all" {
        return Ok(all);
    }
    let names: Vec<&str> = all.iter().map(|t| t.name).collect();
    let picked: Vec<Target> = all.into_iter().filter(|t| t.name == name).collect();
    anyhow::ensure!(!picked.is_empty(), "no fuzz target '{name}' (targets: {}, all)", names.join(", "));
    Ok(picked)
}

fn npy(s: &Sources) -> anyhow::Result<Target> {
    let dir = s.shared.join("data/humanml3d-samples");
    let mut seeds = Vec::new();
    for name in ["Mean.npy", "012314_new_joints.npy", "t2m_std.npy"] {
        seeds.push(read(&dir.join(name))?);
    }
    // A few frames of a real feature file, in float32 and float64, so that inputs stay small.
    let features = maskcontrol_data::npy::read(&dir.join("012314_new_joint_vecs.npy"))?;
    let tmp = tempfile::tempdir()?;
    for (i, width) in [4, 8].into_iter().enumerate() {
        let path = tmp.path().join(format!("{i}.npy"));
        let rows = &features.data[..3 * 263];
        if width == 4 {
            maskcontrol_data::npy::write_f32(&path, &[3, 263], rows)?;
        } else {
            maskcontrol_data::npy::write_f64(&path, &[3, 263], &rows.iter().map(|v| *v as f64).collect::<Vec<_>>())?;
        }
        seeds.push(read(&path)?);
    }
    Ok(Target {
        name: "npy",
        seeds,
        text: false,
        run: Box::new(|bytes| {
            let _ = maskcontrol_data::npy::parse(bytes);
        }),
        _scratch: None,
    })
}

fn bvh(s: &Sources) -> anyhow::Result<Target> {
    let clips = sorted_files(&[s.bandai.join("dataset")], "bvh");
    anyhow::ensure!(!clips.is_empty(), "{}: no BVH clips (run scripts/unpack-bandai.sh)", s.bandai.display());
    let step = (clips.len() / 6).max(1);
    let mut seeds: Vec<Vec<u8>> = Vec::new();
    for clip in clips.iter().step_by(step).take(6) {
        let text = String::from_utf8_lossy(&read(clip)?).into_owned();
        seeds.push(short_bvh(&text, 12));
    }
    let maps: Vec<maskcontrol_data::jointmap::JointMap> = maskcontrol_data::jointmap::PRESETS
        .iter()
        .map(|(n, _)| maskcontrol_data::jointmap::JointMap::preset(n).expect("presets parse"))
        .collect();
    Ok(Target {
        name: "bvh",
        seeds,
        text: true,
        run: Box::new(move |bytes| {
            let text = String::from_utf8_lossy(bytes);
            if let Ok(bvh) = maskcontrol_data::bvh::Bvh::parse(&text) {
                if bvh.num_frames() <= 400 {
                    let _ = bvh.global_positions();
                }
            }
            // The whole conversion of a clip, as `prepare bvh` runs it.
            if let Ok((joints, fps)) = maskcontrol_data::prepare::map_clip(&text, &maps[0]) {
                if let Ok(resampled) = maskcontrol_motion::retarget::resample(&joints, fps, 20.0) {
                    if resampled.len() >= 2 && resampled.len() <= 400 {
                        let _ = maskcontrol_motion::process::process(&resampled, &Default::default());
                    }
                }
            }
        }),
        _scratch: None,
    })
}

fn joint_map(s: &Sources) -> anyhow::Result<Target> {
    let seeds = seeds_under(&[s.repo.join("configs/bvh")], "toml")?;
    Ok(Target {
        name: "joint-map",
        seeds,
        text: true,
        run: Box::new(|bytes| {
            let _ = maskcontrol_data::jointmap::JointMap::from_toml(&String::from_utf8_lossy(bytes));
        }),
        _scratch: None,
    })
}

fn training_toml(s: &Sources) -> anyhow::Result<Target> {
    let seeds = seeds_under(&[s.repo.join("configs/cpu"), s.repo.join("configs/paper")], "toml")?;
    Ok(Target {
        name: "training-toml",
        seeds,
        text: true,
        run: Box::new(|bytes| {
            let text = String::from_utf8_lossy(bytes);
            let _ = maskcontrol_train::vq::VqTrainConfig::parse(&text, "fuzz");
            let _ = maskcontrol_train::transformers::T2mTrainConfig::parse(&text, "fuzz");
            let _ = maskcontrol_train::regularizer::RegularizerTrainConfig::parse(&text, "fuzz");
        }),
        _scratch: None,
    })
}

/// Control inputs for `generate --control`: the JSON files of `examples/control`, and dense
/// `[frames, 22, 3]` arrays (NaN = uncontrolled) through the npy parser.
fn control(s: &Sources) -> anyhow::Result<Target> {
    use maskcontrol_pipeline::control_file::ControlInput;
    let mut seeds = seeds_under(&[s.repo.join("examples/control")], "json")?;
    let tmp = tempfile::tempdir()?;
    let path = tmp.path().join("dense.npy");
    let mut dense = vec![f32::NAN; 4 * 22 * 3];
    dense[..3].copy_from_slice(&[0.0, 0.95, 0.0]);
    maskcontrol_data::npy::write_f32(&path, &[4, 22, 3], &dense)?;
    seeds.push(read(&path)?);
    Ok(Target {
        name: "control",
        seeds,
        text: true,
        run: Box::new(|bytes| {
            if bytes.starts_with(b"\x93NUMPY") {
                if let Ok(a) = maskcontrol_data::npy::parse(bytes) {
                    let _ = ControlInput::from_dense(&a.shape, &a.data, "fuzz");
                }
            } else if let Ok(c) = ControlInput::from_json(&String::from_utf8_lossy(bytes), "fuzz") {
                // What generation does with a parsed input.
                let _ = c.check_length(196, "fuzz");
                let _ = c.shifted(c.start_offset()).dense(196);
                let _ = c.to_json();
            }
        }),
        _scratch: None,
    })
}

/// A tiny model folder (tokenizer and masked transformer) in a scratch directory.
fn tiny_model_folder() -> anyhow::Result<tempfile::TempDir> {
    use maskcontrol_pipeline::model_dir::{write_component, ModelDir};
    let dir = tempfile::tempdir()?;
    let device = burn::tensor::Device::flex();
    let normalizer = maskcontrol_motion::Normalizer::new(vec![0.0; 263], vec![1.0; 263]).expect("valid statistics");
    let vq_config = maskcontrol_rvq::RvqVaeConfig::tiny();
    write_component(dir.path(), &vq_config, &vq_config.init(&device), &normalizer, None, None)?;
    let tokenizer = ModelDir::open(dir.path())?.tokenizer_ref()?;
    let config = maskcontrol_mmm::MaskTransformerConfig::tiny();
    write_component(dir.path(), &config, &config.init(&device), &normalizer, None, Some(tokenizer))?;
    Ok(dir)
}

fn manifest(s: &Sources) -> anyhow::Result<Target> {
    let scratch = tiny_model_folder()?;
    let mut seeds = vec![read(&scratch.path().join("manifest.json"))?];
    for m in ["models/cpu/manifest.json", "models/cpu-tokenizer/manifest.json"] {
        seeds.push(read(&s.repo.join(m))?);
    }
    let root = scratch.path().to_path_buf();
    Ok(Target {
        name: "manifest",
        seeds,
        text: true,
        run: Box::new(move |bytes| {
            use maskcontrol_pipeline::model_dir::ModelDir;
            let path = root.join("manifest.json");
            if std::fs::write(&path, bytes).is_err() {
                return;
            }
            let Ok(dir) = ModelDir::open(&root) else { return };
            let _ = dir.check_consistency();
            let _ = dir.verify_files();
            let _ = dir.normalizer();
            let device = burn::tensor::Device::flex();
            let _ = dir.load::<maskcontrol_rvq::RvqVae>(&device);
            let _ = dir.load::<maskcontrol_mmm::MaskTransformer>(&device);
        }),
        _scratch: Some(scratch),
    })
}

fn safetensors(_: &Sources) -> anyhow::Result<Target> {
    let scratch = tiny_model_folder()?;
    let seeds = vec![read(&scratch.path().join("vq.safetensors"))?, read(&scratch.path().join("mmm.safetensors"))?];
    let path = scratch.path().join("fuzzed.safetensors");
    Ok(Target {
        name: "safetensors",
        seeds,
        text: false,
        run: Box::new(move |bytes| {
            if std::fs::write(&path, bytes).is_err() {
                return;
            }
            let device = burn::tensor::Device::flex();
            let vq = maskcontrol_rvq::RvqVaeConfig::tiny().init(&device);
            let _ = maskcontrol_pipeline::weights::load_weights(vq, &path);
            let mmm = maskcontrol_mmm::MaskTransformerConfig::tiny().init(&device);
            let _ = maskcontrol_pipeline::weights::load_weights(mmm, &path);
        }),
        _scratch: Some(scratch),
    })
}

/// What [`run_in_process`] found.
#[derive(Debug, Default)]
pub struct Findings {
    pub inputs: u64,
    /// `(index, panic message)`.
    pub panics: Vec<(u64, String)>,
    /// `(index, milliseconds)` of inputs slower than the limit.
    pub slow: Vec<(u64, u128)>,
}

/// Run inputs `range` of `target` in this process, catching panics (aborts end the process:
/// the command runs workers for that).
pub fn run_in_process(target: &Target, seed: u64, range: std::ops::Range<u64>, slow_ms: u128) -> Findings {
    let mut findings = Findings::default();
    for index in range {
        let input = target.input(seed, index);
        let start = std::time::Instant::now();
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| target.run(&input)));
        let ms = start.elapsed().as_millis();
        if let Err(payload) = outcome {
            let message = payload
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "a panic".into());
            findings.panics.push((index, message));
        }
        if ms > slow_ms {
            findings.slow.push((index, ms));
        }
        findings.inputs += 1;
    }
    findings
}

/// Run every file in `dir` (found crashes kept as regression inputs) through `target`.
pub fn run_files(target: &Target, dir: &Path) -> Vec<(PathBuf, String)> {
    let mut paths = Vec::new();
    if let Ok(entries) = std::fs::read_dir(dir) {
        paths.extend(entries.flatten().map(|e| e.path()).filter(|p| p.is_file()));
    }
    paths.sort();
    let mut failures = Vec::new();
    for path in paths {
        let Ok(bytes) = std::fs::read(&path) else { continue };
        if let Err(payload) = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| target.run(&bytes))) {
            let message = payload.downcast_ref::<String>().cloned().unwrap_or_else(|| "a panic".into());
            failures.push((path, message));
        }
    }
    failures
}
