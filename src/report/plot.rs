//! The plotting toolkit of the reports: stacked time panels, log-frequency helpers and the
//! colours, over `plotters`' SVG backend.

use std::ops::Range;

use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

/// Plot width, px.
pub(super) const WIDTH: u32 = 1000;
/// Height of one stacked panel, px.
pub(super) const PANEL_H: u32 = 260;
/// Beyond this many points a series is min/max-decimated (keeps the SVG small, the envelope intact).
pub(super) const MAX_POINTS: usize = 2400;
/// Lowest phase drawn on the Bode plot, deg (the delay makes the phase fall without bound).
pub(super) const PHASE_FLOOR_DEG: f64 = -450.0;

pub(super) const C_BLUE: RGBColor = RGBColor(31, 119, 180);
pub(super) const C_ORANGE: RGBColor = RGBColor(230, 120, 20);
pub(super) const C_GREEN: RGBColor = RGBColor(44, 160, 44);
pub(super) const C_RED: RGBColor = RGBColor(214, 39, 40);
pub(super) const C_PURPLE: RGBColor = RGBColor(148, 103, 189);
pub(super) const C_GREY: RGBColor = RGBColor(110, 110, 110);
pub(super) const C_BLACK: RGBColor = RGBColor(0, 0, 0);

pub(super) fn plot_err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("{e}")
}

/// One line on a panel.
pub(super) struct Line<'a> {
    pub(super) label: &'a str,
    pub(super) x: &'a [f64],
    pub(super) y: &'a [f64],
    pub(super) color: RGBColor,
    pub(super) dashed: bool,
}

impl<'a> Line<'a> {
    pub(super) fn solid(label: &'a str, x: &'a [f64], y: &'a [f64], color: RGBColor) -> Self {
        Line {
            label,
            x,
            y,
            color,
            dashed: false,
        }
    }

    pub(super) fn dashed(label: &'a str, x: &'a [f64], y: &'a [f64], color: RGBColor) -> Self {
        Line {
            label,
            x,
            y,
            color,
            dashed: true,
        }
    }
}

/// A horizontal reference line across a panel (e.g. the identified value).
pub(super) struct HLine {
    pub(super) label: String,
    pub(super) y: f64,
    pub(super) color: RGBColor,
}

/// A time-series panel: lines plus horizontal reference lines.
pub(super) struct Panel<'a> {
    pub(super) caption: String,
    pub(super) y_desc: &'a str,
    pub(super) lines: Vec<Line<'a>>,
    pub(super) hlines: Vec<HLine>,
}

pub(super) fn has_data(xs: &[f64], ys: &[f64]) -> bool {
    xs.iter()
        .zip(ys)
        .any(|(x, y)| x.is_finite() && y.is_finite())
}

/// Finite min/max of some values.
pub(super) fn finite_span<'a>(values: impl IntoIterator<Item = &'a f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// A range around `lo..hi` padded by `frac` of its width; a degenerate range is widened
/// around its centre (by 10 % of the value, or ±1 at zero).
pub(super) fn padded(lo: f64, hi: f64, frac: f64) -> Range<f64> {
    let width = hi - lo;
    let scale = lo.abs().max(hi.abs());
    if width > 1e-9 * scale && width.is_finite() {
        let pad = width * frac;
        (lo - pad)..(hi + pad)
    } else {
        let c = 0.5 * (lo + hi);
        let h = if c.abs() > f64::MIN_POSITIVE {
            0.1 * c.abs()
        } else {
            1.0
        };
        (c - h)..(c + h)
    }
}

