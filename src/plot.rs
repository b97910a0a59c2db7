//! Plots as PNG files: line plots (linear or logarithmic axes) and image panels with a colour bar.
//!
//! Drawn with plotters' bitmap backend; text uses the DejaVu Sans font embedded by the `dejavu` crate,
//! so no system font is needed; the PNG is encoded by [`crate::image`] and written atomically.

use crate::image::{Image, ImageError, write_png_rgb};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};
use std::path::Path;
use std::sync::Once;

/// The colours of successive series (a colour-blind-safe palette, Okabe and Ito 2008).
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
    RGBColor(240, 228, 66),
];

/// One series of a line plot.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// The points, in drawing order.
    pub points: Vec<(f64, f64)>,
    /// Index into [`PALETTE`].
    pub color: usize,
    /// Draw markers at the points.
    pub markers: bool,
    /// Draw the line dashed.
    pub dashed: bool,
    /// Draw the markers as open circles (filled otherwise): two series of one colour, told apart.
    pub hollow: bool,
}

impl Series {
    /// A solid line with markers.
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>, color: usize) -> Self {
        Self {
            label: label.into(),
            points,
            color,
            markers: true,
            dashed: false,
            hollow: false,
        }
    }
}

/// A line plot.
#[derive(Debug, Clone)]
pub struct LinePlot {
    /// Title above the plot.
    pub title: String,
    /// Label of the horizontal axis.
    pub x_label: String,
    /// Label of the vertical axis.
    pub y_label: String,
    /// Logarithmic horizontal axis.
    pub log_x: bool,
    /// Logarithmic vertical axis.
    pub log_y: bool,
    /// The series.
    pub series: Vec<Series>,
    /// Size in pixels.
    pub size: (u32, u32),
}

impl LinePlot {
    /// An empty plot of 900 x 600 pixels with linear axes.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            log_x: false,
            log_y: false,
            series: Vec::new(),
            size: (900, 600),
        }
    }
}

fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded font parses; an error here would be a broken build of the `dejavu` crate.
        let _ = register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
        let _ = register_font("sans-serif", FontStyle::Bold, dejavu::sans::bold());
    });
}

fn draw_error(path: &Path, e: impl std::fmt::Display) -> ImageError {
    ImageError::Encode {
        path: path.display().to_string(),
        message: format!("cannot draw the plot: {e}"),
    }
}

/// The range of the finite values (positive ones on a log axis), padded.
fn range(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return if log { (0.1, 10.0) } else { (0.0, 1.0) };
    }
    if log {
        (lo / 1.5, hi * 1.5)
    } else {
        let pad = if hi > lo {
            0.05 * (hi - lo)
        } else {
            0.5 * lo.abs().max(1.0)
        };
        (lo - pad, hi + pad)
    }
}

