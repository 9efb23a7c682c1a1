//! A tiny dependency-free scatter/line plot, rendered into an RGB image and
//! saved as PNG: for "render time vs image error" studies.
//!
//! [`scatter_png`] draws linear axes with "nice" round tick values and numeric
//! tick labels, light grid lines, each [`Series`] as small filled discs joined
//! by lines in the order given, a legend and a title. Text uses an embedded
//! 5x7 bitmap font covering ASCII 32..=126 (other characters print as `?`).
//! Points with a NaN or infinite coordinate are skipped, and the line of their
//! series is broken there. Degenerate ranges (no points, one point, all values
//! equal) are widened to a small range around the value.

use std::path::Path;

use image::ImageEncoder;

/// One data series of a plot.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// `(x, y)` points, joined by lines in this order.
    pub points: Vec<(f64, f64)>,
    /// Colour of the points and lines.
    pub color: [u8; 3],
}

/// Default image size of [`scatter_png`].
pub const DEFAULT_WIDTH: u32 = 800;
/// Default image size of [`scatter_png`].
pub const DEFAULT_HEIGHT: u32 = 600;

/// Renders the series into an 800x600 PNG at `path` (see the module docs).
/// The file is written to a temporary file in the same folder and renamed
/// into place, so readers never see a partial image.
pub fn scatter_png(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), String> {
    scatter_png_sized(
        path,
        DEFAULT_WIDTH,
        DEFAULT_HEIGHT,
        title,
        x_label,
        y_label,
        series,
    )
}

/// [`scatter_png`] with a chosen image size (at least 160x120).
pub fn scatter_png_sized(
    path: &Path,
    width: u32,
    height: u32,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), String> {
    let canvas = render(width, height, title, x_label, y_label, series)?;
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(&canvas.px, width, height, image::ExtendedColorType::Rgb8)
        .map_err(|e| err(&e))?;
    crate::output::write(path, &png).map_err(|e| err(&e))
}

// ---------------------------------------------------------------------------
// Axes.

/// A linear axis: the drawn range and its tick values.
#[derive(Clone, Debug, PartialEq)]
struct Axis {
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
    labels: Vec<String>,
}

/// Heckbert's "nice number": 1, 2, 5 or 10 times a power of ten, near `x`
/// (rounded if `round`, else the next one up).
fn nice_num(x: f64, round: bool) -> f64 {
    let e = x.log10().floor();
    let p = 10f64.powf(e);
    let f = x / p;
    let n = if round {
        if f < 1.5 {
            1.0
        } else if f < 3.0 {
            2.0
        } else if f < 7.0 {
            5.0
        } else {
            10.0
        }
    } else if f <= 1.0 {
        1.0
    } else if f <= 2.0 {
        2.0
    } else if f <= 5.0 {
        5.0
    } else {
        10.0
    };
    n * p
}

/// Axis covering `[min, max]` (the finite data range, or `None` if there is
/// no data) with about `target` ticks at round values.
fn nice_axis(range: Option<(f64, f64)>, target: usize) -> Axis {
    let (mut lo, mut hi) = range.unwrap_or((0.0, 1.0));
    let mag = lo.abs().max(hi.abs());
    if hi - lo <= mag * 1e-12 {
        let pad = if mag > 0.0 { mag * 0.1 } else { 1.0 };
        lo -= pad;
        hi += pad;
    }
    if !(hi - lo).is_finite() {
        // Data spanning most of f64: just label the ends.
        let ticks = vec![lo, hi];
        let labels = ticks.iter().map(|v| format!("{v:.1e}")).collect();
        return Axis {
            lo,
            hi,
            ticks,
            labels,
        };
    }
    let span = nice_num(hi - lo, false);
    let step = nice_num(span / (target.max(2) - 1) as f64, true);
    let glo = (lo / step).floor() * step;
    let ghi = (hi / step).ceil() * step;
    let n = ((ghi - glo) / step).round() as i64;
    let ticks: Vec<f64> = (0..=n)
        .map(|k| {
            let v = glo + k as f64 * step;
            // Snap values within rounding of zero to zero (no "-0.0").
            if v.abs() < step * 1e-9 {
                0.0
            } else {
                v
            }
        })
        .collect();
    let labels = ticks.iter().map(|&v| tick_label(v, step, mag)).collect();
    Axis {
        lo: glo,
        hi: ghi,
        ticks,
        labels,
    }
}

