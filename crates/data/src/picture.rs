//! A still picture of a motion as PNG: the floor, the pelvis path, the skeleton at a few
//! moments (earlier ones fainter), and the control targets and obstacles of
//! [`crate::viewer::Marker`] (targets coloured by their error as in the viewer). The camera is
//! the viewer's default one.

use std::path::Path;

use maskcontrol_motion::Joints;

use crate::fsutil::write_atomic;
use crate::viewer::Marker;
use crate::Result;

type Rgb = [u8; 3];
const CHAINS: [&[usize]; 5] = [&[0, 2, 5, 8, 11], &[0, 1, 4, 7, 10], &[0, 3, 6, 9, 12, 15], &[9, 14, 17, 19, 21], &[9, 13, 16, 18, 20]];
const COLORS: [Rgb; 5] = [[0xd1, 0x49, 0x5b], [0x2e, 0x86, 0xde], [0x55, 0x55, 0x55], [0xf0, 0x93, 0x2b], [0x17, 0xa2, 0xb8]];

struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    fn new(w: usize, h: usize) -> Self {
        Self { w, h, px: vec![255; w * h * 3] }
    }

    fn blend(&mut self, x: i64, y: i64, c: Rgb, alpha: f64) {
        if x < 0 || y < 0 || x >= self.w as i64 || y >= self.h as i64 {
            return;
        }
        let i = (y as usize * self.w + x as usize) * 3;
        for (dst, src) in self.px[i..i + 3].iter_mut().zip(c) {
            *dst = (*dst as f64 * (1.0 - alpha) + src as f64 * alpha).round() as u8;
        }
    }

    fn disc(&mut self, cx: f64, cy: f64, r: f64, c: Rgb, alpha: f64) {
        let (x0, x1, y0, y1) = ((cx - r).floor() as i64, (cx + r).ceil() as i64, (cy - r).floor() as i64, (cy + r).ceil() as i64);
        for y in y0..=y1 {
            for x in x0..=x1 {
                if (x as f64 - cx).powi(2) + (y as f64 - cy).powi(2) <= r * r {
                    self.blend(x, y, c, alpha);
                }
            }
        }
    }

    fn ring(&mut self, cx: f64, cy: f64, r: f64, c: Rgb) {
        let steps = (r * 8.0).max(16.0) as usize;
        for s in 0..steps {
            let a = s as f64 / steps as f64 * std::f64::consts::TAU;
            self.disc(cx + r * a.cos(), cy + r * a.sin(), 1.2, c, 0.8);
        }
    }

    fn line(&mut self, a: [f64; 2], b: [f64; 2], width: f64, c: Rgb, alpha: f64) {
        let steps = ((b[0] - a[0]).hypot(b[1] - a[1]) / (width * 0.5).max(0.5)).ceil().max(1.0) as usize;
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            self.disc(a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, width / 2.0, c, alpha);
        }
    }
}

/// The viewer's orbit angles (0.2 pi, 0.35 rad) around the motion's centre, a little closer.
struct Camera {
    eye: [f64; 3],
    f: [f64; 3],
    right: [f64; 3],
    up: [f64; 3],
    focal: f64,
    w: f64,
    h: f64,
}

