//! Line charts for PNG figures: axes with ticks, labelled in a built-in 5 × 7 pixel font,
//! polylines and shaded bands.
//!
//! Enough to draw a measured profile or a curve beside a reference without a plotting crate.
//! Values are plotted in data coordinates; [`Chart::render`] maps them into the plot area
//! (y upwards) and draws the title, the axis labels and one tick label at each end of each
//! axis and at zero when zero lies inside.

use crate::viz::Image;

/// Glyph width and height in pixels (one more column of spacing between glyphs).
const GLYPH_W: usize = 5;
const GLYPH_H: usize = 7;

/// The rows of a glyph, most significant of the five low bits leftmost. Lower-case letters
/// are drawn as upper-case; characters without a glyph are drawn as a box.
fn glyph(c: char) -> [u8; GLYPH_H] {
    match c.to_ascii_uppercase() {
        ' ' => [0; 7],
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        ',' => [0, 0, 0, 0, 0x0C, 0x04, 0x08],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '-' | '−' => [0, 0, 0, 0x1F, 0, 0, 0],
        '+' => [0, 0x04, 0x04, 0x1F, 0x04, 0x04, 0],
        '=' => [0, 0, 0x1F, 0, 0x1F, 0, 0],
        '/' => [0, 0x01, 0x02, 0x04, 0x08, 0x10, 0],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '_' => [0, 0, 0, 0, 0, 0, 0x1F],
        '²' => [0x0C, 0x02, 0x04, 0x08, 0x0E, 0, 0],
        '°' => [0x0C, 0x12, 0x12, 0x0C, 0, 0, 0],
        _ => [0x1F, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1F],
    }
}

/// Width in pixels of `text` drawn by [`draw_text`].
pub fn text_width(text: &str) -> usize {
    text.chars().count() * (GLYPH_W + 1)
}

/// Draws `text` with its top-left corner at (`row`, `col`); pixels outside are skipped.
pub fn draw_text(img: &mut Image, row: usize, col: usize, text: &str, colour: [u8; 3]) {
    for (k, ch) in text.chars().enumerate() {
        let g = glyph(ch);
        for (r, bits) in g.iter().enumerate() {
            for c in 0..GLYPH_W {
                if bits >> (GLYPH_W - 1 - c) & 1 == 1 {
                    img.put(row + r, col + k * (GLYPH_W + 1) + c, colour);
                }
            }
        }
    }
}

/// Images side by side with a white gutter of `gap` pixels, each under its title.
pub fn titled_row(images: &[Image], titles: &[&str], gap: usize) -> Image {
    let header = GLYPH_H + 5;
    let row = Image::grid(images, images.len(), gap);
    let mut out = Image::new(row.width, header + row.height, [255, 255, 255]);
    out.blit(&row, header, 0);
    let mut col = gap;
    for (img, title) in images.iter().zip(titles) {
        draw_text(&mut out, 3, col, title, [0, 0, 0]);
        col += img.width + gap;
    }
    out
}

/// One drawn series.
#[derive(Clone, Debug)]
enum Series {
    Line { points: Vec<(f64, f64)>, colour: [u8; 3] },
    Band { x: Vec<f64>, lo: Vec<f64>, hi: Vec<f64>, colour: [u8; 3] },
}

/// A line chart.
#[derive(Clone, Debug)]
pub struct Chart {
    title: String,
    x_label: String,
    series: Vec<Series>,
}

/// Margins of the plot area inside a chart image, pixels.
const LEFT: usize = 44;
const RIGHT: usize = 8;
const TOP: usize = 14;
const BOTTOM: usize = 20;

