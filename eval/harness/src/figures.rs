//! The evaluation's figures from the JSON reports `eval control --json` writes (reference §7,
//! appendix Figure 6): control error and FID against time, and convergence curves. The panels
//! are drawn by `maskcontrol_data::plot`.

use std::path::Path;

use maskcontrol_data::plot::{Panel, Point, Series};
use serde_json::Value;

use crate::table::{distinct, steps_suffix};
use crate::{HarnessError, Result};

fn bad(message: String) -> HarnessError {
    HarnessError::Report(message)
}

/// The figures a tradeoff point needs from one report row.
#[derive(Clone, Debug, PartialEq)]
pub struct TradeoffRow {
    pub protocol: String,
    pub name: String,
    pub seconds_per_sample: f64,
    pub avg_err_m: f64,
    pub fid: Option<f64>,
}

/// The rows of an `eval control --json` report, the ground-truth reference rows left out (they
/// take no time and have no error).
pub fn rows_of(path: &Path, report: &Value) -> Result<Vec<TradeoffRow>> {
    let Some(rows) = report.get("rows").and_then(Value::as_array) else {
        return Err(bad(format!("{}: no `rows` list (expected a report written by `eval control --json`)", path.display())));
    };
    let mut out = Vec::new();
    for (i, r) in rows.iter().enumerate() {
        let text = |k: &str| r.get(k).and_then(Value::as_str).map(str::to_string);
        let number = |k: &str| r.get(k).and_then(Value::as_f64);
        let (Some(name), Some(protocol), Some(seconds), Some(err)) =
            (text("name"), text("protocol"), number("seconds_per_sample"), number("avg_err_m"))
        else {
            return Err(bad(format!("{}: row {i} lacks one of name, protocol, seconds_per_sample, avg_err_m", path.display())));
        };
        if name != "ground truth" {
            out.push(TradeoffRow { protocol, name, seconds_per_sample: seconds, avg_err_m: err, fid: number("fid") });
        }
    }
    Ok(out)
}

/// Two panels (control error in cm, FID) against seconds per sample on a log axis; a line per
/// protocol through its rows in order of time, each point named by its row.
pub fn tradeoff_panels(rows: &[TradeoffRow], only: Option<&[String]>) -> Result<Vec<Panel>> {
    let protocols: Vec<String> =
        distinct(rows.iter().map(|r| &r.protocol)).into_iter().filter(|p| only.is_none_or(|o| o.contains(p))).collect();
    if protocols.is_empty() {
        return Err(bad(format!("no rows to plot (for the protocols asked: {})", only.map_or("all".to_string(), |o| o.join(",")))));
    }
    let series = |value: &dyn Fn(&TradeoffRow) -> Option<f64>| -> Vec<Series> {
        protocols
            .iter()
            .map(|p| {
                let mut rows: Vec<&TradeoffRow> = rows.iter().filter(|r| &r.protocol == p).collect();
                rows.sort_by(|a, b| a.seconds_per_sample.total_cmp(&b.seconds_per_sample));
                let points = rows.iter().filter_map(|r| value(r).map(|v| Point::labelled(r.seconds_per_sample, v, &r.name))).collect();
                Series { name: p.clone(), points, markers: true }
            })
            .collect()
    };
    Ok(vec![
        Panel {
            title: "Avg. Err. (mean target distance)".into(),
            x_label: "seconds per sample (log)".into(),
            y_label: "Avg. Err. (cm, log)".into(),
            log_x: true,
            log_y: true,
            series: series(&|r| Some(100.0 * r.avg_err_m)),
            legend: true,
        },
        Panel {
            title: "FID (our evaluator)".into(),
            x_label: "seconds per sample (log)".into(),
            y_label: "FID".into(),
            log_x: true,
            log_y: false,
            series: series(&|r| r.fid),
            legend: true,
        },
    ])
}

/// One convergence curve: a schedule's control error after each final-latent update.
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    pub protocol: String,
    pub name: String,
    pub updates: Vec<f64>,
    pub control_error_m: Vec<f64>,
    pub within_1cm: Vec<f64>,
}

/// A curve's name from its final-stage schedule: `N L-BFGS passes, step S, H pairs` when
/// `lbfgs` holds L-BFGS settings, else `N @ lr A [-> B]` (AdamW).
fn schedule_name(final_iters: Option<u64>, lr: Option<f64>, lr_final: Option<f64>, lbfgs: Option<&Value>) -> String {
    let iters = final_iters.map_or("?".to_string(), |n| n.to_string());
    if let Some(l) = lbfgs.filter(|l| l.is_object()) {
        let step = l.get("first_step").and_then(Value::as_f64).map(|v| (v * 1e6).round() / 1e6);
        return match (step, l.get("history").and_then(Value::as_u64)) {
            (Some(s), Some(h)) => format!("{iters} L-BFGS passes, step {s}, {h} pairs"),
            _ => format!("{iters} L-BFGS passes"),
        };
    }
    match (lr, lr_final) {
        (Some(a), Some(b)) => format!("{iters} @ lr {a} -> {b}"),
        (Some(a), None) => format!("{iters} @ lr {a}"),
        _ => iters,
    }
}