/// Formats a tick value with as many digits as its step needs: fixed point
/// normally, scientific for very large or very small magnitudes.
fn tick_label(v: f64, step: f64, mag: f64) -> String {
    if v == 0.0 {
        return "0".to_string();
    }
    let step_exp = (step.log10() + 1e-9).floor() as i64;
    if !(1e-3..1e6).contains(&mag) {
        let mag_exp = (mag.log10() + 1e-9).floor() as i64;
        let digits = (mag_exp - step_exp).clamp(0, 6) as usize;
        format!("{v:.digits$e}")
    } else {
        let digits = (-step_exp).clamp(0, 12) as usize;
        format!("{v:.digits$}")
    }
}

// ---------------------------------------------------------------------------
// Raster canvas.

struct Canvas {
    w: i64,
    h: i64,
    px: Vec<u8>,
}

/// Glyph cell: 5x7 pixels, advance 6, line height 8 (times the text scale).
const GLYPH_W: i64 = 5;
const GLYPH_H: i64 = 7;
const ADVANCE: i64 = 6;

fn glyph(c: char) -> &'static [u8; 7] {
    let i = c as u32;
    let i = if (32..=126).contains(&i) {
        i
    } else {
        '?' as u32
    };
    &FONT[(i - 32) as usize]
}

fn text_width(s: &str, scale: i64) -> i64 {
    let n = s.chars().count() as i64;
    if n == 0 {
        0
    } else {
        (n * ADVANCE - 1) * scale
    }
}

impl Canvas {
    fn new(w: u32, h: u32, bg: [u8; 3]) -> Self {
        let mut px = Vec::with_capacity(w as usize * h as usize * 3);
        for _ in 0..w as usize * h as usize {
            px.extend_from_slice(&bg);
        }
        Canvas {
            w: w as i64,
            h: h as i64,
            px,
        }
    }

    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && x < self.w && y < self.h {
            let i = ((y * self.w + x) * 3) as usize;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }

    #[cfg(test)]
    fn get(&self, x: i64, y: i64) -> [u8; 3] {
        let i = ((y * self.w + x) * 3) as usize;
        [self.px[i], self.px[i + 1], self.px[i + 2]]
    }

