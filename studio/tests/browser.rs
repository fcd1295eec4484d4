//! The studio in a real browser: headless Chromium (Debian's `chromium`, which scripts/setup.sh
//! installs) driven through the DevTools protocol. Draw a pelvis path with the mouse, pin the
//! right wrist, add an obstacle, Generate with `accurate`, read the errors from the page, and check that the
//! motion's 3D canvas is drawn (against the blank frame before it).

mod common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use common::*;
use headless_chrome::protocol::cdp::Input::{DispatchMouseEvent, DispatchMouseEventTypeOption, MouseButton};
use headless_chrome::protocol::cdp::Page::{CaptureScreenshotFormatOption, Viewport};
use headless_chrome::{Browser, LaunchOptions, Tab};

fn chromium() -> std::path::PathBuf {
    headless_chrome::browser::default_executable().unwrap_or_else(|e| {
        panic!("no Chromium for the browser test ({e}): run scripts/setup.sh (Debian: apt-get install chromium) or set CHROME")
    })
}

fn mouse(tab: &Tab, kind: DispatchMouseEventTypeOption, x: f64, y: f64) {
    let pressed = !matches!(kind, DispatchMouseEventTypeOption::MouseReleased);
    tab.call_method(DispatchMouseEvent {
        Type: kind,
        x,
        y,
        button: Some(MouseButton::Left),
        buttons: Some(if pressed { 1 } else { 0 }),
        click_count: Some(1),
        modifiers: None,
        timestamp: None,
        force: None,
        tangential_pressure: None,
        tilt_x: None,
        tilt_y: None,
        twist: None,
        delta_x: None,
        delta_y: None,
        pointer_Type: None,
    })
    .unwrap();
}

/// The value of a JavaScript expression (through JSON: objects come back whole).
fn eval(tab: &Tab, expression: &str) -> serde_json::Value {
    let text = tab.evaluate(&format!("JSON.stringify({expression})"), false).unwrap().value;
    text.and_then(|t| t.as_str().map(|s| serde_json::from_str(s).unwrap())).unwrap_or(serde_json::Value::Null)
}

/// The page's rectangle of an element, in CSS pixels.
fn rect(tab: &Tab, selector: &str) -> (f64, f64, f64, f64) {
    let r = eval(tab, &format!("(() => {{ const r = document.querySelector('{selector}').getBoundingClientRect(); return [r.left, r.top, r.width, r.height]; }})()"));
    let v: Vec<f64> = r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    (v[0], v[1], v[2], v[3])
}

/// (share of pixels unlike the region's most common colour, distinct colours) of a PNG.
fn picture_statistics(png_bytes: &[u8]) -> (f64, usize) {
    let decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    let mut counts = std::collections::HashMap::new();
    for px in buf[..info.buffer_size()].chunks(channels) {
        *counts.entry([px[0], px[1], px[2]]).or_insert(0usize) += 1;
    }
    let total: usize = counts.values().sum();
    let background = counts.values().copied().max().unwrap_or(0);
    ((total - background) as f64 / total as f64, counts.len())
}

/// Chromium on the studio's page, once the page has asked the server for its joints and presets.
fn open(server: &maskcontrol_studio::Server) -> (Browser, Arc<Tab>) {
    let options = LaunchOptions::default_builder()
        .path(Some(chromium()))
        .window_size(Some((1400, 1000)))
        // Root in a container has no user namespaces for Chromium's sandbox.
        .sandbox(false)
        .idle_browser_timeout(Duration::from_secs(300))
        .build()
        .unwrap();
    let browser = Browser::new(options).expect("Chromium starts");
    let tab = browser.new_tab().unwrap();
    tab.set_default_timeout(Duration::from_secs(30));
    tab.navigate_to(&format!("http://{}/", server.addr)).unwrap().wait_until_navigated().unwrap();
    tab.wait_for_element("#preset option").unwrap();
    (browser, tab)
}