/// The curves of an `eval control --json` report (`reports[].convergence`, repeats averaged), or of a collection
/// (`runs[]` with protocol, final_iters, lr, lr_final or lbfgs, control_error, within_1cm per update).
pub fn curves_of(path: &Path, doc: &Value) -> Result<Vec<Curve>> {
    let numbers = |v: Option<&Value>| -> Option<Vec<f64>> { v?.as_array()?.iter().map(Value::as_f64).collect() };
    let text = |v: Option<&Value>| v.and_then(Value::as_str).unwrap_or("?").to_string();
    let mut curves = Vec::new();
    if let Some(runs) = doc.get("runs").and_then(Value::as_array) {
        for (i, r) in runs.iter().enumerate() {
            let (Some(err), Some(within)) = (numbers(r.get("control_error")), numbers(r.get("within_1cm"))) else {
                return Err(bad(format!("{}: run {i} lacks control_error or within_1cm lists", path.display())));
            };
            let name = schedule_name(
                r.get("final_iters").and_then(Value::as_u64),
                r.get("lr").and_then(Value::as_f64),
                r.get("lr_final").and_then(Value::as_f64),
                r.get("lbfgs"),
            );
            let updates = (0..err.len()).map(|u| u as f64).collect();
            curves.push((Curve { protocol: text(r.get("protocol")), name, updates, control_error_m: err, within_1cm: within }, 1));
        }
    } else if let Some(reports) = doc.get("reports").and_then(Value::as_array) {
        for r in reports {
            let Some(c) = r.get("convergence").filter(|c| !c.is_null()) else { continue };
            let (Some(updates), Some(err), Some(within)) =
                (numbers(c.get("updates")), numbers(c.get("control_error")), numbers(c.get("within_1cm")))
            else {
                return Err(bad(format!("{}: a convergence entry lacks updates, control_error or within_1cm", path.display())));
            };
            let o = r.get("optimization");
            let adam = o.and_then(|o| o.get("adam"));
            let mut name = schedule_name(
                o.and_then(|o| o.get("final_iters")).and_then(Value::as_u64),
                adam.and_then(|a| a.get("lr")).and_then(Value::as_f64).map(|v| (v * 1e6).round() / 1e6),
                adam.and_then(|a| a.get("lr_final")).and_then(Value::as_f64).map(|v| (v * 1e6).round() / 1e6),
                o.and_then(|o| o.get("lbfgs")),
            );
            if let Some(steps) = doc.pointer("/generation/steps").and_then(Value::as_u64) {
                name += &steps_suffix(steps as usize);
            }
            let curve = Curve { protocol: text(r.get("protocol")), name, updates, control_error_m: err, within_1cm: within };
            add_repeat(&mut curves, curve);
        }
    } else {
        return Err(bad(format!("{}: neither `reports` (from `eval control --json`) nor `runs`", path.display())));
    }
    if curves.is_empty() {
        return Err(bad(format!("{}: no convergence curve (the run had no final-latent optimisation)", path.display())));
    }
    Ok(curves.into_iter().map(|(c, _)| c).collect())
}

/// A report's repeats share protocol and schedule: their curves are averaged, update by update.
fn add_repeat(curves: &mut Vec<(Curve, usize)>, c: Curve) {
    match curves.iter_mut().find(|(d, _)| d.protocol == c.protocol && d.name == c.name && d.updates == c.updates) {
        Some((d, n)) => {
            let mean = |a: &mut Vec<f64>, b: &[f64]| a.iter_mut().zip(b).for_each(|(a, b)| *a = (*a * *n as f64 + b) / (*n + 1) as f64);
            mean(&mut d.control_error_m, &c.control_error_m);
            mean(&mut d.within_1cm, &c.within_1cm);
            *n += 1;
        }
        None => curves.push((c, 1)),
    }
}

