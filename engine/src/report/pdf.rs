//! The A4 PDF: laid out by hand as a display list of text, lines and filled shapes, then
//! drawn with krilla (vector paths, DejaVu Sans embedded as subsets).
//!
//! Layout and drawing are separate so the layout can be tested without a PDF (what text is
//! on which page) and the drawing stays a thin loop.

use krilla::color::rgb;
use krilla::geom::{PathBuilder, Point};
use krilla::num::NormalizedF32;
use krilla::page::PageSettings;
use krilla::paint::{Fill, LineCap, LineJoin, Stroke, StrokeDash};
use krilla::text::{Font, TextDirection};
use krilla::{Document, SerializeSettings};
use skrifa::instance::{LocationRef, Size};
use skrifa::{FontRef, MetadataProvider};

use crate::compare::metrics::NORMALISED_POINTS;
use crate::io::session::Side;
use crate::kinematics::Angle;

use super::cycles::{MeanSd, Phase};
use super::normative::SCHWARTZ_2008_CITATION;
use super::{angle_title, Analysis, JointPanel, ReportError, ReportInput, ReportOptions};

const FONT_REGULAR: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../assets/fonts/DejaVuSans.ttf"
));
const FONT_BOLD: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../assets/fonts/DejaVuSans-Bold.ttf"
));

/// A4 in points.
const PAGE_W_PT: f32 = 595.28;
const PAGE_H_PT: f32 = 841.89;
const MARGIN_PT: f32 = 40.0;
/// Where content starts below the running header and ends above the footer.
const CONTENT_TOP_PT: f32 = 62.0;
const CONTENT_BOTTOM_PT: f32 = PAGE_H_PT - 58.0;

/// An sRGB colour.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Rgb(pub u8, pub u8, pub u8);

const BLACK: Rgb = Rgb(0, 0, 0);
const DARK: Rgb = Rgb(60, 60, 60);
const GREY: Rgb = Rgb(120, 120, 120);
const LIGHT: Rgb = Rgb(225, 225, 225);
const BAND: Rgb = Rgb(205, 205, 205);
/// Vicon convention: left red, right green.
const LEFT: Rgb = Rgb(205, 30, 30);
const RIGHT: Rgb = Rgb(0, 140, 60);

const fn side_colour(side: Side) -> Rgb {
    match side {
        Side::Left => LEFT,
        Side::Right => RIGHT,
    }
}

/// Horizontal anchoring of a text.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Align {
    Left,
    Centre,
    Right,
}

/// One drawing operation, in page points (origin top left, y down).
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Op {
    /// A single line of text; `y` is the baseline.
    Text {
        x: f32,
        y: f32,
        size: f32,
        bold: bool,
        colour: Rgb,
        align: Align,
        text: String,
    },
    /// An open polyline.
    Line {
        points: Vec<(f32, f32)>,
        colour: Rgb,
        width: f32,
        dash: Option<[f32; 2]>,
        opacity: f32,
    },
    /// A filled closed polygon.
    Fill {
        points: Vec<(f32, f32)>,
        colour: Rgb,
    },
}

struct Fonts {
    regular: Font,
    bold: Font,
}

/// Text widths from the fonts' advances.
fn text_width(text: &str, size: f32, bold: bool) -> f32 {
    let data = if bold { FONT_BOLD } else { FONT_REGULAR };
    let Ok(font) = FontRef::new(data) else {
        return 0.5 * size * text.chars().count() as f32;
    };
    let charmap = font.charmap();
    let metrics = font.glyph_metrics(Size::new(size), LocationRef::default());
    text.chars()
        .map(|c| {
            charmap
                .map(c)
                .and_then(|g| metrics.advance_width(g))
                .unwrap_or(0.5 * size)
        })
        .sum()
}

