//! A self-contained HTML page (no network needed) that plays a skeleton motion in 3D, with
//! play/pause, a frame slider, speed, orbit and zoom.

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

fn round(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}

pub fn render(joints: &Joints, title: &str, fps: f64, markers: &[Marker]) -> String {
    let frames: Vec<Vec<[f64; 3]>> = joints.frames.iter().map(|p| p.iter().map(|v| v.map(round)).collect()).collect();
    let targets: Vec<serde_json::Value> = markers
        .iter()
        .map(|m| {
            serde_json::json!({ "frame": m.frame, "always": m.frame.is_none(), "position": m.position.map(round), "error": m.error_m, "radius": m.radius })
        })
        .collect();
    let data = serde_json::json!({ "title": title, "fps": fps, "joints": frames, "targets": targets });
    // `</` would end the script element early.
    let json = data.to_string().replace("</", "<\\/");
    TEMPLATE.replace("__TITLE__", &html_escape(title)).replace("__DATA__", &json)
}

pub fn write(path: &Path, joints: &Joints, title: &str, fps: f64, markers: &[Marker]) -> Result<()> {
    write_text_atomic(path, &render(joints, title, fps, markers))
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
