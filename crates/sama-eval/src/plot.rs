//! Figures as PNG and SVG (plotters): panels of line series with optional ± bands, shaded
//! spans and marked lines. The text is drawn with the embedded DejaVu Sans (ab_glyph), so no
//! system font library is needed.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::EvalError;

/// One line of a panel.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// Index into the palette (the same controller keeps its colour across figures).
    pub color: usize,
    /// The points (x, y).
    pub points: Vec<(f64, f64)>,
    /// A band (x, low, high) drawn under the line, e.g. mean ± SD.
    pub band: Vec<(f64, f64, f64)>,
    /// Dashed instead of solid.
    pub dashed: bool,
    /// Mark each point.
    pub markers: bool,
}

impl Series {
    /// A solid line without band or markers.
    pub fn line(name: impl Into<String>, color: usize, points: Vec<(f64, f64)>) -> Self {
        Series {
            name: name.into(),
            color,
            points,
            band: Vec::new(),
            dashed: false,
            markers: false,
        }
    }
}

/// One chart.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    /// Title above the chart.
    pub title: String,
    /// Label of the x axis, with units.
    pub x_label: String,
    /// Label of the y axis, with units.
    pub y_label: String,
    /// The lines.
    pub series: Vec<Series>,
    /// Spans [x0, x1] shaded grey across the chart, with the legend entry `shade_label`.
    pub shade_x: Vec<(f64, f64)>,
    /// Legend entry of the shaded spans.
    pub shade_label: String,
    /// x positions marked by a vertical line.
    pub vlines: Vec<f64>,
    /// Same scale on both axes (top views).
    pub equal_aspect: bool,
    /// Fixed x range (default: the data's, padded).
    pub x_range: Option<(f64, f64)>,
    /// Fixed y range (default: the data's, padded).
    pub y_range: Option<(f64, f64)>,
    /// Upper limit of the y range (a diverged episode would flatten the others).
    pub y_max: Option<f64>,
    /// Room added above the data for the legend, as a fraction of the y range.
    pub headroom: f64,
    /// Where the legend goes.
    pub legend: Legend,
}

/// Where a panel's legend goes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Legend {
    /// Upper right (leave room with [`Panel::headroom`]).
    #[default]
    UpperRight,
    /// Middle right.
    MiddleRight,
}

/// A figure: panels on a grid of `columns` columns, `panel_size` pixels each.
#[derive(Debug, Clone)]
pub struct Figure {
    /// Caption across the top.
    pub caption: String,
    /// The charts, row by row.
    pub panels: Vec<Panel>,
    /// Columns of the grid.
    pub columns: usize,
    /// Size of one panel [px].
    pub panel_size: (u32, u32),
}

/// Colour `i` of the palette (colour-blind friendly, Okabe–Ito).
pub fn color(i: usize) -> RGBColor {
    const P: [RGBColor; 8] = [
        RGBColor(0, 114, 178),
        RGBColor(213, 94, 0),
        RGBColor(0, 158, 115),
        RGBColor(204, 121, 167),
        RGBColor(230, 159, 0),
        RGBColor(86, 180, 233),
        RGBColor(120, 120, 120),
        RGBColor(0, 0, 0),
    ];
    P[i % P.len()]
}

const FONT: &str = "sans-serif";

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // the embedded font parses: a failure would be a broken build, seen by every test
        let _ = plotters::style::register_font(
            FONT,
            FontStyle::Normal,
            include_bytes!("../assets/DejaVuSans.ttf"),
        );
    });
}

