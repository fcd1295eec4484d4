//! Issue 3's figure, checked on main: the committed `cpu` tokenizer (`models/cpu-tokenizer`)
//! reconstructs the real Bandai-Namco test split within 50 mm global MPJPE. The dataset is
//! prepared from the clips as `scripts/prepare-bandai.sh` does, into a temporary folder.

mod common;

use common::*;

#[test]
fn committed_cpu_tokenizer_is_within_50_mm_on_the_test_split() {
    let root = tempfile::tempdir().unwrap();
    let data = root.path().join("bandai-namco-hml");
    let o =
        maskcontrol(&["prepare", "bvh", "--input", path_str(&bandai()), "--preset", "bandai-namco", "--mirror", "--out", path_str(&data)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let json = root.path().join("eval.json");
    let model = repo().join("models/cpu-tokenizer");
    let o =
        maskcontrol(&["vq", "eval", "--model", path_str(&model), "--data", path_str(&data), "--split", "test", "--json", path_str(&json)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let eval: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(eval["motions"], 964, "the test split changed");
    let mpjpe = eval["mpjpe_mm"].as_f64().unwrap();
    assert!(mpjpe <= 50.0, "test-split global MPJPE {mpjpe:.2} mm, above issue 3's 50 mm");
    // The figure RESULTS.md records for these weights (deterministic on one backend): a change
    // here means the data preparation or the decoding changed.
    assert!((mpjpe - 46.42).abs() < 0.2, "test-split global MPJPE {mpjpe:.2} mm, RESULTS.md records 46.42 mm");
    let used: Vec<f64> = eval["usage"].as_array().unwrap().iter().map(|u| u["used"].as_f64().unwrap()).collect();
    assert_eq!(used.len(), 6);
    assert!(used.iter().all(|u| *u > 0.9), "codebook usage {used:?}");
}