/// Wait until the status line says `needle`.
fn status_says(tab: &Tab, needle: &str) -> String {
    let start = Instant::now();
    loop {
        let status = eval(tab, "document.getElementById('status').textContent").as_str().unwrap_or_default().to_string();
        if status.contains(needle) {
            return status;
        }
        assert!(start.elapsed() < Duration::from_secs(30), "the status never said {needle:?}: {status:?}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_control_file_and_a_bvh_file_become_targets_on_the_page() {
    let server = server(limits(1, 4, 300));
    let (_browser, tab) = open(&server);
    let repo = maskcontrol_pipeline::home::home();
    // The README's circle: its text, length and 14 pelvis targets.
    let circle = repo.join("examples/control/walk-circle.json");
    tab.find_element("#load").unwrap().set_input_files(&[circle.to_str().unwrap()]).unwrap();
    status_says(&tab, "loaded walk-circle.json");
    assert_eq!(
        eval(&tab, "[state.path.length, length(), document.getElementById('text').value]"),
        serde_json::json!([14, 196, "a person walks in a circle"])
    );
    // A CMU take's pelvis path: 8 targets over its 119 frames, cut to 116 (a multiple of 4).
    eval(&tab, "document.getElementById('bvh-preset').value = 'cmu'");
    let take = repo.join("tests/data/cmu/01_01-6s.bvh");
    tab.find_element("#bvh").unwrap().set_input_files(&[take.to_str().unwrap()]).unwrap();
    status_says(&tab, "8 targets on pelvis");
    assert_eq!(eval(&tab, "[state.path.length, length(), state.path[7].frame]"), serde_json::json!([8, 116, 115]));
    let forward = eval(&tab, "state.path[7].position[2]").as_f64().unwrap();
    assert!(forward > 1.5, "the take's pelvis ends {forward} m ahead");
    // The wrong joint map is said on the page.
    eval(&tab, "document.getElementById('bvh-preset').value = 'bandai-namco'");
    tab.find_element("#bvh").unwrap().set_input_files(&[take.to_str().unwrap()]).unwrap();
    let said = status_says(&tab, "lacks");
    assert!(said.starts_with("01_01-6s.bvh"), "{said}");
    server.stop().unwrap();
}

#[test]
fn draw_a_path_generate_and_see_the_motion() {
    let server = server(limits(1, 4, 300));
    let (_browser, tab) = open(&server);

    // A curved pelvis path drawn with the mouse: press, 30 moves, release.
    let (left, top, width, height) = rect(&tab, "#floor");
    let at = |u: f64, v: f64| (left + u * width, top + v * height);
    let (x0, y0) = at(0.5, 0.8);
    mouse(&tab, DispatchMouseEventTypeOption::MousePressed, x0, y0);
    for k in 1..=30 {
        let t = k as f64 / 30.0;
        let (x, y) = at(0.5 - 0.12 * t * t, 0.8 - 0.28 * t);
        mouse(&tab, DispatchMouseEventTypeOption::MouseMoved, x, y);
    }
    let (x1, y1) = at(0.38, 0.52);
    mouse(&tab, DispatchMouseEventTypeOption::MouseReleased, x1, y1);
    let path = eval(&tab, "state.path.length");
    assert_eq!(path, serde_json::json!(8), "the stroke is resampled to 8 pelvis targets");

    // Pin the right wrist (the default joint) at frame 60, 1.5 m up, beside the path.
    tab.find_element("button[data-mode=target]").unwrap().click().unwrap();
    let (px, py) = at(0.55, 0.62);
    tab.click_point(headless_chrome::browser::tab::point::Point { x: px, y: py }).unwrap();
    assert_eq!(eval(&tab, "state.pins.length"), serde_json::json!(1));
    // An obstacle the pelvis keeps out of, to the right of the start.
    tab.find_element("button[data-mode=obstacle]").unwrap().click().unwrap();
    let (ox, oy) = at(0.68, 0.72);
    tab.click_point(headless_chrome::browser::tab::point::Point { x: ox, y: oy }).unwrap();
    assert_eq!(eval(&tab, "control().obstacles.length"), serde_json::json!(1));
    eval(&tab, "(document.getElementById('text').value = 'a person walks forward and turns left', document.getElementById('preset').value = 'accurate')");

    // The result region before generating: a blank frame, the baseline of the pixel check.
    let (fl, ft, fw, fh) = rect(&tab, "#motion");
    let clip = Viewport { x: fl + 2.0, y: ft + 2.0, width: fw - 4.0, height: fh - 4.0, scale: 1.0 };
    let blank = tab.capture_screenshot(CaptureScreenshotFormatOption::Png, None, Some(clip.clone()), true).unwrap();

    tab.find_element("#generate").unwrap().click().unwrap();
    let start = Instant::now();
    loop {
        if eval(&tab, "document.getElementById('report').dataset.worstErrorM || ''") != serde_json::json!("") {
            break;
        }
        let status = eval(&tab, "document.getElementById('status').textContent");
        assert!(!status.as_str().unwrap_or("").contains("failed"), "{status}");
        assert!(start.elapsed() < Duration::from_secs(240), "no result in 240 s; status: {status}");
        std::thread::sleep(Duration::from_millis(250));
    }
    let mean: f64 = eval(&tab, "document.getElementById('report').dataset.meanErrorM").as_str().unwrap().parse().unwrap();
    let worst: f64 = eval(&tab, "document.getElementById('report').dataset.worstErrorM").as_str().unwrap().parse().unwrap();
    let shown = eval(&tab, "document.getElementById('report').textContent");
    assert!(worst < 0.01, "accurate puts every target within 1 cm; the page says mean {mean} m, worst {worst} m: {shown}");
    assert!(shown.as_str().unwrap().contains("foot skating"), "{shown}");

    // The motion's page plays in the frame: give it a moment to draw, then compare with the blank.
    tab.wait_for_element("iframe#motion").unwrap();
    let drawn = Instant::now();
    let (share, colours) = loop {
        std::thread::sleep(Duration::from_millis(500));
        let shot = tab.capture_screenshot(CaptureScreenshotFormatOption::Png, None, Some(clip.clone()), true).unwrap();
        let stats = picture_statistics(&shot);
        if stats.0 > 0.01 || drawn.elapsed() > Duration::from_secs(20) {
            break stats;
        }
    };
    let (blank_share, blank_colours) = picture_statistics(&blank);
    assert!(blank_share < 0.005, "the frame before generating is blank ({blank_share}, {blank_colours} colours)");
    assert!(share > 0.01 && colours > 20, "the 3D canvas is drawn: {share} of pixels off the background, {colours} colours");

    // The whole studio, for the README.
    let page = tab.capture_screenshot(CaptureScreenshotFormatOption::Png, None, None, true).unwrap();
    let out = std::env::var_os("STUDIO_SCREENSHOT")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("studio.png"));
    std::fs::write(&out, page).unwrap();
    eprintln!(
        "browser: mean {:.2} mm, worst {:.2} mm; canvas {share:.3} off the background, {colours} colours; {}",
        mean * 1e3,
        worst * 1e3,
        out.display()
    );
    server.stop().unwrap();
}