impl Figure {
    /// Writes `<stem>.png` and `<stem>.svg`, each atomically (drawn into a temporary file
    /// beside it, then renamed).
    pub fn write(&self, stem: &Path) -> Result<(), EvalError> {
        register_font();
        let rows = self.panels.len().div_ceil(self.columns.max(1)) as u32;
        let cols = self.columns.max(1) as u32;
        let caption_h = 40;
        let size = (
            self.panel_size.0 * cols,
            self.panel_size.1 * rows + caption_h,
        );
        let name = stem
            .file_name()
            .map_or("figure".into(), |n| n.to_string_lossy().to_string());
        let tmp = |ext: &str| stem.with_file_name(format!(".{name}.partial.{ext}"));
        let (png, svg) = (stem.with_extension("png"), stem.with_extension("svg"));
        let (png_tmp, svg_tmp) = (tmp("png"), tmp("svg"));
        {
            let root = BitMapBackend::new(&png_tmp, size).into_drawing_area();
            self.draw(&root, caption_h)
                .map_err(|e| EvalError::file(&png, e))?;
            root.present().map_err(|e| EvalError::file(&png, e))?;
        }
        {
            let root = SVGBackend::new(&svg_tmp, size).into_drawing_area();
            self.draw(&root, caption_h)
                .map_err(|e| EvalError::file(&svg, e))?;
            root.present().map_err(|e| EvalError::file(&svg, e))?;
        }
        for (from, to) in [(png_tmp, png), (svg_tmp, svg)] {
            std::fs::rename(&from, &to).map_err(|e| EvalError::file(&to, e))?;
        }
        Ok(())
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        caption_h: u32,
    ) -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let (top, body) = root.split_vertically(caption_h);
        top.titled(&self.caption, (FONT, 22))
            .map_err(|e| e.to_string())?;
        let rows = self.panels.len().div_ceil(self.columns.max(1));
        let areas = body.split_evenly((rows, self.columns.max(1)));
        for (panel, area) in self.panels.iter().zip(areas.iter()) {
            draw_panel(panel, area).map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

fn bounds(panel: &Panel) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for s in &panel.series {
        for &(x, y) in &s.points {
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
        for &(x, lo, hi) in &s.band {
            if x.is_finite() && lo.is_finite() && hi.is_finite() {
                y0 = y0.min(lo);
                y1 = y1.max(hi);
            }
        }
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let pad = |a: f64, b: f64| {
        let d = (b - a).abs().max(1e-6) * 0.05;
        (a - d, b + d)
    };
    let (mut xr, mut yr) = (pad(x0, x1), pad(y0, y1));
    if let Some(r) = panel.x_range {
        xr = r;
    }
    if let Some(r) = panel.y_range {
        yr = r;
    }
    if let Some(m) = panel.y_max {
        yr.1 = yr.1.min(m);
    }
    yr.1 += panel.headroom * (yr.1 - yr.0);
    if panel.equal_aspect {
        // the larger span on both axes, the data centred (the headroom kept above)
        let (cx, cy) = ((xr.0 + xr.1) / 2.0, (yr.0 + yr.1) / 2.0);
        let h = (xr.1 - xr.0).max(yr.1 - yr.0) / 2.0;
        xr = (cx - h, cx + h);
        yr = (cy - h, cy + h);
    }
    (xr, yr)
}

fn draw_panel<DB: DrawingBackend>(
    panel: &Panel,
    area: &DrawingArea<DB, Shift>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let ((x0, x1), (y0, y1)) = bounds(panel);
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, (FONT, 17))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(62)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(&panel.x_label)
        .y_desc(&panel.y_label)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15))
        .light_line_style(RGBColor(246, 246, 246))
        .max_light_lines(2)
        .draw()?;
    let grey = RGBColor(150, 150, 150);
    for (k, &(a, b)) in panel.shade_x.iter().enumerate() {
        let r = chart.draw_series(std::iter::once(Rectangle::new(
            [(a.max(x0), y0), (b.min(x1), y1)],
            grey.mix(0.18).filled(),
        )))?;
        if k == 0 && !panel.shade_label.is_empty() {
            r.label(&panel.shade_label).legend(move |(x, y)| {
                Rectangle::new([(x, y - 6), (x + 18, y + 6)], grey.mix(0.3).filled())
            });
        }
    }
    for &v in &panel.vlines {
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(v, y0), (v, y1)],
            BLACK.stroke_width(1),
        )))?;
    }
    for s in &panel.series {
        let c = color(s.color);
        if !s.band.is_empty() {
            let mut poly: Vec<(f64, f64)> = s.band.iter().map(|&(x, lo, _)| (x, lo)).collect();
            poly.extend(s.band.iter().rev().map(|&(x, _, hi)| (x, hi)));
            chart.draw_series(std::iter::once(Polygon::new(poly, c.mix(0.15).filled())))?;
        }
        let style = c.stroke_width(2);
        let drawn = if s.dashed {
            chart.draw_series(DashedLineSeries::new(s.points.iter().copied(), 8, 5, style))?
        } else {
            chart.draw_series(LineSeries::new(s.points.iter().copied(), style))?
        };
        if !s.name.is_empty() {
            let dashed = s.dashed;
            drawn.label(&s.name).legend(move |(x, y)| {
                // 18 px of line; a dashed series shows it as two dashes with a gap
                let (end, start) = if dashed { (7, 11) } else { (9, 9) };
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(0, 0), (end, 0)], c.stroke_width(2))
                    + PathElement::new(vec![(start, 0), (18, 0)], c.stroke_width(2))
            });
        }
        if s.markers {
            chart.draw_series(
                s.points
                    .iter()
                    .map(|&(x, y)| Circle::new((x, y), 3, c.filled())),
            )?;
        }
    }
    chart
        .configure_series_labels()
        .label_font((FONT, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(200, 200, 200))
        .position(match panel.legend {
            Legend::UpperRight => SeriesLabelPosition::UpperRight,
            Legend::MiddleRight => SeriesLabelPosition::MiddleRight,
        })
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_figure_is_written_as_png_and_svg_with_its_text() {
        let dir = std::env::temp_dir().join(format!("sama-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut s = Series::line("sama", 0, vec![(0.0, 1.0), (1.0, 0.5), (2.0, 0.25)]);
        s.band = vec![(0.0, 0.9, 1.1), (1.0, 0.4, 0.6), (2.0, 0.2, 0.3)];
        s.markers = true;
        let mut d = Series::line("reference", 7, vec![(0.0, 0.0), (2.0, 1.0)]);
        d.dashed = true;
        let fig = Figure {
            caption: "probe".into(),
            panels: vec![Panel {
                title: "APE".into(),
                x_label: "demonstrations".into(),
                y_label: "APE [m]".into(),
                series: vec![s, d],
                shade_x: vec![(0.5, 1.5)],
                shade_label: "wind".into(),
                vlines: vec![1.0],
                ..Panel::default()
            }],
            columns: 1,
            panel_size: (400, 300),
        };
        fig.write(&dir.join("probe")).unwrap();
        let png = std::fs::read(dir.join("probe.png")).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let svg = std::fs::read_to_string(dir.join("probe.svg")).unwrap();
        assert!(svg.contains("APE [m]") && svg.contains("demonstrations"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