/// A short tick label: up to three significant digits.
fn tick(v: f64) -> String {
    let a = v.abs();
    if a < 5e-3 {
        "0".into()
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

impl Chart {
    /// An empty chart.
    pub fn new(title: &str, x_label: &str) -> Self {
        Chart { title: title.into(), x_label: x_label.into(), series: Vec::new() }
    }

    /// Adds a polyline; non-finite points break nothing and are skipped.
    pub fn line(mut self, points: Vec<(f64, f64)>, colour: [u8; 3]) -> Self {
        self.series.push(Series::Line { points, colour });
        self
    }

    /// Adds a shaded band between `lo` and `hi` over `x` (drawn beneath the lines).
    pub fn band(mut self, x: Vec<f64>, lo: Vec<f64>, hi: Vec<f64>, colour: [u8; 3]) -> Self {
        self.series.push(Series::Band { x, lo, hi, colour });
        self
    }

    /// The data range of all series, `((x0, x1), (y0, y1))`, widened where empty.
    fn range(&self) -> ((f64, f64), (f64, f64)) {
        let mut xs = (f64::INFINITY, f64::NEG_INFINITY);
        let mut ys = xs;
        let mut add = |x: f64, y: f64| {
            if x.is_finite() && y.is_finite() {
                xs = (xs.0.min(x), xs.1.max(x));
                ys = (ys.0.min(y), ys.1.max(y));
            }
        };
        for s in &self.series {
            match s {
                Series::Line { points, .. } => points.iter().for_each(|&(x, y)| add(x, y)),
                Series::Band { x, lo, hi, .. } => {
                    for k in 0..x.len() {
                        add(x[k], lo[k]);
                        add(x[k], hi[k]);
                    }
                }
            }
        }
        let widen = |(a, b): (f64, f64)| {
            if !a.is_finite() {
                (0.0, 1.0)
            } else if b - a < 1e-9 {
                (a - 0.5, b + 0.5)
            } else {
                (a, b)
            }
        };
        (widen(xs), widen(ys))
    }

    /// Draws the chart into a `width × height` image.
    pub fn render(&self, width: usize, height: usize) -> Image {
        let mut img = Image::new(width, height, [255, 255, 255]);
        let (pw, ph) = (width.saturating_sub(LEFT + RIGHT).max(1), height.saturating_sub(TOP + BOTTOM).max(1));
        let ((x0, x1), (y0, y1)) = self.range();
        let px = |x: f64| LEFT as f64 + (x - x0) / (x1 - x0) * (pw - 1) as f64;
        let py = |y: f64| TOP as f64 + (y1 - y) / (y1 - y0) * (ph - 1) as f64;
        for s in &self.series {
            if let Series::Band { x, lo, hi, colour } = s {
                for k in 1..x.len() {
                    let (ca, cb) = (px(x[k - 1]).round() as usize, px(x[k]).round() as usize);
                    for c in ca..=cb {
                        let t = if cb > ca { (c - ca) as f64 / (cb - ca) as f64 } else { 0.0 };
                        let l = lo[k - 1] + t * (lo[k] - lo[k - 1]);
                        let h = hi[k - 1] + t * (hi[k] - hi[k - 1]);
                        if !(l.is_finite() && h.is_finite()) {
                            continue;
                        }
                        for r in py(h).round() as usize..=py(l).round() as usize {
                            img.put(r, c, *colour);
                        }
                    }
                }
            }
        }
        let axis = [90, 90, 90];
        for r in TOP..TOP + ph {
            img.put(r, LEFT - 1, axis);
        }
        for c in LEFT - 1..LEFT + pw {
            img.put(TOP + ph, c, axis);
        }
        if y0 < 0.0 && y1 > 0.0 {
            let r = py(0.0).round() as usize;
            for c in (LEFT..LEFT + pw).step_by(3) {
                img.put(r, c, [170, 170, 170]);
            }
        }
        for s in &self.series {
            if let Series::Line { points, colour } = s {
                for w in points.windows(2) {
                    let ((xa, ya), (xb, yb)) = (w[0], w[1]);
                    if [xa, ya, xb, yb].iter().all(|v| v.is_finite()) {
                        segment(&mut img, (py(ya), px(xa)), (py(yb), px(xb)), *colour);
                    }
                }
            }
        }
        let ink = [20, 20, 20];
        draw_text(&mut img, 2, LEFT, &self.title, ink);
        let mut y_ticks = vec![y0, y1];
        if y0 < 0.0 && y1 > 0.0 {
            y_ticks.push(0.0);
        }
        for y in y_ticks {
            let label = tick(y);
            let r = (py(y).round() as usize).saturating_sub(GLYPH_H / 2);
            draw_text(&mut img, r, (LEFT - 3).saturating_sub(text_width(&label)), &label, ink);
        }
        let base = TOP + ph + 3;
        draw_text(&mut img, base, LEFT, &tick(x0), ink);
        let right = tick(x1);
        draw_text(&mut img, base, (LEFT + pw).saturating_sub(text_width(&right)), &right, ink);
        let mid = (LEFT + pw / 2).saturating_sub(text_width(&self.x_label) / 2);
        draw_text(&mut img, base + GLYPH_H + 2, mid, &self.x_label, ink);
        img
    }
}

/// A one-pixel line from `a` to `b` in (row, column) pixel coordinates.
fn segment(img: &mut Image, a: (f64, f64), b: (f64, f64), colour: [u8; 3]) {
    let steps = (b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil().max(1.0) as usize;
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let (r, c) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
        if r >= 0.0 && c >= 0.0 {
            img.put(r.round() as usize, c.round() as usize, colour);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(img: &Image, colour: [u8; 3]) -> usize {
        img.rgb.chunks(3).filter(|p| *p == colour).count()
    }

    #[test]
    fn text_is_drawn_glyph_by_glyph() {
        let mut img = Image::new(20, 10, [255, 255, 255]);
        draw_text(&mut img, 1, 1, "1-", [0, 0, 0]);
        // '1' has 10 lit pixels (stem of 7, foot of 2 more, one serif), '-' has 5.
        assert_eq!(count(&img, [0, 0, 0]), 10 + 5);
        assert_eq!(text_width("abc"), 18);
        // The '-' bar lies on glyph row 3 in columns 7..12.
        assert!((7..12).all(|c| img.rgb[((1 + 3) * 20 + c) * 3] == 0));
    }

    #[test]
    fn titles_stand_over_their_images() {
        let red = [255, 0, 0];
        let img = titled_row(&[Image::new(30, 10, red), Image::new(30, 10, red)], &["-", "--"], 2);
        let header = GLYPH_H + 5;
        assert_eq!((img.width, img.height), (2 + 30 + 2 + 30 + 2, header + 10 + 4));
        assert_eq!(count(&img, red), 2 * 300);
        // One dash over the first image (its column from 2), two over the second (from 34).
        assert_eq!(count(&img, [0, 0, 0]), 3 * GLYPH_W);
        assert_eq!(&img.rgb[((3 + 3) * img.width + 34) * 3..][..3], &[0, 0, 0]);
        assert_eq!(&img.rgb[((header + 2) * img.width + 2) * 3..][..3], &red);
    }

    #[test]
    fn lines_land_where_their_data_says() {
        let red = [255, 0, 0];
        let img = Chart::new("T", "X").line(vec![(0.0, 0.0), (1.0, 1.0)], red).render(120, 80);
        // The diagonal runs from the plot area's bottom-left to its top-right corner.
        let at = |r: usize, c: usize| &img.rgb[(r * 120 + c) * 3..(r * 120 + c) * 3 + 3];
        assert_eq!(at(80 - BOTTOM - 1, LEFT), &red);
        assert_eq!(at(TOP, 120 - RIGHT - 1), &red);
        assert!(count(&img, red) >= 80 - TOP - BOTTOM);
    }

    #[test]
    fn a_band_fills_between_its_bounds() {
        let blue = [0, 0, 255];
        let img = Chart::new("", "")
            .band(vec![0.0, 1.0], vec![0.0, 0.0], vec![1.0, 1.0], blue)
            .line(vec![(0.0, 2.0), (1.0, 2.0)], [0, 0, 0])
            .render(100, 60);
        // The band covers the lower half of the plot area's height (y in [0, 1] of [0, 2]).
        let ph = 60 - TOP - BOTTOM;
        let filled = count(&img, blue);
        let expected = (100 - LEFT - RIGHT) * ph / 2;
        assert!(filled.abs_diff(expected) < expected / 10, "{filled} vs {expected}");
    }
}
