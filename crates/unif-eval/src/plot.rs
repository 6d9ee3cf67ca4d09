//! Line plots of benchmark figures as PNG: panels side by side, each with
//! its own axes, lines coloured per series group, solid or dashed, and a
//! legend. Drawn with plotters into an RGB buffer (egui's Ubuntu font,
//! embedded, so no system fonts are needed) and written with `image`.

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::FontStyle;

/// Picture width, pixels.
pub const WIDTH: u32 = 1800;
/// Picture height, pixels.
pub const HEIGHT: u32 = 620;

/// One line of a panel: `(x, y)` points in x order.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Index into the palette (series of one group share it).
    pub colour: usize,
    /// Dashed instead of solid.
    pub dashed: bool,
    /// The points; non-finite ones must be left out by the caller.
    pub points: Vec<(f64, f64)>,
}

/// One chart: title, y-axis label (x is training minutes) and its lines.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// Caption above the chart.
    pub title: String,
    /// Label of the y axis.
    pub y_label: String,
    /// Legend in the upper right corner (for falling lines) instead of the
    /// lower right (rising ones).
    pub legend_at_top: bool,
    /// The lines.
    pub series: Vec<Series>,
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

fn register_font() -> Result<(), String> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            epaint_default_fonts::UBUNTU_LIGHT,
        )
        .map_err(|_| "egui's Ubuntu font did not load".to_string())
    })
    .clone()
}

/// The range of `values` with a 5 % margin (a unit range around a single
/// value; `[0, 1]` for none).
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        return (lo - 0.5, hi + 0.5);
    }
    let m = 0.05 * (hi - lo);
    (lo - m, hi + m)
}

/// Draws `panels` side by side into a `WIDTH` × `HEIGHT` PNG at `path`; x
/// is "training minutes" in every panel. Errors are plotters' or the
/// file's, as text.
pub fn line_panels(panels: &[Panel], path: &Path) -> Result<(), String> {
    register_font()?;
    let mut buffer = vec![255u8; (WIDTH * HEIGHT * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let areas = root.split_evenly((1, panels.len().max(1)));
        for (panel, area) in panels.iter().zip(areas) {
            let points = || panel.series.iter().flat_map(|s| s.points.iter());
            let (x0, x1) = range(points().map(|p| p.0));
            let (y0, y1) = range(points().map(|p| p.1));
            let mut chart = ChartBuilder::on(&area)
                .caption(&panel.title, ("sans-serif", 24))
                .margin(14)
                .x_label_area_size(44)
                .y_label_area_size(58)
                .build_cartesian_2d(x0.min(0.0)..x1, y0..y1)
                .map_err(|e| e.to_string())?;
            chart
                .configure_mesh()
                .x_desc("training minutes")
                .y_desc(&panel.y_label)
                .label_style(("sans-serif", 16))
                .axis_desc_style(("sans-serif", 18))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(|e| e.to_string())?;
            for s in &panel.series {
                let colour = PALETTE[s.colour % PALETTE.len()];
                let style = ShapeStyle::from(&colour).stroke_width(3);
                let drawn = if s.dashed {
                    chart.draw_series(DashedLineSeries::new(
                        s.points.iter().copied(),
                        10,
                        6,
                        style,
                    ))
                } else {
                    chart.draw_series(LineSeries::new(s.points.iter().copied(), style))
                }
                .map_err(|e| e.to_string())?;
                let dashed = s.dashed;
                drawn.label(&s.label).legend(move |(x, y)| {
                    if dashed {
                        PathElement::new(vec![(x, y), (x + 8, y)], style)
                    } else {
                        PathElement::new(vec![(x, y), (x + 22, y)], style)
                    }
                });
                chart
                    .draw_series(
                        s.points
                            .iter()
                            .map(|&p| Circle::new(p, 4, ShapeStyle::from(&colour).filled())),
                    )
                    .map_err(|e| e.to_string())?;
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(180, 180, 180))
                .label_font(("sans-serif", 15))
                .position(if panel.legend_at_top {
                    SeriesLabelPosition::UpperRight
                } else {
                    SeriesLabelPosition::LowerRight
                })
                .draw()
                .map_err(|e| e.to_string())?;
        }
        root.present().map_err(|e| e.to_string())?;
    }
    let img = image::RgbImage::from_raw(WIDTH, HEIGHT, buffer)
        .ok_or_else(|| "plot buffer of the wrong size".to_string())?;
    img.save(path)
        .map_err(|e| format!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_have_margins_and_survive_degenerate_input() {
        assert_eq!(range([].into_iter()), (0.0, 1.0));
        assert_eq!(range([3.0].into_iter()), (2.5, 3.5));
        let (lo, hi) = range([0.0, 10.0].into_iter());
        assert!((lo + 0.5).abs() < 1e-12 && (hi - 10.5).abs() < 1e-12);
    }
}
