//! Helpers for the integration tests: where the shared data is, and running the CLI.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::OnceLock;

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `../shared` beside the checkout (or `MASKCONTROL_SHARED`).
pub fn shared() -> PathBuf {
    let dir = std::env::var_os("MASKCONTROL_SHARED").map(PathBuf::from).unwrap_or_else(|| repo().join("../shared"));
    assert!(dir.join("data").is_dir(), "shared data not found at {} (set MASKCONTROL_SHARED)", dir.display());
    dir
}

/// The sentence encoder `scripts/setup-text-encoder.sh` installs.
pub fn text_encoder() -> PathBuf {
    let dir = repo().join(maskcontrol_pipeline::text::DEFAULT_DIR);
    assert!(dir.join("model.safetensors").is_file(), "run scripts/setup-text-encoder.sh");
    dir
}

pub fn humanml3d_sample(name: &str) -> PathBuf {
    shared().join("data/humanml3d-samples").join(name)
}

/// The unpacked Bandai-Namco archives (`scripts/unpack-bandai.sh` puts them there).
pub fn bandai() -> PathBuf {
    let dir = std::env::var_os("MASKCONTROL_BANDAI").map(PathBuf::from).unwrap_or_else(|| repo().join("data/bandai-namco"));
    assert!(dir.join("dataset").is_dir(), "unpacked Bandai-Namco clips not found at {} (run scripts/unpack-bandai.sh)", dir.display());
    dir
}

pub fn bandai_clip(name: &str) -> PathBuf {
    let n = if name.starts_with("dataset-1") { 1 } else { 2 };
    bandai().join(format!("dataset/Bandai-Namco-Research-Motiondataset-{n}/data/{name}.bvh"))
}

pub fn maskcontrol(args: &[&str]) -> Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_maskcontrol")).args(args).output().expect("run maskcontrol")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A failure with a one-line `error:` message (no panic, no backtrace) that names `needle`.
pub fn assert_clean_failure(o: &Output, needle: &str) {
    let err = stderr(o);
    assert!(!o.status.success(), "expected failure, got success; stderr: {err}");
    assert!(err.starts_with("error: "), "not a clean error: {err}");
    assert!(!err.contains("panicked") && !err.contains("internal error"), "panic: {err}");
    assert!(err.contains(needle), "error does not mention {needle:?}: {err}");
}

pub fn path_str(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// Real clips of varied content, enough for a train split: for the training tests.
pub const TRAINING_CLIPS: [&str; 10] = [
    "dataset-2_walk_normal_001",
    "dataset-2_walk_active_005",
    "dataset-2_run_normal_032",
    "dataset-2_wave-left-hand_normal_013",
    "dataset-2_wave-right-hand_active_013",
    "dataset-2_raise-up-right-hand_normal_031",
    "dataset-2_raise-up-left-hand_elderly_009",
    "dataset-2_walk-turn-left_normal_003",
    "dataset-1_bow_active_001",
    "dataset-1_slash_normal_001",
];

/// `clips` converted by `maskcontrol prepare bvh --mirror` into `<root>/ds`.
pub fn prepare_clips(root: &Path, clips: &[&str]) -> PathBuf {
    let input = root.join("bvh");
    std::fs::create_dir_all(&input).unwrap();
    for c in clips {
        std::fs::copy(bandai_clip(c), input.join(format!("{c}.bvh"))).unwrap();
    }
    let out = root.join("ds");
    let o = maskcontrol(&["prepare", "bvh", "--input", path_str(&input), "--out", path_str(&out), "--mirror"]);
    assert!(o.status.success(), "{}", stderr(&o));
    out
}

/// The whole Bandai-Namco dataset as `scripts/prepare-bandai.sh` builds it (mirrored), for the
/// tests that read a whole split: prepared once per build of the binary into cargo's temporary
/// folder under target/ (760 MB), where later runs find it. A temporary directory held by a
/// static was never removed: statics are not dropped, and every test run left a copy behind.
pub fn full_dataset() -> &'static Path {
    static DATASET: OnceLock<PathBuf> = OnceLock::new();
    DATASET.get_or_init(|| {
        let bin = Path::new(env!("CARGO_BIN_EXE_maskcontrol"));
        let built = std::fs::metadata(bin).and_then(|m| m.modified()).expect("the maskcontrol binary's time");
        let stamp = built.duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos();
        let root = Path::new(env!("CARGO_TARGET_TMPDIR"));
        let data = root.join(format!("bandai-namco-hml-{stamp}"));
        if data.join("prepare.json").exists() {
            return data;
        }
        // Copies for other builds are stale, and so is what an interrupted run left half-written.
        for entry in std::fs::read_dir(root).unwrap().flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with("bandai-namco-hml-") || name.starts_with("partial-") {
                let _ = std::fs::remove_dir_all(entry.path());
            }
        }
        let partial = root.join(format!("partial-{}", std::process::id()));
        let o = maskcontrol(&[
            "prepare",
            "bvh",
            "--input",
            path_str(&bandai()),
            "--preset",
            "bandai-namco",
            "--mirror",
            "--out",
            path_str(&partial.join("bandai-namco-hml")),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        std::fs::rename(partial.join("bandai-namco-hml"), &data).unwrap();
        let _ = std::fs::remove_dir_all(&partial);
        data
    })
}

/// The `loss` of every line of a run's `metrics.jsonl` that has one.
pub fn losses(run: &Path) -> Vec<f64> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["loss"].as_f64())
        .collect()
}
