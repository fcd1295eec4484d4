//! Evaluation: `train evaluator` on a tiny config and real clips; the committed tokenizer and
//! evaluator on the whole real test split (prepared once for both), the evaluator beside the
//! negative controls that must score clearly lower; figures and tables from committed reports.

mod common;

use std::path::{Path, PathBuf};

use common::*;

fn config(root: &Path, dataset: &Path, out: &Path, temperature: f64) -> PathBuf {
    let path = root.join("evaluator.toml");
    std::fs::write(
        &path,
        format!(
            "[model]\npreset = \"tiny\"\ntext_dim = 384\n[data]\ndataset = \"{}\"\ntext_encoder = \"{}\"\nbatch_size = 8\nmin_frames = 16\n[loss]\ntemperature = {temperature}\n[optim]\nlr = 3e-3\nwarmup_iters = 2\n[run]\niterations = 30\nseed = 5\nout = \"{}\"\nlog_every = 1\nvalidate_every = 30\ncheckpoint_every = 1000\n",
            path_str(dataset),
            path_str(&text_encoder()),
            path_str(out)
        ),
    )
    .unwrap();
    path
}

#[test]
fn the_evaluator_trains_into_a_model_folder() {
    let root = tempfile::tempdir().unwrap();
    let dataset = prepare_clips(root.path(), &TRAINING_CLIPS);
    let out = root.path().join("run");
    let bad = config(root.path(), &dataset, &out, 0.0);
    assert_clean_failure(&maskcontrol(&["train", "evaluator", "--config", path_str(&bad), "--quiet"]), "temperature");
    let good = config(root.path(), &dataset, &out, 0.1);
    let o = maskcontrol(&["train", "evaluator", "--config", path_str(&good), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert!(manifest["components"]["evaluator"].is_object(), "{manifest}");
    let losses: Vec<f64> = std::fs::read_to_string(out.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok()?["loss"].as_f64())
        .collect();
    let (first, last) = (losses[..5].iter().sum::<f64>() / 5.0, losses[losses.len() - 5..].iter().sum::<f64>() / 5.0);
    assert!(last < first * 0.8, "contrastive loss {first:.3} -> {last:.3}");
}

/// Issue 3's figure: the committed `cpu` tokenizer (`models/cpu-tokenizer`) reconstructs the
/// real Bandai-Namco test split within 50 mm global MPJPE.
#[test]
fn committed_cpu_tokenizer_is_within_50_mm_on_the_test_split() {
    let root = tempfile::tempdir().unwrap();
    let data = full_dataset();
    let json = root.path().join("eval.json");
    let model = repo().join("models/cpu-tokenizer");
    let o =
        maskcontrol(&["vq", "eval", "--model", path_str(&model), "--data", path_str(data), "--split", "test", "--json", path_str(&json)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let eval: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(eval["motions"], 964, "the test split changed");
    let mpjpe = eval["mpjpe_mm"].as_f64().unwrap();
    assert!(mpjpe <= 50.0, "test-split global MPJPE {mpjpe:.2} mm, above issue 3's 50 mm");
    // The figure docs/results/tokenizer.md records for these weights (deterministic on one backend): a change
    // here means the data preparation or the decoding changed.
    assert!((mpjpe - 46.42).abs() < 0.2, "test-split global MPJPE {mpjpe:.2} mm, docs/results/tokenizer.md records 46.42 mm");
    let used: Vec<f64> = eval["usage"].as_array().unwrap().iter().map(|u| u["used"].as_f64().unwrap()).collect();
    assert_eq!(used.len(), 6);
    assert!(used.iter().all(|u| *u > 0.9), "codebook usage {used:?}");
}

#[test]
fn committed_evaluator_on_the_test_split_ground_truth() {
    let root = tempfile::tempdir().unwrap();
    let data = full_dataset();
    let model = repo().join("models/cpu");
    let (encoder, json) = (text_encoder(), root.path().join("report.json"));
    // `maskcontrol eval <what> --model models/cpu --data <data> ... --json <file>`, read back.
    let eval = |what: &str, more: &[&str]| -> serde_json::Value {
        let mut args = vec!["eval", what, "--model", path_str(&model), "--data", path_str(data)];
        args.extend(["--text-encoder", path_str(&encoder), "--json", path_str(&json)]);
        args.extend(more);
        let o = maskcontrol(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
    };
    let r = eval("text-motion", &["--split", "test"]);
    let get = |row: &str, key: &str| r[row][key].as_f64().unwrap_or_else(|| panic!("{row}.{key} in {r}"));
    assert!(r["motions"].as_u64().unwrap() >= 640, "{r}");
    // Chance in batches of 32 is 3/32 = 0.094 for top-3.
    assert!(get("ground_truth", "r_precision_top3") > 0.8, "{r}");
    assert!(get("ground_truth", "fid").abs() < 1e-6, "{r}");
    assert!(get("shuffled_captions", "r_precision_top3") < 0.2, "{r}");
    // The mean pose held for each clip's length: only the length tells the clips apart.
    assert!(get("mean_motion", "r_precision_top3") < 0.3, "{r}");
    assert!(get("mean_motion", "fid") > 0.5, "{r}");
    assert!(get("ground_truth", "matching_score") < get("shuffled_captions", "matching_score"), "{r}");

    // The Logits Regularizer's floor (`--true-base`): each clip's own base-layer codes under
    // generated residual layers follow its pelvis far closer than the base does (130 val clips,
    // every frame a target: 0.20 m against 0.45 at one step); codes from another clip, or out
    // of step with the targets, would not.
    let r = eval(
        "control",
        &[
            "--split",
            "test",
            "--clips",
            "16",
            "--protocol",
            "pelvis",
            "--density",
            "100%",
            "--preset",
            "off",
            "--steps",
            "1",
            "--body-iters",
            "0",
            "--true-base",
        ],
    );
    let err = |name: &str| row_value(&r, name, "avg_err_m");
    let (floor, base) = (err("true base codes, no body stage"), err("base, 1 step"));
    assert!(floor < 0.6 * base && floor < 0.35, "true base codes {floor} m against the base's {base} m");

    // The committed branch steers new motions under the default sampler (CFG 4, guidance `once`),
    // alone and without the body stage: measured 0.238 m against the base's 0.289 (0.82x) on these
    // 16 clips; an untrained branch is the base exactly (1.0x), the branch before 0.88x on 200.
    let r = eval("control", &["--split", "test", "--clips", "16", "--protocol", "pelvis", "--preset", "off", "--body-iters", "0"]);
    let err = |name: &str| row_value(&r, name, "avg_err_m");
    let (steered, base) = (err("regularizer"), err("base"));
    assert!(steered < 0.9 * base, "the regularizer alone {steered} m against the base's {base} m");

    // The physical text checks on the same data: prompts no training caption contains, the
    // real clips pass the marks taken from the train split, and the model beats both negative
    // controls clearly (measured: 57 % against 3 % and 20 %; ground truth 92 %).
    let r = eval("text-checks", &["--seeds", "3"]);
    let rate = |name: &str| row_value(&r, name, "pass_rate");
    assert!(r["rows"][0]["results"].as_array().unwrap().iter().all(|p| p["in_training_captions"] == false), "{r}");
    assert!(r["ground_truth_pass_rate"].as_f64().unwrap() >= 0.8, "{r}");
    let (model_rate, shuffled, no_text) = (rate("model"), rate("shuffled prompts"), rate("no text (guidance scale 0)"));
    assert!(model_rate >= 0.4 && model_rate >= shuffled.max(no_text) + 0.2, "model {model_rate}, shuffled {shuffled}, no text {no_text}");
}

/// `field` of the row called `name` in an evaluation report's `rows`.
fn row_value(report: &serde_json::Value, name: &str, field: &str) -> f64 {
    let rows = report["rows"].as_array().unwrap_or_else(|| panic!("no rows in {report}"));
    let row = rows.iter().find(|row| row["name"] == name).unwrap_or_else(|| panic!("no row {name} in {report}"));
    row[field].as_f64().unwrap_or_else(|| panic!("no {field} in row {name}"))
}

/// `plot` on the committed reports: a PNG of the expected size; a report missing a row's
/// figures is refused with its name and leaves no picture behind.
#[test]
fn plot_draws_the_committed_reports_and_refuses_a_broken_one() {
    let dir = tempfile::tempdir().unwrap();
    let results = repo().join("docs/results");
    let png_size = |path: &Path| {
        let bytes = std::fs::read(path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{} is a PNG", path.display());
        let be = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
        (be(16), be(20))
    };
    let tradeoff = dir.path().join("tradeoff.png");
    let fast = results.join("control-fast-test.json");
    let balanced = results.join("control-balanced-test.json");
    let o = maskcontrol(&[
        "plot",
        "tradeoff",
        path_str(&fast),
        path_str(&balanced),
        "--protocol",
        "pelvis,cross",
        "--out",
        path_str(&tradeoff),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(png_size(&tradeoff).0, 2 * 720, "two panels side by side");
    let convergence = dir.path().join("convergence.png");
    let o = maskcontrol(&["plot", "convergence", path_str(&results.join("convergence-val.json")), "--out", path_str(&convergence)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(png_size(&convergence), (2 * 720, 2 * 540 + 40), "error and share panels for pelvis and cross");
    let o = maskcontrol(&["plot", "convergence", path_str(&results.join("convergence-lbfgs-val.json")), "--out", path_str(&convergence)]);
    assert!(o.status.success(), "L-BFGS and AdamW curves together: {}", stderr(&o));

    let broken = dir.path().join("broken.json");
    std::fs::write(&broken, r#"{"rows": [{"name": "fast", "protocol": "pelvis"}]}"#).unwrap();
    let out = dir.path().join("broken.png");
    let o = maskcontrol(&["plot", "tradeoff", path_str(&broken), "--out", path_str(&out)]);
    assert_clean_failure(&o, "broken.json");
    assert!(!out.exists());
    let o = maskcontrol(&["plot", "convergence", path_str(&fast), "--out", path_str(&out)]);
    assert_clean_failure(&o, "control-fast-test.json");
}

/// `eval table` on two committed reports: one table grouped by protocol, the ground-truth row
/// the two share once per protocol; a file that is no report is refused by name.
#[test]
fn eval_table_merges_committed_reports() {
    let dir = tempfile::tempdir().unwrap();
    let results = repo().join("docs/results");
    let (off, fast) = (results.join("full-table-test-off.json"), results.join("full-table-test-fast.json"));
    let out = dir.path().join("table.md");
    let o = maskcontrol(&["eval", "table", path_str(&off), path_str(&fast), "--out", path_str(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = std::fs::read_to_string(&out).unwrap();
    let rows: Vec<&str> = table.lines().skip(2).collect();
    // Per protocol: ground truth, regularizer, base (off), regularizer + fast.
    assert_eq!(rows.len(), 8 * 4, "{table}");
    assert!(rows[0].starts_with("| pelvis | ground truth |") && rows[3].starts_with("| pelvis | regularizer + fast |"), "{table}");
    assert_eq!(rows.iter().filter(|r| r.contains("| ground truth |")).count(), 8, "{table}");
    let broken = dir.path().join("broken.json");
    std::fs::write(&broken, "{\"rows\": 3}").unwrap();
    let o = maskcontrol(&["eval", "table", path_str(&off), path_str(&broken), "--out", path_str(&dir.path().join("no.md"))]);
    assert_clean_failure(&o, "broken.json");
    assert!(!dir.path().join("no.md").exists());
}
