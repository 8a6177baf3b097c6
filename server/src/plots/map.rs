//! Maps: a posterior drawn as evo draws a trajectory, and more. The poses
//! joined in id order (the trajectory), coloured along their length by a
//! value per vertex (a position error, a share of chi2) on a perceptual
//! colour map with its colour bar; landmarks as squares in the same colours;
//! the problem's loop closures as thin grey lines; a reference (the truth,
//! the optimum, another submission) dashed underneath. Equal scales on both
//! axes, so that a map keeps its shape.
//!
//! Size: a page may hold maps of 10,000 poses, so a map is a handful of
//! paths, not an element per vertex. The trajectory is one path per colour,
//! leaving out points within half a pixel of the last one drawn; loop closures
//! are drawn once per pair of pixels, at most [`MAX_CLOSURES`] of them. A map of
//! at most [`super::DENSE`] vertices also has a marker per vertex with its exact
//! position and value (`data-x`, `data-y`, `data-value`) and a tooltip.
//!
//! Every text goes through [`escape`], as in the rest of this module's parent.

use std::collections::HashSet;
use std::fmt::Write as _;

use super::{
    Axis, DENSE, FRAME, Frame, LEGEND_CHARS, LEGEND_ROW, MUTED, REFERENCE, clip, escape, exact, grid_and_axes,
    linear_ticks, marker_path, open_svg, px, readable,
};

/// Colour levels along the colour map: enough that the eye sees a continuum,
/// few enough that a trajectory is a few dozen paths.
pub const LEVELS: usize = 24;
/// Loop closures drawn at most (spread evenly over the problem's); the rest
/// are counted in the legend.
pub const MAX_CLOSURES: usize = 4000;
/// Values above this quantile take the colour map's last colour: one far
/// outlier must not darken the whole map.
pub const COLOUR_QUANTILE: f64 = 0.95;

/// Viridis (perceptually uniform, readable by the colour-blind and in
/// grayscale), sampled at tenths; used up to [`VIRIDIS_END`], so that the
/// last colour is not the pale yellow that vanishes on white.
const VIRIDIS: [(u8, u8, u8); 11] = [
    (0x44, 0x01, 0x54),
    (0x48, 0x24, 0x75),
    (0x41, 0x44, 0x87),
    (0x35, 0x5f, 0x8d),
    (0x2a, 0x78, 0x8e),
    (0x21, 0x91, 0x8c),
    (0x22, 0xa8, 0x84),
    (0x44, 0xbf, 0x70),
    (0x7a, 0xd1, 0x51),
    (0xbd, 0xdf, 0x26),
    (0xfd, 0xe7, 0x25),
];
const VIRIDIS_END: f64 = 0.88;
/// A vertex whose value is not a number (no reference for it).
const NO_VALUE: &str = "#9aa3ab";
const CLOSURE: &str = "#8c959f";

/// The colour of `t` in [0, 1] along the map's part of viridis, as `#rrggbb`.
pub fn colour(t: f64) -> String {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 } * VIRIDIS_END * (VIRIDIS.len() - 1) as f64;
    let i = (t.floor() as usize).min(VIRIDIS.len() - 2);
    let f = t - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    let mix = |p: u8, q: u8| (f64::from(p) + f * (f64::from(q) - f64::from(p))).round() as u8;
    format!("#{:02x}{:02x}{:02x}", mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// The colour of level `k` of [`LEVELS`] (its middle).
pub fn level_colour(k: usize) -> String {
    colour((k as f64 + 0.5) / LEVELS as f64)
}

/// One vertex of a map, in the problem's order (poses in id order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vertex {
    pub id: u64,
    pub pose: bool,
    /// Where it is drawn: x to the right, y upwards.
    pub at: (f64, f64),
    /// What colours it; a value that is not finite is drawn grey.
    pub value: f64,
}

/// A map's reference, drawn dashed underneath: one position per vertex of the map.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    pub name: String,
    pub at: Vec<(f64, f64)>,
}

/// A map to draw.
#[derive(Debug, Clone, PartialEq)]
pub struct Map {
    pub title: String,
    pub x_title: String,
    pub y_title: String,
    pub vertices: Vec<Vertex>,
    /// What the colours say, with the unit: "position error (m)".
    pub value_title: String,
    pub reference: Option<Reference>,
    /// Loop closures as pairs of indices into `vertices`.
    pub closures: Vec<(u32, u32)>,
    /// Where the map may tell them (a training dataset with false loop
    /// closures): each closure's class, in the order of `closures`; empty:
    /// all alike.
    pub closure_classes: Vec<ClosureClass>,
}

pub use mapbench_evaluator::outliers::ClosureClass;