/// The (x, y) points as continuous runs: non-finite values and points outside `y_keep`
/// break the line instead of being drawn to the border. Long series are min/max-decimated
/// to about [`MAX_POINTS`] points.
pub(super) fn runs(xs: &[f64], ys: &[f64], y_keep: Range<f64>) -> Vec<Vec<(f64, f64)>> {
    let n = xs.len().min(ys.len());
    let ok = |i: usize| {
        xs[i].is_finite() && ys[i].is_finite() && ys[i] >= y_keep.start && ys[i] <= y_keep.end
    };
    let bucket = n.div_ceil(MAX_POINTS / 2).max(1);
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    let mut start = 0;
    while start < n {
        let end = (start + bucket).min(n);
        // The finite min and max of the bucket, in index order; a bad point ends the run.
        let mut lo: Option<usize> = None;
        let mut hi: Option<usize> = None;
        let mut broken = false;
        for i in start..end {
            if !ok(i) {
                broken = true;
                continue;
            }
            if lo.is_none_or(|j| ys[i] < ys[j]) {
                lo = Some(i);
            }
            if hi.is_none_or(|j| ys[i] > ys[j]) {
                hi = Some(i);
            }
        }
        if bucket == 1 {
            if let Some(i) = lo {
                cur.push((xs[i], ys[i]));
            }
        } else {
            let mut picks: Vec<usize> = lo.into_iter().chain(hi).collect();
            picks.sort_unstable();
            picks.dedup();
            cur.extend(picks.into_iter().map(|i| (xs[i], ys[i])));
        }
        if broken && !cur.is_empty() {
            out.push(std::mem::take(&mut cur));
        }
        start = end;
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

pub(super) fn style(color: RGBColor) -> ShapeStyle {
    color.stroke_width(2)
}

/// Draws `runs` as one labelled series (the label once).
pub(super) fn draw_runs<'a, 'b: 'a, X>(
    chart: &mut ChartContext<'a, SVGBackend<'b>, Cartesian2d<X, RangedCoordf64>>,
    runs: Vec<Vec<(f64, f64)>>,
    label: &str,
    color: RGBColor,
    dashed: bool,
) -> Result<()>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let st = style(color);
    for (k, run) in runs.into_iter().enumerate() {
        let anno = if dashed {
            chart
                .draw_series(DashedLineSeries::new(run, 8, 5, st))
                .map_err(plot_err)?
        } else {
            chart
                .draw_series(LineSeries::new(run, st))
                .map_err(plot_err)?
        };
        if k == 0 && !label.is_empty() {
            let anno = anno.label(label.to_string());
            if dashed {
                anno.legend(move |(x, y)| {
                    DashedPathElement::new(vec![(x, y), (x + 24, y)], 6, 3, style(color))
                });
            } else {
                anno.legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], style(color))
                });
            }
        }
    }
    Ok(())
}

/// A chart with linear or log x on `area`, with mesh, axis descriptions and caption.
pub(super) fn chart_on<'a, 'b, X>(
    area: &'a DrawingArea<SVGBackend<'b>, Shift>,
    caption: &str,
    x: X,
    y: Range<f64>,
) -> Result<ChartContext<'a, SVGBackend<'b>, Cartesian2d<X::CoordDescType, RangedCoordf64>>>
where
    X: AsRangedCoord<Value = f64>,
{
    ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 18))
        .margin(8)
        .margin_right(20)
        .x_label_area_size(42)
        .y_label_area_size(78)
        .build_cartesian_2d(x, y)
        .map_err(plot_err)
}

pub(super) fn mesh<'a, 'b: 'a, X>(
    chart: &mut ChartContext<'a, SVGBackend<'b>, Cartesian2d<X, RangedCoordf64>>,
    x_desc: &str,
    y_desc: &str,
) -> Result<()>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let y = chart.y_range();
    let scale = y.start.abs().max(y.end.abs());
    let fmt = move |v: &f64| tick(*v, scale);
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 14))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(205, 205, 205))
        .x_labels(12)
        .y_labels(7)
        .y_label_formatter(&fmt)
        .draw()
        .map_err(plot_err)
}

pub(super) fn legend<'a, 'b: 'a, X>(
    chart: &mut ChartContext<'a, SVGBackend<'b>, Cartesian2d<X, RangedCoordf64>>,
    pos: SeriesLabelPosition,
) -> Result<()>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_series_labels()
        .position(pos)
        .label_font(("sans-serif", 13))
        .background_style(WHITE.mix(0.85))
        .border_style(C_GREY)
        .draw()
        .map_err(plot_err)
}

/// A tick label: short, and scientific only where needed; rounding noise of a tick at
/// zero on an axis of magnitude `scale` prints as "0".
pub(super) fn tick(v: f64, scale: f64) -> String {
    if v == 0.0 || v.abs() < 1e-9 * scale {
        return "0".into();
    }
    let a = v.abs();
    if (1e-3..1e5).contains(&a) {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        if s == "-0" { "0".into() } else { s.into() }
    } else {
        format!("{v:.2e}")
    }
}