/// `text` broken at spaces into lines at most `width` points wide (a longer word stays whole).
fn wrap(text: &str, size: f32, width: f32) -> Vec<String> {
    let mut line = String::new();
    let mut lines = Vec::new();
    for word in text.split_whitespace() {
        let candidate = if line.is_empty() {
            word.to_string()
        } else {
            format!("{line} {word}")
        };
        if text_width(&candidate, size, false) > width && !line.is_empty() {
            lines.push(std::mem::replace(&mut line, word.to_string()));
        } else {
            line = candidate;
        }
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

/// The pages being laid out, with a cursor.
pub(crate) struct Layout {
    pub(crate) pages: Vec<Vec<Op>>,
    y: f32,
}

impl Layout {
    fn new() -> Self {
        Self {
            pages: vec![Vec::new()],
            y: CONTENT_TOP_PT,
        }
    }

    fn ops(&mut self) -> &mut Vec<Op> {
        // There is always at least one page.
        let last = self.pages.len() - 1;
        &mut self.pages[last]
    }

    fn new_page(&mut self) {
        self.pages.push(Vec::new());
        self.y = CONTENT_TOP_PT;
    }

    /// Starts a new page unless `height` points fit below the cursor.
    fn ensure(&mut self, height: f32) {
        if self.y + height > CONTENT_BOTTOM_PT {
            self.new_page();
        }
    }

    // One call per text keeps the layout code readable; a style struct would only move the
    // same eight values around.
    #[allow(clippy::too_many_arguments)]
    fn text(
        &mut self,
        x: f32,
        y: f32,
        size: f32,
        bold: bool,
        colour: Rgb,
        align: Align,
        text: &str,
    ) {
        self.ops().push(Op::Text {
            x,
            y,
            size,
            bold,
            colour,
            align,
            text: text.to_string(),
        });
    }

    fn line(&mut self, points: Vec<(f32, f32)>, colour: Rgb, width: f32, dash: Option<[f32; 2]>) {
        self.line_alpha(points, colour, width, dash, 1.0);
    }

    fn line_alpha(
        &mut self,
        points: Vec<(f32, f32)>,
        colour: Rgb,
        width: f32,
        dash: Option<[f32; 2]>,
        opacity: f32,
    ) {
        if points.len() >= 2 {
            self.ops().push(Op::Line {
                points,
                colour,
                width,
                dash,
                opacity,
            });
        }
    }

    fn rect(&mut self, x: f32, y: f32, w: f32, h: f32, colour: Rgb) {
        self.ops().push(Op::Fill {
            points: vec![(x, y), (x + w, y), (x + w, y + h), (x, y + h)],
            colour,
        });
    }

    /// A section heading with some room after it kept on the same page.
    fn heading(&mut self, text: &str, keep_pt: f32) {
        self.ensure(22.0 + keep_pt);
        self.y += 14.0;
        let y = self.y;
        self.text(MARGIN_PT, y, 11.5, true, BLACK, Align::Left, text);
        self.y += 7.0;
    }

    /// A paragraph wrapped to the text width.
    fn paragraph(&mut self, text: &str, size: f32, colour: Rgb) {
        for l in wrap(text, size, PAGE_W_PT - 2.0 * MARGIN_PT) {
            self.ensure(size * 1.35);
            self.y += size * 1.35;
            let y = self.y;
            self.text(MARGIN_PT, y, size, false, colour, Align::Left, &l);
        }
        self.y += 3.0;
    }

    /// A table: header row bold on grey, then rows; `widths` in points, the first column
    /// left-aligned, the others centred. Rows whose first cell starts with `L`/`R` side
    /// markers are coloured by `row_colours`.
    fn table(&mut self, header: &[&str], widths: &[f32], rows: &[(Vec<String>, Rgb)]) {
        const ROW_H: f32 = 13.5;
        const SIZE: f32 = 7.6;
        let total: f32 = widths.iter().sum();
        let draw_header = |l: &mut Layout| {
            let y = l.y;
            l.rect(MARGIN_PT, y, total, ROW_H, LIGHT);
            let mut x = MARGIN_PT;
            for (i, (h, w)) in header.iter().zip(widths).enumerate() {
                let (ax, align) = if i == 0 {
                    (x + 3.0, Align::Left)
                } else {
                    (x + w / 2.0, Align::Centre)
                };
                l.text(ax, y + 9.5, SIZE, true, BLACK, align, h);
                x += w;
            }
            l.y += ROW_H;
        };
        self.ensure(2.0 * ROW_H);
        draw_header(self);
        // A group's label (first cell) is repeated when the group continues on a new page.
        let mut group_label = String::new();
        for (cells, colour) in rows {
            let mut cells = cells.clone();
            if let Some(first) = cells.first_mut() {
                if first.is_empty() {
                    if self.y + ROW_H > CONTENT_BOTTOM_PT && !group_label.is_empty() {
                        *first = group_label.clone();
                    }
                } else {
                    group_label = first.clone();
                }
            }
            if self.y + ROW_H > CONTENT_BOTTOM_PT {
                self.new_page();
                draw_header(self);
            }
            let y = self.y;
            let mut x = MARGIN_PT;
            for (i, (c, w)) in cells.iter().zip(widths).enumerate() {
                let (ax, align) = if i == 0 {
                    (x + 3.0, Align::Left)
                } else {
                    (x + w / 2.0, Align::Centre)
                };
                self.text(ax, y + 9.5, SIZE, false, *colour, align, c);
                x += w;
            }
            self.line(
                vec![(MARGIN_PT, y + ROW_H), (MARGIN_PT + total, y + ROW_H)],
                LIGHT,
                0.5,
                None,
            );
            self.y += ROW_H;
        }
        self.y += 4.0;
    }
}

/// A short joint label for table rows.
const fn angle_short(angle: Angle) -> &'static str {
    match angle {
        Angle::HipFlexion => "Hip flex/ext",
        Angle::KneeFlexion => "Knee flex/ext",
        Angle::AnkleDorsiflexion => "Ankle dors/plant",
        Angle::ForefootDorsiflexion => "Forefoot dors/plant",
    }
}

fn fmt_msd(v: Option<MeanSd>, decimals: usize) -> String {
    match v {
        Some(m) if m.n > 1 => format!("{:.*} ± {:.*}", decimals, m.mean, decimals, m.sd),
        Some(m) => format!("{:.*}", decimals, m.mean),
        None => "–".to_string(),
    }
}

fn fmt_opt(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(|| "–".to_string(), |x| format!("{x:.decimals$}"))
}

const fn side_name(side: Side) -> &'static str {
    match side {
        Side::Left => "Left",
        Side::Right => "Right",
    }
}

