//! The one place that draws: learning curves and heatmaps as PNG (and SVG for the tests),
//! with `plotters` over its bitmap backend and the DejaVu Sans font embedded in the binary
//! (`train/assets/`), so a plot builds offline and renders the same on every machine.
//!
//! Every chart says what it shows without the text around it: a title (env, method or
//! methods, seeds), labelled axes, round ticks, a legend naming each line, and for the
//! shaded bands a legend entry saying they are 95% confidence intervals over seeds. The PNG
//! is encoded with the `png` crate from plotters' RGB buffer (plotters' own encoder would
//! bring in the `image` crate).

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::{Result, TrainError};

/// One curve: a label (its legend entry) and its points.
#[derive(Debug, Clone)]
pub struct Series {
    /// Name of the curve (methods in `mpg report`).
    pub label: String,
    /// `(x, y)` points in drawing order.
    pub points: Vec<(f64, f64)>,
    /// Optional `(x, lo, hi)` band shaded behind the line: a 95% confidence interval over
    /// seeds, as the legend says.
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

/// What a line chart says besides its lines: title, axis labels and the y range.
#[derive(Debug, Clone)]
pub struct LineChart {
    /// Above the plot (env, methods, seeds).
    pub title: String,
    /// Under the x axis.
    pub x_label: String,
    /// Beside the y axis.
    pub y_label: String,
    /// The y axis runs from `.0` to `.1`.
    pub y_range: (f64, f64),
}

impl LineChart {
    /// A learning curve: success rate in [0, 1] over env steps, titled `title`.
    pub fn success(title: impl Into<String>) -> LineChart {
        LineChart {
            title: title.into(),
            x_label: "env steps".into(),
            y_label: "success rate".into(),
            y_range: (0.0, 1.0),
        }
    }
}

/// The legend entry of the shaded bands.
pub const BAND_LEGEND: &str = "shaded: 95% CI of the mean over seeds";

/// A learning curve's title: `env — methods, seeds` (seeds as a list or a count; more than
/// three methods as a count, since the legend names them and their list would run past the
/// chart's width).
pub fn curve_title(env: &str, methods: &[&str], seeds: &[u64]) -> String {
    let mut s: Vec<u64> = seeds.to_vec();
    s.sort_unstable();
    s.dedup();
    let seeds = match s.as_slice() {
        [one] => format!("seed {one}"),
        many if many.len() <= 6 => format!(
            "seeds {}",
            many.iter()
                .map(u64::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
        many => format!("{} seeds", many.len()),
    };
    let methods = if methods.len() > 3 {
        format!("{} methods", methods.len())
    } else {
        methods.join(" vs ")
    };
    format!("{env} — {methods}, {seeds}")
}

/// Width and height of a line chart in pixels.
pub const CHART_SIZE: (u32, u32) = (900, 560);

const FAMILY: &str = "sans-serif";
const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Register the embedded font with plotters once per process (plotters' `ab_glyph` text
/// looks fonts up by family name in a global table).
fn font() -> Result<()> {
    static OK: OnceLock<bool> = OnceLock::new();
    let ok =
        *OK.get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err(TrainError::format(
            "train/assets/DejaVuSans.ttf",
            "the embedded font does not parse",
        ))
    }
}

fn rgb(k: usize) -> RGBColor {
    let c = PALETTE[k % PALETTE.len()].1;
    RGBColor(c[0], c[1], c[2])
}

/// Env steps as a tick label: 0, 500, 2.5k, 40k, 1.5M.
pub fn steps_label(v: f64) -> String {
    let trim = |s: String| {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    let a = v.abs();
    if a >= 1e6 {
        format!("{}M", trim(format!("{:.2}", v / 1e6)))
    } else if a >= 1e3 {
        format!("{}k", trim(format!("{:.1}", v / 1e3)))
    } else {
        trim(format!("{v:.1}"))
    }
}

fn draw_err<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> String {
    e.to_string()
}

/// Draw the chart on any plotters backend (the bitmap for files, SVG for the tests).
fn draw_lines<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    chart: &LineChart,
    series: &[Series],
) -> std::result::Result<(), String> {
    root.fill(&WHITE).map_err(draw_err)?;
    let x_max = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(0.0f64, f64::max);
    let x_max = if x_max > 0.0 { x_max * 1.02 } else { 1.0 };
    let (y0, y1) = chart.y_range;
    let y1 = if y1 > y0 { y1 } else { y0 + 1.0 };
    let mut c = ChartBuilder::on(root)
        .caption(&chart.title, (FAMILY, 22))
        .margin(16)
        .x_label_area_size(52)
        .y_label_area_size(64)
        .build_cartesian_2d(0f64..x_max, y0..y1)
        .map_err(draw_err)?;
    let x_fmt = |v: &f64| steps_label(*v);
    let y_fmt = |v: &f64| format!("{v:.1}");
    c.configure_mesh()
        .x_desc(chart.x_label.as_str())
        .y_desc(chart.y_label.as_str())
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .x_labels(8)
        .y_labels(6)
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 17))
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(215, 215, 215))
        .draw()
        .map_err(draw_err)?;
    for (k, s) in series.iter().enumerate() {
        if s.band.len() >= 2 {
            let mut poly: Vec<(f64, f64)> = s.band.iter().map(|b| (b.0, b.2)).collect();
            poly.extend(s.band.iter().rev().map(|b| (b.0, b.1)));
            c.draw_series(std::iter::once(Polygon::new(
                poly,
                rgb(k).mix(0.18).filled(),
            )))
            .map_err(draw_err)?;
        }
    }
    for (k, s) in series.iter().enumerate() {
        let col = rgb(k);
        c.draw_series(LineSeries::new(
            s.points.iter().copied(),
            col.stroke_width(2),
        ))
        .map_err(draw_err)?
        .label(s.label.as_str())
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], col.filled()));
        c.draw_series(s.points.iter().map(|&p| Circle::new(p, 3, col.filled())))
            .map_err(draw_err)?;
    }
    if series.iter().any(|s| s.band.len() >= 2) {
        let shade = RGBColor(31, 119, 180).mix(0.18);
        c.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
            .map_err(draw_err)?
            .label(BAND_LEGEND)
            .legend(move |(x, y)| Rectangle::new([(x, y - 7), (x + 20, y + 7)], shade.filled()));
    }
    c.configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font((FAMILY, 15))
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(160, 160, 160))
        .draw()
        .map_err(draw_err)?;
    root.present().map_err(draw_err)
}

