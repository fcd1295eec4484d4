//! The transformers and generation, end to end through the CLI on tiny configs and real clips.

mod common;

use std::path::{Path, PathBuf};

use common::*;

/// A tiny tokenizer trained on `dataset` into `out`.
fn train_tokenizer(dataset: &Path, out: &Path, seed: u64) {
    let config = out.with_extension("toml");
    std::fs::write(
        &config,
        format!(
            "[model]\npreset = \"tiny\"\n[data]\ndataset = \"{}\"\nwindow = 32\nbatch_size = 8\n[optim]\nlr = 2e-3\n[run]\niterations = 20\nseed = {seed}\nout = \"{}\"\nlog_every = 5\n",
            dataset.display(),
            out.display()
        ),
    )
    .unwrap();
    let o = maskcontrol(&["train", "vq", "--config", path_str(&config), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// A prepared dataset and a tiny tokenizer trained on it.
fn setup(root: &Path) -> (PathBuf, PathBuf) {
    let dataset = prepare_clips(root, &TRAINING_CLIPS);
    let vq = root.join("vq");
    train_tokenizer(&dataset, &vq, 0);
    (dataset, vq)
}

fn transformer_config(root: &Path, dataset: &Path, vq: &Path, name: &str, out: &Path, iterations: u64) -> PathBuf {
    let path = root.join(format!("{name}.toml"));
    std::fs::write(
        &path,
        format!(
            "[model]\npreset = \"tiny\"\n[data]\ndataset = \"{}\"\nvq = \"{}\"\ntext_encoder = \"{}\"\nbatch_size = 16\nmin_frames = 16\n[optim]\nlr = 3e-3\nwarmup_iters = 5\n[run]\niterations = {iterations}\nseed = 5\nout = \"{}\"\nlog_every = 1\nvalidate_every = 1000\ncheckpoint_every = 1000\n",
            dataset.display(),
            vq.display(),
            text_encoder().display(),
            out.display()
        ),
    )
    .unwrap();
    path
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn transformers_learn_and_generation_is_deterministic() {
    let root = tempfile::tempdir().unwrap();
    let (dataset, vq) = setup(root.path());
    // One model folder gets both transformers (each run copies the tokenizer in).
    let model = root.path().join("model");
    let mmm = transformer_config(root.path(), &dataset, &vq, "mmm", &model.join("mmm-run"), 60);
    let o = maskcontrol(&["train", "mmm", "--config", path_str(&mmm), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let l = losses(&model.join("mmm-run"));
    let l_mmm = l.clone();
    assert!(mean(&l[50..]) < 0.9 * mean(&l[..10]), "masked transformer loss did not fall: {:.3} -> {:.3}", mean(&l[..10]), mean(&l[50..]));
    let residual = transformer_config(root.path(), &dataset, &model.join("mmm-run"), "residual", &model.join("full"), 60);
    let o = maskcontrol(&["train", "residual", "--config", path_str(&residual), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let l = losses(&model.join("full"));
    assert!(
        mean(&l[50..]) < 0.9 * mean(&l[..10]),
        "residual transformer loss did not fall: {:.3} -> {:.3}",
        mean(&l[..10]),
        mean(&l[50..])
    );
    // Pack the three runs into one model folder: each component and its training record come
    // from the run that trained it, though the later runs hold copies of the tokenizer.
    let full = model.join("packed");
    let o = maskcontrol(&[
        "model",
        "pack",
        "--from",
        path_str(&vq),
        "--from",
        path_str(&model.join("mmm-run")),
        "--from",
        path_str(&model.join("full")),
        "--out",
        path_str(&full),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let record = |name: &str| std::fs::read_to_string(full.join("training").join(format!("{name}.toml"))).unwrap();
    assert!(record("vq").contains("window = 32"), "{}", record("vq"));
    for (name, run) in [("mmm", "mmm-run"), ("residual", "full")] {
        let out = format!("out = \"{}\"", model.join(run).display());
        assert!(record(name).contains(&out), "{name}: {}", record(name));
    }
    let manifest = std::fs::read_to_string(full.join("manifest.json")).unwrap();
    assert!(!manifest.contains("\"trained\""), "{manifest}");
    // The packed folder carries the training data's licence and attribution.
    assert!(std::fs::read_to_string(full.join("LICENSE")).unwrap().starts_with("Attribution-NonCommercial 4.0 International"));
    assert!(std::fs::read_to_string(full.join("NOTICE.md")).unwrap().contains("Bandai Namco"));

    // A tokenizer trained again (another seed) has other codes: the transformers trained on the
    // first one are refused beside it, by `model pack` and by the trainers, with the reason.
    let vq2 = root.path().join("vq2");
    train_tokenizer(&dataset, &vq2, 9);
    let refused = model.join("refused");
    let o = maskcontrol(&[
        "model",
        "pack",
        "--from",
        path_str(&vq2),
        "--from",
        path_str(&model.join("mmm-run")),
        "--from",
        path_str(&model.join("full")),
        "--out",
        path_str(&refused),
    ]);
    assert_clean_failure(&o, "'mmm' was trained on tokenizer");
    assert!(stderr(&o).contains("retrain"), "{}", stderr(&o));
    assert!(!refused.exists(), "nothing written");
    let retrain = transformer_config(root.path(), &dataset, &vq2, "mmm2", &model.join("full"), 60);
    assert_clean_failure(
        &maskcontrol(&["train", "mmm", "--config", path_str(&retrain), "--quiet"]),
        "holds 'residual' trained on tokenizer",
    );
    let o =
        maskcontrol(&["train", "vq", "--config", path_str(&vq2.with_extension("toml")), "--out", path_str(&model.join("full")), "--quiet"]);
    assert_clean_failure(&o, "which a new tokenizer would orphan");

    // `[finetune] from` continues a masked transformer: it starts where the run ended (its first
    // losses near that run's last ones, far below a fresh start's), and only on its own tokenizer.
    let continued = |name: &str, tokenizer: &Path| {
        let path = transformer_config(root.path(), &dataset, tokenizer, name, &root.path().join(name), 10);
        let from = format!("[finetune]\nfrom = \"{}\"\n", model.join("mmm-run").display());
        std::fs::write(&path, std::fs::read_to_string(&path).unwrap().replace("[model]\npreset = \"tiny\"\n", &from)).unwrap();
        maskcontrol(&["train", "mmm", "--config", path_str(&path), "--quiet"])
    };
    let o = continued("mmm-continued", &vq);
    assert!(o.status.success(), "{}", stderr(&o));
    let (fresh, end, again) = (mean(&l_mmm[..5]), mean(&l_mmm[50..]), mean(&losses(&root.path().join("mmm-continued"))[..5]));
    assert!(again < 0.5 * (fresh + end), "did not start from the run: {again:.3} (fresh {fresh:.3}, the run's end {end:.3})");
    assert_clean_failure(&continued("mmm-other-tokenizer", &vq2), "trained on another tokenizer");

    let encoder = text_encoder();
    let generate = |out: &Path, extra: &[&str]| {
        let mut args = vec!["generate", "--model", path_str(&full), "--text-encoder", path_str(&encoder), "--out", path_str(out)];
        args.extend_from_slice(extra);
        maskcontrol(&args)
    };
    let a = root.path().join("a");
    let b = root.path().join("b");
    let o = generate(&a, &["--text", "a person waves the right hand", "--length", "80", "--seed", "3"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = generate(&b, &["--text", "a person waves the right hand", "--length", "80", "--seed", "3"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(a.join("joints.npy")).unwrap(), std::fs::read(b.join("joints.npy")).unwrap(), "same seed, different motion");
    assert!(a.join("motion.html").is_file() && a.join("features.npy").is_file());
    let joints = maskcontrol_data::humanml3d::read_joints(&a.join("joints.npy")).unwrap();
    assert_eq!(joints.len(), 80);

    // Every legal length, and guidance scales 0 and 4, through one prompts file.
    let prompts = root.path().join("prompts.txt");
    let lines: String = (40..=196).step_by(4).map(|n| format!("a person walks forward#{n}\n")).collect();
    std::fs::write(&prompts, lines).unwrap();
    for cfg in ["0", "4"] {
        let out = root.path().join(format!("all-{cfg}"));
        let o = generate(&out, &["--prompts", path_str(&prompts), "--cfg", cfg]);
        assert!(o.status.success(), "cfg {cfg}: {}", stderr(&o));
        for (k, n) in (40..=196).step_by(4).enumerate() {
            let j = maskcontrol_data::humanml3d::read_joints(&out.join(format!("{k:03}-0/joints.npy"))).unwrap();
            assert_eq!(j.len(), n, "length {n}");
        }
    }
    // An odd length is rounded with a warning.
    let c = root.path().join("c");
    let o = generate(&c, &["--text", "someone runs", "--length", "50"]);
    assert!(o.status.success() && stderr(&o).contains("rounded to 52"), "{}", stderr(&o));
    // Bad input: no model, a prompts file without lengths.
    let bad = root.path().join("bad.txt");
    std::fs::write(&bad, "a person walks\n").unwrap();
    assert_clean_failure(&generate(&c, &["--prompts", path_str(&bad)]), "caption#length");
    assert_clean_failure(
        &maskcontrol(&["generate", "--model", path_str(&dataset), "--text", "x", "--out", path_str(&c)]),
        "not a model folder",
    );
}

fn metric(run: &Path, name: &str) -> Vec<f64> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()[name].as_f64())
        .collect()
}

#[test]
fn the_regularizer_trains_on_a_frozen_base() {
    // The committed chain as the frozen base: a tiny tokenizer's decoder cannot place joints,
    // so no control loss could fall on it.
    let root = tempfile::tempdir().unwrap();
    let dataset = prepare_clips(root.path(), &TRAINING_CLIPS);
    // Validate on the training clips (ten clips leave the val split nearly empty). Whether the
    // branch learns control is measured on the full data (docs/results/regularizer.md), not in 20 iterations.
    std::fs::copy(dataset.join("train.txt"), dataset.join("val.txt")).unwrap();
    let base = repo().join("models/cpu");
    let config = |from: &Path, out: &Path| {
        let path = out.with_extension("toml");
        std::fs::write(
            &path,
            format!(
                "[model]\npreset = \"tiny\"\n[data]\ndataset = \"{}\"\nvq = \"{}\"\ntext_encoder = \"{}\"\nbatch_size = 8\nmin_frames = 16\n[control]\nmode = \"cross\"\n[loss]\nxent = 0.1\nctrl = 0.9\nguidance = 4.0\n[optim]\nlr = 3e-3\nwarmup_iters = 5\n[run]\niterations = 20\nseed = 5\nout = \"{}\"\nlog_every = 1\nvalidate_every = 20\ncheckpoint_every = 1000\n",
                dataset.display(),
                from.display(),
                text_encoder().display(),
                out.display()
            ),
        )
        .unwrap();
        path
    };
    let out = root.path().join("reg");
    let o = maskcontrol(&["train", "regularizer", "--config", path_str(&config(&base, &out)), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let l1 = metric(&out, "control_l1");
    assert!(l1.len() == 20 && l1.iter().all(|v| v.is_finite() && *v > 0.0), "{l1:?}");
    let val: Vec<f64> = std::fs::read_to_string(out.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["validation"]["control_l1_m"].as_f64())
        .collect();
    assert!(val.len() == 1 && val[0].is_finite() && val[0] > 0.0, "{val:?}");
    // The run folder is a complete model: the frozen base's weights unchanged, the branch
    // recorded against that base.
    assert_eq!(std::fs::read(out.join("mmm.safetensors")).unwrap(), std::fs::read(base.join("mmm.safetensors")).unwrap());
    let manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    // Trained under guidance, the folder reads the branch as that loss did (`once`).
    let reg_config: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("regularizer.json")).unwrap()).unwrap();
    assert_eq!(reg_config["guidance"], "once", "{reg_config}");
    let reg = &manifest["components"]["regularizer"];
    assert_eq!(reg["base"], manifest["components"]["mmm"]["sha256"], "{manifest}");
    assert!(reg["base"].as_str().is_some_and(|s| s.len() == 64));
    // A folder without a base is refused with the reason.
    let o = maskcontrol(&[
        "train",
        "regularizer",
        "--config",
        path_str(&config(&repo().join("models/cpu-tokenizer"), &root.path().join("reg2"))),
        "--quiet",
    ]);
    assert_clean_failure(&o, "has no 'mmm' component");
}
