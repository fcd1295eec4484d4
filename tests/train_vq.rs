//! Training the tokenizer end to end through the CLI, on a tiny config and real clips.

mod common;

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use common::*;
use maskcontrol_pipeline::ModelDir;

fn prepared_dataset(root: &Path) -> PathBuf {
    prepare_clips(root, &TRAINING_CLIPS)
}

fn tiny_config(root: &Path, dataset: &Path, out: &str, iterations: u64) -> PathBuf {
    let text = format!(
        r#"
[model]
preset = "tiny"

[data]
dataset = "{}"
window = 32
batch_size = 16
val_motions = 4

[optim]
lr = 2e-3
warmup_iters = 2

[run]
iterations = {iterations}
seed = 11
out = "{}"
checkpoint_every = 10
validate_every = 1000
log_every = 1
"#,
        dataset.display(),
        root.join(out).display()
    );
    let path = root.join(format!("{out}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn weights(run: &Path) -> Vec<Vec<f32>> {
    let device = Device::flex();
    let model = ModelDir::open(run).unwrap().load_vq(&device).unwrap();
    let mut out = Vec::new();
    for l in 0..model.num_quantizers() {
        out.push(model.codebook(l).into_data().convert::<f32>().try_into_vec::<f32>().unwrap());
    }
    let x = burn::tensor::Tensor::<3>::ones([1, 8, 16], &device);
    out.push(model.decode_latent(x).into_data().convert::<f32>().try_into_vec::<f32>().unwrap());
    out
}

#[test]
fn training_lowers_the_loss_and_resume_is_exact() {
    let root = tempfile::tempdir().unwrap();
    let dataset = prepared_dataset(root.path());

    // One uninterrupted run of 120 iterations.
    let config = tiny_config(root.path(), &dataset, "straight", 120);
    let o = maskcontrol(&["train", "vq", "--config", path_str(&config), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let run = root.path().join("straight");
    let l = losses(&run);
    assert_eq!(l.len(), 120);
    let first: f64 = l[..10].iter().sum::<f64>() / 10.0;
    let last: f64 = l[110..].iter().sum::<f64>() / 10.0;
    assert!(last < 0.85 * first, "loss did not fall: {first:.4} -> {last:.4}");
    for f in [
        "manifest.json",
        "vq.json",
        "vq.safetensors",
        "Mean.npy",
        "Std.npy",
        "train.toml",
        "checkpoint/state.json",
        "checkpoint/optimizer.bpk",
    ] {
        assert!(run.join(f).is_file(), "{f} missing");
    }

    // The same run, interrupted after 47 iterations and resumed.
    let config = tiny_config(root.path(), &dataset, "resumed", 120);
    let o = maskcontrol(&["train", "vq", "--config", path_str(&config), "--quiet", "--stop-after", "47"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let again = maskcontrol(&["train", "vq", "--config", path_str(&config), "--quiet"]);
    assert_clean_failure(&again, "--resume");
    let o = maskcontrol(&["train", "vq", "--config", path_str(&config), "--quiet", "--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let resumed = root.path().join("resumed");
    assert_eq!(losses(&resumed), l, "the loss curves differ");
    assert_eq!(weights(&resumed), weights(&run), "resumed weights differ from the uninterrupted run");

    // The trained tokenizer reconstructs a real clip and reports the error.
    let features = dataset.join("new_joint_vecs/dataset-2_walk_normal_001.npy");
    let joints = root.path().join("rec.npy");
    let decoded = root.path().join("rec-features.npy");
    let o = maskcontrol(&[
        "vq",
        "reconstruct",
        "--model",
        path_str(&run),
        "--features",
        path_str(&features),
        "--out",
        path_str(&joints),
        "--features-out",
        path_str(&decoded),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("MPJPE"), "{}", stdout(&o));
    // The decoded features are the ones the joints were recovered from, cropped to whole tokens.
    use maskcontrol_data::humanml3d::{read_features, read_joints};
    let (input, decoded, joints) = (read_features(&features).unwrap(), read_features(&decoded).unwrap(), read_joints(&joints).unwrap());
    assert_eq!(decoded.len(), input.len() / 4 * 4);
    let recovered = maskcontrol_motion::recover_from_ric(&decoded);
    assert_eq!(recovered.frames.len(), joints.frames.len());
    for (a, b) in recovered.frames.iter().flatten().zip(joints.frames.iter().flatten()) {
        assert!((0..3).all(|c| (a[c] - b[c]).abs() < 1e-5), "{a:?} vs {b:?}");
    }
    let e = maskcontrol(&["vq", "eval", "--model", path_str(&run), "--data", path_str(&dataset), "--split", "train"]);
    assert!(e.status.success() && stdout(&e).contains("perplexity"), "{}", stderr(&e));
}

#[test]
fn mismatched_and_truncated_checkpoints_are_refused() {
    let root = tempfile::tempdir().unwrap();
    let dataset = prepared_dataset(root.path());
    let config = tiny_config(root.path(), &dataset, "run", 2);
    let o = maskcontrol(&["train", "vq", "--config", path_str(&config), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let run = root.path().join("run");
    let features = dataset.join("new_joint_vecs/dataset-2_walk_normal_001.npy");
    let out = root.path().join("rec.npy");
    let reconstruct = |model: &Path| {
        maskcontrol(&["vq", "reconstruct", "--model", path_str(model), "--features", path_str(&features), "--out", path_str(&out)])
    };

    // A config of another size than the weights.
    let wrong = root.path().join("wrong");
    std::fs::create_dir_all(&wrong).unwrap();
    for f in ["manifest.json", "vq.safetensors", "Mean.npy", "Std.npy"] {
        std::fs::copy(run.join(f), wrong.join(f)).unwrap();
    }
    let config = std::fs::read_to_string(run.join("vq.json")).unwrap().replace("\"width\": 32", "\"width\": 48");
    std::fs::write(wrong.join("vq.json"), config).unwrap();
    assert_clean_failure(&reconstruct(&wrong), "does not match the model");
    assert_clean_failure(&reconstruct(&wrong), "vq.safetensors");

    // A truncated weight file.
    let bytes = std::fs::read(run.join("vq.safetensors")).unwrap();
    std::fs::write(wrong.join("vq.safetensors"), &bytes[..bytes.len() / 2]).unwrap();
    std::fs::copy(run.join("vq.json"), wrong.join("vq.json")).unwrap();
    assert_clean_failure(&reconstruct(&wrong), "vq.safetensors");

    // Not a model folder at all.
    assert_clean_failure(&reconstruct(&dataset), "not a model folder");
    assert!(!out.exists());
}

fn train_mpjpe(run: &Path, dataset: &Path) -> f64 {
    let o = maskcontrol(&["vq", "eval", "--model", path_str(run), "--data", path_str(dataset), "--split", "train"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    let value = out.split("MPJPE ").nth(1).and_then(|s| s.split(' ').next()).and_then(|s| s.parse().ok());
    value.unwrap_or_else(|| panic!("no MPJPE in {out}"))
}

/// Code ids of a real clip through the tokenizer in `run`.
fn clip_codes(run: &Path, dataset: &Path) -> Vec<i64> {
    let device = Device::flex();
    let dir = ModelDir::open(run).unwrap();
    let vq = dir.load_vq(&device).unwrap();
    let features = maskcontrol_data::humanml3d::Dataset::open(dataset).unwrap().features("dataset-2_walk_normal_001").unwrap();
    let frames = features.len() / 4 * 4;
    let flat = dir.normalizer().unwrap().normalize(&features).to_flat();
    let x = burn::tensor::Tensor::<3>::from_data(burn::tensor::TensorData::new(flat[..frames * 263].to_vec(), [1, frames, 263]), &device);
    vq.encode(x).into_data().convert::<i64>().try_into_vec::<i64>().unwrap()
}

#[test]
fn decoder_finetune_keeps_the_codes_and_lowers_the_error() {
    let root = tempfile::tempdir().unwrap();
    let dataset = prepared_dataset(root.path());
    let config = tiny_config(root.path(), &dataset, "base", 40);
    let o = maskcontrol(&["train", "vq", "--config", path_str(&config), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let base = root.path().join("base");

    let stage_two = |model_section: &str| {
        format!(
            r#"{model_section}
[data]
dataset = "{}"
window = 64
short_window = 32
long_window = 128
sampling = "frames"
batch_size = 16
val_motions = 4

[optim]
lr = 1e-3

[loss]
position_weight = 1.0

[finetune]
from = "{}"
decoder_only = true
dropout = 0.0
gumbel_temperature = 0.0
quantize_dropout = 0.0

[run]
iterations = 40
seed = 5
out = "{}"
checkpoint_every = 20
validate_every = 1000
log_every = 1
"#,
            dataset.display(),
            base.display(),
            root.path().join("tuned").display()
        )
    };
    // The model comes from the starting tokenizer: a [model] section is refused.
    let bad = root.path().join("bad.toml");
    std::fs::write(&bad, stage_two("[model]\npreset = \"tiny\"\n")).unwrap();
    assert_clean_failure(&maskcontrol(&["train", "vq", "--config", path_str(&bad), "--quiet"]), "remove [model]");
    std::fs::write(&bad, stage_two("").replace("short_window = 32", "short_window = 64")).unwrap();
    assert_clean_failure(&maskcontrol(&["train", "vq", "--config", path_str(&bad), "--quiet"]), "short_window must be");
    std::fs::write(&bad, stage_two("").replace("gumbel_temperature = 0.0", "gumbel_temperature = -1.0")).unwrap();
    assert_clean_failure(&maskcontrol(&["train", "vq", "--config", path_str(&bad), "--quiet"]), "gumbel_temperature must be 0 or more");
    std::fs::write(&bad, stage_two("").replace("long_window = 128", "long_window = 64")).unwrap();
    assert_clean_failure(&maskcontrol(&["train", "vq", "--config", path_str(&bad), "--quiet"]), "long_window must be");
    std::fs::write(&bad, stage_two("").replace("quantize_dropout = 0.0", "quantize_dropout = 1.5")).unwrap();
    assert_clean_failure(&maskcontrol(&["train", "vq", "--config", path_str(&bad), "--quiet"]), "quantize_dropout must be in [0, 1]");
    std::fs::write(&bad, stage_two("").replace("sampling = \"frames\"", "sampling = \"motions\"")).unwrap();
    assert_clean_failure(&maskcontrol(&["train", "vq", "--config", path_str(&bad), "--quiet"]), "sampling");

    let config = root.path().join("tuned.toml");
    std::fs::write(&config, stage_two("")).unwrap();
    let o = maskcontrol(&["train", "vq", "--config", path_str(&config), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let tuned = root.path().join("tuned");
    // The stage's overrides are part of the model config it saves.
    let saved = std::fs::read_to_string(tuned.join("vq.json")).unwrap();
    assert!(
        saved.contains("\"dropout\": 0.0")
            && saved.contains("\"gumbel_temperature\": 0.0")
            && saved.contains("\"quantize_dropout_prob\": 0.0"),
        "{saved}"
    );

    // --from runs the same stage again from its own output; the run folder records it.
    let again = root.path().join("again");
    let o = maskcontrol(&[
        "train",
        "vq",
        "--config",
        path_str(&config),
        "--from",
        path_str(&tuned),
        "--out",
        path_str(&again),
        "--iterations",
        "2",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let recorded = std::fs::read_to_string(again.join("train.toml")).unwrap();
    assert!(recorded.contains(&format!("from = \"{}\"", tuned.display())), "{recorded}");
    let plain = tiny_config(root.path(), &dataset, "plain", 2);
    assert_clean_failure(
        &maskcontrol(&["train", "vq", "--config", path_str(&plain), "--from", path_str(&tuned), "--quiet"]),
        "--from needs",
    );

    // Encoder and codebooks untouched, so the code ids are the same; the decoder changed.
    assert_eq!(clip_codes(&tuned, &dataset), clip_codes(&base, &dataset));
    let (w_base, w_tuned) = (weights(&base), weights(&tuned));
    let layers = w_base.len() - 1;
    assert_eq!(w_base[..layers], w_tuned[..layers], "codebooks changed");
    assert_ne!(w_base[layers], w_tuned[layers], "the decoder did not change");
    let (before, after) = (train_mpjpe(&base, &dataset), train_mpjpe(&tuned, &dataset));
    assert!(after < before, "fine-tuning the decoder did not lower the train MPJPE: {before:.1} -> {after:.1} mm");

    // A packed model keeps the records of both stages.
    let packed = root.path().join("packed");
    let o = maskcontrol(&["model", "pack", "--from", path_str(&base), "--from", path_str(&tuned), "--out", path_str(&packed)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read_to_string(packed.join("training/vq.toml")).unwrap().contains("decoder_only = true"));
    assert!(std::fs::read_to_string(packed.join("training/vq.base.toml")).unwrap().contains("preset = \"tiny\""));
    assert!(packed.join("training/vq.base.jsonl").is_file());
}