/// The subject as printed: pseudonym when asked, else the ID (and name when the session
/// has one).
pub(crate) fn subject_label(input: &ReportInput, options: &ReportOptions) -> String {
    if options.pseudonymise {
        return options
            .pseudonym
            .clone()
            .unwrap_or_else(|| "pseudonymised".to_string());
    }
    let subject = input.subject.as_ref();
    let id = subject.and_then(|s| s.id.clone());
    let name = subject.and_then(|s| s.extra.get("name")?.as_str().map(str::to_string));
    match (name, id) {
        (Some(n), Some(i)) => format!("{n} ({i})"),
        (Some(n), None) => n,
        (None, Some(i)) => i,
        (None, None) => "not recorded".to_string(),
    }
}

fn calibration_text(input: &ReportInput) -> String {
    match &input.calibration {
        None => "none: angles only (no stride length or speed)".to_string(),
        Some(c) => {
            let mut s = c.kind.clone();
            if let Some(mm) = c.mm_per_px {
                s.push_str(&format!(", {mm:.3} mm/px"));
            }
            if let Some([a, b]) = c.inner_corners {
                s.push_str(&format!(", {a}×{b} inner corners"));
            }
            if let Some(sq) = c.square_mm {
                s.push_str(&format!(", {sq} mm squares"));
            }
            if c.mm_per_px.is_none() {
                s.push_str(" (no mm/px scale in the session: no stride length or speed)");
            }
            s
        }
    }
}

fn title_block(l: &mut Layout, input: &ReportInput, options: &ReportOptions, analysis: &Analysis) {
    let y = l.y + 8.0;
    l.text(
        MARGIN_PT,
        y,
        16.0,
        true,
        BLACK,
        Align::Left,
        "Clinical gait report",
    );
    l.text(
        PAGE_W_PT - MARGIN_PT,
        y,
        9.0,
        false,
        GREY,
        Align::Right,
        "Sagittal kinematics from side-view video (markerless)",
    );
    l.y = y + 8.0;
    let age = input
        .subject
        .as_ref()
        .and_then(|s| s.age_years)
        .map_or_else(|| "not recorded".to_string(), |a| format!("{a} years"));
    let date = options
        .session_date
        .clone()
        .or_else(|| input.session_date.clone())
        .unwrap_or_else(|| "not recorded".to_string());
    let mut protocols: Vec<&str> = input
        .trials
        .iter()
        .map(|t| t.trial.protocol.as_str())
        .collect();
    protocols.dedup();
    let trials: Vec<String> = input
        .trials
        .iter()
        .map(|t| {
            let n = t
                .trial
                .events
                .as_ref()
                .map_or(0, |e| e.heel_strike.len().saturating_sub(1));
            format!(
                "{} ({}, {} cycle{})",
                t.trial.name,
                t.trial.side.as_str(),
                n,
                if n == 1 { "" } else { "s" }
            )
        })
        .collect();
    let mut cameras: Vec<String> = input
        .trials
        .iter()
        .map(|t| {
            let fps = t.trial.fps.map_or_else(
                || {
                    let r = &t.rows;
                    match (r.first(), r.last()) {
                        (Some(a), Some(b)) if b.time_s > a.time_s => format!(
                            "{:.1} fps",
                            (b.frame - a.frame) as f64 / (b.time_s - a.time_s)
                        ),
                        _ => "rate unknown".to_string(),
                    }
                },
                |f| format!("{f} fps"),
            );
            format!(
                "one side-view camera, {fps}, walking {}",
                t.trial.direction.as_str()
            )
        })
        .collect();
    cameras.dedup();
    let mut fields: Vec<(&str, String)> = vec![
        ("Laboratory", options.lab_name.clone()),
        ("Subject", subject_label(input, options)),
        ("Age", age),
        ("Session date", date),
        ("Protocol", protocols.join(", ")),
        ("Trials", trials.join("; ")),
        ("Camera", cameras.join("; ")),
        ("Calibration", calibration_text(input)),
        (
            "Normative data",
            format!(
                "Schwartz 2008, {} speed class ({})",
                analysis.speed_class.label(),
                analysis.speed_class_reason
            ),
        ),
    ];
    if !options.pseudonymise {
        if let Some(notes) = input
            .subject
            .as_ref()
            .and_then(|s| s.notes.clone())
            .filter(|n| !n.trim().is_empty())
        {
            fields.push(("Notes", notes));
        }
    }
    let y0 = l.y;
    l.rect(MARGIN_PT, y0, PAGE_W_PT - 2.0 * MARGIN_PT, 0.8, DARK);
    l.y += 4.0;
    for (k, v) in fields {
        l.y += 11.5;
        let y = l.y;
        l.text(MARGIN_PT, y, 8.2, true, DARK, Align::Left, k);
        // Long values wrap under themselves.
        let max_w = PAGE_W_PT - 2.0 * MARGIN_PT - 90.0;
        for (i, part) in wrap(&v, 8.2, max_w).iter().enumerate() {
            if i > 0 {
                l.y += 10.5;
            }
            let y = l.y;
            l.text(MARGIN_PT + 90.0, y, 8.2, false, BLACK, Align::Left, part);
        }
    }
    l.y += 6.0;
    let y = l.y;
    l.rect(MARGIN_PT, y, PAGE_W_PT - 2.0 * MARGIN_PT, 0.5, GREY);
    l.y += 4.0;
}

