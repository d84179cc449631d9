//! Magnitude plots in dB over frequency, PNG or SVG by the file's extension.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// One labelled curve: frequencies in Hz (or the figure's x quantity), magnitudes in dB.
#[derive(Debug, Clone)]
pub struct Curve {
    pub label: String,
    pub frequencies_hz: Vec<f64>,
    pub magnitude_db: Vec<f64>,
    /// Dashed curves mark references (e.g. the analytic FRF under a measured one).
    pub dashed: bool,
    /// Palette index; by default the curve's position in the figure.
    pub color: Option<usize>,
}

impl Curve {
    /// A solid curve of magnitudes in dB over frequencies in Hz.
    pub fn new(
        label: impl Into<String>,
        frequencies_hz: Vec<f64>,
        magnitude_db: Vec<f64>,
    ) -> Curve {
        Curve {
            label: label.into(),
            frequencies_hz,
            magnitude_db,
            dashed: false,
            color: None,
        }
    }

    /// Drawn dashed (a reference under a measured curve).
    pub fn dashed(mut self) -> Curve {
        self.dashed = true;
        self
    }

    /// Drawn in palette colour `index` (so a measured curve and its reference match).
    pub fn color(mut self, index: usize) -> Curve {
        self.color = Some(index);
        self
    }
}

/// What a figure shows.
#[derive(Debug, Clone)]
pub struct Figure {
    pub title: String,
    /// The x axis; `None` is frequency in Hz.
    pub x_label: Option<String>,
    /// E.g. `|F_z / T_x| (dB re 1 N/N·m)`.
    pub y_label: String,
    pub curves: Vec<Curve>,
    /// Frequency on a logarithmic axis (values ≤ 0 are left out).
    pub log_x: bool,
}

/// Figures stacked top to bottom in one file (e.g. storage and loss factor over one axis).
#[derive(Debug, Clone)]
pub struct Panels(pub Vec<Figure>);

impl Panels {
    /// Writes the panels to `path` (`.png` or `.svg`), 1200 px wide, 500 px per panel.
    pub fn write(&self, path: &Path) -> Result<(), PlotError> {
        write_drawing_sized(self, path, (1200, 500 * self.0.len().max(1) as u32))
    }
}

impl Drawing for Panels {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawError>
    where
        DB::ErrorType: 'static,
    {
        for (figure, area) in self.0.iter().zip(root.split_evenly((self.0.len(), 1))) {
            figure.draw(&area)?;
        }
        Ok(())
    }
}

/// Why a plot could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("{path}: the plot format is taken from the extension, which must be .png or .svg")]
    Format { path: String },
    #[error("{path}: no such directory to write the plot into")]
    Directory { path: String },
    #[error("{path}: nothing to plot")]
    Empty { path: String },
    #[error("{path}: {source}")]
    Draw {
        path: String,
        #[source]
        source: BackendError,
    },
}

/// A plotters backend's own error (its type differs per backend: bitmap, SVG).
pub type BackendError = Box<dyn std::error::Error + Send + Sync>;

/// Why a drawing failed, before it is tied to the file it was for.
#[derive(Debug)]
enum DrawError {
    /// No finite point to draw.
    Empty,
    Backend(BackendError),
}

impl<E: std::error::Error + Send + Sync + 'static> From<DrawingAreaErrorKind<E>> for DrawError {
    fn from(e: DrawingAreaErrorKind<E>) -> DrawError {
        DrawError::Backend(Box::new(e))
    }
}

static FONT: Once = Once::new();

/// Plotters renders text with a font we ship, so plots look the same on every machine.
fn register_font() {
    FONT.call_once(|| {
        let bytes = include_bytes!("../../../../assets/fonts/DejaVuSans.ttf");
        // A failure leaves text unrendered but the plot valid; the font is fixed at build time.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, bytes);
    });
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

/// Something drawn on a plotters drawing area, whatever the backend.
trait Drawing {
    /// Draws on `root`, already filled white; [`render`] presents it.
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawError>
    where
        DB::ErrorType: 'static;
}

/// Fills `root` white, draws `drawing` on it and presents it.
fn render<DB: DrawingBackend>(
    drawing: &impl Drawing,
    root: DrawingArea<DB, plotters::coord::Shift>,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    drawing.draw(&root)?;
    Ok(root.present()?)
}

/// The plot format `path` names by its extension: `png` or `svg`.
fn format_of(path: &Path) -> Option<&'static str> {
    match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
        "png" => Some("png"),
        "svg" => Some("svg"),
        _ => None,
    }
}

/// Whether a plot can be written to `path`: a `.png` or `.svg` name in a directory that exists.
/// A command checks before its work, so that a mistyped name fails at once.
pub fn check_path(path: &Path) -> Result<(), PlotError> {
    let name = path.display().to_string();
    if format_of(path).is_none() {
        return Err(PlotError::Format { path: name });
    }
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() && !dir.is_dir() => {
            Err(PlotError::Directory { path: name })
        }
        _ => Ok(()),
    }
}