/// Per protocol, control error (cm, log) against updates; below them the share within 1 cm
/// (so the panels fill rows of as many columns as protocols).
pub fn convergence_panels(curves: &[Curve]) -> Result<Vec<Panel>> {
    let protocols = distinct(curves.iter().map(|c| &c.protocol));
    // Shorter budgets first, so the legend reads in order.
    let mut curves: Vec<&Curve> = curves.iter().collect();
    curves.sort_by_key(|c| c.updates.len());
    let panel = |p: &String, title: &str, y_label: &str, log_y: bool, value: &dyn Fn(&Curve) -> &Vec<f64>, scale: f64| Panel {
        title: format!("{p}: {title}"),
        x_label: "final-latent updates".into(),
        y_label: y_label.into(),
        log_x: false,
        log_y,
        series: curves
            .iter()
            .filter(|c| &c.protocol == p)
            .map(|c| Series {
                name: c.name.clone(),
                points: c.updates.iter().zip(value(c)).map(|(u, v)| Point::new(*u, scale * v)).collect(),
                markers: false,
            })
            .collect(),
        // The share panels repeat the error panels' series, and their data fill the upper right.
        legend: log_y,
    };
    let mut panels = Vec::new();
    for p in &protocols {
        panels.push(panel(p, "control error", "control error (cm, log)", true, &|c| &c.control_error_m, 100.0));
    }
    for p in &protocols {
        panels.push(panel(p, "motions within 1 cm", "share of motions", false, &|c| &c.within_1cm, 1.0));
    }
    if panels.is_empty() {
        return Err(bad("no convergence curve to plot".to_string()));
    }
    Ok(panels)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tradeoff_rows_skip_ground_truth_and_lines_follow_time() {
        let doc = serde_json::json!({ "rows": [
            { "name": "ground truth", "protocol": "pelvis", "seconds_per_sample": 0.0, "avg_err_m": 0.0, "fid": 0.0 },
            { "name": "slow", "protocol": "pelvis", "seconds_per_sample": 9.0, "avg_err_m": 0.002, "fid": 0.07 },
            { "name": "quick", "protocol": "pelvis", "seconds_per_sample": 0.5, "avg_err_m": 0.02, "fid": null },
        ]});
        let rows = rows_of(Path::new("r.json"), &doc).unwrap();
        assert_eq!(rows.len(), 2);
        let panels = tradeoff_panels(&rows, None).unwrap();
        let err = &panels[0].series[0].points;
        assert_eq!(err[0], Point::labelled(0.5, 2.0, "quick"));
        assert!((err[1].y - 0.2).abs() < 1e-12 && err[1].x == 9.0);
        assert_eq!(panels[1].series[0].points.len(), 1, "a row without FID has no FID point");
        assert!(tradeoff_panels(&rows, Some(&["cross".to_string()])).is_err());
    }

    #[test]
    fn a_report_that_is_not_one_names_its_file() {
        let e = rows_of(Path::new("odd.json"), &serde_json::json!({ "what": 1 })).unwrap_err();
        assert!(e.to_string().contains("odd.json") && e.to_string().contains("rows"), "{e}");
        let e = curves_of(Path::new("odd.json"), &serde_json::json!({ "reports": [ { "convergence": null } ] })).unwrap_err();
        assert!(e.to_string().contains("no convergence curve"), "{e}");
    }

    #[test]
    fn curves_come_from_reports_and_from_collections() {
        let report = serde_json::json!({ "reports": [ {
            "protocol": "cross",
            "optimization": { "final_iters": 2, "adam": { "lr": 0.5, "lr_final": null } },
            "convergence": { "updates": [0, 1, 2], "control_error": [0.3, 0.1, 0.01], "within_1cm": [0.0, 0.0, 0.5] }
        } ]});
        let c = curves_of(Path::new("a.json"), &report).unwrap();
        assert_eq!((c[0].name.as_str(), c[0].updates.len()), ("2 @ lr 0.5", 3));
        let mut repeated = report.clone();
        let mut second = report["reports"][0].clone();
        second["convergence"]["control_error"] = serde_json::json!([0.1, 0.1, 0.03]);
        repeated["reports"].as_array_mut().unwrap().push(second);
        repeated["generation"] = serde_json::json!({ "steps": 4 });
        let r = curves_of(Path::new("a.json"), &repeated).unwrap();
        assert_eq!(r.len(), 1, "two repeats, one curve");
        assert_eq!(r[0].name, "2 @ lr 0.5, 4 steps");
        assert!((r[0].control_error_m[0] - 0.2).abs() < 1e-12 && (r[0].control_error_m[2] - 0.02).abs() < 1e-12);
        let runs = serde_json::json!({ "runs": [ { "protocol": "pelvis", "final_iters": 1, "lr": 0.1, "lr_final": 0.01,
            "control_error": [0.5, 0.2], "within_1cm": [0.0, 1.0] } ] });
        let d = curves_of(Path::new("b.json"), &runs).unwrap();
        assert_eq!(d[0].name, "1 @ lr 0.1 -> 0.01");
        let mut lbfgs = report.clone();
        lbfgs["reports"][0]["optimization"]["lbfgs"] = serde_json::json!({ "first_step": 0.2f32, "history": 20 });
        lbfgs["generation"] = serde_json::json!({ "steps": 10 });
        let l = curves_of(Path::new("l.json"), &lbfgs).unwrap();
        assert_eq!(l[0].name, "2 L-BFGS passes, step 0.2, 20 pairs", "the default steps add nothing");
        let panels = convergence_panels(&[c, d].concat()).unwrap();
        assert_eq!(panels.len(), 4, "error and share panels for each of two protocols");
        assert_eq!(panels[0].series[0].points[2], Point::new(2.0, 1.0));
    }
}
