//! Server-side SVG plots, written by hand: line and scatter charts with named
//! series, horizontal reference lines, linear or log10 axes, "nice" ticks, a
//! legend and a title, in a fixed viewBox. Pure: a [`Chart`] in, a `String`
//! holding one `<svg ...>...</svg>` element out. No JavaScript: a point's
//! exact values are in its `data-x` / `data-y` attributes and, readable, in
//! its `<title>` (the browser's tooltip).
//!
//! # The escaping invariant
//!
//! The pages embed this SVG inline, and askama would escape it as text, so the
//! templates render it with `|safe`, and *only* the SVG made here. That is
//! sound because this module escapes every text it writes ([`escape`]: `&`,
//! `<`, `>`, `"` and `'`, and it drops characters XML does not allow): series
//! names, point labels, titles, axis titles and reference-line labels may all
//! come from users (method names). Numbers are written by Rust's formatting
//! and colours, dashes and marker shapes are constants. Anything added to
//! this module that writes text must go through [`escape`].
//!
//! # What is drawn
//!
//! - Non-finite coordinates are dropped, and on a log10 axis so are values
//!   that are not positive; a line breaks where a point was dropped.
//! - An axis without a fixed range spans the data (and the reference lines),
//!   widened to the outer ticks. Points outside a fixed range are not drawn.
//! - Ticks step by 1, 2 or 5 times a power of ten on linear axes, and by
//!   decades on log10 axes (with 2 and 5 in between when the axis spans one
//!   decade or less).
//! - Series take a colour from a colour-blind-safe palette (Okabe and Ito) and
//!   a marker shape and a dash pattern of their own, so that a plot still
//!   reads in grayscale. Secondary series (the baselines) are drawn thinner
//!   with hollow markers.
//! - A chart with no point left to draw is a "no data" SVG of the same size.

use std::fmt::Write as _;

pub mod map;

/// The viewBox width.
pub const WIDTH: f64 = 800.0;
/// The viewBox height.
pub const HEIGHT: f64 = 400.0;

const MARGIN_LEFT: f64 = 78.0;
const MARGIN_TOP: f64 = 40.0;
const MARGIN_BOTTOM: f64 = 54.0;
const MARGIN_RIGHT: f64 = 24.0;
/// The legend's column, right of the plot area.
const LEGEND_WIDTH: f64 = 250.0;
const LEGEND_ROW: f64 = 19.0;
/// Between the frame and the outermost data pixel, so that markers on the
/// axis range's ends are drawn whole.
const INSET: f64 = 8.0;
const MARKER_RADIUS: f64 = 4.5;

/// A series of more points than this is drawn as one path of dots (each a
/// zero-length stroke with a round cap), without a marker, a tooltip and the
/// exact values per point: a marker each made a 3500-pose map 700 kB. Dots
/// that fall on one half-pixel cell are drawn once.
const DENSE: usize = 600;
/// Legend names and titles longer than this are cut (the full text is in a `<title>`).
const LEGEND_CHARS: usize = 26;
const TITLE_CHARS: usize = 96;

/// Okabe and Ito's colour-blind-safe palette, without its yellow (too pale on white).
pub const PALETTE: [&str; 7] = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000"];
/// Dash patterns (SVG `stroke-dasharray`), "" for solid.
pub const DASHES: [&str; 6] = ["", "7 4", "2 3", "9 3 2 3", "4 2", "12 3 3 3 3 3"];
/// Marker shapes, in the order series take them.
pub const MARKERS: [&str; 7] = ["circle", "square", "triangle", "diamond", "triangle-down", "plus", "cross"];

const FONT: &str = "system-ui, -apple-system, 'Segoe UI', Roboto, sans-serif";
const TEXT: &str = "#1d2228";
const MUTED: &str = "#5f6b76";
const GRID: &str = "#e3e8ed";
const FRAME: &str = "#8c959f";
const REFERENCE: &str = "#4d565f";

// ---- the chart description ----

/// How an axis maps values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scale {
    Linear,
    /// Logarithmic, base 10: values that are not positive are dropped.
    Log10,
}

/// One axis: its title, scale and, optionally, a fixed range.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    pub title: String,
    pub scale: Scale,
    /// `None`: the data's range, widened to the outer ticks.
    pub range: Option<(f64, f64)>,
}

impl Axis {
    pub fn linear(title: impl Into<String>) -> Self {
        Axis { title: title.into(), scale: Scale::Linear, range: None }
    }

    pub fn log10(title: impl Into<String>) -> Self {
        Axis { title: title.into(), scale: Scale::Log10, range: None }
    }

    /// A fixed range (ignored if it is not usable on this scale).
    pub fn with_range(mut self, lo: f64, hi: f64) -> Self {
        self.range = Some((lo, hi));
        self
    }
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// A line through the points, in order, without markers.
    Line,
    /// Markers only (a scatter plot).
    Points,
    /// A line and a marker on every point.
    LinePoints,
}

/// A named series of (x, y) points.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub name: String,
    /// An identifier written as the series' `data-key` (e.g. a submission id).
    pub key: Option<String>,
    pub points: Vec<(f64, f64)>,
    /// Per point, a label for its `<title>` (a dataset's slug); may be empty.
    pub labels: Vec<String>,
    pub style: Style,
    /// Drawn thinner, with hollow markers (baselines, beside the entries).
    pub secondary: bool,
    /// Per point, an interval of y (lower, upper) drawn as a translucent band
    /// in the series' colour under the lines (a confidence interval); empty: none.
    pub band: Vec<(f64, f64)>,
}

impl Series {
    pub fn new(name: impl Into<String>, style: Style, points: Vec<(f64, f64)>) -> Self {
        Series { name: name.into(), key: None, points, labels: Vec::new(), style, secondary: false, band: Vec::new() }
    }

    pub fn line(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Series::new(name, Style::Line, points)
    }

    pub fn points(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Series::new(name, Style::Points, points)
    }

    pub fn line_points(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Series::new(name, Style::LinePoints, points)
    }

    /// Per point, the interval of y to shade around it.
    pub fn with_band(mut self, band: Vec<(f64, f64)>) -> Self {
        self.band = band;
        self
    }

    pub fn with_labels(mut self, labels: Vec<String>) -> Self {
        self.labels = labels;
        self
    }

    pub fn with_key(mut self, key: impl Into<String>) -> Self {
        self.key = Some(key.into());
        self
    }

    pub fn secondary(mut self, secondary: bool) -> Self {
        self.secondary = secondary;
        self
    }
}

/// A horizontal reference line across the plot (e.g. chi2 of the ground truth).
#[derive(Debug, Clone, PartialEq)]
pub struct RefLine {
    pub y: f64,
    pub label: String,
}

/// A chart: a title, two axes, series and reference lines.
#[derive(Debug, Clone, PartialEq)]
pub struct Chart {
    pub title: String,
    pub x: Axis,
    pub y: Axis,
    pub series: Vec<Series>,
    pub ref_lines: Vec<RefLine>,
    /// Pixels between consecutive series along x ("dodging"), so that equal
    /// curves stay visible side by side; 0 draws every point at its value.
    pub dodge: f64,
    /// What the hollow markers of secondary series mean (e.g. "hollow: baselines"),
    /// said at the legend's end when some series is secondary.
    pub secondary_label: Option<String>,
}