/// Writes a drawing to `path`, PNG or SVG by its extension, 1200 × 700 px.
fn write_drawing(drawing: &impl Drawing, path: &Path) -> Result<(), PlotError> {
    write_drawing_sized(drawing, path, (1200, 700))
}

/// Writes a drawing to `path`, PNG or SVG by its extension, `size` px.
fn write_drawing_sized(
    drawing: &impl Drawing,
    path: &Path,
    size: (u32, u32),
) -> Result<(), PlotError> {
    let name = path.display().to_string();
    register_font();
    let result = match format_of(path) {
        Some("png") => render(drawing, BitMapBackend::new(path, size).into_drawing_area()),
        Some("svg") => render(drawing, SVGBackend::new(path, size).into_drawing_area()),
        _ => return Err(PlotError::Format { path: name }),
    };
    result.map_err(|e| match e {
        DrawError::Empty => PlotError::Empty { path: name },
        DrawError::Backend(source) => PlotError::Draw { path: name, source },
    })
}

impl Figure {
    /// Writes the figure to `path` (`.png` or `.svg`).
    pub fn write(&self, path: &Path) -> Result<(), PlotError> {
        write_drawing(self, path)
    }
}

impl Figure {
    /// The x coordinate a frequency is drawn at: itself, or its log10 on a log axis.
    fn x_of(&self, f: f64) -> f64 {
        if self.log_x {
            if f > 0.0 {
                f.log10()
            } else {
                f64::NAN
            }
        } else {
            f
        }
    }
}

