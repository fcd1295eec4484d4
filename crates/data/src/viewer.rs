//! A self-contained HTML page (no network needed) that plays a skeleton motion in 3D, with
//! play/pause, a frame slider, speed, orbit and zoom; for a timeline its tracks as bars under
//! the playback, with the seams (where windows or kept spans meet) marked.

use std::path::Path;

use maskcontrol_motion::Joints;

use crate::fsutil::write_text_atomic;
use crate::Result;

const TEMPLATE: &str = include_str!("../assets/viewer.html");

/// A point to show with the motion (e.g. a control target), on one frame or on all.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Marker {
    pub frame: Option<usize>,
    pub position: [f64; 3],
    /// How far the motion ended from it (m): green under 1 cm, amber under 5 cm, red beyond.
    pub error_m: Option<f64>,
    /// Drawn as a sphere of this radius (m) (an obstacle) instead of a dot.
    pub radius: Option<f64>,
}

/// A span of frames drawn as a bar under the playback (a timeline's track).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Band {
    pub label: String,
    pub start: usize,
    pub end: usize,
}

fn round(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}

pub fn render(joints: &Joints, title: &str, fps: f64, markers: &[Marker]) -> String {
    render_with(joints, title, fps, markers, &[], &[])
}

/// [`render`] with bars under the playback and seams marked at frames.
pub fn render_with(joints: &Joints, title: &str, fps: f64, markers: &[Marker], bands: &[Band], seams: &[usize]) -> String {
    let frames: Vec<Vec<[f64; 3]>> = joints.frames.iter().map(|p| p.iter().map(|v| v.map(round)).collect()).collect();
    let targets: Vec<serde_json::Value> = markers
        .iter()
        .map(|m| {
            serde_json::json!({ "frame": m.frame, "always": m.frame.is_none(), "position": m.position.map(round), "error": m.error_m, "radius": m.radius })
        })
        .collect();
    let bands: Vec<serde_json::Value> =
        bands.iter().map(|b| serde_json::json!({ "label": b.label, "start": b.start, "end": b.end })).collect();
    let data = serde_json::json!({ "title": title, "fps": fps, "joints": frames, "targets": targets, "bands": bands, "seams": seams });
    // `</` would end the script element early.
    let json = data.to_string().replace("</", "<\\/");
    TEMPLATE.replace("__TITLE__", &html_escape(title)).replace("__DATA__", &json)
}

pub fn write(path: &Path, joints: &Joints, title: &str, fps: f64, markers: &[Marker]) -> Result<()> {
    write_text_atomic(path, &render(joints, title, fps, markers))
}

/// [`write`] with bars under the playback and seams marked.
pub fn write_with(path: &Path, joints: &Joints, title: &str, fps: f64, markers: &[Marker], bands: &[Band], seams: &[usize]) -> Result<()> {
    write_text_atomic(path, &render_with(joints, title, fps, markers, bands, seams))
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn page_is_self_contained_and_embeds_the_motion() {
        let joints = Joints { frames: vec![[[0.1, 1.0, 0.0]; 22]; 3] };
        let html = render(&joints, "a <test> </script>", 20.0, &[]);
        assert!(!html.contains("http://") && !html.contains("https://") && !html.contains("src="));
        assert!(html.contains("\"fps\":20.0") && html.contains("[0.1,1.0,0.0]"));
        assert_eq!(html.matches("</script>").count(), 1);
        assert!(html.contains("&lt;test&gt;"));
        assert!(!html.contains("__DATA__"));
    }
}