/// How a group of loop closures is drawn: the `data-key` of its path and of
/// its legend entry, its stroke, its width and dash, and its words.
struct ClosureStyle {
    key: &'static str,
    stroke: &'static str,
    extra: &'static str,
    words: &'static str,
}

/// The loop closures' groups: all alike, or by class (true or false, kept or
/// rejected by the method's weights). Colours from Okabe and Ito's set, told
/// apart by the colour-blind; the false ones drawn wider.
const CLOSURE_STYLES: [ClosureStyle; 7] = [
    ClosureStyle { key: "closures", stroke: CLOSURE, extra: r#" stroke-width="0.6""#, words: "loop closures" },
    ClosureStyle { key: "true-kept", stroke: CLOSURE, extra: r#" stroke-width="0.6""#, words: "true, kept" },
    ClosureStyle {
        key: "true-rejected",
        stroke: "#e69f00",
        extra: r#" stroke-width="1.2" stroke-dasharray="3 2""#,
        words: "true, rejected",
    },
    ClosureStyle { key: "false-kept", stroke: "#d55e00", extra: r#" stroke-width="1.6""#, words: "false, kept" },
    ClosureStyle {
        key: "false-rejected",
        stroke: "#0072b2",
        extra: r#" stroke-width="1.2" stroke-dasharray="3 2""#,
        words: "false, rejected",
    },
    ClosureStyle { key: "true", stroke: CLOSURE, extra: r#" stroke-width="0.6""#, words: "true closures" },
    ClosureStyle { key: "false", stroke: "#d55e00", extra: r#" stroke-width="1.6""#, words: "false closures" },
];

/// The style of a closure of class `c` (`None`: no classes).
fn closure_style(c: Option<&ClosureClass>) -> usize {
    match c {
        None => 0,
        Some(ClosureClass { true_edge: true, kept: Some(true) }) => 1,
        Some(ClosureClass { true_edge: true, kept: Some(false) }) => 2,
        Some(ClosureClass { true_edge: false, kept: Some(true) }) => 3,
        Some(ClosureClass { true_edge: false, kept: Some(false) }) => 4,
        Some(ClosureClass { true_edge: true, kept: None }) => 5,
        Some(ClosureClass { true_edge: false, kept: None }) => 6,
    }
}

/// One group of closures as drawn: its style, how many it has and how many were drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct DrawnClosures {
    style: usize,
    total: usize,
    drawn: usize,
}

/// How values map to colour levels: 0 to the [`COLOUR_QUANTILE`] of the values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColourScale {
    pub hi: f64,
    /// Whether some value is above `hi` (the bar's top says "≥").
    pub clamped: bool,
}

impl ColourScale {
    /// The scale of `values` (those not finite or negative left out).
    pub fn of(values: impl Iterator<Item = f64>) -> ColourScale {
        let mut v: Vec<f64> = values.filter(|x| x.is_finite() && *x >= 0.0).collect();
        v.sort_by(f64::total_cmp);
        let max = v.last().copied().unwrap_or(0.0);
        let at = v.get(((v.len() as f64 - 1.0) * COLOUR_QUANTILE).round() as usize).copied().unwrap_or(0.0);
        let hi = if at > 0.0 {
            at
        } else if max > 0.0 {
            max
        } else {
            1.0
        };
        ColourScale { hi, clamped: max > hi }
    }

    /// The colour level of `value`, `None` when it is not finite.
    pub fn level(&self, value: f64) -> Option<usize> {
        value.is_finite().then(|| ((value.max(0.0) / self.hi * LEVELS as f64).floor() as usize).min(LEVELS - 1))
    }
}

/// x and y ranges that hold `points` with equal scales on both axes in a map's
/// plot area, centred, with a margin.
pub fn equal_aspect(points: &[(f64, f64)]) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in points.iter().filter(|(x, y)| x.is_finite() && y.is_finite()) {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if x0 > x1 {
        return ((-1.0, 1.0), (-1.0, 1.0));
    }
    let span = (x1 - x0).max(y1 - y0);
    let pad = if span > 0.0 { 0.03 * span } else { 0.5 };
    let (mut x0, mut x1, mut y0, mut y1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);
    // The plot area of an 800 x 400 chart with a legend: about 456 x 290 pixels inside the insets.
    let aspect = 456.0 / 290.0;
    let (w, h) = (x1 - x0, y1 - y0);
    if w / h < aspect {
        let grow = (h * aspect - w) / 2.0;
        (x0, x1) = (x0 - grow, x1 + grow);
    } else {
        let grow = (w / aspect - h) / 2.0;
        (y0, y1) = (y0 - grow, y1 + grow);
    }
    ((x0, x1), (y0, y1))
}

/// A pixel coordinate with one decimal (a tenth of a pixel is finer than any screen).
fn px1(v: f64) -> String {
    px((v * 10.0).round() / 10.0)
}

impl Map {
    /// The map as one `<svg>` element, every text escaped.
    pub fn render(&self) -> String {
        let mut all: Vec<(f64, f64)> = self.vertices.iter().map(|v| v.at).collect();
        if let Some(r) = &self.reference {
            all.extend(r.at.iter().copied());
        }
        let ((x0, x1), (y0, y1)) = equal_aspect(&all);
        let x_axis = Axis::linear(self.x_title.clone()).with_range(x0, x1);
        let y_axis = Axis::linear(self.y_title.clone()).with_range(y0, y1);
        let f = Frame::new(&x_axis, &y_axis, (x0, x1), (y0, y1), true);
        let scale = ColourScale::of(self.vertices.iter().map(|v| v.value));
        let place = |(x, y): (f64, f64)| f.place(x, y);
        let mut out = String::with_capacity(16 * 1024);
        open_svg(&mut out, &self.title);
        let _ = write!(out, r#"<g class="map" data-vertices="{}">"#, self.vertices.len());
        grid_and_axes(&mut out, &f, &self.x_title, &self.y_title);
        let drawn_closures = self.closures_path(&mut out, &place);
        if let Some(r) = &self.reference {
            self.reference_layer(&mut out, r, &place);
        }
        self.trajectory(&mut out, &scale, &place);
        self.markers(&mut out, &scale, &place);
        out.push_str("</g>");
        self.legend(&mut out, &f, &scale, &drawn_closures);
        out.push_str("</svg>");
        out
    }

    fn poses(&self) -> impl Iterator<Item = &Vertex> {
        self.vertices.iter().filter(|v| v.pose)
    }

    fn has_landmarks(&self) -> bool {
        self.vertices.iter().any(|v| !v.pose)
    }

    fn dense(&self) -> bool {
        self.vertices.len() > DENSE
    }

    /// The loop closures, one thin path per group ([`CLOSURE_STYLES`]), each
    /// group thinned to [`MAX_CLOSURES`] on its own (so that a few false
    /// closures are never thinned away among many true ones).
    fn closures_path(&self, out: &mut String, place: &dyn Fn((f64, f64)) -> Option<(f64, f64)>) -> Vec<DrawnClosures> {
        let classes = (self.closure_classes.len() == self.closures.len()).then_some(&self.closure_classes);
        let mut groups: Vec<Vec<(u32, u32)>> = vec![Vec::new(); CLOSURE_STYLES.len()];
        for (k, &pair) in self.closures.iter().enumerate() {
            groups[closure_style(classes.map(|c| &c[k]))].push(pair);
        }
        let mut drawn_groups = Vec::new();
        for (style, pairs) in groups.iter().enumerate().filter(|(_, p)| !p.is_empty()) {
            let stride = pairs.len().div_ceil(MAX_CLOSURES);
            let mut seen = HashSet::new();
            let mut d = String::new();
            let mut drawn = 0;
            for &(a, b) in pairs.iter().step_by(stride) {
                let (Some(va), Some(vb)) = (self.vertices.get(a as usize), self.vertices.get(b as usize)) else {
                    continue;
                };
                let (Some(p), Some(q)) = (place(va.at), place(vb.at)) else { continue };
                let cell = |p: (f64, f64)| (p.0.round() as i64, p.1.round() as i64);
                let (cp, cq) = (cell(p), cell(q));
                // One line per pair of pixels, either way round; none shorter than a pixel.
                if (p.0 - q.0).hypot(p.1 - q.1) < 1.0 || !seen.insert(if cp <= cq { (cp, cq) } else { (cq, cp) }) {
                    continue;
                }
                let _ = write!(d, "M{} {}L{} {}", px1(p.0), px1(p.1), px1(q.0), px1(q.1));
                drawn += 1;
            }
            let ClosureStyle { key, stroke, extra, words } = &CLOSURE_STYLES[style];
            let _ = write!(
                out,
                r#"<path class="closures" data-key="{key}" data-closures="{n}" data-drawn="{drawn}" d="{d}" fill="none" stroke="{stroke}"{extra} stroke-opacity="0.55"><title>{t}</title></path>"#,
                n = pairs.len(),
                t = escape(&closures_label(words, pairs.len(), drawn)),
            );
            drawn_groups.push(DrawnClosures { style, total: pairs.len(), drawn });
        }
        drawn_groups
    }

    /// The reference: its trajectory dashed, its landmarks as small grey dots.
    fn reference_layer(&self, out: &mut String, r: &Reference, place: &dyn Fn((f64, f64)) -> Option<(f64, f64)>) {
        let poses: Vec<(f64, f64)> =
            self.vertices.iter().zip(&r.at).filter(|(v, _)| v.pose).map(|(_, &at)| at).collect();
        let d = polyline(poses.iter().map(|&at| place(at)), self.dense());
        let _ = write!(out, r#"<g class="reference" data-name="{}">"#, escape(&r.name));
        if !d.is_empty() {
            let _ = write!(
                out,
                r#"<path class="reference-line" data-points="{}" d="{d}" fill="none" stroke="{REFERENCE}" stroke-width="1.3" stroke-dasharray="5 3" stroke-opacity="0.8" stroke-linejoin="round"><title>{}</title></path>"#,
                poses.len(),
                escape(&r.name)
            );
        }
        let mut dots = String::new();
        let mut count = 0;
        for (_, &at) in self.vertices.iter().zip(&r.at).filter(|(v, _)| !v.pose) {
            if let Some((x, y)) = place(at) {
                let _ = write!(dots, "M{} {}h0", px1(x), px1(y));
                count += 1;
            }
        }
        if !dots.is_empty() {
            let _ = write!(
                out,
                r#"<path class="reference-landmarks" data-points="{count}" d="{dots}" fill="none" stroke="{REFERENCE}" stroke-width="3" stroke-linecap="round" stroke-opacity="0.45"/>"#
            );
        }
        out.push_str("</g>");
    }

    /// The poses joined in id order, each segment in the colour of its two
    /// ends' mean value (to within a level): one path per colour level, each run of one colour
    /// simplified (on a dense map) to within [`TOLERANCE`] of a pixel.
    fn trajectory(&self, out: &mut String, scale: &ColourScale, place: &dyn Fn((f64, f64)) -> Option<(f64, f64)>) {
        let poses: Vec<(Option<(f64, f64)>, f64)> = self.poses().map(|v| (place(v.at), v.value)).collect();
        // Runs of segments of one level: (level, points), consecutive runs sharing their end points.
        let mut runs: Vec<(usize, Vec<(f64, f64)>)> = Vec::new();
        let mut open = false;
        for w in poses.windows(2) {
            let ((Some(p), vp), (Some(q), vq)) = (w[0], w[1]) else {
                open = false;
                continue;
            };
            // Grey (the extra level) where a value is missing.
            let level = scale.level(0.5 * (vp + vq)).unwrap_or(LEVELS);
            // A run keeps its colour while the segments stay within a level of
            // it: a noisy map would otherwise change colour at every pose and
            // be a path per segment. The colour is then off by a level at most.
            match runs.last_mut() {
                Some((l, points)) if open && *l != LEVELS && level != LEVELS && l.abs_diff(level) <= 1 => {
                    points.push(q)
                }
                Some((l, points)) if open && *l == level => points.push(q),
                _ => runs.push((level, vec![p, q])),
            }
            open = true;
        }
        let mut paths: Vec<String> = vec![String::new(); LEVELS + 1];
        for (level, points) in &runs {
            write_run(&mut paths[*level], points, self.dense());
        }
        let _ = write!(out, r#"<g class="trajectory" data-poses="{}">"#, poses.len());
        for (k, d) in paths.iter().enumerate().filter(|(_, d)| !d.is_empty()) {
            let c = if k == LEVELS { NO_VALUE.to_owned() } else { level_colour(k) };
            let _ = write!(
                out,
                r#"<path class="segment" data-level="{k}" d="{d}" fill="none" stroke="{c}" stroke-width="2" stroke-linejoin="round" stroke-linecap="round"/>"#
            );
        }
        out.push_str("</g>");
    }

    /// A marker per vertex with its tooltip on a small map; on a dense one,
    /// the landmarks as one path of squares per colour (the trajectory has the poses).
    fn markers(&self, out: &mut String, scale: &ColourScale, place: &dyn Fn((f64, f64)) -> Option<(f64, f64)>) {
        let paint = |v: &Vertex| scale.level(v.value).map_or(NO_VALUE.to_owned(), level_colour);
        if self.dense() {
            let mut paths: Vec<String> = vec![String::new(); LEVELS + 1];
            for v in self.vertices.iter().filter(|v| !v.pose) {
                if let Some((x, y)) = place(v.at) {
                    let _ = write!(paths[scale.level(v.value).unwrap_or(LEVELS)], "M{} {}h0", px1(x), px1(y));
                }
            }
            out.push_str(r#"<g class="landmarks">"#);
            for (k, d) in paths.iter().enumerate().filter(|(_, d)| !d.is_empty()) {
                let c = if k == LEVELS { NO_VALUE.to_owned() } else { level_colour(k) };
                let _ = write!(
                    out,
                    r#"<path class="landmark-dots" data-level="{k}" d="{d}" fill="none" stroke="{c}" stroke-width="4" stroke-linecap="square"/>"#
                );
            }
            out.push_str("</g>");
            return;
        }
        let circle = marker_path(0, 2.6);
        let square = marker_path(1, 3.2);
        out.push_str(r#"<g class="vertices">"#);
        for v in &self.vertices {
            let Some((x, y)) = place(v.at) else { continue };
            let what = if v.pose { "pose" } else { "landmark" };
            let tip = format!("{what} {}: {} = {}", v.id, self.value_title, readable(v.value));
            let _ = write!(
                out,
                r##"<path class="pt {what}" data-id="{id}" data-x="{ex}" data-y="{ey}" data-value="{ev}" transform="translate({cx} {cy})" d="{shape}" fill="{c}" stroke="#ffffff" stroke-width="0.7"><title>{t}</title></path>"##,
                id = v.id,
                ex = exact(v.at.0),
                ey = exact(v.at.1),
                ev = exact(v.value),
                cx = px(x),
                cy = px(y),
                shape = if v.pose { &circle } else { &square },
                c = paint(v),
                t = escape(&tip)
            );
        }
        out.push_str("</g>");
    }

    /// The legend's entries, then the colour bar with its ticks.
    fn legend(&self, out: &mut String, f: &Frame, scale: &ColourScale, drawn_closures: &[DrawnClosures]) {
        let x0 = f.right + 16.0;
        let mid = level_colour(LEVELS / 2);
        // (data-key, the sample's look, the text)
        let mut entries = vec![(
            "trajectory",
            Sample::Line(&mid, r#" stroke-width="2""#),
            "trajectory (poses in id order)".to_owned(),
        )];
        if self.has_landmarks() {
            entries.push(("landmarks", Sample::Square(&mid), "landmarks".to_owned()));
        }
        for g in drawn_closures {
            let style = &CLOSURE_STYLES[g.style];
            entries.push((
                style.key,
                Sample::Line(style.stroke, style.extra),
                closures_label(style.words, g.total, g.drawn),
            ));
        }
        if let Some(r) = &self.reference {
            let dashed = r#" stroke-width="1.3" stroke-dasharray="5 3""#;
            entries.push(("reference", Sample::Line(REFERENCE, dashed), format!("{} (dashed)", r.name)));
        }
        out.push_str(r#"<g class="legend" font-size="11">"#);
        let mut y = f.top + 10.0;
        for (key, sample, text) in &entries {
            let _ = write!(out, r#"<g class="legend-entry" data-key="{key}"><title>{}</title>"#, escape(text));
            match sample {
                Sample::Line(stroke, extra) => {
                    let _ = write!(
                        out,
                        r#"<line x1="{}" y1="{y}" x2="{}" y2="{y}" stroke="{stroke}"{extra}/>"#,
                        px(x0),
                        px(x0 + 30.0),
                        y = px(y)
                    );
                }
                Sample::Square(fill) => {
                    let _ = write!(
                        out,
                        r##"<path transform="translate({} {})" d="{}" fill="{fill}" stroke="#ffffff" stroke-width="0.7"/>"##,
                        px(x0 + 15.0),
                        px(y),
                        marker_path(1, 3.2)
                    );
                }
            }
            let _ = write!(
                out,
                r#"<text x="{}" y="{}">{}</text></g>"#,
                px(x0 + 38.0),
                px(y + 4.0),
                escape(&clip(text, LEGEND_CHARS + 4))
            );
            y += LEGEND_ROW;
        }
        out.push_str("</g>");
        self.colour_bar(out, x0, y + 8.0, f.bottom, scale);
    }

    /// A vertical bar of the [`LEVELS`] colours from 0 (bottom) to the scale's top, with ticks.
    fn colour_bar(&self, out: &mut String, x0: f64, top: f64, bottom: f64, scale: &ColourScale) {
        let (bar_top, bar_bottom) = (top + 16.0, bottom - 6.0);
        if bar_bottom - bar_top < 40.0 {
            return;
        }
        let _ = write!(
            out,
            r#"<g class="colour-bar" data-hi="{hi}" data-clamped="{cl}" font-size="11"><text class="colour-title" x="{x}" y="{ty}" fill="{MUTED}">{t}<title>{full}</title></text>"#,
            hi = exact(scale.hi),
            cl = scale.clamped,
            x = px(x0),
            ty = px(top + 4.0),
            t = escape(&clip(&self.value_title, LEGEND_CHARS + 8)),
            full = escape(&format!(
                "{}: colours from 0 to the {}th percentile of the map's values; above it, the last colour",
                self.value_title,
                (COLOUR_QUANTILE * 100.0).round()
            ))
        );
        let h = (bar_bottom - bar_top) / LEVELS as f64;
        for k in 0..LEVELS {
            let y = bar_bottom - (k + 1) as f64 * h;
            let _ = write!(
                out,
                r#"<rect x="{}" y="{}" width="14" height="{}" fill="{}"/>"#,
                px(x0),
                px(y),
                px(h + 0.3),
                level_colour(k)
            );
        }
        let _ = write!(
            out,
            r#"<rect x="{}" y="{}" width="14" height="{}" fill="none" stroke="{FRAME}" stroke-width="0.8"/>"#,
            px(x0),
            px(bar_top),
            px(bar_bottom - bar_top)
        );
        let ticks = linear_ticks(0.0, scale.hi, 5, false);
        for (v, label) in ticks.values.iter().zip(&ticks.labels) {
            let y = bar_bottom - v / scale.hi * (bar_bottom - bar_top);
            // The top's own label ("≥ hi") says the last colour's value: no tick beside it.
            if scale.clamped && y - bar_top < 12.0 {
                continue;
            }
            let _ = write!(
                out,
                r#"<line x1="{a}" y1="{y}" x2="{b}" y2="{y}" stroke="{FRAME}"/><text class="tick" x="{tx}" y="{ty}" data-value="{e}">{l}</text>"#,
                a = px(x0 + 14.0),
                b = px(x0 + 18.0),
                y = px(y),
                tx = px(x0 + 22.0),
                ty = px(y + 4.0),
                e = exact(*v),
                l = escape(label)
            );
        }
        if scale.clamped {
            let _ = write!(
                out,
                r#"<text class="tick top" x="{}" y="{}" fill="{MUTED}">≥ {}</text>"#,
                px(x0 + 22.0),
                px(bar_top + 4.0),
                escape(&readable(scale.hi))
            );
        }
        out.push_str("</g>");
    }
}

/// What a legend entry's sample looks like.
enum Sample<'a> {
    /// A line: its stroke and further attributes.
    Line(&'a str, &'static str),
    /// A landmark's square, filled.
    Square(&'a str),
}

fn closures_label(words: &str, total: usize, drawn: usize) -> String {
    if drawn < total { format!("{words} ({drawn} of {total})") } else { format!("{words} ({total})") }
}

/// How far (in pixels) a dense map's simplified lines may stray from the
/// points they stand for: less than a line's width, so that no eye tells.
pub const TOLERANCE: f64 = 0.35;

/// Path data through `points` in order, broken where a point is `None`; when
/// `dense`, each unbroken run simplified to within [`TOLERANCE`].
fn polyline(points: impl Iterator<Item = Option<(f64, f64)>>, dense: bool) -> String {
    let mut d = String::new();
    let mut run: Vec<(f64, f64)> = Vec::new();
    for p in points {
        match p {
            Some(p) => run.push(p),
            None => {
                write_run(&mut d, &run, dense);
                run.clear();
            }
        }
    }
    write_run(&mut d, &run, dense);
    d
}

/// One unbroken line as "M x y L x y ...", simplified when `dense`.
fn write_run(d: &mut String, points: &[(f64, f64)], dense: bool) {
    let kept = if dense { simplify(points, TOLERANCE) } else { (0..points.len()).collect() };
    for (n, &i) in kept.iter().enumerate() {
        let (x, y) = points[i];
        let _ = write!(d, "{}{} {}", if n == 0 { "M" } else { "L" }, px1(x), px1(y));
    }
}

/// The indices of the points that a line through them keeps within
/// `tolerance` of every point (Douglas and Peucker's algorithm): always the
/// first and the last.
pub fn simplify(points: &[(f64, f64)], tolerance: f64) -> Vec<usize> {
    if points.len() <= 2 {
        return (0..points.len()).collect();
    }
    let mut keep = vec![false; points.len()];
    keep[0] = true;
    keep[points.len() - 1] = true;
    let mut stack = vec![(0, points.len() - 1)];
    while let Some((a, b)) = stack.pop() {
        let ((ax, ay), (bx, by)) = (points[a], points[b]);
        let (dx, dy) = (bx - ax, by - ay);
        let length = dx.hypot(dy);
        let distance = |&(x, y): &(f64, f64)| {
            if length == 0.0 { (x - ax).hypot(y - ay) } else { ((x - ax) * dy - (y - ay) * dx).abs() / length }
        };
        let far = (a + 1..b).map(|i| (i, distance(&points[i]))).max_by(|p, q| p.1.total_cmp(&q.1));
        if let Some((i, dist)) = far
            && dist > tolerance
        {
            keep[i] = true;
            stack.push((a, i));
            stack.push((i, b));
        }
    }
    keep.iter().enumerate().filter(|(_, k)| **k).map(|(i, _)| i).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square_walk(n: usize, landmarks: usize) -> Map {
        let mut vertices: Vec<Vertex> = (0..n)
            .map(|i| {
                let t = i as f64 / n as f64 * std::f64::consts::TAU;
                Vertex { id: i as u64, pose: true, at: (10.0 * t.cos(), 6.0 * t.sin()), value: i as f64 / n as f64 }
            })
            .collect();
        vertices.extend((0..landmarks).map(|j| Vertex {
            id: (n + j) as u64,
            pose: false,
            at: (j as f64 * 0.5 - 3.0, 1.0),
            value: 0.25,
        }));
        let reference =
            Reference { name: "ground truth".into(), at: vertices.iter().map(|v| (v.at.0, v.at.1 + 0.2)).collect() };
        Map {
            title: "a <map>".into(),
            x_title: "x (m)".into(),
            y_title: "y (m)".into(),
            closures: (0..n as u32 / 2).map(|i| (i, i + n as u32 / 2)).collect(),
            vertices,
            value_title: "position error (m)".into(),
            reference: Some(reference),
            closure_classes: Vec::new(),
        }
    }

    #[test]
    fn a_training_maps_closures_are_drawn_by_class_each_in_the_legend() {
        let mut map = square_walk(40, 0);
        // 20 closures: 17 true kept, 1 true rejected, 1 false kept, 1 false rejected.
        let class = |true_edge, kept| ClosureClass { true_edge, kept: Some(kept) };
        map.closure_classes = (0..20).map(|_| class(true, true)).collect();
        map.closure_classes[3] = class(true, false);
        map.closure_classes[7] = class(false, true);
        map.closure_classes[11] = class(false, false);
        let svg = map.render();
        for (key, n, words) in [
            ("true-kept", 17, "true, kept (17)"),
            ("true-rejected", 1, "true, rejected (1)"),
            ("false-kept", 1, "false, kept (1)"),
            ("false-rejected", 1, "false, rejected (1)"),
        ] {
            assert!(svg.contains(&format!(r#"data-key="{key}" data-closures="{n}" data-drawn="{n}""#)), "{key}: {svg}");
            assert!(
                svg.contains(&format!(r#"<g class="legend-entry" data-key="{key}"><title>{words}</title>"#)),
                "{key}"
            );
        }
        assert!(!svg.contains(r#"data-key="closures""#), "no unclassed group");
        // Without the method's weights: true and false only.
        for c in &mut map.closure_classes {
            c.kept = None;
        }
        let svg = map.render();
        assert!(
            svg.contains(r#"data-key="true" data-closures="18""#)
                && svg.contains(r#"data-key="false" data-closures="2""#)
        );
        assert!(svg.contains("<title>false closures (2)</title>"), "{svg}");
    }

    #[test]
    fn colours_run_along_viridis_from_dark_to_light() {
        assert_eq!(colour(0.0), "#440154");
        assert_eq!(colour(f64::NAN), "#440154");
        // The end of the used part: 0.88 of the way, between viridis' 0.8 and 0.9.
        let end = colour(1.0);
        assert_eq!(end, colour(7.0), "clamped");
        let luminance = |c: &str| {
            let v = |i: usize| f64::from(u8::from_str_radix(&c[i..i + 2], 16).unwrap());
            0.2126 * v(1) + 0.7152 * v(3) + 0.0722 * v(5)
        };
        let levels: Vec<f64> = (0..LEVELS).map(|k| luminance(&level_colour(k))).collect();
        assert!(levels.windows(2).all(|w| w[1] > w[0]), "lighter level by level: {levels:?}");
        assert!(luminance(&end) < 200.0, "the last colour stays visible on white: {end}");
    }

    #[test]
    fn the_scale_reaches_the_95th_percentile_and_says_when_it_clamps() {
        let s = ColourScale::of((0..=100).map(f64::from));
        assert_eq!(s.hi, 95.0);
        assert!(s.clamped);
        assert_eq!(s.level(0.0), Some(0));
        assert_eq!(s.level(94.9), Some(LEVELS - 1));
        assert_eq!(s.level(1e9), Some(LEVELS - 1));
        assert_eq!(s.level(f64::NAN), None);
        let flat = ColourScale::of([0.0, 0.0].into_iter());
        assert_eq!((flat.hi, flat.clamped), (1.0, false));
    }

    #[test]
    fn a_small_map_has_every_vertex_a_trajectory_closures_a_dashed_reference_and_a_bar() {
        let map = square_walk(40, 3);
        let svg = map.render();
        assert!(svg.contains(r#"aria-label="a &lt;map&gt;""#), "escaped");
        assert_eq!(svg.matches(r#"<path class="pt pose""#).count(), 40);
        assert_eq!(svg.matches(r#"<path class="pt landmark""#).count(), 3);
        assert!(
            svg.contains(r#"<path class="closures" data-key="closures" data-closures="20" data-drawn="20""#),
            "{svg}"
        );
        assert!(svg.contains(r#"<path class="reference-line" data-points="40""#));
        assert!(svg.contains(r#"stroke-dasharray="5 3""#));
        assert!(svg.contains(r#"<path class="reference-landmarks" data-points="3""#));
        // The trajectory: 39 segments over several colours, each segment once.
        let segments: usize = svg
            .split(r#"<path class="segment""#)
            .skip(1)
            .map(|p| p.split('"').nth(3).unwrap().matches('L').count())
            .sum();
        assert_eq!(segments, 39);
        assert!(svg.matches(r#"<path class="segment""#).count() > 10, "many colours");
        assert_eq!(svg.matches(r#"<rect x="#).count(), LEVELS + 1, "the bar's levels and its frame");
        assert!(svg.contains("position error (m)"));
        for key in ["trajectory", "landmarks", "closures", "reference"] {
            assert!(svg.contains(&format!(r#"data-key="{key}""#)), "{key} in the legend");
        }
    }

    #[test]
    fn a_dense_map_is_a_few_paths() {
        let map = square_walk(10_000, 500);
        let svg = map.render();
        assert_eq!(svg.matches(r#"class="pt"#).count(), 0, "no marker per vertex");
        assert!(svg.matches("<path").count() < 2 * LEVELS + 10);
        assert!(svg.len() < 300_000, "{} bytes", svg.len());
        assert!(svg.contains(r#"<path class="landmark-dots""#));
    }

    #[test]
    fn closures_beyond_the_cap_are_counted_not_drawn() {
        let mut map = square_walk(100, 0);
        map.closures = (0..10_000u32).map(|i| (i % 100, (i * 7 + 31) % 100)).collect();
        let svg = map.render();
        let drawn: usize = svg.split(r#"data-drawn=""#).nth(1).unwrap().split('"').next().unwrap().parse().unwrap();
        assert!(drawn <= MAX_CLOSURES && drawn > 0);
        assert!(svg.contains(&format!("loop closures ({drawn} of 10000)")));
    }

    #[test]
    fn simplifying_keeps_corners_and_drops_straight_runs() {
        // An L of 101 points: the corner and the ends stay.
        let l: Vec<(f64, f64)> =
            (0..=50).map(|i| (f64::from(i), 0.0)).chain((1..=50).map(|i| (50.0, f64::from(i)))).collect();
        assert_eq!(simplify(&l, TOLERANCE), [0, 50, 100]);
        // A wiggle larger than the tolerance is kept, a smaller one is not.
        let wiggle = [(0.0, 0.0), (5.0, 0.5), (10.0, 0.0)];
        assert_eq!(simplify(&wiggle, TOLERANCE), [0, 1, 2]);
        assert_eq!(simplify(&wiggle, 0.6), [0, 2]);
        // A line that turns back on itself keeps its far end.
        let back = [(0.0, 0.0), (10.0, 0.0), (0.0, 0.0)];
        assert_eq!(simplify(&back, TOLERANCE), [0, 1, 2]);
        assert_eq!(simplify(&[(1.0, 1.0)], TOLERANCE), [0]);
    }

    #[test]
    fn equal_aspect_keeps_the_shape_and_holds_every_point() {
        let ((x0, x1), (y0, y1)) = equal_aspect(&[(0.0, 0.0), (100.0, 10.0), (f64::NAN, 5.0)]);
        assert!(x0 < 0.0 && x1 > 100.0 && y0 < 0.0 && y1 > 10.0);
        assert!(((x1 - x0) / (y1 - y0) - 456.0 / 290.0).abs() < 1e-9);
        assert_eq!(equal_aspect(&[]), ((-1.0, 1.0), (-1.0, 1.0)));
    }

    #[test]
    fn missing_values_are_grey_and_missing_positions_break_the_line() {
        let mut map = square_walk(10, 0);
        map.vertices[3].value = f64::NAN;
        map.vertices[6].at = (f64::NAN, 0.0);
        map.reference = None;
        map.closures.clear();
        let svg = map.render();
        assert!(svg.contains(&format!(r#"data-level="{LEVELS}""#)), "grey segments");
        assert_eq!(svg.matches(r#"<path class="pt pose""#).count(), 9);
        assert!(!svg.contains("reference") && !svg.contains("closures"));
    }
}
