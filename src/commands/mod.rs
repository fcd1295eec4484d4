pub mod dataset;
pub mod eval;
pub mod generate;
pub mod model;
pub mod motion;
pub mod prepare;
pub mod text;
pub mod train;
pub mod vq;

/// A progress bar in the project's style, hidden when stderr is not a terminal.
pub fn progress_bar(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{spinner}} [{{elapsed_precise}}] {{wide_bar}} {{pos}}/{{len}} {what} ({{per_sec}}, ETA {{eta}})"
        ))
        .expect("valid template"),
    );
    bar
}
