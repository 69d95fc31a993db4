//! Line charts as PNG with no font or plotting dependency: a tiny rasteriser (axes, grid,
//! anti-aliasing-free lines, a 3×5 digit font for tick labels) over the `png` encoder, so
//! plots build offline and render identically everywhere.

use std::path::Path;

use crate::error::{Result, TrainError};

/// One curve: a label (for the caller's legend text) and its points.
#[derive(Debug, Clone)]
pub struct Series {
    /// Name of the curve (methods in `mpg report`).
    pub label: String,
    /// `(x, y)` points in drawing order.
    pub points: Vec<(f64, f64)>,
    /// Optional `(x, lo, hi)` band drawn lighter behind the line (confidence intervals).
    pub band: Vec<(f64, f64, f64)>,
}

/// Distinct colours, in the order series are drawn (the legend in reports uses the same).
pub const PALETTE: [(&str, [u8; 3]); 8] = [
    ("blue", [31, 119, 180]),
    ("orange", [255, 127, 14]),
    ("green", [44, 160, 44]),
    ("red", [214, 39, 40]),
    ("purple", [148, 103, 189]),
    ("brown", [140, 86, 75]),
    ("pink", [227, 119, 194]),
    ("grey", [127, 127, 127]),
];

const W: usize = 800;
const H: usize = 500;
const LEFT: usize = 60;
const RIGHT: usize = 20;
const TOP: usize = 20;
const BOTTOM: usize = 40;

struct Canvas {
    px: Vec<u8>,
}

impl Canvas {
    fn new() -> Self {
        Canvas {
            px: vec![255; W * H * 3],
        }
    }
    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < W && (y as usize) < H {
            let i = (y as usize * W + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }
    fn blend(&mut self, x: i64, y: i64, c: [u8; 3], a: f32) {
        if x >= 0 && y >= 0 && (x as usize) < W && (y as usize) < H {
            let i = (y as usize * W + x as usize) * 3;
            for (p, &ck) in self.px[i..i + 3].iter_mut().zip(&c) {
                *p = (*p as f32 * (1.0 - a) + ck as f32 * a).round() as u8;
            }
        }
    }
    /// Bresenham, `thick` pixels wide (a square brush).
    fn line(&mut self, (x0, y0): (i64, i64), (x1, y1): (i64, i64), c: [u8; 3], thick: i64) {
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let (mut x, mut y, mut err) = (x0, y0, dx + dy);
        loop {
            for ox in 0..thick {
                for oy in 0..thick {
                    self.set(x + ox - thick / 2, y + oy - thick / 2, c);
                }
            }
            if x == x1 && y == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }
    /// Digits, `.`, `-`, `k`, `M` and `%` in a 3×5 font at scale 2.
    fn text(&mut self, x: i64, y: i64, s: &str, c: [u8; 3]) {
        let mut cx = x;
        for ch in s.chars() {
            let g: [u8; 5] = match ch {
                '0' => [7, 5, 5, 5, 7],
                '1' => [2, 6, 2, 2, 7],
                '2' => [7, 1, 7, 4, 7],
                '3' => [7, 1, 7, 1, 7],
                '4' => [5, 5, 7, 1, 1],
                '5' => [7, 4, 7, 1, 7],
                '6' => [7, 4, 7, 5, 7],
                '7' => [7, 1, 1, 1, 1],
                '8' => [7, 5, 7, 5, 7],
                '9' => [7, 5, 7, 1, 7],
                '.' => [0, 0, 0, 0, 2],
                '-' => [0, 0, 7, 0, 0],
                'k' => [4, 5, 6, 5, 5],
                'M' => [5, 7, 7, 5, 5],
                '%' => [5, 1, 2, 4, 5],
                _ => [0; 5],
            };
            for (row, bits) in g.iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        for o in 0..4 {
                            self.set(cx + col * 2 + o % 2, y + row as i64 * 2 + o / 2, c);
                        }
                    }
                }
            }
            cx += 8;
        }
    }
}