/// Draw a line plot into a PNG file.
pub fn write_line_plot(path: &Path, plot: &LinePlot) -> Result<(), ImageError> {
    register_fonts();
    let (w, h) = plot.size;
    let mut buffer = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_error(path, e))?;
        let xs = plot
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.0));
        let ys = plot
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1));
        let (x0, x1) = range(xs, plot.log_x);
        let (y0, y1) = range(ys, plot.log_y);
        macro_rules! draw {
            ($x:expr, $y:expr) => {{
                let mut chart = ChartBuilder::on(&root)
                    .caption(&plot.title, ("sans-serif", 22))
                    .margin(12)
                    .x_label_area_size(48)
                    .y_label_area_size(80)
                    .build_cartesian_2d($x, $y)
                    .map_err(|e| draw_error(path, e))?;
                chart
                    .configure_mesh()
                    .x_desc(&plot.x_label)
                    .y_desc(&plot.y_label)
                    .label_style(("sans-serif", 15))
                    .axis_desc_style(("sans-serif", 17))
                    .x_label_formatter(&|v| format_axis_tick(*v, (x0, x1)))
                    .y_label_formatter(&|v| format_axis_tick(*v, (y0, y1)))
                    .draw()
                    .map_err(|e| draw_error(path, e))?;
                for s in &plot.series {
                    let color = PALETTE[s.color % PALETTE.len()];
                    let points: Vec<(f64, f64)> = s
                        .points
                        .iter()
                        .copied()
                        .filter(|(x, y)| {
                            x.is_finite()
                                && y.is_finite()
                                && (!plot.log_x || *x > 0.0)
                                && (!plot.log_y || *y > 0.0)
                        })
                        .collect();
                    let style = color.stroke_width(2);
                    let anno = if s.dashed {
                        chart
                            .draw_series(DashedLineSeries::new(points.clone(), 8, 5, style))
                            .map_err(|e| draw_error(path, e))?
                    } else {
                        chart
                            .draw_series(LineSeries::new(points.clone(), style))
                            .map_err(|e| draw_error(path, e))?
                    };
                    // The legend's sample line is dashed like the series: two segments with a gap.
                    let (end, start) = if s.dashed { (7, 13) } else { (10, 10) };
                    anno.label(&s.label).legend(move |(x, y)| {
                        EmptyElement::at((x, y))
                            + PathElement::new(vec![(0, 0), (end, 0)], color.stroke_width(2))
                            + PathElement::new(vec![(start, 0), (20, 0)], color.stroke_width(2))
                    });

                    if s.markers {
                        let marker = if s.hollow {
                            color.stroke_width(1)
                        } else {
                            color.filled()
                        };
                        chart
                            .draw_series(points.iter().map(|p| Circle::new(*p, 3, marker)))
                            .map_err(|e| draw_error(path, e))?;
                    }
                }
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .label_font(("sans-serif", 15))
                    .position(SeriesLabelPosition::UpperRight)
                    .draw()
                    .map_err(|e| draw_error(path, e))?;
            }};
        }
        match (plot.log_x, plot.log_y) {
            (true, true) => draw!((x0..x1).log_scale(), (y0..y1).log_scale()),
            (true, false) => draw!((x0..x1).log_scale(), y0..y1),
            (false, true) => draw!(x0..x1, (y0..y1).log_scale()),
            (false, false) => draw!(x0..x1, y0..y1),
        }
        root.present().map_err(|e| draw_error(path, e))?;
    }
    write_png_rgb(path, w as usize, h as usize, &buffer)
}

/// A tick label of an axis over `range`: every label of the axis in one notation, scientific when
/// the axis reaches magnitudes that [`format_tick`] writes so (an axis from 1e-6 to 1e-2 had `1e-4`
/// next to `0.001`), otherwise as [`format_tick`].
fn format_axis_tick(v: f64, range: (f64, f64)) -> String {
    let plain = |a: f64| a == 0.0 || PLAIN.contains(&a);
    if v != 0.0 && !(plain(range.0.abs()) && plain(range.1.abs())) {
        scientific(v)
    } else {
        format_tick(v)
    }
}

/// `v` in scientific notation with the fewest digits (up to 4) that give it back to 1e-6 relative: the
/// ticks 0.1 and 0.11 of one axis read `1e-1` and `1.1e-1`, not both `1e-1`.
fn scientific(v: f64) -> String {
    (0..4)
        .map(|digits| format!("{v:.digits$e}"))
        .find(|s| {
            s.parse::<f64>()
                .is_ok_and(|x| (x - v).abs() <= 1e-6 * v.abs())
        })
        .unwrap_or_else(|| format!("{v:.4e}"))
}

/// The magnitudes that tick labels write plainly (others in scientific notation).
const PLAIN: std::ops::Range<f64> = 1e-3..1e4;

/// A compact tick label: plain for moderate magnitudes, scientific otherwise.
fn format_tick(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".into()
    } else if PLAIN.contains(&a) {
        let s = format!("{v:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        scientific(v)
    }
}

/// The colour of `t` in `[0, 1]` on the viridis map.
pub fn viridis(t: f64) -> RGBColor {
    let c = ViridisRGB::get_color(t.clamp(0.0, 1.0));
    RGBColor(c.0, c.1, c.2)
}

