//! Line charts as PNG, for the evaluation's figures: control error and FID against seconds per
//! sample (the paper's Figure 6) and control error against optimisation updates. Drawn by
//! plotters on an RGB buffer and encoded by [`crate::picture`]'s writer; text is set in DejaVu
//! Sans, embedded in the binary, so a figure looks the same on every machine and needs no
//! system font library.

use std::path::Path;
use std::sync::Once;

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;

use crate::picture::write_rgb_png;
use crate::{DataError, Result};

/// One point of a series, optionally labelled on the chart (a preset's name, say).
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub label: Option<String>,
}

impl Point {
    pub fn new(x: f64, y: f64) -> Self {
        Self { x, y, label: None }
    }

    pub fn labelled(x: f64, y: f64, label: impl Into<String>) -> Self {
        Self { x, y, label: Some(label.into()) }
    }
}

/// A named line (with a marker on each point when `markers`).
#[derive(Clone, Debug)]
pub struct Series {
    pub name: String,
    pub points: Vec<Point>,
    pub markers: bool,
}

/// One chart: its axes and lines. A logarithmic axis drops the points it cannot show (zero or
/// below); a panel left without any point is an error rather than an empty picture.
#[derive(Clone, Debug, Default)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_x: bool,
    pub log_y: bool,
    pub series: Vec<Series>,
    /// Draw the series' legend (upper right); panels that repeat another's series can leave it.
    pub legend: bool,
}

/// Colour-blind-safe (Okabe-Ito, then grey and wine), in the order series take them.
const PALETTE: [RGBColor; 10] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
    RGBColor(240, 228, 66),
    RGBColor(128, 128, 128),
    RGBColor(136, 34, 85),
];
const PANEL_WIDTH: usize = 720;
const HEIGHT: usize = 540;
const TITLE_HEIGHT: usize = 40;
const FONT: &str = "sans-serif";

/// The panels under `title` in rows of `columns`, as RGB pixels (`PANEL_WIDTH` x `HEIGHT` each).
pub fn render(title: &str, panels: &[Panel], columns: usize) -> Result<(usize, usize, Vec<u8>)> {
    static FONTS: Once = Once::new();
    FONTS.call_once(|| {
        // The embedded font parses; a failure here would be a broken dependency, not bad input.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
    if panels.is_empty() {
        return Err(DataError::Invalid("a figure needs at least one panel".into()));
    }
    let columns = columns.clamp(1, panels.len());
    let rows = panels.len().div_ceil(columns);
    let (w, h) = (PANEL_WIDTH * columns, HEIGHT * rows + TITLE_HEIGHT);
    let mut pixels = vec![255u8; w * h * 3];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (w as u32, h as u32)).into_drawing_area();
        let drawing = |e: &dyn std::fmt::Display| DataError::Invalid(format!("drawing {title:?}: {e}"));
        let root = root.titled(title, (FONT, 22)).map_err(|e| drawing(&e))?;
        for (area, panel) in root.split_evenly((rows, columns)).iter().zip(panels) {
            draw_panel(area, panel).map_err(|e| DataError::Invalid(format!("panel {:?} of {title:?}: {e}", panel.title)))?;
        }
        root.present().map_err(|e| drawing(&e))?;
    }
    Ok((w, h, pixels))
}