fn nice_steps(v: f64) -> String {
    if v >= 1e6 {
        format!("{:.1}M", v / 1e6)
    } else if v >= 1e4 {
        format!("{:.0}k", v / 1e3)
    } else if v >= 1e3 {
        format!("{:.1}k", v / 1e3)
    } else {
        format!("{v:.0}")
    }
}

/// Draw `series` (x: env steps, y: success rate in `[y_min, y_max]`) into a PNG at `path`.
/// Colours follow [`PALETTE`] in series order.
pub fn line_chart(path: &Path, series: &[Series], y_min: f64, y_max: f64) -> Result<()> {
    let mut cv = Canvas::new();
    let x_max = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(0.0f64, f64::max)
        .max(1.0);
    let (pw, ph) = ((W - LEFT - RIGHT) as f64, (H - TOP - BOTTOM) as f64);
    let yr = (y_max - y_min).max(1e-12);
    let map = |x: f64, y: f64| -> (i64, i64) {
        let px = LEFT as f64 + (x / x_max).clamp(0.0, 1.0) * pw;
        let py = TOP as f64 + (1.0 - ((y - y_min) / yr).clamp(0.0, 1.0)) * ph;
        (px.round() as i64, py.round() as i64)
    };
    let grid = [225, 225, 225];
    let ink = [40, 40, 40];
    for i in 0..=5 {
        let f = i as f64 / 5.0;
        let (_, y) = map(0.0, y_min + f * yr);
        cv.line((LEFT as i64, y), ((W - RIGHT) as i64, y), grid, 1);
        cv.text(4, y - 5, &format!("{:.1}", y_min + f * yr), ink);
        let (x, _) = map(f * x_max, y_min);
        cv.line((x, TOP as i64), (x, (H - BOTTOM) as i64), grid, 1);
        cv.text(x - 12, (H - BOTTOM + 8) as i64, &nice_steps(f * x_max), ink);
    }
    let (x0, y0) = map(0.0, y_min);
    cv.line((x0, y0), ((W - RIGHT) as i64, y0), ink, 1);
    cv.line((x0, y0), (x0, TOP as i64), ink, 1);
    for (k, s) in series.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()].1;
        for w in s.band.windows(2) {
            let ((xa, la, ha), (xb, lb, hb)) = (w[0], w[1]);
            let (pa, pb) = (map(xa, 0.0).0, map(xb, 0.0).0);
            for px in pa..=pb {
                let t = if pb > pa {
                    (px - pa) as f64 / (pb - pa) as f64
                } else {
                    0.0
                };
                let (lo, hi) = (la + t * (lb - la), ha + t * (hb - ha));
                let (ytop, ybot) = (map(0.0, hi).1, map(0.0, lo).1);
                for py in ytop..=ybot {
                    cv.blend(px, py, c, 0.15);
                }
            }
        }
        for w in s.points.windows(2) {
            cv.line(map(w[0].0, w[0].1), map(w[1].0, w[1].1), c, 2);
        }
        for &(x, y) in &s.points {
            let (px, py) = map(x, y);
            for ox in -2..=2 {
                for oy in -2..=2 {
                    cv.set(px + ox, py + oy, c);
                }
            }
        }
    }
    write_rgb_png(path, W, H, &cv.px)
}

