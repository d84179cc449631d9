//! What `mountsim waterfall` reports of a recorded run-up: the waterfall, each order's cut beside
//! the exact model's order response, where each cut peaks, and the model's modes (the lines a
//! Campbell diagram draws across the orders). Computed here, rendered by the binary.

use serde::{Deserialize, Serialize};

use crate::spectrum::from_bag::Signal;
use crate::spectrum::runup::{
    exact_order_cut, order_cut, waterfall, OrderCut, OrderError, RecordedRunup, Waterfall,
};
use mountsim_model::linear::LinearModel;
use mountsim_model::sensor::Sensor;

/// A recorded run-up, analysed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunupReport {
    pub bag: String,
    /// The signal analysed, e.g. `total.force.z`.
    pub output: String,
    /// Of the amplitudes: `N` or `N·m`.
    pub unit: String,
    /// The run-up's input, e.g. `torque.x` (`None`: a bag without mountsim's configuration).
    pub input: Option<String>,
    /// The lowest and highest shaft speed, rpm.
    pub speed_rpm: [f64; 2],
    /// How long the shaft is known, s.
    pub duration_s: f64,
    /// The bag's configuration's undamped modes, Hz, ascending (none without one).
    pub modes_hz: Vec<f64>,
    pub orders: Vec<OrderReport>,
    pub waterfall: Waterfall,
}

/// One order: its cut, the exact model's order response on the same windows, and where the cut
/// peaks.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct OrderReport {
    #[serde(flatten)]
    pub cut: OrderCut,
    /// The order's configured amplitude on the run-up's input (0 when the run-up does not drive
    /// this order).
    pub input_amplitude: f64,
    /// The order's amplitude times the exact (ZOH) response at each window's order frequency
    /// (empty without the bag's configuration).
    pub exact: Vec<f64>,
    /// The largest amplitude of the cut.
    pub peak: Option<OrderPeak>,
    /// The largest |cut − exact| in dB over windows more than 2 % from every mode (the steady
    /// order response holds there), `None` when no window is.
    pub worst_db_off_resonance: Option<f64>,
}

/// Where an order cut peaks.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct OrderPeak {
    pub speed_rpm: f64,
    pub frequency_hz: f64,
    pub amplitude: f64,
    /// The exact model's amplitude there.
    pub exact: Option<f64>,
    /// The cut's speed resolution there (the speed a window spans), rpm.
    pub speed_span_rpm: f64,
}

impl RunupReport {
    /// `orders` of `recorded` (windows of `revolutions`), and its waterfall with lines
    /// `resolution_hz` apart; `sensor` and `signal` name what was read.
    pub fn new(
        bag: &str,
        recorded: &RecordedRunup,
        sensor: &Sensor,
        signal: &Signal,
        orders: &[f64],
        revolutions: f64,
        resolution_hz: f64,
    ) -> Result<RunupReport, OrderError> {
        let (shaft, rate) = (&recorded.shaft, recorded.rate_hz);
        let fall = waterfall(&recorded.samples, rate, shaft, resolution_hz)?;
        let modes_hz: Vec<f64> = match &recorded.config {
            Some(config) => LinearModel::new(config)
                .modes()?
                .iter()
                .map(|m| m.frequency_hz)
                .collect(),
            None => Vec::new(),
        };
        let near_a_mode = |f: f64| modes_hz.iter().any(|m| (f - m).abs() <= 0.02 * m);
        let mut reports = Vec::new();
        for &order in orders {
            let cut = order_cut(&recorded.samples, rate, shaft, order, revolutions)?;
            let (exact, input_amplitude) = match (&recorded.config, &recorded.runup) {
                (Some(config), Some(runup)) => (
                    exact_order_cut(config, rate, runup, sensor, &signal.topic, &cut)?,
                    runup.amplitude_of(order),
                ),
                _ => (Vec::new(), 0.0),
            };
            let peak = (0..cut.amplitude.len())
                .max_by(|&a, &b| cut.amplitude[a].total_cmp(&cut.amplitude[b]))
                .map(|k| OrderPeak {
                    speed_rpm: cut.speed_rpm[k],
                    frequency_hz: cut.frequency_hz[k],
                    amplitude: cut.amplitude[k],
                    exact: exact.get(k).copied(),
                    speed_span_rpm: cut.speed_span_rpm[k],
                });
            let worst = (0..exact.len())
                .filter(|&k| !near_a_mode(cut.frequency_hz[k]) && exact[k] > 0.0)
                .map(|k| crate::spectrum::to_db(cut.amplitude[k] / exact[k]))
                .max_by(|a, b| a.abs().total_cmp(&b.abs()));
            reports.push(OrderReport {
                input_amplitude,
                cut,
                exact,
                peak,
                worst_db_off_resonance: worst,
            });
        }
        let [lo, hi] = shaft.speed_range_rpm();
        Ok(RunupReport {
            bag: bag.to_string(),
            output: sensor.to_string(),
            unit: signal.component.unit().to_string(),
            input: recorded.runup.as_ref().map(|r| r.input.to_string()),
            speed_rpm: [lo, hi],
            duration_s: shaft.span_s()[1] - shaft.span_s()[0],
            modes_hz,
            orders: reports,
            waterfall: fall,
        })
    }
}