impl Chart {
    pub fn new(title: impl Into<String>, x: Axis, y: Axis) -> Self {
        Chart {
            title: title.into(),
            x,
            y,
            series: Vec::new(),
            ref_lines: Vec::new(),
            dodge: 0.0,
            secondary_label: None,
        }
    }

    pub fn with_series(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }

    pub fn with_ref_line(mut self, y: f64, label: impl Into<String>) -> Self {
        self.ref_lines.push(RefLine { y, label: label.into() });
        self
    }

    pub fn with_secondary_label(mut self, label: impl Into<String>) -> Self {
        self.secondary_label = Some(label.into());
        self
    }

    pub fn with_dodge(mut self, pixels: f64) -> Self {
        self.dodge = if pixels.is_finite() { pixels } else { 0.0 };
        self
    }
}

// ---- escaping and numbers ----

/// Text as XML character data or an attribute value: `& < > " '` escaped, and
/// the characters XML 1.0 does not allow (most controls) dropped.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            '\t' | '\n' | '\r' => out.push(c),
            c if (c as u32) < 0x20 || c == '\u{FFFE}' || c == '\u{FFFF}' => {}
            c => out.push(c),
        }
    }
    out
}

/// At most `max` characters, with "…" when cut.
fn clip(s: &str, max: usize) -> String {
    match s.char_indices().nth(max.saturating_sub(1)) {
        Some((i, _)) if s.chars().count() > max => format!("{}…", &s[..i]),
        _ => s.to_owned(),
    }
}

/// The exact value, as Rust writes it (shortest round trip): for `data-x`.
fn exact(v: f64) -> String {
    format!("{v:?}")
}

/// A readable value: 6 significant digits (for tooltips).
pub fn readable(v: f64) -> String {
    if v == 0.0 {
        return "0".to_owned();
    }
    let a = v.abs();
    if (1e-4..1e6).contains(&a) {
        let decimals = (5 - a.log10().floor() as i32).clamp(0, 10) as usize;
        let s = format!("{v:.decimals$}");
        let s = if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_owned() } else { s };
        if s.trim_start_matches('-').split('.').next().is_some_and(|int| int.len() <= 6) {
            return s;
        }
    }
    sci(&format!("{v:.5e}"))
}

/// "2.50e-5" as "2.5e-5".
fn sci(s: &str) -> String {
    match s.split_once('e') {
        Some((m, e)) if m.contains('.') => format!("{}e{e}", m.trim_end_matches('0').trim_end_matches('.')),
        _ => s.to_owned(),
    }
}

/// A pixel coordinate (two decimals).
fn px(v: f64) -> String {
    let s = format!("{v:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".to_owned() } else { s.to_owned() }
}

// ---- ticks ----

/// An axis' range and its labelled tick values.
#[derive(Debug, Clone, PartialEq)]
pub struct Ticks {
    pub lo: f64,
    pub hi: f64,
    pub values: Vec<f64>,
    pub labels: Vec<String>,
}

/// `mantissa * 10^exp` as a tick label: plainly, or as "2.5e-7" when
/// `scientific`.
fn tick_label(mantissa: i64, exp: i32, scientific: bool) -> String {
    if mantissa == 0 {
        return "0".to_owned();
    }
    let v = scaled(mantissa, exp);
    if scientific {
        let digits = mantissa.unsigned_abs().to_string().len() as i32;
        let precision = (digits - 1).max(0) as usize;
        format!("{v:.precision$e}")
    } else {
        let decimals = (-exp).max(0) as usize;
        format!("{v:.decimals$}")
    }
}

/// `mantissa * 10^exp`, correctly rounded where possible (3 * 10^-1 is 0.3, not 0.30000000000000004).
fn scaled(mantissa: i64, exp: i32) -> f64 {
    let exp = exp.clamp(-320, 320);
    if exp >= 0 { mantissa as f64 * 10f64.powi(exp) } else { mantissa as f64 / 10f64.powi(-exp) }
}

/// Ticks over `[lo, hi]` stepping by 1, 2 or 5 times a power of ten, about
/// `target` of them. With `widen`, the range grows to the outer ticks.
pub fn linear_ticks(lo: f64, hi: f64, target: usize, widen: bool) -> Ticks {
    let (mut lo, mut hi) = if lo <= hi { (lo, hi) } else { (hi, lo) };
    if !(lo.is_finite() && hi.is_finite()) {
        (lo, hi) = (0.0, 1.0);
    }
    if lo == hi {
        let half = if lo == 0.0 { 1.0 } else { lo.abs() / 2.0 };
        (lo, hi) = (lo - half, hi + half);
    }
    let span = hi - lo;
    if !span.is_finite() || span <= 0.0 {
        // Too wide to step (near f64::MAX), or too narrow to tell apart: the ends only.
        return Ticks { lo, hi, values: vec![lo, hi], labels: vec![readable(lo), readable(hi)] };
    }
    let raw = span / target.max(1) as f64;
    let mut exp = raw.log10().floor() as i32;
    let norm = raw / 10f64.powi(exp);
    let mut mult: i64 = match norm {
        n if n <= 1.0 + 1e-9 => 1,
        n if n <= 2.0 + 1e-9 => 2,
        n if n <= 5.0 + 1e-9 => 5,
        _ => 10,
    };
    if mult == 10 {
        mult = 1;
        exp += 1;
    }
    let step = scaled(mult, exp);
    let (first, last) = if widen {
        ((lo / step + 1e-9).floor(), (hi / step - 1e-9).ceil())
    } else {
        ((lo / step - 1e-9).ceil(), (hi / step + 1e-9).floor())
    };
    if !(first.is_finite() && last.is_finite()) || last - first > 200.0 || first.abs() > 1e15 || last.abs() > 1e15 {
        return Ticks { lo, hi, values: vec![lo, hi], labels: vec![readable(lo), readable(hi)] };
    }
    let (first, last) = (first as i64, last as i64);
    if widen {
        lo = scaled(first * mult, exp);
        hi = scaled(last * mult, exp);
    }
    let largest = scaled(first.abs().max(last.abs()) * mult, exp);
    let scientific = exp < -4 || largest >= 1e6;
    let mut ticks = Ticks { lo, hi, values: Vec::new(), labels: Vec::new() };
    for i in first..=last {
        ticks.values.push(scaled(i * mult, exp));
        ticks.labels.push(tick_label(i * mult, exp, scientific));
    }
    ticks
}

