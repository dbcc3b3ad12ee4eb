//! `report.html` of `storey demo`: the day's Table 2 row beside the paper's, and plots
//! (localization error along the day, speed, time per task) as inline SVG, with the
//! per-floor route pictures beside it. One self-contained file, no scripts.

use std::fmt::Write as _;

/// One row of the table: what, measured, the paper's.
pub struct Row {
    /// The figure.
    pub what: String,
    /// Measured.
    pub ours: String,
    /// The paper's (Table 2), or empty.
    pub paper: String,
}

/// What a report shows.
pub struct Report<'a> {
    /// Title.
    pub title: String,
    /// The table.
    pub rows: Vec<Row>,
    /// Localization error (simulation s, m).
    pub error: &'a [(f64, f64)],
    /// True speed (simulation s, m/s).
    pub speed: &'a [(f64, f64)],
    /// Seconds per task (driving, riding, delivering, docking, …).
    pub tasks: &'a [(String, f64)],
    /// Pictures beside the report (file names, relative).
    pub pictures: &'a [String],
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// A line plot of `points` (x, y) with its axes' ranges labelled.
fn line_plot(points: &[(f64, f64)], x_label: &str, y_label: &str) -> String {
    let (w, h, m) = (720.0, 220.0, 48.0);
    let finite: Vec<(f64, f64)> = points.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
    let mut svg = format!("<svg width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" role=\"img\">");
    if finite.is_empty() {
        svg.push_str("<text x=\"20\" y=\"40\">no data</text></svg>");
        return svg;
    }
    let (x0, x1) = finite.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| (a.0.min(p.0), a.1.max(p.0)));
    let y1 = finite.iter().fold(0.0f64, |a, p| a.max(p.1)).max(1e-9);
    let sx = (w - 2.0 * m) / (x1 - x0).max(1e-9);
    let sy = (h - 2.0 * m) / y1;
    let _ = write!(
        svg,
        "<line x1=\"{m}\" y1=\"{b}\" x2=\"{r}\" y2=\"{b}\" stroke=\"#444\"/><line x1=\"{m}\" y1=\"{m}\" x2=\"{m}\" y2=\"{b}\" stroke=\"#444\"/>",
        b = h - m,
        r = w - m
    );
    let pts: Vec<String> =
        finite.iter().map(|p| format!("{:.1},{:.1}", m + (p.0 - x0) * sx, h - m - p.1 * sy)).collect();
    let _ = write!(svg, "<polyline fill=\"none\" stroke=\"#c0392b\" stroke-width=\"1\" points=\"{}\"/>", pts.join(" "));
    let _ = write!(
        svg,
        "<text x=\"{m}\" y=\"{ty}\" font-size=\"11\">{x0:.0}</text><text x=\"{r}\" y=\"{ty}\" font-size=\"11\" text-anchor=\"end\">{x1:.0} {xl}</text>\
         <text x=\"{lx}\" y=\"{m}\" font-size=\"11\" text-anchor=\"end\">{y1:.3}</text><text x=\"{lx}\" y=\"{b}\" font-size=\"11\" text-anchor=\"end\">0</text>\
         <text x=\"{m}\" y=\"16\" font-size=\"12\">{yl}</text>",
        ty = h - m + 16.0,
        r = w - m,
        lx = m - 4.0,
        b = h - m,
        xl = esc(x_label),
        yl = esc(y_label)
    );
    svg.push_str("</svg>");
    svg
}

/// Horizontal bars of `values` (label, seconds).
fn bars(values: &[(String, f64)]) -> String {
    let (w, row) = (720.0, 24.0);
    let h = row * values.len() as f64 + 10.0;
    let max = values.iter().fold(0.0f64, |a, v| a.max(v.1)).max(1e-9);
    let mut svg = format!("<svg width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" role=\"img\">");
    for (i, (label, v)) in values.iter().enumerate() {
        let y = i as f64 * row + 4.0;
        let len = (w - 260.0) * v / max;
        let _ = write!(
            svg,
            "<text x=\"110\" y=\"{ty}\" font-size=\"12\" text-anchor=\"end\">{}</text><rect x=\"118\" y=\"{y}\" width=\"{len:.1}\" height=\"{bh}\" fill=\"#2e86c1\"/><text x=\"{tx:.1}\" y=\"{ty}\" font-size=\"12\">{v:.0} s</text>",
            esc(label),
            ty = y + 14.0,
            bh = row - 6.0,
            tx = 124.0 + len
        );
    }
    svg.push_str("</svg>");
    svg
}

/// The report as HTML.
pub fn html(r: &Report) -> String {
    let mut s = format!(
        "<!doctype html><meta charset=utf-8><title>{t}</title><style>body{{font-family:sans-serif;margin:2em;max-width:64em}}\
         table{{border-collapse:collapse}}td,th{{border:1px solid #bbb;padding:.3em .6em;text-align:right}}\
         td:first-child,th:first-child{{text-align:left}}img{{max-width:32em;margin:.5em}}</style><h1>{t}</h1>\
         <table id=table2><tr><th>figure</th><th>measured</th><th>paper (Table 2)</th></tr>",
        t = esc(&r.title)
    );
    for row in &r.rows {
        let _ =
            write!(s, "<tr><td>{}</td><td>{}</td><td>{}</td></tr>", esc(&row.what), esc(&row.ours), esc(&row.paper));
    }
    s.push_str("</table><h2>Localization error along the day</h2>");
    s.push_str(&line_plot(r.error, "s", "error (m)"));
    s.push_str("<h2>Speed</h2>");
    s.push_str(&line_plot(r.speed, "s", "speed (m/s)"));
    s.push_str("<h2>Time per task</h2>");
    s.push_str(&bars(r.tasks));
    if !r.pictures.is_empty() {
        s.push_str("<h2>Routes driven (green truth, red estimate)</h2>");
        for p in r.pictures {
            let _ = write!(s, "<img src=\"{0}\" alt=\"{0}\">", esc(p));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_report_holds_the_table_and_a_plot_per_series() {
        let rows = vec![Row { what: "boardings".into(), ours: "5".into(), paper: "5".into() }];
        let error = [(0.0, 0.02), (10.0, 0.05)];
        let speed = [(0.0, 0.0), (10.0, 0.8)];
        let tasks = [("driving".to_string(), 120.0), ("<riding>".to_string(), 30.0)];
        let r = Report { title: "day 1".into(), rows, error: &error, speed: &speed, tasks: &tasks, pictures: &[] };
        let h = html(&r);
        assert!(h.contains("<td>boardings</td><td>5</td><td>5</td>"));
        assert_eq!(h.matches("<polyline").count(), 2);
        // The longest bar is 720 - 260 = 460 px; 30 s of 120 s is a quarter of it.
        assert!(h.contains("width=\"460.0\"") && h.contains("width=\"115.0\""), "{h}");
        assert!(h.contains("&lt;riding&gt;") && !h.contains("<riding>"));
        assert!(line_plot(&[], "s", "m").contains("no data"));
    }
}