impl Camera {
    fn new(joints: &Joints, w: usize, h: usize) -> Self {
        use maskcontrol_motion::quat::{cross, normalize, sub};
        let (mut lo, mut hi) = ([f64::MAX; 3], [f64::MIN; 3]);
        for p in joints.frames.iter().flatten() {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let target = [(lo[0] + hi[0]) / 2.0, 0.9, (lo[2] + hi[2]) / 2.0];
        let dist = (1.1 * (hi[0] - lo[0]).hypot(hi[2] - lo[2])).max(3.0);
        let (az, el) = (std::f64::consts::PI * 0.2, 0.35f64);
        let eye = [target[0] + dist * el.cos() * az.sin(), target[1] + dist * el.sin(), target[2] + dist * el.cos() * az.cos()];
        let f = normalize(sub(target, eye));
        let right = normalize(cross(f, [0.0, 1.0, 0.0]));
        let up = cross(right, f);
        Self { eye, f, right, up, focal: 0.9 * w.min(h) as f64, w: w as f64, h: h as f64 }
    }

    /// Screen position and depth, or `None` behind the camera.
    fn project(&self, p: [f64; 3]) -> Option<[f64; 3]> {
        use maskcontrol_motion::quat::{dot, sub};
        let d = sub(p, self.eye);
        let z = dot(d, self.f);
        (z > 0.05).then(|| [self.w / 2.0 + self.focal * dot(d, self.right) / z, self.h / 2.0 - self.focal * dot(d, self.up) / z, z])
    }
}

fn error_color(e: Option<f64>) -> Rgb {
    match e {
        None => [230, 126, 34],
        Some(e) if e < 0.01 => [39, 174, 96],
        Some(e) if e < 0.05 => [241, 196, 15],
        Some(_) => [192, 57, 43],
    }
}

/// Draw `joints` with `markers` on a `width` x `height` picture, the skeleton at `poses` evenly
/// spaced frames; RGB bytes, row-major.
pub fn render(joints: &Joints, markers: &[Marker], width: usize, height: usize, poses: usize) -> Vec<u8> {
    let mut c = Canvas::new(width, height);
    if joints.frames.is_empty() {
        return c.px;
    }
    let cam = Camera::new(joints, width, height);
    let seg = |c: &mut Canvas, a: [f64; 3], b: [f64; 3], w: f64, col: Rgb, alpha: f64| {
        if let (Some(p), Some(q)) = (cam.project(a), cam.project(b)) {
            c.line([p[0], p[1]], [q[0], q[1]], w, col, alpha);
        }
    };
    let (mut lo, mut hi) = ([f64::MAX; 3], [f64::MIN; 3]);
    for p in joints.frames.iter().flatten() {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let (x0, x1, z0, z1) = (lo[0].floor() - 1.0, hi[0].ceil() + 1.0, lo[2].floor() - 1.0, hi[2].ceil() + 1.0);
    let mut x = x0;
    while x <= x1 {
        seg(&mut c, [x, 0.0, z0], [x, 0.0, z1], 1.0, [200, 204, 210], 1.0);
        x += 0.5;
    }
    let mut z = z0;
    while z <= z1 {
        seg(&mut c, [x0, 0.0, z], [x1, 0.0, z], 1.0, [200, 204, 210], 1.0);
        z += 0.5;
    }
    for m in markers.iter().filter(|m| m.radius.is_some()) {
        if let (Some(p), Some(r)) = (cam.project(m.position), m.radius) {
            let r = cam.focal * r / p[2];
            c.disc(p[0], p[1], r, [120, 120, 140], 0.2);
            c.ring(p[0], p[1], r, [80, 80, 100]);
        }
    }
    for w in joints.frames.windows(2) {
        seg(&mut c, [w[0][0][0], 0.002, w[0][0][2]], [w[1][0][0], 0.002, w[1][0][2]], 2.5, [136, 136, 136], 1.0);
    }
    let t_max = joints.frames.len() - 1;
    let count = poses.max(1);
    for k in 0..count {
        let t = if count == 1 { t_max } else { k * t_max / (count - 1) };
        let alpha = 0.25 + 0.75 * (k + 1) as f64 / count as f64;
        let pose = &joints.frames[t];
        for (chain, col) in CHAINS.iter().zip(COLORS) {
            for pair in chain.windows(2) {
                seg(&mut c, pose[pair[0]], pose[pair[1]], 4.0, col, alpha);
            }
        }
    }
    for m in markers.iter().filter(|m| m.radius.is_none()) {
        if let Some(p) = cam.project(m.position) {
            c.disc(p[0], p[1], 6.0, [255, 255, 255], 1.0);
            c.disc(p[0], p[1], 5.0, error_color(m.error_m), 1.0);
        }
    }
    c.px
}

/// [`render`] to a PNG file (1200 x 700, six poses), written atomically.
pub fn write_png(path: &Path, joints: &Joints, markers: &[Marker]) -> Result<()> {
    let (w, h) = (1200usize, 700usize);
    write_rgb_png(path, w, h, &render(joints, markers, w, h, 6))
}

/// 8-bit RGB pixels, row by row, to a PNG file, written atomically.
pub(crate) fn write_rgb_png(path: &Path, w: usize, h: usize, pixels: &[u8]) -> Result<()> {
    let encode = |out: &mut dyn std::io::Write| -> std::io::Result<()> {
        let mut encoder = png::Encoder::new(out, w as u32, h as u32);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header().map_err(std::io::Error::other)?;
        writer.write_image_data(pixels).map_err(std::io::Error::other)
    };
    write_atomic(path, encode)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_picture_shows_the_skeleton_and_a_target_in_its_colour() {
        let mut pose = [[0.0; 3]; 22];
        for (j, p) in pose.iter_mut().enumerate() {
            *p = [0.02 * j as f64, 0.05 * j as f64, 0.0];
        }
        let joints = Joints { frames: vec![pose; 4] };
        let marker = Marker { frame: Some(0), position: [0.0, 1.0, 0.0], error_m: Some(0.001), radius: None };
        let px = render(&joints, &[marker], 300, 200, 2);
        assert_eq!(px.len(), 300 * 200 * 3);
        let has = |c: Rgb| px.chunks(3).any(|p| p == c);
        assert!(has([39, 174, 96]), "a green target");
        assert!(has(COLORS[2]) || px.chunks(3).any(|p| p[0] == p[1] && p[1] == p[2] && p[0] < 120), "the spine is drawn");
    }
}