/// Ticks over `[lo, hi]` (both positive) at decades, and at 2 and 5 times
/// them when the range spans a decade or less. With `widen`, the range grows
/// to whole decades.
pub fn log_ticks(lo: f64, hi: f64, widen: bool) -> Ticks {
    let (mut lo, mut hi) = if lo <= hi { (lo, hi) } else { (hi, lo) };
    if !(lo > 0.0 && hi.is_finite() && lo.is_finite()) {
        (lo, hi) = (1.0, 10.0);
    }
    let mut dlo = ((lo.log10() + 1e-9).floor() as i32).clamp(-300, 300);
    let mut dhi = ((hi.log10() - 1e-9).ceil() as i32).clamp(-300, 300);
    if dhi <= dlo {
        dhi = dlo + 1;
    }
    if widen {
        lo = scaled(1, dlo);
        hi = scaled(1, dhi);
    } else {
        dlo = dlo.min(dhi - 1);
    }
    let decades = dhi - dlo;
    let every = ((decades + 7) / 8).max(1);
    let scientific = |e: i32| !(-4..=5).contains(&e);
    let inside = |v: f64| v >= lo * (1.0 - 1e-9) && v <= hi * (1.0 + 1e-9);
    let mut ticks: Vec<(f64, String)> = Vec::new();
    let mut d = dlo;
    while d <= dhi {
        let v = scaled(1, d);
        if inside(v) {
            ticks.push((v, tick_label(1, d, scientific(d))));
        }
        d += every;
    }
    if decades <= 1 || ticks.len() < 2 {
        for d in dlo..=dhi {
            for m in [2, 5] {
                let v = scaled(m, d);
                if inside(v) {
                    ticks.push((v, tick_label(m, d, scientific(d))));
                }
            }
        }
        ticks.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    if ticks.is_empty() {
        ticks = vec![(lo, readable(lo)), (hi, readable(hi))];
    }
    let (values, labels) = ticks.into_iter().unzip();
    Ticks { lo, hi, values, labels }
}

// ---- mapping values to pixels ----

/// Maps an axis' values to pixels: `lo` to `px_lo`, `hi` to `px_hi`
/// (for y, `px_lo` is the bottom, the larger pixel).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mapping {
    pub scale: Scale,
    pub lo: f64,
    pub hi: f64,
    pub px_lo: f64,
    pub px_hi: f64,
}

impl Mapping {
    fn t(&self, v: f64) -> Option<f64> {
        match self.scale {
            _ if !v.is_finite() => None,
            Scale::Linear => Some(v),
            Scale::Log10 => (v > 0.0).then(|| v.log10()),
        }
    }

    /// The value's pixel, or `None` if it cannot be drawn on this axis
    /// (non-finite, or not positive on a log axis). Values outside the range
    /// map outside the pixel range.
    pub fn map(&self, v: f64) -> Option<f64> {
        let (a, b, x) = (self.t(self.lo)?, self.t(self.hi)?, self.t(v)?);
        if b == a {
            return Some((self.px_lo + self.px_hi) / 2.0);
        }
        Some(self.px_lo + (x - a) / (b - a) * (self.px_hi - self.px_lo))
    }

    /// Whether `v` can be drawn and lies within the range.
    pub fn contains(&self, v: f64) -> bool {
        let (Some(a), Some(b), Some(x)) = (self.t(self.lo), self.t(self.hi), self.t(v)) else { return false };
        let slack = (b - a).abs() * 1e-9;
        x >= a.min(b) - slack && x <= a.max(b) + slack
    }
}

/// Where a chart's data goes: the plot area and the two mappings.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// The plot area's frame: left, top, right, bottom.
    pub left: f64,
    pub top: f64,
    pub right: f64,
    pub bottom: f64,
    pub x: Mapping,
    pub y: Mapping,
    pub x_ticks: Ticks,
    pub y_ticks: Ticks,
}

impl Frame {
    /// The pixel of a point, if it is drawable and within both ranges.
    pub fn place(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        if !(self.x.contains(x) && self.y.contains(y)) {
            return None;
        }
        Some((self.x.map(x)?, self.y.map(y)?))
    }
}

impl Chart {
    /// The points of series `i` that can be drawn on these axes' scales (finite,
    /// positive on log axes), with their indices in the series.
    fn drawable(&self, s: &Series) -> Vec<(usize, f64, f64)> {
        let ok = |v: f64, scale: Scale| v.is_finite() && (scale == Scale::Linear || v > 0.0);
        s.points
            .iter()
            .enumerate()
            .filter(|(_, (x, y))| ok(*x, self.x.scale) && ok(*y, self.y.scale))
            .map(|(i, &(x, y))| (i, x, y))
            .collect()
    }

    fn has_legend(&self) -> bool {
        !self.series.is_empty()
    }

    /// The plot area and mappings, or `None` when no point can be drawn.
    pub fn frame(&self) -> Option<Frame> {
        let points: Vec<(f64, f64)> =
            self.series.iter().flat_map(|s| self.drawable(s)).map(|(_, x, y)| (x, y)).collect();
        if points.is_empty() {
            return None;
        }
        let ys = points.iter().map(|p| p.1).chain(
            self.ref_lines.iter().map(|r| r.y).filter(|&y| y.is_finite() && (self.y.scale == Scale::Linear || y > 0.0)),
        );
        let x_range = min_max(points.iter().map(|p| p.0))?;
        let y_range = min_max(ys)?;
        Some(Frame::new(&self.x, &self.y, x_range, y_range, self.has_legend()))
    }
}

impl Frame {
    /// The plot area of an 800 x 400 chart (narrower with a legend column)
    /// and its axes' mappings over `data`'s ranges or the axes' fixed ones.
    fn new(x_axis: &Axis, y_axis: &Axis, x_range: (f64, f64), y_range: (f64, f64), legend: bool) -> Frame {
        let (left, top) = (MARGIN_LEFT, MARGIN_TOP);
        let right = WIDTH - if legend { LEGEND_WIDTH } else { MARGIN_RIGHT };
        let bottom = HEIGHT - MARGIN_BOTTOM;
        let x_ticks = axis_ticks(x_axis, x_range, 7);
        let y_ticks = axis_ticks(y_axis, y_range, 6);
        let x =
            Mapping { scale: x_axis.scale, lo: x_ticks.lo, hi: x_ticks.hi, px_lo: left + INSET, px_hi: right - INSET };
        let y =
            Mapping { scale: y_axis.scale, lo: y_ticks.lo, hi: y_ticks.hi, px_lo: bottom - INSET, px_hi: top + INSET };
        Frame { left, top, right, bottom, x, y, x_ticks, y_ticks }
    }
}