fn legend(l: &mut Layout, any_marker: bool) {
    l.y += 12.0;
    let y = l.y;
    let mut x = MARGIN_PT;
    let item = |l: &mut Layout, x: &mut f32, draw: &dyn Fn(&mut Layout, f32), label: &str| {
        draw(l, *x);
        l.text(*x + 20.0, y + 2.5, 7.4, false, DARK, Align::Left, label);
        *x += 26.0 + text_width(label, 7.4, false);
    };
    item(
        l,
        &mut x,
        &|l: &mut Layout, x: f32| l.rect(x, y - 3.0, 16.0, 6.0, BAND),
        "Normative mean ± 1 SD",
    );
    item(
        l,
        &mut x,
        &|l: &mut Layout, x: f32| l.line(vec![(x, y), (x + 16.0, y)], LEFT, 1.6, None),
        "Left (mean)",
    );
    item(
        l,
        &mut x,
        &|l: &mut Layout, x: f32| l.line(vec![(x, y), (x + 16.0, y)], RIGHT, 1.6, None),
        "Right (mean)",
    );
    item(
        l,
        &mut x,
        &|l: &mut Layout, x: f32| l.line(vec![(x, y), (x + 16.0, y)], DARK, 0.7, Some([1.2, 1.4])),
        "mean ± 1 SD",
    );
    item(
        l,
        &mut x,
        &|l: &mut Layout, x: f32| l.line_alpha(vec![(x, y), (x + 16.0, y)], DARK, 0.5, None, 0.5),
        "single cycles",
    );
    if any_marker {
        item(
            l,
            &mut x,
            &|l: &mut Layout, x: f32| {
                l.line(vec![(x, y), (x + 16.0, y)], BLACK, 1.0, Some([3.5, 2.0]))
            },
            "marker-based (mean)",
        );
    }
    l.y += 10.0;
    let y = l.y;
    l.text(
        MARGIN_PT,
        y,
        7.0,
        false,
        GREY,
        Align::Left,
        "Vertical lines: toe off (dashed, in the side's colour, mean over cycles); grey: normative foot off.",
    );
    l.y += 2.0;
}

/// Labels of the positive and negative directions of an angle.
const fn direction_labels(angle: Angle) -> (&'static str, &'static str) {
    match angle {
        Angle::HipFlexion | Angle::KneeFlexion => ("Flex", "Ext"),
        Angle::AnkleDorsiflexion | Angle::ForefootDorsiflexion => ("Dors", "Plan"),
    }
}

/// A "nice" y range and tick step for values in `lo..hi`.
fn y_axis(lo: f64, hi: f64) -> (f64, f64, f64) {
    let (lo, hi) = if hi - lo < 10.0 {
        let mid = (lo + hi) / 2.0;
        (mid - 5.0, mid + 5.0)
    } else {
        (lo, hi)
    };
    let range = hi - lo;
    let step = if range <= 45.0 {
        10.0
    } else if range <= 100.0 {
        20.0
    } else {
        30.0
    };
    ((lo / step).floor() * step, (hi / step).ceil() * step, step)
}