    fn fill_rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
        for y in y0.max(0)..=y1.min(self.h - 1) {
            for x in x0.max(0)..=x1.min(self.w - 1) {
                self.set(x, y, c);
            }
        }
    }

    fn hline(&mut self, x0: i64, x1: i64, y: i64, c: [u8; 3]) {
        self.fill_rect(x0.min(x1), y, x0.max(x1), y, c);
    }

    fn vline(&mut self, x: i64, y0: i64, y1: i64, c: [u8; 3]) {
        self.fill_rect(x, y0.min(y1), x, y0.max(y1), c);
    }

    fn rect_outline(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
        self.hline(x0, x1, y0, c);
        self.hline(x0, x1, y1, c);
        self.vline(x0, y0, y1, c);
        self.vline(x1, y0, y1, c);
    }

    /// Bresenham line `thick` pixels wide, drawn only inside `clip`
    /// (`x0, y0, x1, y1` inclusive).
    fn line(
        &mut self,
        (mut x0, mut y0): (i64, i64),
        (x1, y1): (i64, i64),
        thick: i64,
        clip: (i64, i64, i64, i64),
        c: [u8; 3],
    ) {
        let dx = (x1 - x0).abs();
        let dy = -(y1 - y0).abs();
        let sx = if x0 < x1 { 1 } else { -1 };
        let sy = if y0 < y1 { 1 } else { -1 };
        let mut err = dx + dy;
        let lo = -(thick - 1) / 2;
        let hi = lo + thick - 1;
        loop {
            for oy in lo..=hi {
                for ox in lo..=hi {
                    let (x, y) = (x0 + ox, y0 + oy);
                    if x >= clip.0 && x <= clip.2 && y >= clip.1 && y <= clip.3 {
                        self.set(x, y, c);
                    }
                }
            }
            if x0 == x1 && y0 == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x0 += sx;
            }
            if e2 <= dx {
                err += dx;
                y0 += sy;
            }
        }
    }

    fn disc(&mut self, cx: i64, cy: i64, r: i64, c: [u8; 3]) {
        for y in -r..=r {
            for x in -r..=r {
                if x * x + y * y <= r * r + r {
                    self.set(cx + x, cy + y, c);
                }
            }
        }
    }

    /// Horizontal text with its top-left corner at `(x, y)`.
    fn text(&mut self, x: i64, y: i64, s: &str, scale: i64, c: [u8; 3]) {
        for (i, ch) in s.chars().enumerate() {
            let g = glyph(ch);
            let ox = x + i as i64 * ADVANCE * scale;
            for (gy, row) in g.iter().enumerate() {
                for gx in 0..GLYPH_W {
                    if row & (1 << (GLYPH_W - 1 - gx)) != 0 {
                        let px = ox + gx * scale;
                        let py = y + gy as i64 * scale;
                        self.fill_rect(px, py, px + scale - 1, py + scale - 1, c);
                    }
                }
            }
        }
    }

    /// Text rotated 90 degrees counter-clockwise (reading upwards), with the
    /// start of its baseline side at `(x, y)`: glyph tops face left, the
    /// text runs from `y` upwards and spans `x .. x + 7 * scale`.
    fn text_up(&mut self, x: i64, y: i64, s: &str, scale: i64, c: [u8; 3]) {
        for (i, ch) in s.chars().enumerate() {
            let g = glyph(ch);
            let oy = y - i as i64 * ADVANCE * scale;
            for (gy, row) in g.iter().enumerate() {
                for gx in 0..GLYPH_W {
                    if row & (1 << (GLYPH_W - 1 - gx)) != 0 {
                        let px = x + gy as i64 * scale;
                        let py = oy - gx * scale;
                        self.fill_rect(px, py - scale + 1, px + scale - 1, py, c);
                    }
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------
// Layout and rendering.

const WHITE: [u8; 3] = [255, 255, 255];
const BLACK: [u8; 3] = [0, 0, 0];
const GRID: [u8; 3] = [228, 228, 228];
const FRAME: [u8; 3] = [60, 60, 60];

/// Where the data goes: the plot rectangle (inclusive pixel bounds) and the
/// axes mapped onto it.
struct Layout {
    left: i64,
    top: i64,
    right: i64,
    bottom: i64,
    x: Axis,
    y: Axis,
    scale: i64,
}

impl Layout {
    fn map(&self, (x, y): (f64, f64)) -> (i64, i64) {
        let fx = (x - self.x.lo) / (self.x.hi - self.x.lo);
        let fy = (y - self.y.lo) / (self.y.hi - self.y.lo);
        let px = self.left as f64 + fx * (self.right - self.left) as f64;
        let py = self.bottom as f64 - fy * (self.bottom - self.top) as f64;
        (px.round() as i64, py.round() as i64)
    }
}

fn finite(p: &(f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

fn data_range(series: &[Series], pick: fn(&(f64, f64)) -> f64) -> Option<(f64, f64)> {
    series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|p| finite(p))
        .map(pick)
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

fn layout(w: u32, h: u32, title: &str, x_label: &str, y_label: &str, series: &[Series]) -> Layout {
    let scale: i64 = if w.min(h) >= 400 { 2 } else { 1 };
    let s = scale;
    let x = nice_axis(data_range(series, |p| p.0), 7);
    let y = nice_axis(data_range(series, |p| p.1), 7);
    let tick = 3 * s;
    let text_h = GLYPH_H * s;
    let top = if title.is_empty() {
        6 * s
    } else {
        4 * s + text_h + 6 * s
    };
    let x_label_h = if x_label.is_empty() {
        0
    } else {
        text_h + 4 * s
    };
    let bottom = h as i64 - 1 - (4 * s + x_label_h + text_h + 2 * s + tick);
    let y_tick_w = y.labels.iter().map(|l| text_width(l, s)).max().unwrap_or(0);
    let y_label_w = if y_label.is_empty() {
        0
    } else {
        text_h + 4 * s
    };
    let left = 4 * s + y_label_w + y_tick_w + 2 * s + tick;
    let last_x = x.labels.last().map(|l| text_width(l, s)).unwrap_or(0);
    let right = w as i64 - 1 - (8 * s).max(last_x / 2 + 2 * s);
    Layout {
        left,
        top,
        right,
        bottom,
        x,
        y,
        scale,
    }
}

fn render(
    w: u32,
    h: u32,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<Canvas, String> {
    if w < 160 || h < 120 {
        return Err(format!("plot size {w}x{h} is below the minimum 160x120"));
    }
    let l = layout(w, h, title, x_label, y_label, series);
    if l.right - l.left < 20 || l.bottom - l.top < 20 {
        return Err(format!("plot size {w}x{h} leaves no room for the data"));
    }
    let s = l.scale;
    let mut c = Canvas::new(w, h, WHITE);
    let text_h = GLYPH_H * s;
    let tick = 3 * s;

    // Title, centred.
    if !title.is_empty() {
        let tw = text_width(title, s);
        c.text((w as i64 - tw) / 2, 4 * s, title, s, BLACK);
    }

    // Grid and ticks.
    for (v, label) in l.x.ticks.iter().zip(&l.x.labels) {
        let (px, _) = l.map((*v, l.y.lo));
        c.vline(px, l.top, l.bottom, GRID);
        c.vline(px, l.bottom, l.bottom + tick, FRAME);
        let tw = text_width(label, s);
        c.text(px - tw / 2, l.bottom + tick + 2 * s, label, s, BLACK);
    }
    for (v, label) in l.y.ticks.iter().zip(&l.y.labels) {
        let (_, py) = l.map((l.x.lo, *v));
        c.hline(l.left, l.right, py, GRID);
        c.hline(l.left - tick, l.left, py, FRAME);
        let tw = text_width(label, s);
        c.text(l.left - tick - 2 * s - tw, py - text_h / 2, label, s, BLACK);
    }
    c.rect_outline(l.left, l.top, l.right, l.bottom, FRAME);

    // Axis labels.
    if !x_label.is_empty() {
        let tw = text_width(x_label, s);
        let y = l.bottom + tick + 2 * s + text_h + 4 * s;
        c.text((l.left + l.right - tw) / 2, y, x_label, s, BLACK);
    }
    if !y_label.is_empty() {
        let tw = text_width(y_label, s);
        c.text_up(4 * s, (l.top + l.bottom + tw) / 2, y_label, s, BLACK);
    }

    // Data: lines first, then points on top, series in order.
    let clip = (l.left + 1, l.top + 1, l.right - 1, l.bottom - 1);
    let thick = s;
    for ser in series {
        let mut prev: Option<(i64, i64)> = None;
        for p in &ser.points {
            if !finite(p) {
                prev = None;
                continue;
            }
            let q = l.map(*p);
            if let Some(pq) = prev {
                c.line(pq, q, thick, clip, ser.color);
            }
            prev = Some(q);
        }
    }
    let r = s + 2;
    for ser in series {
        for p in ser.points.iter().filter(|p| finite(p)) {
            let (px, py) = l.map(*p);
            c.disc(px, py, r, ser.color);
        }
    }

    // Legend, top right inside the plot.
    let entries: Vec<&Series> = series.iter().filter(|s| !s.label.is_empty()).collect();
    if !entries.is_empty() {
        let row_h = text_h + 4 * s;
        let sample = 12 * s;
        let label_w = entries
            .iter()
            .map(|e| text_width(&e.label, s))
            .max()
            .unwrap_or(0);
        let box_w = 4 * s + sample + 4 * s + label_w + 4 * s;
        let box_h = entries.len() as i64 * row_h + 4 * s;
        let x1 = l.right - 4 * s;
        let x0 = (x1 - box_w).max(l.left + 1);
        let y0 = l.top + 4 * s;
        let y1 = y0 + box_h;
        c.fill_rect(x0, y0, x1, y1, WHITE);
        c.rect_outline(x0, y0, x1, y1, FRAME);
        for (i, e) in entries.iter().enumerate() {
            let ty = y0 + 4 * s + i as i64 * row_h;
            let cy = ty + text_h / 2;
            let sx0 = x0 + 4 * s;
            let full = (0, 0, c.w - 1, c.h - 1);
            c.line((sx0, cy), (sx0 + sample, cy), thick, full, e.color);
            c.disc(sx0 + sample / 2, cy, r, e.color);
            c.text(sx0 + sample + 4 * s, ty, &e.label, s, BLACK);
        }
    }
    Ok(c)
}

// ---------------------------------------------------------------------------
// Font: ASCII 32..=126, 7 rows of 5 bits each (bit 4 = leftmost column).

#[rustfmt::skip]
const FONT: [[u8; 7]; 95] = [
    [0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00], // ' '
    [0x04, 0x04, 0x04, 0x04, 0x04, 0x00, 0x04], // '!'
    [0x0a, 0x0a, 0x0a, 0x00, 0x00, 0x00, 0x00], // '"'
    [0x0a, 0x0a, 0x1f, 0x0a, 0x1f, 0x0a, 0x0a], // '#'
    [0x04, 0x0f, 0x14, 0x0e, 0x05, 0x1e, 0x04], // '$'
    [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03], // '%'
    [0x0c, 0x12, 0x14, 0x08, 0x15, 0x12, 0x0d], // '&'
    [0x04, 0x04, 0x08, 0x00, 0x00, 0x00, 0x00], // '''
    [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02], // '('
    [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08], // ')'
    [0x00, 0x04, 0x15, 0x0e, 0x15, 0x04, 0x00], // '*'
    [0x00, 0x04, 0x04, 0x1f, 0x04, 0x04, 0x00], // '+'
    [0x00, 0x00, 0x00, 0x00, 0x0c, 0x04, 0x08], // ','
    [0x00, 0x00, 0x00, 0x1f, 0x00, 0x00, 0x00], // '-'
    [0x00, 0x00, 0x00, 0x00, 0x00, 0x0c, 0x0c], // '.'
    [0x00, 0x01, 0x02, 0x04, 0x08, 0x10, 0x00], // '/'
    [0x0e, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0e], // '0'
    [0x04, 0x0c, 0x04, 0x04, 0x04, 0x04, 0x0e], // '1'
    [0x0e, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1f], // '2'
    [0x1f, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0e], // '3'
    [0x02, 0x06, 0x0a, 0x12, 0x1f, 0x02, 0x02], // '4'
    [0x1f, 0x10, 0x1e, 0x01, 0x01, 0x11, 0x0e], // '5'
    [0x06, 0x08, 0x10, 0x1e, 0x11, 0x11, 0x0e], // '6'
    [0x1f, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08], // '7'
    [0x0e, 0x11, 0x11, 0x0e, 0x11, 0x11, 0x0e], // '8'
    [0x0e, 0x11, 0x11, 0x0f, 0x01, 0x02, 0x0c], // '9'
    [0x00, 0x0c, 0x0c, 0x00, 0x0c, 0x0c, 0x00], // ':'
    [0x00, 0x0c, 0x0c, 0x00, 0x0c, 0x04, 0x08], // ';'
    [0x02, 0x04, 0x08, 0x10, 0x08, 0x04, 0x02], // '<'
    [0x00, 0x00, 0x1f, 0x00, 0x1f, 0x00, 0x00], // '='
    [0x08, 0x04, 0x02, 0x01, 0x02, 0x04, 0x08], // '>'
    [0x0e, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04], // '?'
    [0x0e, 0x11, 0x01, 0x0d, 0x15, 0x15, 0x0e], // '@'
    [0x0e, 0x11, 0x11, 0x1f, 0x11, 0x11, 0x11], // 'A'
    [0x1e, 0x11, 0x11, 0x1e, 0x11, 0x11, 0x1e], // 'B'
    [0x0e, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0e], // 'C'
    [0x1c, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1c], // 'D'
    [0x1f, 0x10, 0x10, 0x1e, 0x10, 0x10, 0x1f], // 'E'
    [0x1f, 0x10, 0x10, 0x1e, 0x10, 0x10, 0x10], // 'F'
    [0x0e, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0f], // 'G'
    [0x11, 0x11, 0x11, 0x1f, 0x11, 0x11, 0x11], // 'H'
    [0x0e, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0e], // 'I'
    [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0c], // 'J'
    [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11], // 'K'
    [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1f], // 'L'
    [0x11, 0x1b, 0x15, 0x15, 0x11, 0x11, 0x11], // 'M'
    [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11], // 'N'
    [0x0e, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0e], // 'O'
    [0x1e, 0x11, 0x11, 0x1e, 0x10, 0x10, 0x10], // 'P'
    [0x0e, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0d], // 'Q'
    [0x1e, 0x11, 0x11, 0x1e, 0x14, 0x12, 0x11], // 'R'
    [0x0f, 0x10, 0x10, 0x0e, 0x01, 0x01, 0x1e], // 'S'
    [0x1f, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04], // 'T'
    [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0e], // 'U'
    [0x11, 0x11, 0x11, 0x11, 0x11, 0x0a, 0x04], // 'V'
    [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0a], // 'W'
    [0x11, 0x11, 0x0a, 0x04, 0x0a, 0x11, 0x11], // 'X'
    [0x11, 0x11, 0x0a, 0x04, 0x04, 0x04, 0x04], // 'Y'
    [0x1f, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1f], // 'Z'
    [0x0e, 0x08, 0x08, 0x08, 0x08, 0x08, 0x0e], // '['
    [0x00, 0x10, 0x08, 0x04, 0x02, 0x01, 0x00], // 'backslash'
    [0x0e, 0x02, 0x02, 0x02, 0x02, 0x02, 0x0e], // ']'
    [0x04, 0x0a, 0x11, 0x00, 0x00, 0x00, 0x00], // '^'
    [0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x1f], // '_'
    [0x08, 0x04, 0x02, 0x00, 0x00, 0x00, 0x00], // '`'
    [0x00, 0x00, 0x0e, 0x01, 0x0f, 0x11, 0x0f], // 'a'
    [0x10, 0x10, 0x16, 0x19, 0x11, 0x11, 0x1e], // 'b'
    [0x00, 0x00, 0x0e, 0x10, 0x10, 0x11, 0x0e], // 'c'
    [0x01, 0x01, 0x0d, 0x13, 0x11, 0x11, 0x0f], // 'd'
    [0x00, 0x00, 0x0e, 0x11, 0x1f, 0x10, 0x0e], // 'e'
    [0x06, 0x09, 0x08, 0x1c, 0x08, 0x08, 0x08], // 'f'
    [0x00, 0x0f, 0x11, 0x11, 0x0f, 0x01, 0x0e], // 'g'
    [0x10, 0x10, 0x16, 0x19, 0x11, 0x11, 0x11], // 'h'
    [0x04, 0x00, 0x0c, 0x04, 0x04, 0x04, 0x0e], // 'i'
    [0x02, 0x00, 0x06, 0x02, 0x02, 0x12, 0x0c], // 'j'
    [0x10, 0x10, 0x12, 0x14, 0x18, 0x14, 0x12], // 'k'
    [0x0c, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0e], // 'l'
    [0x00, 0x00, 0x1a, 0x15, 0x15, 0x11, 0x11], // 'm'
    [0x00, 0x00, 0x16, 0x19, 0x11, 0x11, 0x11], // 'n'
    [0x00, 0x00, 0x0e, 0x11, 0x11, 0x11, 0x0e], // 'o'
    [0x00, 0x00, 0x1e, 0x11, 0x1e, 0x10, 0x10], // 'p'
    [0x00, 0x00, 0x0d, 0x13, 0x0f, 0x01, 0x01], // 'q'
    [0x00, 0x00, 0x16, 0x19, 0x10, 0x10, 0x10], // 'r'
    [0x00, 0x00, 0x0e, 0x10, 0x0e, 0x01, 0x1e], // 's'
    [0x08, 0x08, 0x1c, 0x08, 0x08, 0x09, 0x06], // 't'
    [0x00, 0x00, 0x11, 0x11, 0x11, 0x13, 0x0d], // 'u'
    [0x00, 0x00, 0x11, 0x11, 0x11, 0x0a, 0x04], // 'v'
    [0x00, 0x00, 0x11, 0x11, 0x15, 0x15, 0x0a], // 'w'
    [0x00, 0x00, 0x11, 0x0a, 0x04, 0x0a, 0x11], // 'x'
    [0x00, 0x00, 0x11, 0x11, 0x0f, 0x01, 0x0e], // 'y'
    [0x00, 0x00, 0x1f, 0x02, 0x04, 0x08, 0x1f], // 'z'
    [0x02, 0x04, 0x04, 0x08, 0x04, 0x04, 0x02], // '{'
    [0x04, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04], // '|'
    [0x08, 0x04, 0x04, 0x02, 0x04, 0x04, 0x08], // '}'
    [0x00, 0x00, 0x08, 0x15, 0x02, 0x00, 0x00], // '~'
];

#[cfg(test)]
mod tests {
    use super::*;

    fn read_png(path: &Path) -> image::RgbImage {
        image::open(path).unwrap().to_rgb8()
    }

    fn count_color(img: &image::RgbImage, c: [u8; 3]) -> usize {
        img.pixels().filter(|p| p.0 == c).count()
    }

    fn study() -> Vec<Series> {
        vec![
            Series {
                label: "linespace 16^3".into(),
                points: vec![(0.5, 0.08), (1.2, 0.05), (2.5, 0.02), (6.0, 0.004)],
                color: [200, 30, 30],
            },
            Series {
                label: "exact".into(),
                points: vec![(9.0, 0.0)],
                color: [20, 90, 220],
            },
        ]
    }

    #[test]
    fn writes_png_of_default_size_with_series_colours() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("plot.png");
        let series = study();
        scatter_png(
            &path,
            "Time vs FLIP",
            "render time [s]",
            "mean FLIP",
            &series,
        )
        .unwrap();
        let img = read_png(&path);
        assert_eq!(img.dimensions(), (DEFAULT_WIDTH, DEFAULT_HEIGHT));
        for s in &series {
            assert!(count_color(&img, s.color) > 50, "{:?}", s.color);
        }
        // Black text (title, labels) and white background are present.
        assert!(count_color(&img, BLACK) > 500);
        assert!(count_color(&img, WHITE) > 200_000);
        // Only the final file is left in the folder (temp file renamed).
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1);
    }

    #[test]
    fn points_land_where_the_axes_say() {
        let series = study();
        let (w, h) = (DEFAULT_WIDTH, DEFAULT_HEIGHT);
        let c = render(w, h, "t", "x", "y", &series).unwrap();
        let l = layout(w, h, "t", "x", "y", &series);
        // Axes enclose the data with round ends.
        assert_eq!((l.x.lo, l.x.hi), (0.0, 10.0));
        assert_eq!((l.y.lo, l.y.hi), (0.0, 0.08));
        for s in &series {
            for &p in &s.points {
                let (px, py) = l.map(p);
                assert_eq!(c.get(px, py), s.color, "{p:?}");
            }
        }
        // Plot corners map to the frame.
        assert_eq!(l.map((0.0, 0.0)), (l.left, l.bottom));
        assert_eq!(l.map((10.0, 0.08)), (l.right, l.top));
    }

    #[test]
    fn nan_and_degenerate_inputs_do_not_panic() {
        let dir = tempfile::tempdir().unwrap();
        let cases: Vec<Vec<Series>> = vec![
            vec![],
            vec![Series {
                label: "one".into(),
                points: vec![(3.0, 7.0)],
                color: [0, 160, 0],
            }],
            vec![Series {
                label: "flat".into(),
                points: vec![(1.0, 0.0), (2.0, 0.0), (3.0, 0.0)],
                color: [0, 160, 0],
            }],
            vec![Series {
                label: "nan".into(),
                points: vec![
                    (f64::NAN, 1.0),
                    (1.0, 2.0),
                    (2.0, f64::NAN),
                    (3.0, f64::INFINITY),
                    (4.0, 3.0),
                ],
                color: [0, 160, 0],
            }],
            vec![Series {
                label: "all nan".into(),
                points: vec![(f64::NAN, f64::NAN)],
                color: [0, 160, 0],
            }],
            vec![Series {
                label: "tiny".into(),
                points: vec![(1e-9, 3e-7), (2e-9, 1e-7)],
                color: [0, 160, 0],
            }],
            vec![Series {
                label: "huge".into(),
                points: vec![(1e9, -5e7), (3e9, 2e8)],
                color: [0, 160, 0],
            }],
        ];
        for (i, series) in cases.iter().enumerate() {
            let path = dir.path().join(format!("p{i}.png"));
            scatter_png(&path, "degenerate", "x", "y", series).unwrap();
            let img = read_png(&path);
            assert_eq!(img.dimensions(), (800, 600));
            if !series.is_empty() {
                assert!(count_color(&img, [0, 160, 0]) > 0, "case {i}");
            }
        }
        // Finite points of the NaN series are drawn where they belong.
        let l = layout(800, 600, "", "", "", &cases[3]);
        let c = render(800, 600, "", "", "", &cases[3]).unwrap();
        assert_eq!(c.get(l.map((1.0, 2.0)).0, l.map((1.0, 2.0)).1), [0, 160, 0]);
        assert_eq!(c.get(l.map((4.0, 3.0)).0, l.map((4.0, 3.0)).1), [0, 160, 0]);
        // One point or equal values still give a non-empty range around them.
        let one = layout(800, 600, "", "", "", &cases[1]);
        assert!(one.x.lo < 3.0 && one.x.hi > 3.0 && one.y.lo < 7.0 && one.y.hi > 7.0);
        let flat = layout(800, 600, "", "", "", &cases[2]);
        assert!(flat.y.lo < 0.0 && flat.y.hi > 0.0);
    }

    #[test]
    fn nice_ticks() {
        let a = nice_axis(Some((0.13, 0.87)), 7);
        assert_eq!((a.lo, a.hi), (0.0, 1.0));
        assert_eq!(a.labels, ["0", "0.2", "0.4", "0.6", "0.8", "1.0"]);
        let b = nice_axis(Some((-3.0, 47.0)), 7);
        assert_eq!((b.lo, b.hi), (-10.0, 50.0));
        assert_eq!(b.labels, ["-10", "0", "10", "20", "30", "40", "50"]);
        let c = nice_axis(Some((2e6, 9e6)), 7);
        assert_eq!(c.labels.first().unwrap(), "2e6");
        let d = nice_axis(None, 7);
        assert_eq!((d.lo, d.hi), (0.0, 1.0));
        let e = nice_axis(Some((5.0, 5.0)), 7);
        assert!(e.lo <= 4.5 && e.hi >= 5.5);
        for ax in [a, b, c, d, e] {
            assert!(ax.ticks.windows(2).all(|t| t[1] > t[0]));
            assert_eq!(ax.ticks.len(), ax.labels.len());
        }
    }

    #[test]
    fn font_covers_printable_ascii() {
        assert_eq!(FONT.len(), 126 - 32 + 1);
        // Every printable glyph except space has ink; only 5 bits are used.
        for (i, g) in FONT.iter().enumerate() {
            assert!(g.iter().all(|r| r & !0x1f == 0));
            assert_eq!(
                g.iter().any(|&r| r != 0),
                i != 0,
                "glyph {}",
                (i + 32) as u8 as char
            );
        }
        // Glyphs are distinct.
        for (i, a) in FONT.iter().enumerate() {
            for (j, b) in FONT.iter().enumerate().skip(i + 1) {
                assert_ne!(
                    a,
                    b,
                    "{} {}",
                    (i + 32) as u8 as char,
                    (j + 32) as u8 as char
                );
            }
        }
        let mut c = Canvas::new(200, 20, WHITE);
        c.text(1, 1, "Az09", 1, BLACK);
        c.text_up(150, 18, "y", 1, BLACK);
        assert!(c.px.chunks(3).any(|p| p == BLACK));
    }

    #[test]
    fn too_small_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        assert!(scatter_png_sized(&dir.path().join("s.png"), 50, 40, "", "", "", &[]).is_err());
        // Missing folders are made, but not through a file.
        std::fs::write(dir.path().join("afile"), b"").unwrap();
        assert!(scatter_png(&dir.path().join("afile/p.png"), "", "", "", &[]).is_err());
    }
}