/// [`render`] to a PNG file, written atomically.
pub fn write_png(path: &Path, title: &str, panels: &[Panel], columns: usize) -> Result<()> {
    let (w, h, pixels) = render(title, panels, columns).map_err(|e| DataError::file(path, e.to_string()))?;
    write_rgb_png(path, w, h, &pixels)
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

fn draw_panel(area: &Area, panel: &Panel) -> std::result::Result<(), String> {
    let shown = |s: &Series| -> Vec<Point> {
        s.points
            .iter()
            .filter(|p| p.x.is_finite() && p.y.is_finite() && (!panel.log_x || p.x > 0.0) && (!panel.log_y || p.y > 0.0))
            .cloned()
            .collect()
    };
    let series: Vec<(&Series, Vec<Point>)> = panel.series.iter().map(|s| (s, shown(s))).collect();
    let all: Vec<&Point> = series.iter().flat_map(|(_, p)| p).collect();
    if all.is_empty() {
        return Err("no point to draw (non-finite values, or zero on a logarithmic axis)".into());
    }
    // Room to the right for point labels, and above the data for the legend (upper right).
    let labelled = all.iter().any(|p| p.label.is_some());
    let x = axis_range(all.iter().map(|p| p.x), panel.log_x, 0.06, if labelled { 0.22 } else { 0.04 });
    let y = axis_range(all.iter().map(|p| p.y), panel.log_y, 0.06, 0.25);
    // plotters gives linear and logarithmic axes different types: one body, four instances.
    match (panel.log_x, panel.log_y) {
        (false, false) => draw_in(area, panel, &series, x.0..x.1, y.0..y.1),
        (true, false) => draw_in(area, panel, &series, (x.0..x.1).log_scale(), y.0..y.1),
        (false, true) => draw_in(area, panel, &series, x.0..x.1, (y.0..y.1).log_scale()),
        (true, true) => draw_in(area, panel, &series, (x.0..x.1).log_scale(), (y.0..y.1).log_scale()),
    }
}

/// The data's extent with margins, as shares of the span (of its logarithm on a log axis).
fn axis_range(values: impl Iterator<Item = f64> + Clone, log: bool, below: f64, above: f64) -> (f64, f64) {
    let lo = values.clone().fold(f64::INFINITY, f64::min);
    let hi = values.fold(f64::NEG_INFINITY, f64::max);
    if log {
        let (lo, hi) = if hi / lo < 1.01 { (lo / 2.0, hi * 2.0) } else { (lo, hi) };
        let ratio = hi / lo;
        (lo / ratio.powf(below), hi * ratio.powf(above))
    } else {
        let span = if hi - lo > 1e-12 * hi.abs().max(1.0) { hi - lo } else { hi.abs().max(1.0) };
        (lo - below * span, hi + above * span)
    }
}

fn draw_in<X, Y>(area: &Area, panel: &Panel, series: &[(&Series, Vec<Point>)], x: X, y: Y) -> std::result::Result<(), String>
where
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let err = |e: &dyn std::fmt::Display| e.to_string();
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, (FONT, 18))
        .margin(14)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(x, y)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(&panel.x_label)
        .y_desc(&panel.y_label)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 15))
        .light_line_style(RGBColor(235, 235, 235))
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .draw()
        .map_err(|e| err(&e))?;
    for (i, (s, points)) in series.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(points.iter().map(|p| (p.x, p.y)), color.stroke_width(2)))
            .map_err(|e| err(&e))?
            .label(s.name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(3)));
        if s.markers {
            chart.draw_series(points.iter().map(|p| Circle::new((p.x, p.y), 4, color.filled()))).map_err(|e| err(&e))?;
        }
        let labels = points.iter().filter_map(|p| {
            p.label.as_ref().map(|l| EmptyElement::at((p.x, p.y)) + Text::new(l.clone(), (6, -16), (FONT, 13).into_font().color(&color)))
        });
        chart.draw_series(labels).map_err(|e| err(&e))?;
    }
    if !panel.legend {
        return Ok(());
    }
    chart
        .configure_series_labels()
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| err(&e))?;
    Ok(())
}

/// A tick value without float noise or trailing zeros: 100, 0.075, 2.5.
fn tick(v: f64) -> String {
    let text = format!("{v:.4}");
    let text = text.trim_end_matches('0').trim_end_matches('.');
    if text == "-0" {
        "0".into()
    } else {
        text.into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panel(log: bool, points: Vec<Point>) -> Panel {
        Panel {
            title: "t".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            log_x: log,
            log_y: log,
            series: vec![Series { name: "a".into(), points, markers: true }],
            legend: true,
        }
    }

    #[test]
    fn a_line_is_drawn_in_its_colour_and_the_text_is_set() {
        let (w, h, px) = render(
            "figure",
            &[
                panel(false, vec![Point::new(0.0, 0.0), Point::labelled(1.0, 2.0, "p")]),
                panel(true, vec![Point::new(1.0, 1.0), Point::new(100.0, 0.01)]),
            ],
            2,
        )
        .unwrap();
        assert_eq!((w, h, px.len()), (2 * PANEL_WIDTH, HEIGHT + TITLE_HEIGHT, w * h * 3));
        let first = PALETTE[0];
        let count = |c: RGBColor| px.chunks(3).filter(|p| p == &[c.0, c.1, c.2]).count();
        assert!(count(first) > 200, "the series' line: {} pixels", count(first));
        // Anti-aliased glyphs leave grey pixels that nothing else in the figure draws.
        let grey = px.chunks(3).filter(|p| p[0] == p[1] && p[1] == p[2] && p[0] > 40 && p[0] < 200).count();
        assert!(grey > 100, "title, ticks and axis names are set: {grey} grey pixels");
    }

    #[test]
    fn nothing_drawable_is_an_error_not_an_empty_picture() {
        let e = render("f", &[panel(true, vec![Point::new(0.0, 1.0), Point::new(f64::NAN, 2.0)])], 1).unwrap_err();
        assert!(e.to_string().contains("no point to draw"), "{e}");
        assert!(render("f", &[], 1).is_err());
    }

    #[test]
    fn ticks_read_as_numbers() {
        assert_eq!([tick(100.0), tick(0.075), tick(2.5), tick(-0.00001), tick(0.07500000000000001)], ["100", "0.075", "2.5", "0", "0.075"]);
    }

    #[test]
    fn ranges_cover_the_data_with_a_margin() {
        let (lo, hi) = axis_range([1.0, 3.0].into_iter(), false, 0.05, 0.25);
        assert!((lo - 0.9).abs() < 1e-12 && (hi - 3.5).abs() < 1e-12);
        let (lo, hi) = axis_range([0.1, 1000.0].into_iter(), true, 0.25, 0.25);
        assert!((lo - 0.01).abs() < 1e-9 && (hi - 10_000.0).abs() < 1e-6);
        let (lo, hi) = axis_range([5.0, 5.0].into_iter(), true, 0.0, 0.0);
        assert!(lo < 5.0 && hi > 5.0);
    }
}