/// Draw `series` into a PNG at `path` ([`CHART_SIZE`]), colours following [`PALETTE`] in
/// series order.
pub fn line_chart(path: &Path, chart: &LineChart, series: &[Series]) -> Result<()> {
    font()?;
    let (w, h) = CHART_SIZE;
    let mut px = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut px, (w, h)).into_drawing_area();
        draw_lines(&root, chart, series).map_err(|e| TrainError::format(path, e))?;
    }
    write_rgb_png(path, w as usize, h as usize, &px)
}

/// The same chart as SVG text (text stays text, so a test can read the labels back).
pub fn line_chart_svg(chart: &LineChart, series: &[Series]) -> Result<String> {
    font()?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, CHART_SIZE).into_drawing_area();
        draw_lines(&root, chart, series).map_err(TrainError::InvalidInput)?;
    }
    Ok(svg)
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

/// What a heatmap says besides its cells.
#[derive(Debug, Clone)]
pub struct HeatmapText {
    /// Above the map (env, method, what is drawn).
    pub title: String,
    /// Under the map (columns, left to right).
    pub x_label: String,
    /// Beside the map (rows; the axis counts from the top row, 0).
    pub y_label: String,
    /// Beside the colour bar (the value drawn).
    pub scale_label: String,
}

/// A colour of the viridis-like ramp for `t` in [0, 1]; grey for non-finite values.
fn ramp(t: f32) -> RGBColor {
    if !t.is_finite() {
        return RGBColor(128, 128, 128);
    }
    // Three stops of a viridis-like ramp.
    let stops = [
        (68.0f32, 1.0f32, 84.0f32),
        (33.0, 145.0, 140.0),
        (253.0, 231.0, 37.0),
    ];
    let t = t.clamp(0.0, 1.0) * 2.0;
    let (i, f) = if t >= 2.0 {
        (1, 1.0)
    } else {
        (t as usize, t.fract())
    };
    let (a, b) = (stops[i], stops[i + 1]);
    RGBColor(
        (a.0 + f * (b.0 - a.0)) as u8,
        (a.1 + f * (b.1 - a.1)) as u8,
        (a.2 + f * (b.2 - a.2)) as u8,
    )
}