/// A row of image panels with one shared colour scale `[0, max]` and a colour bar: `scale(v)` maps a
/// value to `[0, 1]` (for example linear or square-root); background pixels are drawn white.
pub fn write_image_panels(
    path: &Path,
    title: &str,
    panels: &[(String, &Image)],
    max: f64,
    bar_label: &str,
) -> Result<(), ImageError> {
    register_fonts();
    let cell = 220u32;
    let (w, h) = (panels.len() as u32 * (cell + 20) + 120, cell + 110);
    let mut buffer = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_error(path, e))?;
        root.draw(&Text::new(
            title.to_string(),
            (12, 8),
            ("sans-serif", 20).into_font(),
        ))
        .map_err(|e| draw_error(path, e))?;
        for (k, (label, image)) in panels.iter().enumerate() {
            let x0 = 12 + k as i32 * (cell as i32 + 20);
            let y0 = 64;
            root.draw(&Text::new(
                label.clone(),
                (x0, 40),
                ("sans-serif", 16).into_font(),
            ))
            .map_err(|e| draw_error(path, e))?;
            for py in 0..cell {
                for px in 0..cell {
                    let column = (px as usize * image.width) / cell as usize;
                    let row = (py as usize * image.height) / cell as usize;
                    let index = row * image.width + column;
                    let color = if image.mask[index] {
                        viridis(image.values[index] / max)
                    } else {
                        WHITE
                    };
                    root.draw_pixel((x0 + px as i32, y0 + py as i32), &color)
                        .map_err(|e| draw_error(path, e))?;
                }
            }
        }
        // The colour bar.
        let bx = w as i32 - 96;
        for py in 0..cell as i32 {
            let t = 1.0 - py as f64 / (cell as f64 - 1.0);
            for px in 0..18 {
                root.draw_pixel((bx + px, 64 + py), &viridis(t))
                    .map_err(|e| draw_error(path, e))?;
            }
        }
        for (t, y) in [
            (1.0, 64),
            (0.5, 64 + cell as i32 / 2),
            (0.0, 64 + cell as i32 - 14),
        ] {
            root.draw(&Text::new(
                format_tick(t * max),
                (bx + 22, y),
                ("sans-serif", 13).into_font(),
            ))
            .map_err(|e| draw_error(path, e))?;
        }
        root.draw(&Text::new(
            bar_label.to_string(),
            (bx - 30, 64 + cell as i32 + 12),
            ("sans-serif", 13).into_font(),
        ))
        .map_err(|e| draw_error(path, e))?;
        root.present().map_err(|e| draw_error(path, e))?;
    }
    write_png_rgb(path, w as usize, h as usize, &buffer)
}

/// The quantile of a column's first image that is white on [`GridScale::GreyPerColumn`].
pub const GREY_QUANTILE: f64 = 0.99;

/// How the cells of an image grid are coloured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GridScale {
    /// Grey levels, each column scaled to the [`GREY_QUANTILE`] of its first row's sphere pixels
    /// (images of different brightness side by side, as the paper's Fig. 4; brighter pixels white, so
    /// that a firefly does not darken the column), with the sRGB curve.
    GreyPerColumn,
    /// The viridis map on one shared scale `[0, max]`, with a colour bar; values above `max` take the
    /// top colour (the caller names its scale in the bar's label).
    Shared(f64),
}

