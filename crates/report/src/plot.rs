//! Line charts as inline SVG (no script needed to read them).

use std::fmt::Write;

/// One named line: (x, y) points in order of x.
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

const PALETTE: [&str; 12] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
    "#393b79", "#637939",
];
const W: f64 = 520.0;
const H: f64 = 280.0;
const LEFT: f64 = 58.0;
const RIGHT: f64 = 12.0;
const TOP: f64 = 30.0;
const BOTTOM: f64 = 36.0;

/// "Nice" tick values covering [lo, hi]: steps of 1, 2 or 5 times a power of ten.
fn ticks(lo: f64, hi: f64, target: usize) -> Vec<f64> {
    let span = (hi - lo).max(f64::MIN_POSITIVE);
    let raw = span / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step =
        [1.0, 2.0, 5.0, 10.0].into_iter().map(|m| m * mag).find(|s| span / s <= target as f64).unwrap_or(mag * 10.0);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

fn label(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.0e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// Width of one character of the 10 px tick font, for laying out the legend (an upper
/// bound for the sans-serif fonts a browser picks).
const CHAR_W: f64 = 6.0;

/// Where each series' legend key goes: in rows below the x axis, left to right and
/// wrapped at the plot's width, so that no key covers a curve however many are drawn.
/// Returns each key's (x, y) of its line's left end.
fn legend_layout(series: &[Series]) -> Vec<(f64, f64)> {
    let (mut x, mut y) = (LEFT, H + 6.0);
    series
        .iter()
        .map(|ser| {
            let w = 22.0 + CHAR_W * ser.name.chars().count() as f64 + 14.0;
            if x > LEFT && x + w > W - RIGHT {
                x = LEFT;
                y += 14.0;
            }
            let at = (x, y);
            x += w;
            at
        })
        .collect()
}

/// An SVG chart of `series` (x: training step); `log_y` plots log10(y) and leaves out
/// non-positive values. Returns "" when no series has a plottable point.
pub fn chart(title: &str, y_label: &str, series: &[Series], log_y: bool) -> String {
    let tf = |y: f64| if log_y { y.log10() } else { y };
    let pts: Vec<Vec<(f64, f64)>> = series
        .iter()
        .map(|s| {
            s.points
                .iter()
                .filter(|p| p.0.is_finite() && p.1.is_finite() && (!log_y || p.1 > 0.0))
                .map(|&(x, y)| (x, tf(y)))
                .collect()
        })
        .collect();
    let all: Vec<&(f64, f64)> = pts.iter().flatten().collect();
    if all.is_empty() {
        return String::new();
    }
    let (mut x0, mut x1) = all.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (mut y0, mut y1) = all.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    if x1 <= x0 {
        x1 = x0 + 1.0;
        x0 -= 1.0;
    }
    if y1 - y0 < 1e-9 {
        y0 -= 0.5;
        y1 += 0.5;
    } else {
        let pad = 0.05 * (y1 - y0);
        y0 -= pad;
        y1 += pad;
    }
    if log_y {
        y0 = y0.floor().min(y1 - 1.0);
        y1 = y1.ceil();
    }
    let px = |x: f64| LEFT + (x - x0) / (x1 - x0) * (W - LEFT - RIGHT);
    let py = |y: f64| TOP + (y1 - y) / (y1 - y0) * (H - TOP - BOTTOM);
    let keys = legend_layout(series);
    let height = keys.last().map_or(H, |k| k.1 + 10.0);
    let mut s = String::new();
    let _ = write!(
        s,
        r#"<svg class="chart" viewBox="0 0 {W} {height}" role="img" aria-label="{t}"><title>{t}</title>"#,
        t = crate::html::escape(title)
    );
    let _ = write!(s, r#"<text x="{}" y="18" class="ct">{}</text>"#, LEFT, crate::html::escape(title));
    // Axes and grid.
    let yt: Vec<f64> = if log_y { (y0 as i64..=y1 as i64).map(|e| e as f64).collect() } else { ticks(y0, y1, 5) };
    for &t in &yt {
        let y = py(t);
        let text = if log_y { label(10f64.powf(t)) } else { label(t) };
        let _ = write!(
            s,
            r##"<line x1="{LEFT}" x2="{}" y1="{y:.1}" y2="{y:.1}" stroke="#ddd"/><text x="{}" y="{:.1}" class="tk" text-anchor="end">{text}</text>"##,
            W - RIGHT,
            LEFT - 4.0,
            y + 4.0
        );
    }
    for t in ticks(x0, x1, 6) {
        let x = px(t);
        let _ = write!(
            s,
            r##"<line x1="{x:.1}" x2="{x:.1}" y1="{TOP}" y2="{}" stroke="#eee"/><text x="{x:.1}" y="{}" class="tk" text-anchor="middle">{}</text>"##,
            H - BOTTOM,
            H - BOTTOM + 14.0,
            label(t)
        );
    }
    let _ = write!(
        s,
        r##"<rect x="{LEFT}" y="{TOP}" width="{}" height="{}" fill="none" stroke="#888"/><text x="{}" y="{}" class="tk" text-anchor="middle">step</text><text x="12" y="{}" class="tk" transform="rotate(-90 12 {})" text-anchor="middle">{}</text>"##,
        W - LEFT - RIGHT,
        H - TOP - BOTTOM,
        (LEFT + W - RIGHT) / 2.0,
        H - 4.0,
        (TOP + H - BOTTOM) / 2.0,
        (TOP + H - BOTTOM) / 2.0,
        crate::html::escape(y_label)
    );
    for (i, (ser, p)) in series.iter().zip(&pts).enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        if p.is_empty() {
            continue;
        }
        let path: Vec<String> = p.iter().map(|&(x, y)| format!("{:.1},{:.1}", px(x), py(y))).collect();
        let _ = write!(s, r#"<polyline fill="none" stroke="{c}" stroke-width="1.5" points="{}"/>"#, path.join(" "));
        let (lx, ly) = keys[i];
        let _ = write!(
            s,
            r#"<line x1="{lx}" x2="{}" y1="{ly}" y2="{ly}" stroke="{c}" stroke-width="2"/><text x="{}" y="{}" class="tk">{}</text>"#,
            lx + 18.0,
            lx + 22.0,
            ly + 4.0,
            crate::html::escape(&ser.name)
        );
    }
    s.push_str("</svg>");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 10.0, 5), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        let t = ticks(12.3, 31.7, 5);
        assert_eq!(t, vec![15.0, 20.0, 25.0, 30.0]);
    }

    #[test]
    fn chart_draws_each_series_and_skips_nonpositive_in_log() {
        let a = Series { name: "rgb".into(), points: vec![(0.0, 0.5), (10.0, 0.1), (20.0, 0.0)] };
        let b = Series { name: "σ".into(), points: vec![(0.0, 0.2), (20.0, 0.05)] };
        let svg = chart("Surface losses", "loss", &[a, b], true);
        assert_eq!(svg.matches("<polyline").count(), 2);
        // The zero is left out of the log plot: two points in the first line.
        let first = svg.split("<polyline").nth(1).unwrap();
        let pts = first.split("points=\"").nth(1).unwrap().split('"').next().unwrap();
        assert_eq!(pts.split(' ').count(), 2);
        assert!(chart("empty", "y", &[Series { name: "x".into(), points: vec![] }], false).is_empty());
    }

    #[test]
    fn legend_keys_sit_below_the_plot_in_rows_that_fit_its_width() {
        let names =
            ["rgb", "σ", "colour", "eikonal", "depth", "multiview photometric", "sweep points", "camera free space"];
        let series: Vec<Series> =
            names.iter().map(|n| Series { name: (*n).into(), points: vec![(0.0, 1.0)] }).collect();
        let keys = legend_layout(&series);
        for ((x, y), ser) in keys.iter().zip(&series) {
            assert!(*y > H - BOTTOM + 14.0, "{} at y {y} is inside the plot", ser.name);
            assert!(
                *x >= LEFT && x + 22.0 + CHAR_W * ser.name.chars().count() as f64 <= W - RIGHT,
                "{} overflows",
                ser.name
            );
        }
        let rows = keys.iter().map(|k| k.1 as i64).collect::<std::collections::BTreeSet<_>>().len();
        assert!(rows >= 2, "eight names wrap onto more than one row");
        // The SVG is made taller to hold them.
        let svg = chart("Surface losses", "loss", &series, false);
        let last = keys.last().unwrap().1;
        assert!(svg.contains(&format!("viewBox=\"0 0 {W} {}\"", last + 10.0)), "{}", &svg[..120]);
    }
}