/// Space around a heatmap's cells: left (y labels), right (gap, colour bar and its labels),
/// top (title), bottom (x labels).
const HM_LEFT: u32 = 70;
const HM_RIGHT: u32 = 150;
const HM_TOP: u32 = 50;
const HM_BOTTOM: u32 = 60;

fn draw_heatmap<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    grid: &[Vec<f32>],
    (lo, hi): (f32, f32),
    text: &HeatmapText,
) -> std::result::Result<(), String> {
    let (rows, cols) = (grid.len(), grid[0].len());
    root.fill(&WHITE).map_err(draw_err)?;
    let area = root.titled(&text.title, (FAMILY, 18)).map_err(draw_err)?;
    let (w, _) = area.dim_in_pixel();
    let (map_area, bar_area) = area.split_horizontally(w.saturating_sub(HM_RIGHT));
    let (rf, cf) = (rows as f64, cols as f64);
    let mut c = ChartBuilder::on(&map_area)
        .margin(8)
        .x_label_area_size(HM_BOTTOM - 14)
        .y_label_area_size(HM_LEFT - 8)
        .build_cartesian_2d(0f64..cf, 0f64..rf)
        .map_err(draw_err)?;
    // The y axis counts rows from the top, as the grid is given.
    let x_fmt = |v: &f64| format!("{v:.0}");
    let y_fmt = |v: &f64| format!("{:.0}", rf - v);
    c.configure_mesh()
        .disable_mesh()
        .x_desc(text.x_label.as_str())
        .y_desc(text.y_label.as_str())
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .x_labels(cols.min(10) + 1)
        .y_labels(rows.min(10) + 1)
        .label_style((FAMILY, 13))
        .axis_desc_style((FAMILY, 15))
        .draw()
        .map_err(draw_err)?;
    let span = hi - lo;
    c.draw_series(grid.iter().enumerate().flat_map(|(r, row)| {
        row.iter().enumerate().map(move |(k, &v)| {
            let (x, y) = (k as f64, rf - r as f64);
            Rectangle::new([(x, y), (x + 1.0, y - 1.0)], ramp((v - lo) / span).filled())
        })
    }))
    .map_err(draw_err)?;
    // A thin white line between cells, as the eye needs to count them.
    c.draw_series(grid.iter().enumerate().flat_map(|(r, row)| {
        (0..row.len()).map(move |k| {
            let (x, y) = (k as f64, rf - r as f64);
            Rectangle::new([(x, y), (x + 1.0, y - 1.0)], WHITE.stroke_width(1))
        })
    }))
    .map_err(draw_err)?;
    // The colour bar: the ramp from lo (bottom) to hi (top), with its value ticks.
    let (blo, bhi) = (f64::from(lo), f64::from(hi));
    let mut b = ChartBuilder::on(&bar_area)
        .margin_top(8)
        .margin_bottom(8 + HM_BOTTOM - 14)
        .margin_left(14)
        .margin_right(8)
        .set_label_area_size(LabelAreaPosition::Right, 56)
        .build_cartesian_2d(0f64..1.0, blo..bhi)
        .map_err(draw_err)?;
    let v_fmt = |v: &f64| {
        let a = v.abs();
        if a != 0.0 && !(1e-2..1e4).contains(&a) {
            format!("{v:.0e}")
        } else {
            format!("{v:.2}")
        }
    };
    b.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc(text.scale_label.as_str())
        .y_label_formatter(&v_fmt)
        .y_labels(6)
        .label_style((FAMILY, 12))
        .axis_desc_style((FAMILY, 14))
        .draw()
        .map_err(draw_err)?;
    const STRIPS: usize = 64;
    let step = (bhi - blo) / STRIPS as f64;
    b.draw_series((0..STRIPS).map(|i| {
        let y = blo + i as f64 * step;
        let t = (i as f32 + 0.5) / STRIPS as f32;
        Rectangle::new([(0.0, y), (1.0, y + step)], ramp(t).filled())
    }))
    .map_err(draw_err)?;
    if grid.iter().flatten().any(|v| !v.is_finite()) {
        let (_, bh) = bar_area.dim_in_pixel();
        let y = bh as i32 - 30;
        bar_area
            .draw(&Rectangle::new(
                [(14, y), (28, y + 12)],
                RGBColor(128, 128, 128).filled(),
            ))
            .map_err(draw_err)?;
        bar_area
            .draw(&Text::new("no value", (32, y), (FAMILY, 12)))
            .map_err(draw_err)?;
    }
    root.present().map_err(draw_err)
}