/// A grid of images: `rows` of `(label, images)`, one image per column, with column labels on top.
///
/// 1. The layout: square cells of 200 pixels, a margin for the row labels on the left and the column
///    labels on top, and room for the colour bar on the right with a shared scale.
/// 2. The title and the column labels.
/// 3. Each row: its label, then its images (`draw_grid_cell`); a grey column is scaled to the
///    [`GREY_QUANTILE`] of the first row's image in that column.
/// 4. With a shared scale, the colour bar (`draw_grid_bar`).
pub fn write_image_grid(
    path: &Path,
    title: &str,
    columns: &[String],
    rows: &[(String, Vec<&Image>)],
    scale: GridScale,
    bar_label: &str,
) -> Result<(), ImageError> {
    register_fonts();
    // 1. The layout.
    let cell = 200u32;
    let (left, top, gap) = (130u32, 70u32, 12u32);
    let bar = if matches!(scale, GridScale::Shared(_)) {
        110
    } else {
        10
    };
    let w = left + columns.len() as u32 * (cell + gap) + bar;
    let h = top + rows.len() as u32 * (cell + gap) + 10;
    let mut buffer = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_error(path, e))?;
        // 2. The title and the column labels.
        root.draw(&grid_text(title, 12, 8, 20))
            .map_err(|e| draw_error(path, e))?;
        for (c, label) in columns.iter().enumerate() {
            root.draw(&grid_text(
                label,
                (left + c as u32 * (cell + gap)) as i32,
                42,
                16,
            ))
            .map_err(|e| draw_error(path, e))?;
        }
        // 3. The rows.
        for (r, (label, images)) in rows.iter().enumerate() {
            let y0 = (top + r as u32 * (cell + gap)) as i32;
            root.draw(&grid_text(label, 8, y0 + cell as i32 / 2 - 8, 15))
                .map_err(|e| draw_error(path, e))?;
            for (c, image) in images.iter().enumerate() {
                let x0 = (left + c as u32 * (cell + gap)) as i32;
                let column_max = rows[0]
                    .1
                    .get(c)
                    .map_or(1.0, |i| i.quantile(GREY_QUANTILE))
                    .max(f64::MIN_POSITIVE);
                draw_grid_cell(&root, path, image, (x0, y0), cell, column_max, scale)?;
            }
        }
        // 4. The colour bar.
        if let GridScale::Shared(max) = scale {
            let bx = (w - bar + 16) as i32;
            let span = (rows.len() as u32 * (cell + gap) - gap) as i32;
            draw_grid_bar(&root, path, (bx, top as i32), span, max, bar_label)?;
        }
        root.present().map_err(|e| draw_error(path, e))?;
    }
    write_png_rgb(path, w as usize, h as usize, &buffer)
}

/// A label of an image grid: the text `s` at `(x, y)` in the sans-serif font of this size.
fn grid_text(s: &str, x: i32, y: i32, size: u32) -> Text<'static, (i32, i32), String> {
    Text::new(s.to_string(), (x, y), ("sans-serif", size).into_font())
}

/// Draw `image` into the square cell of `cell` pixels whose top left corner is `origin`, each pixel of
/// the cell taking the colour of the image pixel under it ([`grid_color`]).
fn draw_grid_cell(
    root: &DrawingArea<BitMapBackend<'_>, Shift>,
    path: &Path,
    image: &Image,
    origin: (i32, i32),
    cell: u32,
    column_max: f64,
    scale: GridScale,
) -> Result<(), ImageError> {
    let (x0, y0) = origin;
    for py in 0..cell {
        for px in 0..cell {
            let column = (px as usize * image.width) / cell as usize;
            let row = (py as usize * image.height) / cell as usize;
            let k = row * image.width + column;
            let color = grid_color(image, k, scale, column_max);
            root.draw_pixel((x0 + px as i32, y0 + py as i32), &color)
                .map_err(|e| draw_error(path, e))?;
        }
    }
    Ok(())
}

/// The colour of pixel `k` of `image` in a grid: a background pixel is black on the grey scale and
/// white on the shared one; a sphere pixel is its value over `column_max` through the sRGB curve (grey),
/// or over the shared maximum through [`viridis`].
fn grid_color(image: &Image, k: usize, scale: GridScale, column_max: f64) -> RGBColor {
    if !image.mask[k] {
        match scale {
            GridScale::GreyPerColumn => BLACK,
            GridScale::Shared(_) => WHITE,
        }
    } else {
        match scale {
            GridScale::GreyPerColumn => {
                let x = (image.values[k] / column_max).clamp(0.0, 1.0);
                let srgb = if x <= 0.0031308 {
                    12.92 * x
                } else {
                    1.055 * x.powf(1.0 / 2.4) - 0.055
                };
                let g = (srgb * 255.0).round() as u8;
                RGBColor(g, g, g)
            }
            GridScale::Shared(max) => viridis(image.values[k] / max),
        }
    }
}