fn min_max(vs: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    vs.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// An axis' ticks: over its fixed range when usable, else over the data, widened.
fn axis_ticks(axis: &Axis, data: (f64, f64), target: usize) -> Ticks {
    let fixed = axis
        .range
        .filter(|&(lo, hi)| lo.is_finite() && hi.is_finite() && lo < hi && (axis.scale == Scale::Linear || lo > 0.0));
    match (axis.scale, fixed) {
        (Scale::Linear, Some((lo, hi))) => linear_ticks(lo, hi, target, false),
        (Scale::Linear, None) => linear_ticks(data.0, data.1, target, true),
        (Scale::Log10, Some((lo, hi))) => log_ticks(lo, hi, false),
        (Scale::Log10, None) => log_ticks(data.0, data.1, true),
    }
}

// ---- markers ----

/// The outline of marker `shape` (an index into [`MARKERS`]) centred on the
/// origin, as SVG path data.
fn marker_path(shape: usize, r: f64) -> String {
    let f = px;
    match shape % MARKERS.len() {
        0 => format!("M{} 0a{r} {r} 0 1 0 {} 0a{r} {r} 0 1 0 {} 0Z", f(-r), f(2.0 * r), f(-2.0 * r)),
        1 => {
            let s = r * 0.9;
            format!("M{} {}H{}V{}H{}Z", f(-s), f(-s), f(s), f(s), f(-s))
        }
        2 => format!("M0 {}L{} {}L{} {}Z", f(-1.2 * r), f(1.1 * r), f(0.8 * r), f(-1.1 * r), f(0.8 * r)),
        3 => format!("M0 {}L{} 0L0 {}L{} 0Z", f(-1.3 * r), f(1.3 * r), f(1.3 * r), f(-1.3 * r)),
        4 => format!("M0 {}L{} {}L{} {}Z", f(1.2 * r), f(1.1 * r), f(-0.8 * r), f(-1.1 * r), f(-0.8 * r)),
        5 => {
            let (a, b) = (r * 1.15, r * 0.4);
            format!(
                "M{} {}H{}V{}H{}V{}H{}V{}H{}V{}H{}V{}Z",
                f(-b),
                f(-a),
                f(b),
                f(-b),
                f(a),
                f(b),
                f(b),
                f(a),
                f(-b),
                f(b),
                f(-a),
                f(-b)
            )
        }
        _ => {
            // The plus turned by 45 degrees.
            let (a, b) = (r * 1.15, r * 0.4);
            let pts = [
                (-b, -a),
                (b, -a),
                (b, -b),
                (a, -b),
                (a, b),
                (b, b),
                (b, a),
                (-b, a),
                (-b, b),
                (-a, b),
                (-a, -b),
                (-b, -b),
            ];
            let c = std::f64::consts::FRAC_1_SQRT_2;
            let mut d = String::new();
            for (i, (x, y)) in pts.iter().enumerate() {
                let (u, v) = ((x - y) * c, (x + y) * c);
                let _ = write!(d, "{}{} {}", if i == 0 { "M" } else { "L" }, f(u), f(v));
            }
            d.push('Z');
            d
        }
    }
}

/// A point as drawn: its index in the series, its values and its pixel.
#[derive(Debug, Clone, Copy)]
struct Placed {
    index: usize,
    x: f64,
    y: f64,
    cx: f64,
    cy: f64,
}

/// A marker's fill, stroke and stroke width: hollow for secondary series.
fn marker_paint(secondary: bool, colour: &str) -> (&str, &str, f64) {
    if secondary { ("#ffffff", colour, 1.5) } else { (colour, "#ffffff", 0.8) }
}

/// A series' look: colour, dash, marker.
fn look(i: usize) -> (&'static str, &'static str, usize) {
    (PALETTE[i % PALETTE.len()], DASHES[i % DASHES.len()], i % MARKERS.len())
}

// ---- rendering ----

fn open_svg(out: &mut String, title: &str) {
    let _ = write!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" class="plot" viewBox="0 0 {w} {h}" role="img" aria-label="{t}" font-family="{font}" font-size="12" fill="{TEXT}">"#,
        w = WIDTH,
        h = HEIGHT,
        t = escape(title),
        font = FONT,
    );
    let _ = write!(out, r##"<rect class="background" width="{WIDTH}" height="{HEIGHT}" fill="#ffffff"/>"##);
    let _ = write!(
        out,
        r#"<text class="plot-title" x="{}" y="24" font-size="15" font-weight="600">{}</text>"#,
        MARGIN_LEFT,
        escape(&clip(title, TITLE_CHARS))
    );
}

/// The SVG of a chart with nothing to draw.
fn render_empty(chart: &Chart) -> String {
    let mut out = String::new();
    open_svg(&mut out, &chart.title);
    let (l, t, r, b) = (MARGIN_LEFT, MARGIN_TOP, WIDTH - MARGIN_RIGHT, HEIGHT - MARGIN_BOTTOM);
    let _ = write!(
        out,
        r#"<rect class="frame" x="{}" y="{}" width="{}" height="{}" fill="none" stroke="{GRID}" stroke-dasharray="4 4"/>"#,
        px(l),
        px(t),
        px(r - l),
        px(b - t)
    );
    let _ = write!(
        out,
        r#"<text class="no-data" x="{}" y="{}" text-anchor="middle" font-size="16" fill="{MUTED}">no data</text>"#,
        px((l + r) / 2.0),
        px((t + b) / 2.0)
    );
    out.push_str("</svg>");
    out
}

/// The grid, the frame, the ticks and the axis titles of frame `f`.
fn grid_and_axes(out: &mut String, f: &Frame, x_title: &str, y_title: &str) {
    out.push_str(r#"<g class="grid">"#);
    for &v in &f.x_ticks.values {
        if let Some(x) = f.x.map(v) {
            let _ = write!(
                out,
                r#"<line x1="{x}" y1="{t}" x2="{x}" y2="{b}" stroke="{GRID}"/>"#,
                x = px(x),
                t = px(f.top),
                b = px(f.bottom)
            );
        }
    }
    for &v in &f.y_ticks.values {
        if let Some(y) = f.y.map(v) {
            let _ = write!(
                out,
                r#"<line x1="{l}" y1="{y}" x2="{r}" y2="{y}" stroke="{GRID}"/>"#,
                y = px(y),
                l = px(f.left),
                r = px(f.right)
            );
        }
    }
    out.push_str("</g>");
    let _ = write!(
        out,
        r#"<rect class="frame" x="{}" y="{}" width="{}" height="{}" fill="none" stroke="{FRAME}"/>"#,
        px(f.left),
        px(f.top),
        px(f.right - f.left),
        px(f.bottom - f.top)
    );
    out.push_str(r#"<g class="x-ticks" text-anchor="middle">"#);
    for (v, label) in f.x_ticks.values.iter().zip(&f.x_ticks.labels) {
        if let Some(x) = f.x.map(*v) {
            let _ = write!(
                out,
                r#"<line x1="{x}" y1="{b}" x2="{x}" y2="{b5}" stroke="{FRAME}"/><text class="tick" x="{x}" y="{ty}" data-value="{e}">{l}</text>"#,
                x = px(x),
                b = px(f.bottom),
                b5 = px(f.bottom + 5.0),
                ty = px(f.bottom + 18.0),
                e = exact(*v),
                l = escape(label)
            );
        }
    }
    out.push_str("</g>");
    out.push_str(r#"<g class="y-ticks" text-anchor="end">"#);
    for (v, label) in f.y_ticks.values.iter().zip(&f.y_ticks.labels) {
        if let Some(y) = f.y.map(*v) {
            let _ = write!(
                out,
                r#"<line x1="{l5}" y1="{y}" x2="{l}" y2="{y}" stroke="{FRAME}"/><text class="tick" x="{tx}" y="{ty}" data-value="{e}">{lab}</text>"#,
                y = px(y),
                l = px(f.left),
                l5 = px(f.left - 5.0),
                tx = px(f.left - 8.0),
                ty = px(y + 4.0),
                e = exact(*v),
                lab = escape(label)
            );
        }
    }
    out.push_str("</g>");
    let _ = write!(
        out,
        r#"<text class="axis-title x" x="{}" y="{}" text-anchor="middle" fill="{MUTED}">{}</text>"#,
        px((f.left + f.right) / 2.0),
        px(HEIGHT - 12.0),
        escape(x_title)
    );
    let (cx, cy) = (18.0, (f.top + f.bottom) / 2.0);
    let _ = write!(
        out,
        r#"<text class="axis-title y" x="{x}" y="{y}" text-anchor="middle" fill="{MUTED}" transform="rotate(-90 {x} {y})">{t}</text>"#,
        x = px(cx),
        y = px(cy),
        t = escape(y_title)
    );
}

impl Chart {
    /// The chart as one `<svg>` element, every text escaped.
    pub fn render(&self) -> String {
        let Some(f) = self.frame() else { return render_empty(self) };
        let mut out = String::with_capacity(4096);
        open_svg(&mut out, &self.title);
        grid_and_axes(&mut out, &f, &self.x.title, &self.y.title);
        self.reference_lines(&mut out, &f);
        // Every line first, then every marker, so that no line hides a point.
        let n = self.series.len();
        let offset = |i: usize| self.dodge * (i as f64 - (n as f64 - 1.0) / 2.0);
        // The bands under everything else.
        for (i, s) in self.series.iter().enumerate() {
            Self::series_band(&mut out, &f, i, s, offset(i));
        }
        for (i, s) in self.series.iter().enumerate() {
            self.series_line(&mut out, &f, i, s, offset(i));
        }
        for (i, s) in self.series.iter().enumerate() {
            self.series_points(&mut out, &f, i, s, offset(i));
        }
        self.legend(&mut out, &f);
        out.push_str("</svg>");
        out
    }

    fn reference_lines(&self, out: &mut String, f: &Frame) {
        for r in &self.ref_lines {
            if !f.y.contains(r.y) {
                continue;
            }
            let Some(y) = f.y.map(r.y) else { continue };
            let _ = write!(
                out,
                r#"<g class="ref-line" data-y="{e}"><title>{t}</title><line x1="{l}" y1="{y}" x2="{r}" y2="{y}" stroke="{REFERENCE}" stroke-width="1.3" stroke-dasharray="6 3 1 3"/><text x="{tx}" y="{ty}" text-anchor="end" font-size="11" fill="{REFERENCE}">{label}</text></g>"#,
                e = exact(r.y),
                t = escape(&format!("{}: {}", r.label, readable(r.y))),
                l = px(f.left),
                r = px(f.right),
                y = px(y),
                tx = px(f.right - 6.0),
                // Above the line, or below it when the frame's top is too close.
                ty = px(if y - f.top < 18.0 { y + 15.0 } else { y - 5.0 }),
                label = escape(&r.label)
            );
        }
    }

    /// The drawn points of a series, `None` where a point is not drawn (which
    /// breaks the line).
    fn placed(f: &Frame, s: &Series, offset: f64) -> Vec<Option<Placed>> {
        s.points
            .iter()
            .enumerate()
            .map(|(index, &(x, y))| f.place(x, y).map(|(cx, cy)| Placed { index, x, y, cx: cx + offset, cy }))
            .collect()
    }

    /// A series' band: one polygon along the upper ends and back along the lower.
    fn series_band(out: &mut String, f: &Frame, i: usize, s: &Series, offset: f64) {
        if s.band.len() != s.points.len() || s.points.is_empty() {
            return;
        }
        let mut upper = Vec::new();
        let mut lower = Vec::new();
        for (&(x, _), &(lo, hi)) in s.points.iter().zip(&s.band) {
            if let (Some((cx, top)), Some((_, bottom))) = (f.place(x, hi), f.place(x, lo)) {
                upper.push((cx + offset, top));
                lower.push((cx + offset, bottom));
            }
        }
        if upper.is_empty() {
            return;
        }
        let mut d = String::new();
        for (k, (x, y)) in upper.iter().chain(lower.iter().rev()).enumerate() {
            let _ = write!(d, "{}{} {}", if k == 0 { "M" } else { "L" }, px(*x), px(*y));
        }
        let (colour, _, _) = look(i);
        let _ = write!(
            out,
            r#"<path class="band" data-series="{i}" d="{d}Z" fill="{colour}" fill-opacity="0.12" stroke="none"><title>{}</title></path>"#,
            escape(&format!("{}: 95% interval", s.name))
        );
    }

    fn series_line(&self, out: &mut String, f: &Frame, i: usize, s: &Series, offset: f64) {
        if !matches!(s.style, Style::Line | Style::LinePoints) {
            return;
        }
        let (colour, dash, _) = look(i);
        let mut d = String::new();
        let mut pen_down = false;
        // A dense line (a large map's trajectory) leaves out the points within
        // half a pixel of the last one drawn: the same line, a fraction of the bytes.
        let dense = s.points.len() > DENSE;
        let mut last: Option<(f64, f64)> = None;
        for p in Self::placed(f, s, offset) {
            match p {
                Some(p) if dense && pen_down && last.is_some_and(|(x, y)| (p.cx - x).hypot(p.cy - y) < 0.5) => {}
                Some(p) => {
                    let _ = write!(d, "{}{} {}", if pen_down { "L" } else { "M" }, px(p.cx), px(p.cy));
                    pen_down = true;
                    last = Some((p.cx, p.cy));
                }
                None => pen_down = false,
            }
        }
        if d.is_empty() {
            return;
        }
        let width = if s.secondary { 1.6 } else { 2.2 };
        let _ = write!(
            out,
            r#"<path class="line" data-series="{i}" d="{d}" fill="none" stroke="{colour}" stroke-width="{width}" stroke-linejoin="round""#
        );
        if !dash.is_empty() {
            let _ = write!(out, r#" stroke-dasharray="{dash}""#);
        }
        let _ = write!(out, "><title>{}</title></path>", escape(&s.name));
    }

    /// The series' group, `data-name` and `data-key` on it, with its markers.
    fn series_points(&self, out: &mut String, f: &Frame, i: usize, s: &Series, offset: f64) {
        let (colour, _, shape) = look(i);
        let _ = write!(out, r#"<g class="series" data-series="{i}" data-name="{}""#, escape(&s.name));
        if let Some(k) = &s.key {
            let _ = write!(out, r#" data-key="{}""#, escape(k));
        }
        out.push('>');
        if matches!(s.style, Style::Points | Style::LinePoints) && s.points.len() > DENSE {
            Self::dense_points(out, f, i, s, offset, colour);
        } else if matches!(s.style, Style::Points | Style::LinePoints) {
            let shape_d = marker_path(shape, MARKER_RADIUS);
            let (fill, stroke, sw) = marker_paint(s.secondary, colour);
            for Placed { index, x, y, cx, cy } in Self::placed(f, s, offset).into_iter().flatten() {
                let label = s.labels.get(index).filter(|l| !l.is_empty()).unwrap_or(&s.name);
                let tip = format!("{label}: {} = {}, {} = {}", self.x.title, readable(x), self.y.title, readable(y));
                let _ = write!(
                    out,
                    r#"<path class="pt" data-series="{i}" data-x="{ex}" data-y="{ey}" transform="translate({px_} {py_})" d="{shape_d}" fill="{fill}" stroke="{stroke}" stroke-width="{sw}"><title>{t}</title></path>"#,
                    ex = exact(x),
                    ey = exact(y),
                    px_ = px(cx),
                    py_ = px(cy),
                    t = escape(&tip)
                );
            }
        }
        out.push_str("</g>");
    }

    /// A dense series as one path of dots ([`DENSE`]); a secondary one lighter.
    fn dense_points(out: &mut String, f: &Frame, i: usize, s: &Series, offset: f64, colour: &str) {
        let mut seen = std::collections::HashSet::new();
        let mut d = String::new();
        for p in Self::placed(f, s, offset).into_iter().flatten() {
            if seen.insert(((p.cx * 2.0).round() as i64, (p.cy * 2.0).round() as i64)) {
                let _ = write!(d, "M{} {}h0", px((p.cx * 10.0).round() / 10.0), px((p.cy * 10.0).round() / 10.0));
            }
        }
        let (width, opacity) =
            if s.secondary { (MARKER_RADIUS * 1.6, " stroke-opacity=\"0.35\"") } else { (MARKER_RADIUS * 1.4, "") };
        let _ = write!(
            out,
            r#"<path class="pts" data-series="{i}" data-points="{n}" d="{d}" fill="none" stroke="{colour}" stroke-width="{w}" stroke-linecap="round"{opacity}><title>{t}: {n} points</title></path>"#,
            n = s.points.len(),
            w = px(width),
            t = escape(&s.name)
        );
    }

    fn legend(&self, out: &mut String, f: &Frame) {
        if !self.has_legend() {
            return;
        }
        let x0 = f.right + 16.0;
        let note = self.secondary_label.as_ref().filter(|_| self.series.iter().any(|s| s.secondary));
        let rows =
            (((f.bottom - f.top) / LEGEND_ROW).floor() as usize).saturating_sub(usize::from(note.is_some())).max(1);
        let shown = if self.series.len() > rows { rows - 1 } else { self.series.len() };
        out.push_str(r#"<g class="legend" font-size="11">"#);
        for (i, s) in self.series.iter().enumerate().take(shown) {
            let (colour, dash, shape) = look(i);
            let y = f.top + 10.0 + i as f64 * LEGEND_ROW;
            let _ = write!(out, r#"<g class="legend-entry" data-series="{i}"><title>{}</title>"#, escape(&s.name));
            let width = if s.secondary { 1.6 } else { 2.2 };
            if matches!(s.style, Style::Line | Style::LinePoints) {
                let _ = write!(
                    out,
                    r#"<line x1="{}" y1="{y}" x2="{}" y2="{y}" stroke="{colour}" stroke-width="{width}""#,
                    px(x0),
                    px(x0 + 30.0),
                    y = px(y)
                );
                if !dash.is_empty() {
                    let _ = write!(out, r#" stroke-dasharray="{dash}""#);
                }
                out.push_str("/>");
            }
            if matches!(s.style, Style::Points | Style::LinePoints) {
                let (fill, stroke, sw) = marker_paint(s.secondary, colour);
                let _ = write!(
                    out,
                    r#"<path transform="translate({} {})" d="{}" fill="{fill}" stroke="{stroke}" stroke-width="{sw}"/>"#,
                    px(x0 + 15.0),
                    px(y),
                    marker_path(shape, MARKER_RADIUS)
                );
            }
            let _ = write!(
                out,
                r#"<text x="{}" y="{}">{}</text></g>"#,
                px(x0 + 38.0),
                px(y + 4.0),
                escape(&clip(&s.name, LEGEND_CHARS))
            );
        }
        let mut row = shown;
        if shown < self.series.len() {
            let y = f.top + 10.0 + row as f64 * LEGEND_ROW;
            let _ = write!(
                out,
                r#"<text class="legend-more" x="{}" y="{}" fill="{MUTED}">and {} more</text>"#,
                px(x0 + 38.0),
                px(y + 4.0),
                self.series.len() - shown
            );
            row += 1;
        }
        if let Some(note) = note {
            let y = f.top + 10.0 + row as f64 * LEGEND_ROW + 6.0;
            let _ = write!(
                out,
                r#"<g class="legend-note"><path transform="translate({} {})" d="{}" fill="none" stroke="{MUTED}" stroke-width="1.5"/><text x="{}" y="{}" fill="{MUTED}">{}</text></g>"#,
                px(x0 + 15.0),
                px(y),
                marker_path(0, MARKER_RADIUS),
                px(x0 + 38.0),
                px(y + 4.0),
                escape(&clip(note, LEGEND_CHARS))
            );
        }
        out.push_str("</g>");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The (series, data-x, data-y, pixel x, pixel y) of every point of an SVG.
    fn points(svg: &str) -> Vec<(usize, f64, f64, f64, f64)> {
        svg.split(r#"<path class="pt" "#)
            .skip(1)
            .map(|p| {
                let attr = |name: &str| {
                    let start = p.find(&format!("{name}=\"")).unwrap() + name.len() + 2;
                    p[start..].split('"').next().unwrap().to_owned()
                };
                let t = attr("transform");
                let t = t.strip_prefix("translate(").unwrap().strip_suffix(')').unwrap();
                let (a, b) = t.split_once(' ').unwrap();
                (
                    attr("data-series").parse().unwrap(),
                    attr("data-x").parse().unwrap(),
                    attr("data-y").parse().unwrap(),
                    a.parse().unwrap(),
                    b.parse().unwrap(),
                )
            })
            .collect()
    }

    fn chart() -> Chart {
        Chart::new("t", Axis::linear("x"), Axis::linear("y"))
    }

    #[test]
    fn linear_ticks_step_by_one_two_five() {
        let t = linear_ticks(0.0, 1.0, 5, false);
        assert_eq!(t.values, [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]);
        assert_eq!(t.labels, ["0", "0.2", "0.4", "0.6", "0.8", "1.0"]);
        let t = linear_ticks(0.04, 0.16, 7, true);
        assert_eq!((t.lo, t.hi), (0.04, 0.16));
        assert_eq!(t.labels, ["0.04", "0.06", "0.08", "0.10", "0.12", "0.14", "0.16"]);
        // Widened to the outer ticks.
        let t = linear_ticks(3.0, 97.0, 5, true);
        assert_eq!((t.lo, t.hi), (0.0, 100.0));
        assert_eq!(t.labels, ["0", "20", "40", "60", "80", "100"]);
        let t = linear_ticks(-7.0, 12.0, 4, true);
        assert_eq!(t.values, [-10.0, -5.0, 0.0, 5.0, 10.0, 15.0]);
        // Not widened: inside the range only.
        let t = linear_ticks(0.13, 0.87, 4, false);
        assert_eq!(t.values, [0.2, 0.4, 0.6, 0.8]);
        assert_eq!((t.lo, t.hi), (0.13, 0.87));
        // Exactly written: 3 x 0.1 is 0.3.
        let t = linear_ticks(0.0, 0.5, 5, false);
        assert_eq!(t.values, [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]);
    }

    #[test]
    fn tiny_huge_and_degenerate_ranges_have_ticks() {
        let t = linear_ticks(0.0, 5e-6, 5, true);
        assert_eq!(t.labels, ["0", "1e-6", "2e-6", "3e-6", "4e-6", "5e-6"]);
        let t = linear_ticks(0.0, 2.5e7, 5, true);
        assert_eq!(t.labels, ["0", "5e6", "1.0e7", "1.5e7", "2.0e7", "2.5e7"]);
        let t = linear_ticks(4.0, 4.0, 5, true);
        assert!(t.lo < 4.0 && t.hi > 4.0 && t.values.len() >= 3, "{t:?}");
        let t = linear_ticks(0.0, 0.0, 5, true);
        assert_eq!((t.lo, t.hi), (-1.0, 1.0));
        let t = linear_ticks(-f64::MAX, f64::MAX, 5, true);
        assert_eq!(t.values.len(), 2);
        let t = linear_ticks(f64::NAN, 1.0, 5, true);
        assert!(t.values.iter().all(|v| v.is_finite()));
        for (lo, hi) in [(1e-300, 2e-300), (1.0, 1.0 + 1e-15), (-1e15, 1e15), (123456.0, 123457.0)] {
            let t = linear_ticks(lo, hi, 6, true);
            assert!(!t.values.is_empty() && t.values.len() <= 202, "{lo} {hi}: {t:?}");
            assert_eq!(t.values.len(), t.labels.len());
        }
    }

    #[test]
    fn log_ticks_are_decades() {
        let t = log_ticks(0.003, 420.0, true);
        assert_eq!((t.lo, t.hi), (0.001, 1000.0));
        assert_eq!(t.labels, ["0.001", "0.01", "0.1", "1", "10", "100", "1000"]);
        let t = log_ticks(1e-9, 1e7, true);
        assert_eq!(t.labels, ["1e-9", "1e-7", "1e-5", "0.001", "0.1", "10", "1000", "100000", "1e7"]);
        // One decade: 2 and 5 in between.
        let t = log_ticks(2.0, 8.0, true);
        assert_eq!((t.lo, t.hi), (1.0, 10.0));
        assert_eq!(t.labels, ["1", "2", "5", "10"]);
        let t = log_ticks(10.0, 10.0, true);
        assert_eq!((t.lo, t.hi), (10.0, 100.0));
        // A fixed range keeps its ends.
        let t = log_ticks(0.5, 20.0, false);
        assert_eq!((t.lo, t.hi), (0.5, 20.0));
        assert_eq!(t.values, [1.0, 10.0]);
        let t = log_ticks(-1.0, 0.0, true);
        assert_eq!((t.lo, t.hi), (1.0, 10.0));
    }

    #[test]
    fn mapping_puts_values_at_their_pixels() {
        let m = Mapping { scale: Scale::Linear, lo: 0.0, hi: 10.0, px_lo: 100.0, px_hi: 600.0 };
        assert_eq!(m.map(0.0), Some(100.0));
        assert_eq!(m.map(10.0), Some(600.0));
        assert_eq!(m.map(2.5), Some(225.0));
        assert_eq!(m.map(f64::NAN), None);
        assert_eq!(m.map(f64::INFINITY), None);
        assert!(!m.contains(11.0) && m.contains(10.0) && m.contains(0.0));
        // y: up is smaller pixels.
        let m = Mapping { scale: Scale::Linear, lo: 0.0, hi: 1.0, px_lo: 300.0, px_hi: 50.0 };
        assert_eq!(m.map(0.2), Some(250.0));
        let m = Mapping { scale: Scale::Log10, lo: 1.0, hi: 1000.0, px_lo: 0.0, px_hi: 300.0 };
        assert!((m.map(10.0).unwrap() - 100.0).abs() < 1e-9);
        assert!((m.map(100.0).unwrap() - 200.0).abs() < 1e-9);
        assert_eq!(m.map(0.0), None);
        assert_eq!(m.map(-5.0), None);
    }

    #[test]
    fn each_point_is_drawn_at_its_mapped_pixel_with_its_exact_values() {
        let pts = vec![(0.1, 2.0), (0.35, 7.25), (1.0 / 3.0, 0.1 + 0.2)];
        let c = chart()
            .with_series(Series::line_points("a", pts.clone()))
            .with_series(Series::points("b", vec![(0.9, 1e-3)]));
        let f = c.frame().unwrap();
        let svg = c.render();
        // Lines are drawn under every marker.
        assert!(svg.find(r#"class="line""#).unwrap() < svg.find(r#"class="pt""#).unwrap());
        let got = points(&svg);
        assert_eq!(got.len(), 4);
        for (k, &(x, y)) in pts.iter().chain(&[(0.9, 1e-3)]).enumerate() {
            let (series, dx, dy, cx, cy) = got[k];
            assert_eq!(series, usize::from(k == 3));
            assert_eq!((dx, dy), (x, y), "exact values round-trip");
            assert!((cx - f.x.map(x).unwrap()).abs() <= 0.005, "x pixel of point {k}");
            assert!((cy - f.y.map(y).unwrap()).abs() <= 0.005, "y pixel of point {k}");
            assert!(cx >= f.left && cx <= f.right && cy >= f.top && cy <= f.bottom);
        }
        // The data's range ends at the outer ticks, inside the frame.
        assert_eq!((f.x.lo, f.x.hi), (0.0, 1.0));
        assert_eq!((f.y.lo, f.y.hi), (0.0, 8.0));
        assert!(f.x.px_lo > f.left && f.y.px_lo < f.bottom);
    }

    #[test]
    fn dodging_offsets_series_in_pixels_only() {
        let c = chart()
            .with_series(Series::line_points("a", vec![(1.0, 1.0), (2.0, 1.0)]))
            .with_series(Series::line_points("b", vec![(1.0, 1.0), (2.0, 1.0)]))
            .with_dodge(4.0);
        let f = c.frame().unwrap();
        let got = points(&c.render());
        assert_eq!(got[0].1, 1.0);
        assert!((got[0].3 - (f.x.map(1.0).unwrap() - 2.0)).abs() < 0.005);
        assert!((got[2].3 - (f.x.map(1.0).unwrap() + 2.0)).abs() < 0.005);
    }

    #[test]
    fn log_axes_skip_values_that_are_not_positive() {
        let c = Chart::new("t", Axis::log10("x"), Axis::log10("y")).with_series(Series::line_points(
            "s",
            vec![(1.0, 10.0), (0.0, 5.0), (10.0, -1.0), (100.0, 1000.0), (1000.0, 0.5)],
        ));
        let svg = c.render();
        let got: Vec<(f64, f64)> = points(&svg).iter().map(|p| (p.1, p.2)).collect();
        assert_eq!(got, [(1.0, 10.0), (100.0, 1000.0), (1000.0, 0.5)]);
        let f = c.frame().unwrap();
        assert_eq!((f.x.lo, f.x.hi), (1.0, 1000.0));
        assert_eq!((f.y.lo, f.y.hi), (0.1, 1000.0));
        // The line breaks where points were dropped.
        let line = svg.split(r#"<path class="line""#).nth(1).unwrap();
        let line = line.split(r#" d=""#).nth(1).unwrap().split('"').next().unwrap();
        assert_eq!(line.matches('M').count(), 2, "{line}");
        assert_eq!(line.matches('L').count(), 1, "{line}");
        // Only non-positive values on a log axis: no data.
        let c = Chart::new("t", Axis::linear("x"), Axis::log10("y"))
            .with_series(Series::points("s", vec![(1.0, 0.0), (2.0, -3.0)]));
        assert!(c.render().contains("no data"));
    }

    #[test]
    fn non_finite_values_are_dropped() {
        let c = chart().with_series(Series::points(
            "s",
            vec![(f64::NAN, 1.0), (1.0, f64::INFINITY), (2.0, 3.0), (f64::NEG_INFINITY, 0.0)],
        ));
        let got = points(&c.render());
        assert_eq!(got.len(), 1);
        assert_eq!((got[0].1, got[0].2), (2.0, 3.0));
        assert!(!c.render().contains("NaN") && !c.render().contains("inf"));
    }

    #[test]
    fn empty_plots_say_no_data() {
        for c in [
            chart(),
            chart().with_series(Series::line("empty", vec![])),
            chart().with_series(Series::points("nan", vec![(f64::NAN, f64::NAN)])),
            chart().with_ref_line(1.0, "only a reference line"),
        ] {
            let svg = c.render();
            assert!(svg.starts_with("<svg ") && svg.ends_with("</svg>"), "{svg}");
            assert!(svg.contains(">no data</text>"));
            assert!(!svg.contains(r#"class="pt""#));
        }
    }

    #[test]
    fn every_text_is_escaped() {
        assert_eq!(escape(r#"a&b<c>d"e'f"#), "a&amp;b&lt;c&gt;d&quot;e&#39;f");
        assert_eq!(escape("bell\u{7}tab\t"), "belltab\t");
        let evil = r#"</svg><script>alert("x")</script>&'"#;
        let c = Chart::new(evil, Axis::linear(evil), Axis::log10(evil))
            .with_series(Series::points(evil, vec![(1.0, 1.0)]).with_labels(vec![evil.into()]).with_key(evil))
            .with_series(Series::line(evil, vec![(1.0, 2.0), (2.0, 3.0)]))
            .with_ref_line(2.0, evil);
        for svg in [c.render(), Chart::new(evil, Axis::linear(evil), Axis::linear(evil)).render()] {
            assert!(!svg.contains("<script") && !svg.contains("</svg><"), "{svg}");
            assert!(!svg.contains(r#"("x")"#) && !svg.contains("&'"));
            assert_eq!(svg.matches("<svg").count(), 1);
            assert_eq!(svg.matches("</svg>").count(), 1);
            assert!(svg.contains("&lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt;&amp;&#39;"));
        }
    }

    #[test]
    fn a_dense_map_is_one_path_of_dots_and_stays_small() {
        // Two series of 10,000 points each, a map of a 10,000-pose dataset over its reference.
        let spiral = |k: f64| -> Vec<(f64, f64)> {
            (0..10_000).map(|i| f64::from(i) / 100.0).map(|t| ((t + k) * t.cos(), (t + k) * t.sin())).collect()
        };
        let chart = Chart::new("map", Axis::linear("x (m)"), Axis::linear("y (m)"))
            .with_series(Series::points("reference", spiral(0.5)).secondary(true))
            .with_series(Series::points("posterior", spiral(0.0)));
        let svg = chart.render();
        println!("a map of two series of 10,000 points: {} bytes", svg.len());
        assert!(svg.len() < 300_000, "{} bytes", svg.len());
        assert_eq!(svg.matches(r#"<path class="pts""#).count(), 2);
        assert!(!svg.contains(r#"class="pt""#), "no marker per point");
        assert!(svg.contains(r#"data-points="10000""#) && svg.contains("stroke-linecap=\"round\""));
        // A small series keeps its markers and their exact values.
        let small = Chart::new("few", Axis::linear("x"), Axis::linear("y"))
            .with_series(Series::points("a", vec![(0.0, 0.0), (1.0, 1.0)]))
            .render();
        assert_eq!(small.matches(r#"class="pt""#).count(), 2);
    }

    #[test]
    fn points_carry_their_label_in_a_title() {
        let c = chart().with_series(
            Series::points("suite", vec![(3.2, 0.4), (4.0, 0.5)]).with_labels(vec!["tiny-a".into(), String::new()]),
        );
        let svg = c.render();
        assert!(svg.contains("<title>tiny-a: x = 3.2, y = 0.4</title>"), "{svg}");
        assert!(svg.contains("<title>suite: x = 4, y = 0.5</title>"), "an empty label falls back to the name");
    }

    #[test]
    fn series_differ_in_colour_dash_and_marker() {
        let c = (0..7).fold(chart(), |c, i| c.with_series(Series::line_points(format!("s{i}"), vec![(i as f64, 1.0)])));
        let svg = c.render();
        for colour in PALETTE {
            assert!(svg.contains(&format!(r#"stroke="{colour}""#)), "colour {colour}");
        }
        let shapes: std::collections::HashSet<String> = (0..7).map(|i| marker_path(i, 4.5)).collect();
        assert_eq!(shapes.len(), 7, "seven marker shapes");
        for dash in &DASHES[1..] {
            assert!(svg.contains(&format!(r#"stroke-dasharray="{dash}""#)), "dash {dash}");
        }
        assert_eq!(svg.matches(r#"<g class="legend-entry""#).count(), 7);
        // Secondary series have hollow markers, explained at the legend's end.
        let c = chart().with_series(Series::points("base", vec![(1.0, 1.0)]).secondary(true));
        assert!(c.render().contains(r##"fill="#ffffff" stroke="#0072B2""##));
        assert!(!c.render().contains("legend-note"));
        let svg = c.with_secondary_label("hollow: baselines").render();
        assert!(svg.contains(r#"<g class="legend-note">"#) && svg.contains(">hollow: baselines</text>"));
    }

    #[test]
    fn reference_lines_widen_the_range_and_are_labelled() {
        let c = chart().with_series(Series::points("s", vec![(1.0, 0.2), (2.0, 0.5)])).with_ref_line(1.0, "truth");
        let f = c.frame().unwrap();
        assert!(f.y.hi >= 1.0);
        let svg = c.render();
        assert!(svg.contains(r#"<g class="ref-line" data-y="1.0">"#), "{svg}");
        assert!(svg.contains(">truth</text>"));
        // Outside a fixed range: not drawn.
        let c = Chart::new("t", Axis::linear("x"), Axis::linear("y").with_range(0.0, 1.0))
            .with_series(Series::points("s", vec![(1.0, 0.5), (2.0, 1.5)]))
            .with_ref_line(2.0, "high");
        let svg = c.render();
        assert!(!svg.contains("ref-line"));
        assert_eq!(points(&svg).len(), 1, "a point outside the fixed range is not drawn");
        let f = c.frame().unwrap();
        assert_eq!((f.y.lo, f.y.hi), (0.0, 1.0));
    }

    #[test]
    fn a_long_legend_says_how_many_more() {
        let c = (0..40).fold(chart(), |c, i| c.with_series(Series::points(format!("s{i}"), vec![(i as f64, 1.0)])));
        let svg = c.render();
        assert!(svg.contains("more</text>"));
        assert_eq!(points(&svg).len(), 40, "every series is drawn");
        let long = "a very long method name that does not fit the legend";
        let svg = chart().with_series(Series::points(long, vec![(1.0, 1.0)])).render();
        assert!(svg.contains(&format!("<title>{long}</title>")) && svg.contains("…</text>"));
    }

    #[test]
    fn readable_numbers_have_six_digits() {
        assert_eq!(readable(0.1 + 0.2), "0.3");
        assert_eq!(readable(1234.56789), "1234.57");
        assert_eq!(readable(2.5e-7), "2.5e-7");
        assert_eq!(readable(0.0), "0");
        assert_eq!(readable(1e9), "1e9");
    }
}
