//! Magnitude plots in dB over frequency, PNG or SVG by the file's extension.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

/// One labelled curve: frequencies in Hz, magnitudes in dB.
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
    /// E.g. `|F_z / T_x| (dB re 1 N/N·m)`.
    pub y_label: String,
    pub curves: Vec<Curve>,
}

/// Why a plot could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("{path}: the plot format is taken from the extension, which must be .png or .svg")]
    Format { path: String },
    #[error("{path}: nothing to plot")]
    Empty { path: String },
    #[error("{path}: {message}")]
    Draw { path: String, message: String },
}

static FONT: Once = Once::new();

/// Plotters renders text with a font we ship, so plots look the same on every machine.
fn register_font() {
    FONT.call_once(|| {
        let bytes = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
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

impl Figure {
    /// Writes the figure to `path` (`.png` or `.svg`).
    pub fn write(&self, path: &Path) -> Result<(), PlotError> {
        let name = path.display().to_string();
        let extension = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        let size = (1200, 700);
        let result = match extension.as_deref() {
            Some("png") => {
                register_font();
                self.draw(BitMapBackend::new(path, size).into_drawing_area(), &name)
            }
            Some("svg") => {
                register_font();
                self.draw(SVGBackend::new(path, size).into_drawing_area(), &name)
            }
            _ => return Err(PlotError::Format { path: name }),
        };
        result.map_err(|message| PlotError::Draw {
            path: name,
            message,
        })
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, plotters::coord::Shift>,
        name: &str,
    ) -> Result<(), String>
    where
        DB::ErrorType: 'static,
    {
        let points = self
            .curves
            .iter()
            .flat_map(|c| c.frequencies_hz.iter().zip(&c.magnitude_db));
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for (&x, &y) in points {
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
        if x0 > x1 {
            return Err(PlotError::Empty {
                path: name.to_string(),
            }
            .to_string());
        }
        if x1 - x0 < 1e-9 {
            x1 = x0 + 1.0;
        }
        let margin = ((y1 - y0) * 0.05).max(1.0);
        let (y0, y1) = (y0 - margin, y1 + margin);

        let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(&self.title, ("sans-serif", 26))
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("Frequency (Hz)")
            .y_desc(&self.y_label)
            .label_style(("sans-serif", 16))
            .axis_desc_style(("sans-serif", 18))
            .draw()
            .map_err(err)?;
        for (i, curve) in self.curves.iter().enumerate() {
            let color = PALETTE[curve.color.unwrap_or(i) % PALETTE.len()];
            let data: Vec<(f64, f64)> = curve
                .frequencies_hz
                .iter()
                .copied()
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
            series
                .map_err(err)?
                .label(curve.label.clone())
                .legend(move |(x, y)| {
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
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
        Ok(())
    }
}