/// Draws a stack of time-series panels sharing the time axis.
pub(super) fn time_panels(
    title: &str,
    x_desc: &str,
    panels: &[Panel<'_>],
) -> Result<Option<String>> {
    let any = panels
        .iter()
        .flat_map(|p| &p.lines)
        .any(|l| has_data(l.x, l.y));
    if !any {
        return Ok(None);
    }
    let t_span = finite_span(
        panels
            .iter()
            .flat_map(|p| &p.lines)
            .filter(|l| has_data(l.x, l.y))
            .flat_map(|l| l.x.iter()),
    )
    .expect("a line has data");
    let t_range = if t_span.1 > t_span.0 {
        t_span.0..t_span.1
    } else {
        padded(t_span.0, t_span.1, 0.05)
    };

    let mut svg = String::new();
    {
        let height = 34 + PANEL_H * panels.len() as u32;
        let root = SVGBackend::with_string(&mut svg, (WIDTH, height)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let root = root.titled(title, ("sans-serif", 22)).map_err(plot_err)?;
        let areas = root.split_evenly((panels.len(), 1));
        for (area, panel) in areas.iter().zip(panels) {
            draw_time_panel(area, panel, t_range.clone(), x_desc)?;
        }
        root.present().map_err(plot_err)?;
    }
    Ok(Some(svg))
}

pub(super) fn draw_time_panel(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    panel: &Panel<'_>,
    t_range: Range<f64>,
    x_desc: &str,
) -> Result<()> {
    let data: Vec<&Line<'_>> = panel.lines.iter().filter(|l| has_data(l.x, l.y)).collect();
    let hlines: Vec<&HLine> = panel.hlines.iter().filter(|h| h.y.is_finite()).collect();
    let span = finite_span(
        data.iter()
            .flat_map(|l| l.y.iter())
            .chain(hlines.iter().map(|h| &h.y)),
    );
    let y_range = match span {
        Some((lo, hi)) => padded(lo, hi, 0.08),
        None => 0.0..1.0,
    };
    let mut chart = chart_on(area, &panel.caption, t_range.clone(), y_range.clone())?;
    mesh(&mut chart, x_desc, panel.y_desc)?;
    if data.is_empty() {
        let mid = 0.5 * (t_range.start + t_range.end);
        chart
            .draw_series(std::iter::once(Text::new(
                "no data recorded",
                (mid, 0.5),
                ("sans-serif", 16).into_font().color(&C_GREY),
            )))
            .map_err(plot_err)?;
        return Ok(());
    }
    for h in &hlines {
        let pts = vec![(t_range.start, h.y), (t_range.end, h.y)];
        draw_runs(&mut chart, vec![pts], &h.label, h.color, true)?;
    }
    for l in &data {
        draw_runs(
            &mut chart,
            runs(l.x, l.y, f64::NEG_INFINITY..f64::INFINITY),
            l.label,
            l.color,
            l.dashed,
        )?;
    }
    let pts = data
        .iter()
        .flat_map(|l| runs(l.x, l.y, f64::NEG_INFINITY..f64::INFINITY))
        .flatten()
        .chain(hlines.iter().flat_map(|h| {
            let t = t_range.clone();
            (0..=20).map(move |k| (t.start + (t.end - t.start) * k as f64 / 20.0, h.y))
        }));
    let corner = emptiest_corner(pts, &t_range, &y_range);
    legend(&mut chart, corner)
}

/// The legend corner with the fewest data points under it (ties: upper right first).
pub(super) fn emptiest_corner(
    pts: impl Iterator<Item = (f64, f64)>,
    x: &Range<f64>,
    y: &Range<f64>,
) -> SeriesLabelPosition {
    // Upper right, lower right, upper left, lower left.
    let mut count = [0usize; 4];
    for (px, py) in pts {
        let u = (px - x.start) / (x.end - x.start);
        let v = (py - y.start) / (y.end - y.start);
        let right = u > 0.6;
        let left = u < 0.4;
        let top = v > 0.6;
        let bottom = v < 0.4;
        for (k, hit) in [right && top, right && bottom, left && top, left && bottom]
            .into_iter()
            .enumerate()
        {
            count[k] += usize::from(hit);
        }
    }
    let best = (0..4).min_by_key(|k| count[*k]).unwrap_or(0);
    [
        SeriesLabelPosition::UpperRight,
        SeriesLabelPosition::LowerRight,
        SeriesLabelPosition::UpperLeft,
        SeriesLabelPosition::LowerLeft,
    ][best]
        .clone()
}

/// Linear interpolation of `ys` at `x` on a log-`xs` axis (xs ascending, positive).
pub(super) fn interp_log(xs: &[f64], ys: &[f64], x: f64) -> Option<f64> {
    if !(x > 0.0 && x.is_finite()) {
        return None;
    }
    xs.windows(2).zip(ys.windows(2)).find_map(|(xw, yw)| {
        let (x0, x1) = (xw[0], xw[1]);
        if !(x0 > 0.0 && x1 > x0 && yw[0].is_finite() && yw[1].is_finite()) {
            return None;
        }
        (x0 <= x && x <= x1).then(|| {
            let s = (x.ln() - x0.ln()) / (x1.ln() - x0.ln());
            yw[0] + s * (yw[1] - yw[0])
        })
    })
}

/// The first frequency where `ys` crosses `level` downwards, interpolated on log x.
pub(super) fn crossing_down(xs: &[f64], ys: &[f64], level: f64) -> Option<f64> {
    xs.windows(2).zip(ys.windows(2)).find_map(|(xw, yw)| {
        let (x0, x1) = (xw[0], xw[1]);
        let (a, b) = (yw[0] - level, yw[1] - level);
        if !(x0 > 0.0 && x1 > x0 && a.is_finite() && b.is_finite()) {
            return None;
        }
        (a >= 0.0 && b < 0.0).then(|| {
            let s = a / (a - b);
            (x0.ln() + s * (x1.ln() - x0.ln())).exp()
        })
    })
}