/// Encode `px` (`w × h` RGB, row-major) as a PNG and write it atomically.
fn write_rgb_png(path: &Path, w: usize, h: usize, px: &[u8]) -> Result<()> {
    let mut bytes = Vec::new();
    let mut enc = png::Encoder::new(&mut bytes, w as u32, h as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let png_err = |e: png::EncodingError| TrainError::format(path, e.to_string());
    let mut wr = enc.write_header().map_err(png_err)?;
    wr.write_image_data(px).map_err(png_err)?;
    wr.finish().map_err(png_err)?;
    mpg_envs::dataset::write_atomic(path, &bytes)?;
    Ok(())
}

/// Write `grid` (rows top to bottom, equal lengths) as a PNG heatmap, `cell` pixels per
/// value, colours from dark blue (`lo`) through green to yellow (`hi`); non-finite values
/// are grey.
pub fn heatmap(path: &Path, grid: &[Vec<f32>], lo: f32, hi: f32, cell: usize) -> Result<()> {
    let rows = grid.len();
    let cols = grid.first().map_or(0, Vec::len);
    if rows == 0 || cols == 0 || cell == 0 || grid.iter().any(|r| r.len() != cols) {
        return Err(TrainError::InvalidInput(
            "a heatmap needs a non-empty rectangular grid".into(),
        ));
    }
    if !(lo.is_finite() && hi.is_finite() && hi > lo) {
        return Err(TrainError::InvalidInput(format!(
            "heatmap range [{lo}, {hi}] is empty or not finite"
        )));
    }
    // Three stops of a viridis-like ramp.
    let stops = [
        (68.0f32, 1.0f32, 84.0f32),
        (33.0, 145.0, 140.0),
        (253.0, 231.0, 37.0),
    ];
    let colour = |v: f32| -> [u8; 3] {
        if !v.is_finite() {
            return [128, 128, 128];
        }
        let t = ((v - lo) / (hi - lo)).clamp(0.0, 1.0) * 2.0;
        let (i, f) = if t >= 2.0 {
            (1, 1.0)
        } else {
            (t as usize, t.fract())
        };
        let (a, b) = (stops[i], stops[i + 1]);
        [
            (a.0 + f * (b.0 - a.0)) as u8,
            (a.1 + f * (b.1 - a.1)) as u8,
            (a.2 + f * (b.2 - a.2)) as u8,
        ]
    };
    let (w, h) = (cols * cell, rows * cell);
    let mut px = vec![0u8; w * h * 3];
    for (r, row) in grid.iter().enumerate() {
        for (c, &v) in row.iter().enumerate() {
            let rgb = colour(v);
            for y in r * cell..(r + 1) * cell {
                for x in c * cell..(c + 1) * cell {
                    // A one-pixel grid line between cells.
                    let edge = x % cell == 0 || y % cell == 0;
                    let o = (y * w + x) * 3;
                    px[o..o + 3].copy_from_slice(if edge { &[255, 255, 255] } else { &rgb });
                }
            }
        }
    }
    write_rgb_png(path, w, h, &px)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heatmap_colours_follow_the_values() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("h.png");
        heatmap(&p, &[vec![0.0, 1.0], vec![0.5, f32::NAN]], 0.0, 1.0, 10).unwrap();
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&p).unwrap()));
        let mut r = dec.read_info().unwrap();
        assert_eq!((r.info().width, r.info().height), (20, 20));
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        r.next_frame(&mut buf).unwrap();
        let at = |x: usize, y: usize| &buf[(y * 20 + x) * 3..(y * 20 + x) * 3 + 3];
        assert_eq!(at(5, 5), &[68, 1, 84]);
        assert_eq!(at(15, 5), &[253, 231, 37]);
        assert_eq!(at(15, 15), &[128, 128, 128]);
        assert!(heatmap(&p, &[vec![0.0], vec![]], 0.0, 1.0, 4).is_err());
        assert!(heatmap(&p, &[vec![0.0]], 1.0, 1.0, 4).is_err());
    }

    #[test]
    fn writes_a_decodable_png() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.png");
        let s = Series {
            label: "a".into(),
            points: vec![(0.0, 0.1), (1000.0, 0.5), (2000.0, 0.9)],
            band: vec![(0.0, 0.0, 0.2), (2000.0, 0.8, 1.0)],
        };
        line_chart(&p, &[s], 0.0, 1.0).unwrap();
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&p).unwrap()));
        let r = dec.read_info().unwrap();
        assert_eq!((r.info().width, r.info().height), (800, 500));
    }
}