/// Draws one joint panel in the box (x, y, w, h).
fn plot(l: &mut Layout, panel: &JointPanel, x: f32, y: f32, w: f32, h: f32) {
    const LEFT_PAD: f32 = 26.0;
    const TOP_PAD: f32 = 16.0;
    const BOTTOM_PAD: f32 = 24.0;
    let (px0, py0) = (x + LEFT_PAD, y + TOP_PAD);
    let (pw, ph) = (w - LEFT_PAD - 6.0, h - TOP_PAD - BOTTOM_PAD);

    // Value range over everything drawn.
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let mut take = |v: f64| {
        if v.is_finite() {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    };
    if let Some(n) = &panel.norm {
        for (m, s) in n.mean_deg.iter().zip(&n.sd_deg) {
            take(m - s);
            take(m + s);
        }
    }
    for s in &panel.sides {
        for c in &s.cycles {
            c.cycle.values_deg.iter().flatten().for_each(|v| take(*v));
            if let Some(mb) = &c.marker_based_deg {
                mb.iter().flatten().for_each(|v| take(*v));
            }
        }
    }
    if !lo.is_finite() {
        (lo, hi) = (-10.0, 10.0);
    }
    let (ymin, ymax, step) = y_axis(lo - 2.0, hi + 2.0);
    let to_x = |pct: f64| px0 + pw * (pct / 100.0) as f32;
    let to_y = |v: f64| py0 + ph * ((ymax - v) / (ymax - ymin)) as f32;

    // Title.
    l.text(
        x + w / 2.0,
        y + 10.0,
        8.6,
        true,
        BLACK,
        Align::Centre,
        angle_title(panel.angle),
    );

    // Grid and axes.
    let mut t = ymin;
    while t <= ymax + 1e-9 {
        let yy = to_y(t);
        let colour = if t.abs() < 1e-9 { GREY } else { LIGHT };
        l.line(
            vec![(px0, yy), (px0 + pw, yy)],
            colour,
            if t.abs() < 1e-9 { 0.7 } else { 0.4 },
            None,
        );
        l.text(
            px0 - 3.0,
            yy + 2.5,
            6.6,
            false,
            DARK,
            Align::Right,
            &format!("{t:.0}"),
        );
        t += step;
    }
    for k in 0..=5 {
        let pct = 20.0 * f64::from(k);
        let xx = to_x(pct);
        l.line(vec![(xx, py0 + ph), (xx, py0 + ph + 2.5)], DARK, 0.5, None);
        l.text(
            xx,
            py0 + ph + 10.0,
            6.6,
            false,
            DARK,
            Align::Centre,
            &format!("{pct:.0}"),
        );
    }
    l.text(
        px0 + pw / 2.0,
        py0 + ph + 19.5,
        6.8,
        false,
        DARK,
        Align::Centre,
        panel.phase.axis_label(),
    );
    let (pos, neg) = direction_labels(panel.angle);
    l.text(px0 + 2.0, py0 + 7.0, 6.0, false, GREY, Align::Left, pos);
    l.text(
        px0 + 2.0,
        py0 + ph - 2.5,
        6.0,
        false,
        GREY,
        Align::Left,
        neg,
    );
    l.text(x + 4.0, py0 - 4.0, 6.4, false, DARK, Align::Left, "deg");

    // Normative band and mean.
    if let Some(n) = &panel.norm {
        let mut band: Vec<(f32, f32)> = n
            .percent
            .iter()
            .zip(n.mean_deg.iter().zip(&n.sd_deg))
            .map(|(p, (m, s))| (to_x(*p), to_y(m + s)))
            .collect();
        band.extend(
            n.percent
                .iter()
                .zip(n.mean_deg.iter().zip(&n.sd_deg))
                .rev()
                .map(|(p, (m, s))| (to_x(*p), to_y(m - s))),
        );
        l.ops().push(Op::Fill {
            points: band,
            colour: BAND,
        });
        let mean: Vec<(f32, f32)> = n
            .percent
            .iter()
            .zip(&n.mean_deg)
            .map(|(p, m)| (to_x(*p), to_y(*m)))
            .collect();
        l.line(mean, Rgb(165, 165, 165), 0.6, None);
    }
    if let Some(fo) = panel.norm_toe_off_percent {
        l.line(vec![(to_x(fo), py0), (to_x(fo), py0 + ph)], GREY, 0.8, None);
    }

    let steps = (NORMALISED_POINTS - 1) as f64;
    // Splits a curve at its gaps into polylines.
    let polylines = |values: &[Option<f64>]| -> Vec<Vec<(f32, f32)>> {
        let mut out = Vec::new();
        let mut cur = Vec::new();
        for (k, v) in values.iter().enumerate() {
            match v {
                Some(v) => cur.push((to_x(100.0 * k as f64 / steps), to_y(*v))),
                None => {
                    if cur.len() > 1 {
                        out.push(std::mem::take(&mut cur));
                    }
                    cur.clear();
                }
            }
        }
        if cur.len() > 1 {
            out.push(cur);
        }
        out
    };

    for s in &panel.sides {
        let colour = side_colour(s.side);
        for c in &s.cycles {
            for p in polylines(&c.cycle.values_deg) {
                l.line_alpha(p, colour, 0.5, None, 0.45);
            }
        }
        let upper: Vec<Option<f64>> = s
            .mean
            .iter()
            .map(|m| m.filter(|m| m.n > 1).map(|m| m.mean + m.sd))
            .collect();
        let lower: Vec<Option<f64>> = s
            .mean
            .iter()
            .map(|m| m.filter(|m| m.n > 1).map(|m| m.mean - m.sd))
            .collect();
        for p in polylines(&upper).into_iter().chain(polylines(&lower)) {
            l.line(p, colour, 0.7, Some([1.2, 1.4]));
        }
        let mean: Vec<Option<f64>> = s.mean.iter().map(|m| m.map(|m| m.mean)).collect();
        for p in polylines(&mean) {
            l.line(p, colour, 1.6, None);
        }
        if !s.marker_mean.is_empty() {
            let mb: Vec<Option<f64>> = s.marker_mean.iter().map(|m| m.map(|m| m.mean)).collect();
            for p in polylines(&mb) {
                l.line(p, BLACK, 1.0, Some([3.5, 2.0]));
            }
        }
        if let Some(to) = s.toe_off_percent {
            let xx = to_x(to.mean);
            l.line(
                vec![(xx, py0), (xx, py0 + ph)],
                colour,
                0.9,
                Some([3.0, 2.0]),
            );
        }
    }

    // Frame last, over the curves.
    l.line(
        vec![
            (px0, py0),
            (px0 + pw, py0),
            (px0 + pw, py0 + ph),
            (px0, py0 + ph),
            (px0, py0),
        ],
        DARK,
        0.6,
        None,
    );
    if panel.sides.is_empty() {
        l.text(
            px0 + pw / 2.0,
            py0 + ph / 2.0,
            7.5,
            false,
            GREY,
            Align::Centre,
            "no complete cycle",
        );
    }
}

fn plots(l: &mut Layout, analysis: &Analysis) {
    const COLS: usize = 2;
    const PLOT_H: f32 = 178.0;
    let gap = 14.0;
    let w = (PAGE_W_PT - 2.0 * MARGIN_PT - gap) / COLS as f32;
    for row in analysis.panels.chunks(COLS) {
        l.ensure(PLOT_H + 4.0);
        let y = l.y + 4.0;
        for (i, panel) in row.iter().enumerate() {
            plot(l, panel, MARGIN_PT + i as f32 * (w + gap), y, w, PLOT_H);
        }
        l.y = y + PLOT_H;
    }
}

fn parameter_table(l: &mut Layout, analysis: &Analysis) {
    l.heading("Kinematic parameters", 60.0);
    l.paragraph(
        "Mean ± SD over cycles, degrees. IC: initial contact (0 %); TO: toe off; at: where the peak is, % of the phase. \"Norm\": the normative mean curve.",
        7.2,
        DARK,
    );
    let header = [
        "Joint", "Side", "Cycles", "IC", "TO", "Max", "at %", "Min", "at %", "ROM",
    ];
    let widths = [112.0, 36.0, 34.0, 46.0, 46.0, 46.0, 40.0, 46.0, 40.0, 46.0];
    let mut rows = Vec::new();
    for p in &analysis.panels {
        let joint = match p.phase {
            Phase::Cycle => angle_short(p.angle).to_string(),
            Phase::Stance => format!("{} (stance)", angle_short(p.angle)),
        };
        let row = |label: &str, side: &str, n: String, v: &super::ValueSummary| -> Vec<String> {
            vec![
                label.to_string(),
                side.to_string(),
                n,
                fmt_msd(v.initial_contact_deg, 1),
                fmt_msd(v.toe_off_deg, 1),
                fmt_msd(v.max_deg, 1),
                fmt_msd(v.max_at_percent, 0),
                fmt_msd(v.min_deg, 1),
                fmt_msd(v.min_at_percent, 0),
                fmt_msd(v.rom_deg, 1),
            ]
        };
        let mut first = true;
        if let Some(nv) = &p.norm_values {
            rows.push((row(&joint, "Norm", "–".into(), nv), GREY));
            first = false;
        }
        for s in &p.sides {
            let label = if first { joint.as_str() } else { "" };
            first = false;
            rows.push((
                row(
                    label,
                    side_name(s.side),
                    s.cycles.len().to_string(),
                    &s.values,
                ),
                side_colour(s.side),
            ));
        }
        if p.sides.is_empty() {
            rows.push((vec![joint.clone(), "–".into(), "0".into()], GREY));
        }
    }
    l.table(&header, &widths, &rows);

    l.heading("Peaks by phase", 40.0);
    l.paragraph(
        "Mean ± SD over cycles, degrees. Stance: initial contact to toe off; swing: toe off to the next initial contact (none when the phase is stance only).",
        7.2,
        DARK,
    );
    let header = [
        "Joint",
        "Side",
        "Stance max",
        "Stance min",
        "Swing max",
        "Swing min",
    ];
    let widths = [140.0, 44.0, 80.0, 80.0, 80.0, 80.0];
    let mut rows = Vec::new();
    for p in &analysis.panels {
        let cells = |label: &str, side: &str, v: &super::ValueSummary| -> Vec<String> {
            vec![
                label.to_string(),
                side.to_string(),
                fmt_msd(v.stance_max_deg, 1),
                fmt_msd(v.stance_min_deg, 1),
                fmt_msd(v.swing_max_deg, 1),
                fmt_msd(v.swing_min_deg, 1),
            ]
        };
        let joint = angle_short(p.angle);
        let mut first = true;
        if let Some(nv) = &p.norm_values {
            rows.push((cells(joint, "Norm", nv), GREY));
            first = false;
        }
        for s in &p.sides {
            let label = if first { joint } else { "" };
            first = false;
            rows.push((
                cells(label, side_name(s.side), &s.values),
                side_colour(s.side),
            ));
        }
    }
    l.table(&header, &widths, &rows);
}

fn time_distance_table(l: &mut Layout, input: &ReportInput, analysis: &Analysis) {
    l.heading("Time–distance parameters", 50.0);
    if analysis.time_distance.is_empty() {
        l.paragraph(
            "No complete stride: the trials need at least two heel strikes.",
            7.6,
            DARK,
        );
        return;
    }
    let scaled = input.mm_per_px().is_some();
    let header = [
        "Side",
        "Strides",
        "Stride time (s)",
        "Cadence (steps/min)*",
        "Stance (%)",
        "Stride length (m)",
        "Speed (m/s)",
    ];
    let widths = [44.0, 40.0, 76.0, 100.0, 70.0, 96.0, 88.0];
    let missing = if scaled {
        "– (no tracked leg point)"
    } else {
        "– (not calibrated)"
    };
    let rows: Vec<(Vec<String>, Rgb)> = analysis
        .time_distance
        .iter()
        .map(|t| {
            let or_missing = |v: Option<MeanSd>, d: usize| {
                if v.is_some() {
                    fmt_msd(v, d)
                } else {
                    missing.to_string()
                }
            };
            (
                vec![
                    side_name(t.side).to_string(),
                    t.strides.to_string(),
                    fmt_msd(t.stride_time_s, 3),
                    fmt_msd(t.cadence_steps_per_min, 1),
                    fmt_msd(t.stance_percent, 1),
                    or_missing(t.stride_length_m, 2),
                    or_missing(t.speed_m_per_s, 2),
                ],
                side_colour(t.side),
            )
        })
        .collect();
    l.table(&header, &widths, &rows);
    l.paragraph(
        "* Cadence = 120 / stride time: only the leg in focus has events, so left and right steps are assumed equal. Stride length: forward displacement, between successive heel strikes, of the tracked distal leg segment, times the calibration scale.",
        7.0,
        DARK,
    );
}

fn profile_table(l: &mut Layout, analysis: &Analysis) {
    l.heading("Sagittal profile score (adaptation of GPS/GVS)", 60.0);
    l.paragraph(
        "ADAPTATION, not the published Gait Profile Score: the Gait Variable Score (GVS) of Baker et al. 2009 is computed here for the sagittal hip, knee and ankle angles only (RMS difference from the normative mean over the gait cycle, per cycle, then averaged), and the profile score is the RMS of those GVS. The published GPS uses nine 3-D kinematic variables; the two are not interchangeable.",
        7.2,
        DARK,
    );
    if analysis.profile_scores.is_empty() {
        l.paragraph("No cycle-normalised angle with normative data.", 7.6, DARK);
        return;
    }
    let angles = [
        Angle::HipFlexion,
        Angle::KneeFlexion,
        Angle::AnkleDorsiflexion,
    ];
    let header = [
        "Side",
        "GVS hip (°)",
        "GVS knee (°)",
        "GVS ankle (°)",
        "Sagittal profile score (°)",
    ];
    let widths = [60.0, 80.0, 80.0, 80.0, 130.0];
    let rows: Vec<(Vec<String>, Rgb)> = analysis
        .profile_scores
        .iter()
        .map(|p| {
            let mut cells = vec![side_name(p.side).to_string()];
            for a in angles {
                cells.push(fmt_opt(
                    p.variable_scores_deg
                        .iter()
                        .find(|(x, _)| *x == a)
                        .map(|x| x.1),
                    1,
                ));
            }
            cells.push(fmt_opt(p.profile_score_deg, 1));
            (cells, side_colour(p.side))
        })
        .collect();
    l.table(&header, &widths, &rows);
}

fn comparison_table(l: &mut Layout, input: &ReportInput) {
    l.heading("Comparison with the marker-based reference", 50.0);
    let with: Vec<_> = input
        .trials
        .iter()
        .filter(|t| t.metrics.is_some())
        .collect();
    if with.is_empty() {
        l.paragraph(
            "No marker-based reference was compared for these trials.",
            7.6,
            DARK,
        );
        return;
    }
    l.paragraph(
        "Per trial and angle, over the frames both systems cover: Δ = |mean(markerless) − mean(marker-based)|; RMSD after each curve's own mean is removed; r: Pearson correlation; n: frames; RMSD_V max and Δ_V max: largest index between any two trials' time-normalised marker-based curves (intra-subject variability).",
        7.2,
        DARK,
    );
    let header = [
        "Trial",
        "Angle",
        "Δ (°)",
        "RMSD (°)",
        "r",
        "n",
        "Sync (s)",
        "RMSD_V max (°)",
        "Δ_V max (°)",
    ];
    let widths = [62.0, 118.0, 38.0, 46.0, 38.0, 32.0, 42.0, 70.0, 64.0];
    let mut rows = Vec::new();
    for t in with {
        let Some(m) = &t.metrics else { continue };
        for (column, a) in &m.angles {
            let v = m.variability.get(column);
            let angle = t
                .trial
                .protocol
                .angles()
                .iter()
                .find(|a| a.column() == column)
                .map_or_else(|| column.clone(), |a| angle_title(*a).to_string());
            rows.push((
                vec![
                    t.trial.name.clone(),
                    angle,
                    format!("{:.1}", a.delta_deg),
                    format!("{:.1}", a.rmsd_deg),
                    fmt_opt(a.r, 2),
                    a.n.to_string(),
                    format!("{:.3}", a.sync_offset_s),
                    fmt_opt(v.map(|v| v.rmsd_v_max_deg), 1),
                    fmt_opt(v.map(|v| v.delta_v_max_deg), 1),
                ],
                side_colour(t.trial.side),
            ));
        }
    }
    l.table(&header, &widths, &rows);
}

/// Lays out the whole report (content only; headers and footers are added by [`finish`]).
pub(crate) fn layout(input: &ReportInput, options: &ReportOptions, analysis: &Analysis) -> Layout {
    let mut l = Layout::new();
    title_block(&mut l, input, options, analysis);
    let any_marker = analysis
        .panels
        .iter()
        .any(|p| p.sides.iter().any(|s| !s.marker_mean.is_empty()));
    legend(&mut l, any_marker);
    plots(&mut l, analysis);
    parameter_table(&mut l, analysis);
    time_distance_table(&mut l, input, analysis);
    profile_table(&mut l, analysis);
    comparison_table(&mut l, input);
    if !input.warnings.is_empty() {
        l.heading("Notes from processing", 20.0);
        for w in &input.warnings {
            l.paragraph(&format!("• {w}"), 7.2, DARK);
        }
    }
    finish(&mut l, input, options, analysis);
    l
}

/// Adds the running header and the footer to every page.
fn finish(l: &mut Layout, input: &ReportInput, options: &ReportOptions, analysis: &Analysis) {
    let total = l.pages.len();
    let subject = subject_label(input, options);
    let footer = format!(
        "Normative data: {SCHWARTZ_2008_CITATION}; {} speed class.",
        analysis.speed_class.label()
    );
    for (i, page) in l.pages.iter_mut().enumerate() {
        let mut extra = Layout {
            pages: vec![Vec::new()],
            y: 0.0,
        };
        extra.text(
            MARGIN_PT,
            30.0,
            8.0,
            true,
            DARK,
            Align::Left,
            &options.lab_name,
        );
        extra.text(
            PAGE_W_PT - MARGIN_PT,
            30.0,
            8.0,
            false,
            DARK,
            Align::Right,
            &format!("Subject: {subject}"),
        );
        extra.line(
            vec![(MARGIN_PT, 36.0), (PAGE_W_PT - MARGIN_PT, 36.0)],
            GREY,
            0.5,
            None,
        );
        let fy = PAGE_H_PT - 40.0;
        extra.line(
            vec![(MARGIN_PT, fy - 10.0), (PAGE_W_PT - MARGIN_PT, fy - 10.0)],
            GREY,
            0.5,
            None,
        );
        extra.text(MARGIN_PT, fy, 6.4, false, GREY, Align::Left, &footer);
        extra.text(
            MARGIN_PT,
            fy + 9.0,
            6.4,
            false,
            GREY,
            Align::Left,
            concat!(
                "Sagitta ",
                env!("CARGO_PKG_VERSION"),
                ": markerless 2-D sagittal analysis; not a 3-D marker-based gait analysis."
            ),
        );
        extra.text(
            PAGE_W_PT - MARGIN_PT,
            fy + 9.0,
            7.0,
            false,
            DARK,
            Align::Right,
            &format!("Page {} of {total}", i + 1),
        );
        page.extend(extra.pages.remove(0));
    }
}

fn paint_of(c: Rgb) -> krilla::paint::Paint {
    rgb::Color::new(c.0, c.1, c.2).into()
}

fn path_of(points: &[(f32, f32)], close: bool) -> Option<krilla::geom::Path> {
    let mut pb = PathBuilder::new();
    let (first, rest) = points.split_first()?;
    pb.move_to(first.0, first.1);
    for p in rest {
        pb.line_to(p.0, p.1);
    }
    if close {
        pb.close();
    }
    pb.finish()
}

/// Draws the laid-out pages into a PDF.
fn draw(l: &Layout, title: &str) -> Result<Vec<u8>, ReportError> {
    let fonts = Fonts {
        regular: Font::new(FONT_REGULAR.into(), 0).ok_or_else(|| ReportError::Pdf {
            reason: "the embedded regular font cannot be read".into(),
        })?,
        bold: Font::new(FONT_BOLD.into(), 0).ok_or_else(|| ReportError::Pdf {
            reason: "the embedded bold font cannot be read".into(),
        })?,
    };
    let mut document = Document::new_with(SerializeSettings::default());
    document.set_metadata(
        krilla::metadata::Metadata::new()
            .title(title.to_string())
            .creator(concat!("Sagitta ", env!("CARGO_PKG_VERSION")).to_string()),
    );
    for ops in &l.pages {
        let settings =
            PageSettings::from_wh(PAGE_W_PT, PAGE_H_PT).ok_or_else(|| ReportError::Pdf {
                reason: "invalid page size".into(),
            })?;
        let mut page = document.start_page_with(settings);
        let mut surface = page.surface();
        for op in ops {
            match op {
                Op::Text {
                    x,
                    y,
                    size,
                    bold,
                    colour,
                    align,
                    text,
                } => {
                    let w = text_width(text, *size, *bold);
                    let x0 = match align {
                        Align::Left => *x,
                        Align::Centre => x - w / 2.0,
                        Align::Right => x - w,
                    };
                    surface.set_stroke(None);
                    surface.set_fill(Some(Fill {
                        paint: paint_of(*colour),
                        ..Fill::default()
                    }));
                    let font = if *bold { &fonts.bold } else { &fonts.regular };
                    surface.draw_text(
                        Point::from_xy(x0, *y),
                        font.clone(),
                        *size,
                        text,
                        false,
                        TextDirection::Auto,
                    );
                }
                Op::Line {
                    points,
                    colour,
                    width,
                    dash,
                    opacity,
                } => {
                    let Some(path) = path_of(points, false) else {
                        continue;
                    };
                    surface.set_fill(None);
                    surface.set_stroke(Some(Stroke {
                        paint: paint_of(*colour),
                        width: *width,
                        line_cap: LineCap::Butt,
                        line_join: LineJoin::Round,
                        opacity: NormalizedF32::new(opacity.clamp(0.0, 1.0))
                            .unwrap_or(NormalizedF32::ONE),
                        dash: dash.map(|d| StrokeDash {
                            array: d.to_vec(),
                            offset: 0.0,
                        }),
                        ..Stroke::default()
                    }));
                    surface.draw_path(&path);
                }
                Op::Fill { points, colour } => {
                    let Some(path) = path_of(points, true) else {
                        continue;
                    };
                    surface.set_stroke(None);
                    surface.set_fill(Some(Fill {
                        paint: paint_of(*colour),
                        ..Fill::default()
                    }));
                    surface.draw_path(&path);
                }
            }
        }
        surface.finish();
        page.finish();
    }
    document.finish().map_err(|e| ReportError::Pdf {
        reason: format!("{e}"),
    })
}

/// Lays out and draws the report.
pub(crate) fn render(
    input: &ReportInput,
    options: &ReportOptions,
    analysis: &Analysis,
) -> Result<Vec<u8>, ReportError> {
    let l = layout(input, options, analysis);
    let title = format!("Clinical gait report: {}", subject_label(input, options));
    draw(&l, &title)
}