/// The colour bar of a grid on the shared scale `[0, max]`: a viridis strip `span` pixels high whose
/// top left corner is `origin`, ticks at its top, middle and bottom, and `bar_label` above it.
fn draw_grid_bar(
    root: &DrawingArea<BitMapBackend<'_>, Shift>,
    path: &Path,
    origin: (i32, i32),
    span: i32,
    max: f64,
    bar_label: &str,
) -> Result<(), ImageError> {
    let (bx, top) = origin;
    for py in 0..span {
        let t = 1.0 - py as f64 / (span as f64 - 1.0);
        for px in 0..18 {
            root.draw_pixel((bx + px, top + py), &viridis(t))
                .map_err(|e| draw_error(path, e))?;
        }
    }
    for (t, y) in [(1.0, top), (0.5, top + span / 2), (0.0, top + span - 14)] {
        root.draw(&grid_text(&format_tick(t * max), bx + 22, y, 13))
            .map_err(|e| draw_error(path, e))?;
    }
    root.draw(&grid_text(bar_label, bx - 10, 42, 13))
        .map_err(|e| draw_error(path, e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_axis_labels_its_ticks_in_one_notation() {
        assert_eq!(format_axis_tick(1e-3, (1e-6, 1e-2)), "1e-3");
        assert_eq!(format_axis_tick(1e-4, (1e-6, 1e-2)), "1e-4");
        assert_eq!(format_axis_tick(0.25, (0.0, 2.0)), "0.25");
        assert_eq!(format_axis_tick(2e4, (1.0, 1e5)), "2e4");
        assert_eq!(format_axis_tick(10.0, (1.0, 1e5)), "1e1");
        assert_eq!(format_axis_tick(0.0, (-1e-5, 1e-5)), "0");
        assert_eq!(format_axis_tick(0.11, (1e-4, 0.2)), "1.1e-1");
        assert_eq!(format_axis_tick(0.1, (1e-4, 0.2)), "1e-1");
    }

    #[test]
    fn plots_are_written_as_png() {
        let dir = tempfile::tempdir().unwrap();
        let mut plot = LinePlot::new("test", "x", "y");
        plot.log_x = true;
        plot.log_y = true;
        plot.series.push(Series::new(
            "a",
            vec![(1.0, 1.0), (10.0, 0.1), (100.0, 0.01)],
            0,
        ));
        plot.series.push(Series {
            dashed: true,
            ..Series::new("b", vec![(1.0, 2.0), (100.0, 0.5)], 1)
        });
        let path = dir.path().join("p.png");
        write_line_plot(&path, &plot).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        let image = Image {
            width: 4,
            height: 4,
            values: (0..16).map(f64::from).collect(),
            mask: vec![true; 16],
        };
        let path = dir.path().join("i.png");
        write_image_panels(
            &path,
            "panels",
            &[("one".into(), &image), ("two".into(), &image)],
            15.0,
            "value",
        )
        .unwrap();
        assert!(std::fs::metadata(&path).unwrap().len() > 100);
        let path = dir.path().join("g.png");
        let rows = vec![
            ("a".to_string(), vec![&image, &image]),
            ("b".to_string(), vec![&image, &image]),
        ];
        let columns = vec!["one".to_string(), "two".to_string()];
        write_image_grid(&path, "grid", &columns, &rows, GridScale::GreyPerColumn, "").unwrap();
        write_image_grid(
            &path,
            "grid",
            &columns,
            &rows,
            GridScale::Shared(15.0),
            "value",
        )
        .unwrap();
        assert!(std::fs::metadata(&path).unwrap().len() > 100);
    }
}
