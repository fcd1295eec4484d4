//! The fuzz targets' short, fixed-seed version: a few thousand mutated inputs per parser and
//! every kept regression input, in process. `maskcontrol-fuzz` runs the long version.

use std::path::PathBuf;

use maskcontrol_fuzz::{run_files, run_in_process, targets, Sources};

#[test]
fn no_parser_panics_on_mutated_real_files() {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let sources = Sources::beside(&repo);
    std::panic::set_hook(Box::new(|_| {}));
    let mut problems = Vec::new();
    for target in targets(&sources).expect("fuzz seeds (run scripts/setup.sh)") {
        let count = if target.name == "manifest" || target.name == "safetensors" { 500 } else { 2000 };
        let findings = run_in_process(&target, 7, 0..count, 5000);
        assert_eq!(findings.inputs, count);
        problems.extend(findings.panics.iter().map(|(i, m)| format!("{} input {i}: panic: {m}", target.name)));
        problems.extend(findings.slow.iter().map(|(i, ms)| format!("{} input {i}: {ms} ms", target.name)));
        for (path, m) in run_files(&target, &repo.join("fuzz/regressions").join(target.name)) {
            problems.push(format!("{}: panic: {m}", path.display()));
        }
    }
    let _ = std::panic::take_hook();
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn mutations_are_replayable_and_vary() {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let all = targets(&Sources::beside(&repo)).unwrap();
    let t = all.iter().find(|t| t.name == "bvh").unwrap();
    assert_eq!(t.input(3, 42), t.input(3, 42));
    let distinct: std::collections::HashSet<Vec<u8>> = (0..50).map(|i| t.input(3, i)).collect();
    assert!(distinct.len() > 45, "{} distinct inputs of 50", distinct.len());
    let unchanged = (0..50).filter(|i| t.seeds.contains(&t.input(3, *i))).count();
    assert!(unchanged <= 2, "{unchanged} of 50 inputs equal a seed file");
}