impl Drawing for Figure {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawError>
    where
        DB::ErrorType: 'static,
    {
        let points = self.curves.iter().flat_map(|c| {
            c.frequencies_hz
                .iter()
                .map(|f| self.x_of(*f))
                .zip(c.magnitude_db.iter().copied())
        });
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for (x, y) in points {
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
        if x0 > x1 {
            return Err(DrawError::Empty);
        }
        if x1 - x0 < 1e-9 {
            x1 = x0 + 1.0;
        }
        // 5 % of the span, and something around a flat curve (a loss factor of 0.05 needs less
        // than a decibel curve's 1 dB).
        let margin = ((y1 - y0) * 0.05)
            .max(0.01 * y0.abs().max(y1.abs()))
            .max(1e-12);
        let (y0, y1) = (y0 - margin, y1 + margin);

        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, ("sans-serif", 26))
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        // On a log axis the coordinate is log10 f; its labels name the frequency.
        let hz = |x: &f64| {
            let f = 10f64.powf(*x);
            if f >= 100.0 {
                format!("{f:.0}")
            } else if f >= 10.0 {
                format!("{f:.1}")
            } else {
                format!("{f:.2}")
            }
        };
        let plain = |x: &f64| format!("{x:.1}");
        chart
            .configure_mesh()
            .x_label_formatter(if self.log_x { &hz } else { &plain })
            .x_desc(self.x_label.as_deref().unwrap_or("Frequency (Hz)"))
            .y_desc(&self.y_label)
            .label_style(("sans-serif", 16))
            .axis_desc_style(("sans-serif", 18))
            .draw()?;
        for (i, curve) in self.curves.iter().enumerate() {
            let color = PALETTE[curve.color.unwrap_or(i) % PALETTE.len()];
            let data: Vec<(f64, f64)> = curve
                .frequencies_hz
                .iter()
                .map(|f| self.x_of(*f))
                .zip(curve.magnitude_db.iter().copied())
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            // A measured curve is broad and light, its reference thin and dashed on top, so both
            // stay visible where they agree.
            let series = if curve.dashed {
                chart.draw_series(DashedLineSeries::new(data, 7, 5, color.stroke_width(2)))
            } else {
                chart.draw_series(LineSeries::new(data, color.mix(0.55).stroke_width(4)))
            };
            let dashed = curve.dashed;
            series?.label(curve.label.clone()).legend(move |(x, y)| {
                if dashed {
                    // A short dash marks the reference curves in the legend.
                    PathElement::new(vec![(x, y), (x + 9, y)], color.stroke_width(2))
                } else {
                    PathElement::new(vec![(x, y), (x + 24, y)], color.mix(0.55).stroke_width(4))
                }
            });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(("sans-serif", 16))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
        Ok(())
    }
}

/// Values over a grid of two parameters, as coloured cells with a colour scale.
#[derive(Debug, Clone)]
pub struct HeatMap {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// What the colour means, with its unit.
    pub value_label: String,
    pub xs: Vec<f64>,
    pub ys: Vec<f64>,
    /// `values[iy][ix]`; non-finite cells are drawn grey.
    pub values: Vec<Vec<f64>>,
    /// Lines drawn over the cells in white (x in `frequencies_hz`, y in `magnitude_db`), each
    /// labelled at its last point inside the map: e.g. a Campbell diagram's orders and modes.
    pub overlay: Vec<Curve>,
}

/// A perceptually ordered blue → yellow ramp for t in [0, 1].
fn ramp(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64| (a + (b - a) * t) as u8;
    RGBColor(lerp(48.0, 253.0), lerp(18.0, 231.0), lerp(120.0, 37.0))
}

impl HeatMap {
    pub fn write(&self, path: &Path) -> Result<(), PlotError> {
        write_drawing(self, path)
    }
}

/// Edges of the cells centred on `centres` (which must be sorted).
fn cell_edges(centres: &[f64]) -> Vec<f64> {
    let n = centres.len();
    if n == 1 {
        return vec![centres[0] - 0.5, centres[0] + 0.5];
    }
    let mut edges = Vec::with_capacity(n + 1);
    edges.push(centres[0] - 0.5 * (centres[1] - centres[0]));
    for w in centres.windows(2) {
        edges.push(0.5 * (w[0] + w[1]));
    }
    edges.push(centres[n - 1] + 0.5 * (centres[n - 1] - centres[n - 2]));
    edges
}

impl Drawing for HeatMap {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawError>
    where
        DB::ErrorType: 'static,
    {
        if self.xs.is_empty() || self.ys.is_empty() {
            return Err(DrawError::Empty);
        }
        let finite: Vec<f64> = self
            .values
            .iter()
            .flatten()
            .copied()
            .filter(|v| v.is_finite())
            .collect();
        let lo = finite.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let span = if hi > lo { hi - lo } else { 1.0 };
        let (xe, ye) = (cell_edges(&self.xs), cell_edges(&self.ys));
        let (plot, scale) = root.split_horizontally(1050);
        let mut chart = ChartBuilder::on(&plot)
            .caption(&self.title, ("sans-serif", 24))
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(xe[0]..xe[xe.len() - 1], ye[0]..ye[ye.len() - 1])?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .label_style(("sans-serif", 16))
            .axis_desc_style(("sans-serif", 18))
            .draw()?;
        let cells = self
            .values
            .iter()
            .enumerate()
            .flat_map(|(iy, row)| row.iter().enumerate().map(move |(ix, v)| (ix, iy, *v)));
        chart.draw_series(cells.map(|(ix, iy, v)| {
            let color = if v.is_finite() {
                ramp((v - lo) / span)
            } else {
                RGBColor(200, 200, 200)
            };
            Rectangle::new([(xe[ix], ye[iy]), (xe[ix + 1], ye[iy + 1])], color.filled())
        }))?;
        let (x_range, y_range) = (xe[0]..=xe[xe.len() - 1], ye[0]..=ye[ye.len() - 1]);
        for line in &self.overlay {
            // Each segment in 256 steps, so that a line from beyond the map is drawn inside it.
            let vertices: Vec<(f64, f64)> = line
                .frequencies_hz
                .iter()
                .zip(&line.magnitude_db)
                .map(|(x, y)| (*x, *y))
                .collect();
            let points: Vec<(f64, f64)> = vertices
                .windows(2)
                .flat_map(|w| {
                    let ((x0, y0), (x1, y1)) = (w[0], w[1]);
                    (0..=256).map(move |i| {
                        let f = i as f64 / 256.0;
                        (x0 + f * (x1 - x0), y0 + f * (y1 - y0))
                    })
                })
                .filter(|(x, y)| x_range.contains(x) && y_range.contains(y))
                .collect();
            // Thin, so that a ridge of the data under a line stays visible.
            let style = ShapeStyle::from(&WHITE).stroke_width(1);
            chart.draw_series(LineSeries::new(points.iter().copied(), style))?;
            if let Some(&end) = points.last() {
                // Left of and above its end, inside the map.
                let anchor = Pos::new(HPos::Right, VPos::Bottom);
                let font = ("sans-serif", 14).into_font().color(&WHITE).pos(anchor);
                chart.draw_series(std::iter::once(Text::new(line.label.clone(), end, font)))?;
            }
        }
        // The colour scale, labelled at both ends.
        let mut bar = ChartBuilder::on(&scale)
            .margin_top(60)
            .margin_bottom(65)
            .margin_right(10)
            .y_label_area_size(0)
            .right_y_label_area_size(70)
            .build_cartesian_2d(0.0..1.0, lo..lo + span)?;
        bar.configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_desc(&self.value_label)
            .label_style(("sans-serif", 14))
            .draw()?;
        let steps = 64;
        bar.draw_series((0..steps).map(|i| {
            let (a, b) = (i as f64 / steps as f64, (i + 1) as f64 / steps as f64);
            Rectangle::new(
                [(0.0, lo + a * span), (1.0, lo + b * span)],
                ramp(a).filled(),
            )
        }))?;
        Ok(())
    }
}