/// Write `grid` (rows top to bottom, equal lengths) as a PNG heatmap, `cell` pixels per
/// value, colours from dark blue (`lo`) through green to yellow (`hi`) with a colour bar;
/// non-finite values are grey. The image is the cells plus room for the title, the axes
/// and the colour bar ([`heatmap_size`]).
pub fn heatmap(
    path: &Path,
    grid: &[Vec<f32>],
    lo: f32,
    hi: f32,
    cell: usize,
    text: &HeatmapText,
) -> Result<()> {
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
    font()?;
    let (w, h) = heatmap_size(rows, cols, cell);
    let mut px = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut px, (w, h)).into_drawing_area();
        draw_heatmap(&root, grid, (lo, hi), text).map_err(|e| TrainError::format(path, e))?;
    }
    write_rgb_png(path, w as usize, h as usize, &px)
}

/// The pixel size of a heatmap of `rows × cols` cells of `cell` pixels (at least 340 × 200
/// pixels of map, so a title of an env id, a method and a map fits over a small grid).
pub fn heatmap_size(rows: usize, cols: usize, cell: usize) -> (u32, u32) {
    let mw = (cols * cell).max(340) as u32;
    let mh = (rows * cell).max(200) as u32;
    (HM_LEFT + mw + HM_RIGHT + 16, HM_TOP + mh + HM_BOTTOM + 16)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(p: &Path) -> (u32, u32, Vec<u8>) {
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(p).unwrap()));
        let mut r = dec.read_info().unwrap();
        let (w, h) = (r.info().width, r.info().height);
        assert_eq!(r.info().color_type, png::ColorType::Rgb);
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        r.next_frame(&mut buf).unwrap();
        (w, h, buf)
    }

    /// Pixels of exactly `c` in the rectangle `[x0, x1) × [y0, y1)`.
    fn count(px: &[u8], w: u32, (x0, y0, x1, y1): (u32, u32, u32, u32), c: [u8; 3]) -> usize {
        let mut n = 0;
        for y in y0..y1 {
            for x in x0..x1 {
                let i = ((y * w + x) * 3) as usize;
                n += usize::from(px[i..i + 3] == c);
            }
        }
        n
    }

    /// Two methods with bands, as `mpg report` draws them; both flat at the bottom, so the
    /// upper half of the plot holds only the legend.
    fn report_like() -> Vec<Series> {
        let curve = |y: f64| Series {
            label: String::new(),
            points: vec![(0.0, y), (2500.0, y + 0.05), (5000.0, y)],
            band: vec![(0.0, y - 0.05, y + 0.05), (5000.0, y - 0.02, y + 0.1)],
        };
        let mut a = curve(0.1);
        a.label = "mpg".into();
        let mut b = curve(0.2);
        b.label = "gail".into();
        vec![a, b]
    }

    #[test]
    fn report_curves_have_a_title_axis_labels_a_legend_and_round_ticks() {
        let title = curve_title(
            "MPG-GridCorners-BottomLeft-v0",
            &["mpg", "gail"],
            &[1, 0, 2],
        );
        assert_eq!(
            title,
            "MPG-GridCorners-BottomLeft-v0 — mpg vs gail, seeds 0, 1, 2"
        );
        let chart = LineChart::success(title.clone());
        let svg = line_chart_svg(&chart, &report_like()).unwrap();
        let texts: Vec<&str> = svg
            .split("<text")
            .skip(1)
            .filter_map(|t| t.split_once('>').and_then(|(_, r)| r.split_once("</text>")))
            .map(|(t, _)| t.trim())
            .collect();
        for want in [
            title.as_str(),
            "env steps",
            "success rate",
            "mpg",
            "gail",
            BAND_LEGEND,
        ] {
            assert!(texts.contains(&want), "no text {want:?} in {texts:?}");
        }
        // Round ticks: every x label is a multiple of 500 env steps, y labels of 0.1.
        for t in ["0", "1k", "2k", "3k", "4k", "5k"] {
            assert!(texts.contains(&t), "no x tick {t} in {texts:?}");
        }
        for t in ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0"] {
            assert!(texts.contains(&t), "no y tick {t} in {texts:?}");
        }

        // The PNG: its size, and each method's legend swatch (a block of its exact colour)
        // in the upper left, where no curve goes.
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("curves.png");
        line_chart(&p, &chart, &report_like()).unwrap();
        let (w, h, px) = decode(&p);
        assert_eq!((w, h), CHART_SIZE);
        let legend = (60, 40, w / 2, h / 2);
        for (name, c) in &PALETTE[..2] {
            let n = count(&px, w, legend, *c);
            assert!(n >= 150, "the {name} swatch: {n} pixels");
        }
        assert_eq!(count(&px, w, legend, PALETTE[2].1), 0, "only two methods");
        // Text is drawn (dark pixels) under the x axis and left of the y axis.
        let dark = |x0: u32, y0: u32, x1: u32, y1: u32| {
            (y0..y1)
                .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                .filter(|&(x, y)| {
                    let i = ((y * w + x) * 3) as usize;
                    px[i..i + 3].iter().all(|&c| c < 100)
                })
                .count()
        };
        assert!(dark(w / 3, h - 30, 2 * w / 3, h) > 30, "no x axis label");
        assert!(dark(0, h / 3, 30, 2 * h / 3) > 30, "no y axis label");
    }

    #[test]
    fn tick_labels_are_short_and_round() {
        assert_eq!(steps_label(0.0), "0");
        assert_eq!(steps_label(500.0), "500");
        assert_eq!(steps_label(2500.0), "2.5k");
        assert_eq!(steps_label(40_000.0), "40k");
        assert_eq!(steps_label(1_500_000.0), "1.5M");
        assert_eq!(curve_title("E", &["mpg"], &[3]), "E — mpg, seed 3");
        assert_eq!(
            curve_title("E", &["a", "b"], &(0..10).collect::<Vec<_>>()),
            "E — a vs b, 10 seeds"
        );
        assert_eq!(
            curve_title("E", &["a", "b", "c", "d", "e"], &[0, 1]),
            "E — 5 methods, seeds 0, 1"
        );
    }

    #[test]
    fn heatmap_colours_follow_the_values_with_a_colour_bar() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("h.png");
        let text = HeatmapText {
            title: "grid: d(s, a)".into(),
            x_label: "column".into(),
            y_label: "row".into(),
            scale_label: "d".into(),
        };
        heatmap(
            &p,
            &[vec![0.0, 1.0], vec![0.5, f32::NAN]],
            0.0,
            1.0,
            60,
            &text,
        )
        .unwrap();
        let (w, h, px) = decode(&p);
        assert_eq!((w, h), heatmap_size(2, 2, 60));
        let map = (HM_LEFT, HM_TOP, w - HM_RIGHT, h - HM_BOTTOM);
        // The low and high ends fill their cells (less the white cell lines).
        for (c, what) in [
            ([68, 1, 84], "lo"),
            ([253, 231, 37], "hi"),
            ([128, 128, 128], "NaN"),
        ] {
            let n = count(&px, w, map, c);
            assert!(n > 40 * 40, "{what}: {n} pixels");
        }
        // The colour bar, right of the map: the ramp in many steps.
        let mut shades = std::collections::BTreeSet::new();
        for y in HM_TOP..h - HM_BOTTOM {
            for x in w - HM_RIGHT..w {
                let i = ((y * w + x) * 3) as usize;
                let c = [px[i], px[i + 1], px[i + 2]];
                if c[0] != c[1] || c[1] != c[2] {
                    shades.insert(c);
                }
            }
        }
        assert!(shades.len() >= 32, "{} colours in the bar", shades.len());
        assert!(heatmap(&p, &[vec![0.0], vec![]], 0.0, 1.0, 4, &text).is_err());
        assert!(heatmap(&p, &[vec![0.0]], 1.0, 1.0, 4, &text).is_err());
    }
}
