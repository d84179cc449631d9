//! Run-ups as NVH engineers read them: a waterfall (short-time spectra against shaft speed), and
//! order cuts (one motor order's amplitude against speed) beside the exact model's order
//! response.
//!
//! Order cuts are the angle-domain Fourier coefficient evaluated on the time samples (the
//! time-variant DFT of Blough): over a window of `R` shaft revolutions centred on θ_c,
//!
//!   c = Σ w(θ_n) (y_n − ȳ) e^{−i2π·o·θ_n} Δθ_n,   amplitude = 2|c| / Σ w(θ_n) Δθ_n,
//!
//! with θ_n the shaft's revolutions at sample n, Δθ_n = speed·Δt, a Hann window w over the R
//! revolutions and ȳ the window's weighted mean. It is what resampling to the shaft angle and a
//! DFT over R revolutions compute, without the interpolation: the kernel follows the shaft
//! exactly. The order resolution is 1/R (orders 2/R apart are separated by the Hann main lobe);
//! windows overlap by half.
//!
//! The waterfall is a short-time spectrum in time: Hann segments of `fs / resolution` samples,
//! overlapping by half, each scaled so that a sine reads its amplitude, and placed at the speed
//! of its centre.
//!
//! The shaft is the run-up the bag's own configuration drove (`motor_runup`), so its angle is
//! exact; t = 0 is the first recorded sample (tick 0).

use std::f64::consts::PI;

use nalgebra::Complex;
use serde::{Deserialize, Serialize};

use mountsim_model::config::{Config, Excitation, Input, Signal};
use mountsim_model::linear::LinearError;
use mountsim_model::sensor::Sensor;
use mountsim_plant::excitation::{runup_revolutions, runup_speed};

/// The shaft of a configured run-up (`motor_runup`): a linear speed ramp from its first speed,
/// starting at t = 0 (tick 0).
#[derive(Debug, Clone, PartialEq)]
pub struct Runup {
    /// The wrench component the run-up drives.
    pub input: Input,
    /// From, to; rpm.
    pub speed_rpm: [f64; 2],
    /// s.
    pub duration_s: f64,
    /// (order, amplitude in the input's unit).
    pub orders: Vec<(f64, f64)>,
}

/// Why an order cut cannot be taken.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OrderError {
    /// No shaft speed to track against.
    #[error("no speed information: {0}")]
    NoSpeed(String),
    #[error("the shaft's message {index}: {reason}")]
    BadShaft { index: usize, reason: String },
    #[error("order {order}: must be a positive number")]
    BadOrder { order: f64 },
    #[error(
        "order {order} is at or above the Nyquist frequency ({nyquist_hz} Hz) for the whole run: \
         at its lowest speed, {lowest_rpm} rpm, it is at {lowest_hz} Hz"
    )]
    AboveNyquist {
        order: f64,
        nyquist_hz: f64,
        lowest_rpm: f64,
        lowest_hz: f64,
    },
    #[error(
        "the shaft's messages span {first_s:.3} to {last_s:.3} s from the signal's first sample, \
         the signal 0 to {signal_s:.3} s: they do not overlap (two clocks?)"
    )]
    ShaftElsewhere {
        first_s: f64,
        last_s: f64,
        signal_s: f64,
    },
    #[error("{revolutions} revolutions per window: must be a finite number > 0")]
    BadWindow { revolutions: f64 },
    #[error(
        "the run-up covers {covered:.2} revolutions in the record: fewer than one window of \
         {revolutions}"
    )]
    TooShort { covered: f64, revolutions: f64 },
    #[error(
        "{revolutions} revolutions per window hold {cycles:.3} cycles of order {order}: a window \
         must hold at least one (at least {least} revolutions)",
        cycles = order * revolutions,
        least = 1.0 / order
    )]
    WindowShorterThanOrder { order: f64, revolutions: f64 },
    #[error(
        "the run holds {rpm} rpm from start to end: a waterfall against speed needs a run-up \
         (an order cut of it is the order's steady response)"
    )]
    ConstantSpeed { rpm: f64 },
    #[error(
        "a resolution of {resolution_hz} Hz: must be between {finest_hz:.3} Hz (one segment over \
         the whole run-up) and {coarsest_hz} Hz (16 samples per segment)"
    )]
    BadResolution {
        resolution_hz: f64,
        finest_hz: f64,
        coarsest_hz: f64,
    },
    #[error("the sample rate {rate_hz} Hz: must be a finite number > 0")]
    BadRate { rate_hz: f64 },
    #[error("sample {index} is {value}: an order cut of it would be meaningless")]
    NotFinite { index: usize, value: f64 },
    #[error(transparent)]
    Model(#[from] LinearError),
}

impl Runup {
    /// The configuration's run-up: its one `motor_runup` excitation term on the drive unit.
    pub fn of(config: &Config) -> Result<Runup, OrderError> {
        let mut runups = config
            .excitation
            .iter()
            .filter_map(|e: &Excitation| match &e.signal {
                Signal::MotorRunup {
                    speed_rpm,
                    duration_s,
                    orders,
                } if e.component.actuator.is_none() => Some(Runup {
                    input: e.component.clone(),
                    speed_rpm: *speed_rpm,
                    duration_s: *duration_s,
                    orders: orders.iter().map(|o| (o.order, o.amplitude)).collect(),
                }),
                _ => None,
            });
        match (runups.next(), runups.next()) {
            (Some(runup), None) => Ok(runup),
            (None, _) => Err(OrderError::NoSpeed(format!(
                "{} has no motor_runup excitation on the drive unit",
                config.name
            ))),
            (Some(_), Some(_)) => Err(OrderError::NoSpeed(format!(
                "{} has more than one motor_runup excitation: which shaft is meant?",
                config.name
            ))),
        }
    }

    fn rev_per_s(&self) -> [f64; 2] {
        [self.speed_rpm[0] / 60.0, self.speed_rpm[1] / 60.0]
    }

    /// Shaft revolutions at `t` s.
    pub fn revolutions(&self, t: f64) -> f64 {
        runup_revolutions(self.rev_per_s(), self.duration_s, t)
    }

    /// Shaft speed at `t` s, rpm.
    pub fn speed_rpm(&self, t: f64) -> f64 {
        60.0 * runup_speed(self.rev_per_s(), self.duration_s, t)
    }

    /// The amplitude the run-up drives `order` with (0: not one of its orders).
    pub fn amplitude_of(&self, order: f64) -> f64 {
        self.orders
            .iter()
            .filter(|(o, _)| *o == order)
            .map(|(_, a)| a)
            .sum()
    }
}

/// A shaft's angle against time: the configured run-up's exact ramp, or one measured in the bag.
#[derive(Debug, Clone, PartialEq)]
pub enum Shaft {
    Ramp(Runup),
    Measured(MeasuredShaft),
}

/// A shaft's revolutions and speed at message times (s from the first analysed sample),
/// interpolated linearly between them.
#[derive(Debug, Clone, PartialEq)]
pub struct MeasuredShaft {
    /// Ascending.
    pub time_s: Vec<f64>,
    /// Strictly ascending: the shaft turns one way.
    pub revolutions: Vec<f64>,
    /// > 0.
    pub speed_rpm: Vec<f64>,
}

impl MeasuredShaft {
    /// From messages `(t s, angle rad, speed rad/s)` in time order: the angle where every
    /// message has one (wrapped or unwrapped; the whole turns between two messages from their
    /// speeds where both give one, else the nearest half turn; the speed from the angle's
    /// differences where a message gives none), else the speed integrated (trapezoidal).
    pub fn new(messages: &[(f64, Option<f64>, Option<f64>)]) -> Result<MeasuredShaft, OrderError> {
        let bad = |index: usize, why: &str| OrderError::BadShaft {
            index,
            reason: why.to_string(),
        };
        if messages.len() < 2 {
            return Err(bad(messages.len(), "fewer than two shaft messages"));
        }
        let time_s: Vec<f64> = messages.iter().map(|m| m.0).collect();
        for (i, w) in time_s.windows(2).enumerate() {
            if w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater) {
                return Err(bad(i + 1, "its stamp does not follow the one before"));
            }
        }
        let turn = 2.0 * PI;
        let finite = |v: Option<f64>| v.filter(|x| x.is_finite());
        let revolutions: Vec<f64> = if messages.iter().all(|m| finite(m.1).is_some()) {
            let mut unwrapped: Vec<f64> = Vec::with_capacity(messages.len());
            let mut before: Option<&(f64, Option<f64>, Option<f64>)> = None;
            for m in messages {
                let angle = m.1.unwrap_or_default();
                let total = match (unwrapped.last(), before) {
                    (Some(total), Some(b)) => {
                        let step = (angle - b.1.unwrap_or_default()) / turn;
                        // The whole turns between two messages: those the speeds say it made
                        // (a shaft sampled at 15 Hz turns several between them, and an encoder's
                        // unwrapped angle already holds them), else the nearest half turn.
                        let turns = match (finite(b.2), finite(m.2)) {
                            (Some(va), Some(vb)) => {
                                let expected = 0.5 * (va + vb) / turn * (m.0 - b.0);
                                (expected - step).round()
                            }
                            _ => -(step + 0.5).floor(),
                        };
                        total + step + turns
                    }
                    _ => 0.0,
                };
                before = Some(m);
                unwrapped.push(total);
            }
            unwrapped
        } else {
            let mut revs = vec![0.0];
            for (i, w) in messages.windows(2).enumerate() {
                let (Some(a), Some(b)) = (finite(w[0].2), finite(w[1].2)) else {
                    return Err(bad(
                        i,
                        "neither an angle on every message nor a finite speed",
                    ));
                };
                revs.push(revs[i] + 0.5 * (a + b) / turn * (w[1].0 - w[0].0));
            }
            revs
        };
        let speed_rpm: Vec<f64> = (0..messages.len())
            .map(|i| match finite(messages[i].2) {
                Some(v) => 60.0 * v / turn,
                None => {
                    let (a, b) = (i.saturating_sub(1), (i + 1).min(messages.len() - 1));
                    60.0 * (revolutions[b] - revolutions[a]) / (time_s[b] - time_s[a])
                }
            })
            .collect();
        for i in 1..messages.len() {
            if revolutions[i].partial_cmp(&revolutions[i - 1]) != Some(std::cmp::Ordering::Greater)
            {
                return Err(bad(i, "the shaft stands or turns backwards"));
            }
        }
        if let Some(i) = speed_rpm
            .iter()
            .position(|v| v.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater))
        {
            return Err(bad(i, "its speed is not positive"));
        }
        Ok(MeasuredShaft {
            time_s,
            revolutions,
            speed_rpm,
        })
    }

    /// `values` (one per message) interpolated linearly at `t`, clamped to the ends.
    fn at(&self, values: &[f64], t: f64) -> f64 {
        interpolate(&self.time_s, values, t)
    }
}

/// `ys` over ascending `xs` (at least two), linearly at `x`, clamped to the ends.
fn interpolate(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    let i = xs.partition_point(|&v| v <= x).clamp(1, xs.len() - 1);
    let f = ((x - xs[i - 1]) / (xs[i] - xs[i - 1])).clamp(0.0, 1.0);
    ys[i - 1] + f * (ys[i] - ys[i - 1])
}

impl Shaft {
    /// Revolutions at `t` s.
    pub fn revolutions(&self, t: f64) -> f64 {
        match self {
            Shaft::Ramp(r) => r.revolutions(t),
            Shaft::Measured(m) => m.at(&m.revolutions, t),
        }
    }

    /// Speed at `t` s, rpm.
    pub fn speed_rpm(&self, t: f64) -> f64 {
        match self {
            Shaft::Ramp(r) => r.speed_rpm(t),
            Shaft::Measured(m) => m.at(&m.speed_rpm, t),
        }
    }

    /// The time at which the shaft has turned `revolutions`.
    pub fn time_at(&self, revolutions: f64) -> f64 {
        match self {
            Shaft::Ramp(r) => time_at(r, revolutions),
            Shaft::Measured(m) => interpolate(&m.revolutions, &m.time_s, revolutions),
        }
    }

    /// `[first, last]` s the shaft is known over.
    pub fn span_s(&self) -> [f64; 2] {
        match self {
            Shaft::Ramp(r) => [0.0, r.duration_s],
            Shaft::Measured(m) => [m.time_s[0], m.time_s[m.time_s.len() - 1]],
        }
    }

    /// The lowest and highest speed, rpm.
    pub fn speed_range_rpm(&self) -> [f64; 2] {
        match self {
            Shaft::Ramp(r) => [
                r.speed_rpm[0].min(r.speed_rpm[1]),
                r.speed_rpm[0].max(r.speed_rpm[1]),
            ],
            Shaft::Measured(m) => m
                .speed_rpm
                .iter()
                .fold([f64::INFINITY, f64::NEG_INFINITY], |[a, b], &v| {
                    [a.min(v), b.max(v)]
                }),
        }
    }

    /// Whether the speed stays within 0.1 % of one value: a stationary tone, not a run-up.
    pub fn is_constant_speed(&self) -> bool {
        let [lo, hi] = self.speed_range_rpm();
        hi - lo <= 1e-3 * hi
    }
}

/// One order's amplitude and phase against shaft speed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct OrderCut {
    pub order: f64,
    /// Shaft revolutions per window (the order resolution is 1/this).
    pub revolutions: f64,
    /// Window centres: s into the run-up.
    pub time_s: Vec<f64>,
    /// The shaft speed at each centre, rpm.
    pub speed_rpm: Vec<f64>,
    /// order × speed / 60, Hz.
    pub frequency_hz: Vec<f64>,
    /// The speed span each window covers, rpm: the cut's speed resolution there.
    pub speed_span_rpm: Vec<f64>,
    /// Amplitude of the order, in the signal's unit.
    pub amplitude: Vec<f64>,
    /// Phase against sin(2π·order·revolutions), degrees.
    pub phase_deg: Vec<f64>,
}

/// The order cut of `order` in `samples` (sample n at n / `rate_hz` s into the run-up), with
/// windows of `revolutions` shaft revolutions overlapping by half, over the run-up's duration.
/// Windows whose order frequency reaches the Nyquist frequency are left out.
pub fn order_cut(
    samples: &[f64],
    rate_hz: f64,
    shaft: &Shaft,
    order: f64,
    revolutions: f64,
) -> Result<OrderCut, OrderError> {
    if !(order.is_finite() && order > 0.0) {
        return Err(OrderError::BadOrder { order });
    }
    if !(revolutions.is_finite() && revolutions > 0.0) {
        return Err(OrderError::BadWindow { revolutions });
    }
    // Less than a cycle of the order is no measure of it (`--revolutions 0.001` passed "within
    // 400 dB" of the exact model; 1e-9 computed for 45 s).
    if order * revolutions < 1.0 {
        return Err(OrderError::WindowShorterThanOrder { order, revolutions });
    }
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(OrderError::BadRate { rate_hz });
    }
    all_finite(samples)?;
    let nyquist_hz = 0.5 * rate_hz;
    let [lowest_rpm, _] = shaft.speed_range_rpm();
    if order * lowest_rpm / 60.0 >= nyquist_hz {
        return Err(OrderError::AboveNyquist {
            order,
            nyquist_hz,
            lowest_rpm,
            lowest_hz: order * lowest_rpm / 60.0,
        });
    }
    // The samples the shaft is known over, and its angle at each.
    let (first, end) = sample_span(samples.len(), rate_hz, shaft);
    let time = |n: usize| n as f64 / rate_hz;
    let theta: Vec<f64> = (first..end).map(|n| shaft.revolutions(time(n))).collect();
    let start = theta.first().copied().unwrap_or(0.0);
    let covered = theta.last().copied().unwrap_or(0.0) - start;
    if covered < revolutions {
        return Err(OrderError::TooShort {
            covered,
            revolutions,
        });
    }

    let mut cut = OrderCut {
        order,
        revolutions,
        time_s: Vec::new(),
        speed_rpm: Vec::new(),
        frequency_hz: Vec::new(),
        speed_span_rpm: Vec::new(),
        amplitude: Vec::new(),
        phase_deg: Vec::new(),
    };
    let half = 0.5 * revolutions;
    let mut from = start;
    while from + revolutions <= start + covered {
        let centre = from + half;
        let lo = theta.partition_point(|&th| th < from);
        let hi = theta.partition_point(|&th| th <= from + revolutions);
        // Σ w·y·K·Δθ less the window's weighted mean times Σ w·K·Δθ: a static force (the
        // weight the mounts carry, 10⁵ times a high order's amplitude) leaks nothing.
        let (mut sum, mut leak, mut mean, mut weight) =
            (Complex::new(0.0, 0.0), Complex::new(0.0, 0.0), 0.0, 0.0);
        for (i, &th) in theta.iter().enumerate().take(hi).skip(lo) {
            let n = first + i;
            let w = 0.5 * (1.0 - (2.0 * PI * (th - from) / revolutions).cos());
            let w = w * shaft.speed_rpm(time(n)) / 60.0 / rate_hz;
            let kernel = Complex::from_polar(1.0, -2.0 * PI * order * th);
            sum += kernel * (w * samples[n]);
            leak += kernel * w;
            mean += w * samples[n];
            weight += w;
        }
        let sum = sum - leak * (mean / weight.max(f64::MIN_POSITIVE));
        let t = shaft.time_at(centre);
        let speed = shaft.speed_rpm(t);
        let frequency = order * speed / 60.0;
        if frequency < nyquist_hz && weight > 0.0 {
            // y = a·sin(2πoθ + φ) gives c = (a/2i)·e^{iφ}·Σ wΔθ.
            let c = sum * 2.0 / weight;
            let span = shaft.speed_rpm(shaft.time_at(from + revolutions))
                - shaft.speed_rpm(shaft.time_at(from));
            cut.time_s.push(t);
            cut.speed_rpm.push(speed);
            cut.frequency_hz.push(frequency);
            cut.speed_span_rpm.push(span.abs());
            cut.amplitude.push(c.norm());
            cut.phase_deg.push((c * Complex::i()).arg().to_degrees());
        }
        from += half;
    }
    Ok(cut)
}

/// Refuses the first sample that is not a number: a NaN in is an error, never a NaN out.
fn all_finite(samples: &[f64]) -> Result<(), OrderError> {
    match samples.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        Some((index, &value)) => Err(OrderError::NotFinite { index, value }),
        None => Ok(()),
    }
}

/// The samples `[first, end)` of a record of `len` at `rate_hz` that lie where `shaft` is known.
fn sample_span(len: usize, rate_hz: f64, shaft: &Shaft) -> (usize, usize) {
    let [from, to] = shaft.span_s();
    let first = (from * rate_hz).ceil().max(0.0) as usize;
    let end = len.min((to * rate_hz).floor() as usize + 1);
    (first.min(end), end)
}

/// The time at which the shaft has turned `revolutions` (the run-up's angle is a quadratic in t).
fn time_at(runup: &Runup, revolutions: f64) -> f64 {
    let [n0, n1] = runup.rev_per_s();
    let slope = (n1 - n0) / runup.duration_s;
    if slope.abs() < 1e-12 * n0.abs().max(1e-300) {
        return revolutions / n0;
    }
    // n0·t + slope·t²/2 = revolutions, the root with t ≥ 0 (stable form).
    let disc = (n0 * n0 + 2.0 * slope * revolutions).max(0.0);
    2.0 * revolutions / (n0 + disc.sqrt())
}

/// Short-time spectra of a run-up against shaft speed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Waterfall {
    /// Samples per segment (Hann window, overlapping by half).
    pub nperseg: usize,
    /// Line spacing, Hz.
    pub resolution_hz: f64,
    /// Segment centres, s into the run-up.
    pub time_s: Vec<f64>,
    /// The shaft speed at each centre, rpm.
    pub speed_rpm: Vec<f64>,
    pub frequencies_hz: Vec<f64>,
    /// `amplitude[segment][line]`: the amplitude a sine at that line would have, in the signal's
    /// unit.
    pub amplitude: Vec<Vec<f64>>,
}

/// The waterfall of `samples` (sample n at n / `rate_hz` s into the run-up) over the run-up's
/// duration, with lines `resolution_hz` apart.
pub fn waterfall(
    samples: &[f64],
    rate_hz: f64,
    shaft: &Shaft,
    resolution_hz: f64,
) -> Result<Waterfall, OrderError> {
    use rustfft::FftPlanner;
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(OrderError::BadRate { rate_hz });
    }
    if shaft.is_constant_speed() {
        return Err(OrderError::ConstantSpeed {
            rpm: shaft.speed_range_rpm()[0],
        });
    }
    let nperseg = (rate_hz / resolution_hz).round();
    let (first, end) = sample_span(samples.len(), rate_hz, shaft);
    let samples = &samples[..end];
    let available = end - first;
    // From 16 samples per segment to one segment over the whole run-up (a resolution that is
    // not a positive number gives no segment length in that range).
    if !(16.0..=available as f64).contains(&nperseg) {
        return Err(OrderError::BadResolution {
            resolution_hz,
            finest_hz: rate_hz / available.max(1) as f64,
            coarsest_hz: rate_hz / 16.0,
        });
    }
    let nperseg = nperseg as usize;
    all_finite(samples)?;
    let window = super::welch::hann(nperseg);
    let gain = 2.0 / window.iter().sum::<f64>();
    let fft = FftPlanner::new().plan_fft_forward(nperseg);
    let lines = nperseg / 2 + 1;
    let resolution_hz = rate_hz / nperseg as f64;
    let mut buffer = vec![Complex::new(0.0, 0.0); nperseg];
    let mut fall = Waterfall {
        nperseg,
        resolution_hz,
        time_s: Vec::new(),
        speed_rpm: Vec::new(),
        frequencies_hz: (0..lines).map(|k| k as f64 * resolution_hz).collect(),
        amplitude: Vec::new(),
    };
    let hop = nperseg / 2;
    let mut start = first;
    while start + nperseg <= end {
        let segment = &samples[start..start + nperseg];
        // The window's weighted mean: the static load leaks nothing, not even into line 0.
        let mean = segment.iter().zip(&window).map(|(y, w)| y * w).sum::<f64>() * gain / 2.0;
        for ((b, y), w) in buffer.iter_mut().zip(segment).zip(&window) {
            *b = Complex::new((y - mean) * w, 0.0);
        }
        fft.process(&mut buffer);
        let t = (start as f64 + 0.5 * (nperseg - 1) as f64) / rate_hz;
        fall.time_s.push(t);
        fall.speed_rpm.push(shaft.speed_rpm(t));
        fall.amplitude
            .push(buffer[..lines].iter().map(|x| x.norm() * gain).collect());
        start += hop;
    }
    Ok(fall)
}

/// A run-up recorded in a bag: one signal's samples from its first, and the shaft.
#[derive(Debug, Clone)]
pub struct RecordedRunup {
    pub samples: Vec<f64>,
    pub rate_hz: f64,
    pub shaft: Shaft,
    /// The configuration the bag embeds (mountsim's bags): the exact model to compare with.
    pub config: Option<Config>,
    /// Its run-up, when it has one: the input and each order's amplitude.
    pub runup: Option<Runup>,
    /// What each file's pass saw.
    pub files: Vec<mountsim_bag::bag::FileSummary>,
}

/// Where a bag made elsewhere keeps its shaft: `sensor_msgs/msg/JointState` messages on `topic`,
/// the joint named `joint` (or each message's first). The angle is `position` (rad) where every
/// message has one, else `velocity` (rad/s) integrated; their header stamps share the analysed
/// signal's clock.
#[derive(Debug, Clone, PartialEq)]
pub struct ShaftTopic {
    pub topic: String,
    pub joint: Option<String>,
}

/// Reads `output` from `bag` for run-up analysis: every tick must be there (an order cut needs
/// the shaft angle of each sample). The shaft is `shaft_topic`'s, or else the `motor_runup` of
/// the configuration the bag embeds.
pub fn read_runup(
    bag: &mountsim_bag::bag::Bag,
    output: &super::from_bag::Signal,
    shaft_topic: Option<&ShaftTopic>,
    mode: mountsim_bag::bag::ReadMode,
) -> Result<RecordedRunup, RunupReadError> {
    let mut samples = Vec::new();
    let mut first_stamp = None;
    let read = super::from_bag::read_paired(bag, None, output, mode, |stamp, _, y| {
        first_stamp.get_or_insert(stamp);
        samples.push(y)
    })?;
    if read.irregular_steps > 0 {
        return Err(RunupReadError::Gaps {
            irregular: read.irregular_steps,
        });
    }
    let runup = read.config.as_ref().map(Runup::of);
    let shaft = match shaft_topic {
        Some(topic) => Shaft::Measured(read_shaft(bag, topic, first_stamp.unwrap_or(0), mode)?),
        None => match (&read.config, &runup) {
            (Some(_), Some(runup)) => Shaft::Ramp(runup.clone()?),
            _ => {
                return Err(OrderError::NoSpeed(match read.warnings.first() {
                    Some(why) => format!("the bag's configuration does not parse ({why})"),
                    None => "the bag embeds no configuration to take a motor_runup from; name a \
                             shaft topic (sensor_msgs/msg/JointState)"
                        .into(),
                })
                .into())
            }
        },
    };
    if let Shaft::Measured(measured) = &shaft {
        let signal_s = samples.len().saturating_sub(1) as f64 / read.rate_hz;
        let (first, last) = (
            measured.time_s[0],
            measured.time_s[measured.time_s.len() - 1],
        );
        if last < 0.0 || first > signal_s {
            return Err(OrderError::ShaftElsewhere {
                first_s: first,
                last_s: last,
                signal_s,
            }
            .into());
        }
    }
    Ok(RecordedRunup {
        samples,
        rate_hz: read.rate_hz,
        shaft,
        config: read.config,
        runup: runup.and_then(Result::ok),
        files: read.files,
    })
}

/// The shaft from `topic`'s JointState messages, in seconds from `t0_ns`.
fn read_shaft(
    bag: &mountsim_bag::bag::Bag,
    topic: &ShaftTopic,
    t0_ns: u64,
    mode: mountsim_bag::bag::ReadMode,
) -> Result<MeasuredShaft, RunupReadError> {
    use mountsim_bag::msg::schema::JOINT_STATE;
    use mountsim_bag::msg::JointState;
    let mut messages = Vec::new();
    super::from_bag::visit_messages(bag, mode, |m| -> Result<(), RunupReadError> {
        if m.topic() != topic.topic {
            return Ok(());
        }
        let bad = |reason: String| RunupReadError::ShaftMessage {
            topic: topic.topic.clone(),
            index: messages.len(),
            reason,
        };
        if m.type_name() != JOINT_STATE || m.channel.message_encoding != "cdr" {
            return Err(bad(format!(
                "type {} ({}), expected {JOINT_STATE} (cdr)",
                m.type_name(),
                m.channel.message_encoding
            )));
        }
        let msg = JointState::decode_cdr(m.data).map_err(|e| bad(e.to_string()))?;
        let i = match &topic.joint {
            None => 0,
            Some(name) => msg
                .name
                .iter()
                .position(|n| n == name)
                .ok_or_else(|| bad(format!("no joint `{name}` (it names {:?})", msg.name)))?,
        };
        let (position, velocity) = (msg.position.get(i).copied(), msg.velocity.get(i).copied());
        if position.is_none() && velocity.is_none() {
            return Err(bad(format!(
                "joint {i} has neither a position nor a velocity"
            )));
        }
        // The difference in integers first: epoch stamps (1.8e18 ns) lose 256 ns in an f64,
        // which put spurious orders 70 dB down into an encoder's angle (#37).
        let t = (i128::from(msg.stamp.to_ns()) - i128::from(t0_ns)) as f64 * 1e-9;
        messages.push((t, position, velocity));
        Ok(())
    })?;
    if messages.is_empty() {
        return Err(OrderError::NoSpeed(format!("no messages on {}", topic.topic)).into());
    }
    // Messages in stamp order, whatever order they were logged in.
    messages.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(MeasuredShaft::new(&messages)?)
}

impl From<mountsim_bag::bag::BagError> for RunupReadError {
    fn from(e: mountsim_bag::bag::BagError) -> Self {
        RunupReadError::Bag(e.into())
    }
}

/// Why a bag's run-up cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum RunupReadError {
    #[error(transparent)]
    Bag(#[from] super::from_bag::FftError),
    #[error(transparent)]
    Order(#[from] OrderError),
    #[error(
        "{irregular} stamp steps differ from the first: an order cut needs every tick of the run \
         (a bag with gaps, or one recorded with dropped samples)"
    )]
    Gaps { irregular: u64 },
    #[error("{topic} message {index}: {reason}")]
    ShaftMessage {
        topic: String,
        index: usize,
        reason: String,
    },
}

/// What the exact model says `cut` is: the order's amplitude in the run-up times the exact
/// discrete (ZOH at `rate_hz`) response from the run-up's input to `sensor` at each window's order
/// frequency — the steady-state order response, which a slow enough run-up approaches.
pub fn exact_order_cut(
    config: &Config,
    rate_hz: f64,
    runup: &Runup,
    sensor: &Sensor,
    topic: &str,
    cut: &OrderCut,
) -> Result<Vec<f64>, OrderError> {
    let amplitude = runup.amplitude_of(cut.order);
    let (magnitude, _) = super::from_bag::exact_response(
        config,
        rate_hz,
        &runup.input,
        sensor,
        topic,
        &cut.frequency_hz,
    )?;
    Ok(magnitude.iter().map(|m| m * amplitude).collect())
}

/// Run-ups on the exact linear engine, for the tests.
#[cfg(test)]
mod tests_support {
    use super::*;
    use mountsim_model::config::{builtin, Order};
    use mountsim_plant::engine::EngineKind;
    use mountsim_plant::rig::Rig;

    pub fn with_runup(
        name: &str,
        speed_rpm: [f64; 2],
        duration_s: f64,
        orders: &[(f64, f64)],
    ) -> Config {
        let mut config = builtin(name).unwrap().unwrap();
        config.excitation = vec![Excitation {
            component: "torque.x".parse().unwrap(),
            signal: Signal::MotorRunup {
                speed_rpm,
                duration_s,
                orders: orders
                    .iter()
                    .map(|&(order, amplitude)| Order { order, amplitude })
                    .collect(),
            },
        }];
        config
    }

    /// `config` stepped by the exact linear engine for `seconds`: total F_z per tick.
    pub fn total_fz(config: &Config, seconds: f64) -> Vec<f64> {
        let mut rig = Rig::builder(config)
            .engine(EngineKind::Linear, None)
            .build()
            .unwrap();
        let ticks = (seconds * config.simulation.rate_hz) as usize;
        (0..ticks).map(|_| rig.step().unwrap().total[2]).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::tests_support::{total_fz, with_runup};
    use super::*;
    use mountsim_model::config::builtin;
    use mountsim_model::linear::LinearModel;

    use crate::spectrum::to_db as db;

    /// b0 run up from 1500 to 6000 rpm in 8 s on orders 6 and 12: each cut agrees with the exact
    /// model's order response within 1 dB away from ±2 % of each resonance, and order 12's peak
    /// is where 12·rpm/60 meets the mount resonance, within the cut's speed resolution.
    #[test]
    fn a_runup_on_the_linear_engine_agrees_with_the_exact_order_response() {
        let config = with_runup("b0", [1500.0, 6000.0], 8.0, &[(6.0, 10.0), (12.0, 5.0)]);
        let rate = config.simulation.rate_hz;
        let runup = Runup::of(&config).unwrap();
        let y = total_fz(&config, 8.0);
        let sensor: Sensor = "total.force.z".parse().unwrap();
        let modes: Vec<f64> = LinearModel::new(&config)
            .modes()
            .unwrap()
            .iter()
            .map(|m| m.frequency_hz)
            .collect();
        let near_a_mode = |f: f64| modes.iter().any(|m| (f - m).abs() <= 0.02 * m);
        for order in [6.0, 12.0] {
            let cut = order_cut(&y, rate, &Shaft::Ramp(runup.clone()), order, 4.0).unwrap();
            let exact =
                exact_order_cut(&config, rate, &runup, &sensor, "/total/force", &cut).unwrap();
            assert!(cut.amplitude.len() > 100, "{} windows", cut.amplitude.len());
            let mut compared = 0;
            // The first windows hold the start's transient (the run-up starts at full amplitude).
            for k in (0..cut.amplitude.len()).filter(|&k| cut.time_s[k] > 0.5) {
                if near_a_mode(cut.frequency_hz[k]) {
                    continue;
                }
                let error = db(cut.amplitude[k]) - db(exact[k]);
                assert!(
                    error.abs() < 1.0,
                    "order {order} at {:.0} rpm ({:.1} Hz): {:.2} dB from the exact model",
                    cut.speed_rpm[k],
                    cut.frequency_hz[k],
                    error
                );
                compared += 1;
            }
            assert!(compared > 100, "order {order}: {compared} windows compared");
        }
        // Order 12 crosses the mount resonance (the highest peak of b0's F_z in 300–1000 Hz).
        let cut = order_cut(&y, rate, &Shaft::Ramp(runup.clone()), 12.0, 4.0).unwrap();
        let k = (0..cut.amplitude.len())
            .filter(|&k| (300.0..1000.0).contains(&cut.frequency_hz[k]))
            .max_by(|&a, &b| cut.amplitude[a].total_cmp(&cut.amplitude[b]))
            .unwrap();
        let grid: Vec<f64> = (0..=14000).map(|i| 300.0 + 0.05 * i as f64).collect();
        let (exact, _) = super::super::from_bag::exact_response(
            &config,
            rate,
            &runup.input,
            &sensor,
            "/total/force",
            &grid,
        )
        .unwrap();
        let peak = (0..grid.len())
            .max_by(|&a, &b| exact[a].total_cmp(&exact[b]))
            .unwrap();
        let resonance_rpm = 60.0 * grid[peak] / 12.0;
        assert!(
            (cut.speed_rpm[k] - resonance_rpm).abs() <= cut.speed_span_rpm[k],
            "order 12 peaks at {:.0} rpm, the resonance ({:.1} Hz) is met at {resonance_rpm:.0} rpm, \
             the cut resolves {:.0} rpm",
            cut.speed_rpm[k],
            grid[peak],
            cut.speed_span_rpm[k]
        );
    }

    /// At constant speed the "run-up" is a stationary tone: its order cut is flat and equals
    /// |H| times the amplitude at order × rpm / 60.
    #[test]
    fn a_constant_speed_gives_a_flat_cut_equal_to_the_frf() {
        let config = with_runup("b0", [3000.0, 3000.0], 3.0, &[(6.0, 10.0)]);
        let rate = config.simulation.rate_hz;
        let runup = Runup::of(&config).unwrap();
        assert!(Shaft::Ramp(runup.clone()).is_constant_speed());
        let y = total_fz(&config, 3.0);
        let cut = order_cut(&y, rate, &Shaft::Ramp(runup.clone()), 6.0, 10.0).unwrap();
        let sensor: Sensor = "total.force.z".parse().unwrap();
        let exact = exact_order_cut(&config, rate, &runup, &sensor, "/total/force", &cut).unwrap();
        let settled: Vec<usize> = (0..cut.time_s.len())
            .filter(|&k| cut.time_s[k] > 1.0)
            .collect();
        assert!(settled.len() > 10);
        for &k in &settled {
            assert!((cut.frequency_hz[k] - 300.0).abs() < 1e-9);
            let error = db(cut.amplitude[k]) - db(exact[k]);
            assert!(
                error.abs() < 0.01,
                "{:.4} dB at {:.2} s",
                error,
                cut.time_s[k]
            );
        }
    }

    /// A sine of known amplitude and phase on the shaft angle is read back exactly, and a
    /// neighbouring order 2/R away does not leak into it.
    #[test]
    fn a_pure_order_reads_back_its_amplitude_and_phase() {
        let runup = Runup {
            input: "torque.x".parse().unwrap(),
            speed_rpm: [600.0, 3000.0],
            duration_s: 4.0,
            orders: vec![(3.0, 2.0)],
        };
        let rate = 4000.0;
        let y: Vec<f64> = (0..16000)
            .map(|n| {
                let th = runup.revolutions(n as f64 / rate);
                2.0 * (2.0 * PI * 3.0 * th + 0.5).sin() + 7.0 * (2.0 * PI * 4.0 * th).sin()
            })
            .collect();
        let cut = order_cut(&y, rate, &Shaft::Ramp(runup.clone()), 3.0, 4.0).unwrap();
        for k in 0..cut.amplitude.len() {
            assert!(
                (cut.amplitude[k] - 2.0).abs() < 1e-3,
                "{}",
                cut.amplitude[k]
            );
            assert!((cut.phase_deg[k] - 0.5f64.to_degrees()).abs() < 0.05);
        }
        // The speed rises through each window: its span is the speed change over R revolutions.
        assert!(cut.speed_span_rpm.iter().all(|&s| s > 0.0));
        assert!((cut.speed_rpm[0] - runup.speed_rpm(cut.time_s[0])).abs() < 1e-9);
    }

    /// A slow run-up of one pure order: each segment's highest line is the order's frequency
    /// within a line, reading its amplitude within the Hann window's scalloping (1.42 dB).
    #[test]
    fn the_waterfall_reads_an_order_at_its_frequency_and_amplitude() {
        let runup = Runup {
            input: "torque.x".parse().unwrap(),
            speed_rpm: [3000.0, 3600.0],
            duration_s: 4.0,
            orders: vec![(6.0, 3.0)],
        };
        let rate = 4000.0;
        let y: Vec<f64> = (0..16000)
            .map(|n| 50.0 + 3.0 * (2.0 * PI * 6.0 * runup.revolutions(n as f64 / rate)).sin())
            .collect();
        let fall = waterfall(&y, rate, &Shaft::Ramp(runup.clone()), 4.0).unwrap();
        assert_eq!((fall.nperseg, fall.resolution_hz), (1000, 4.0));
        assert_eq!(fall.time_s.len(), 31);
        for (s, spectrum) in fall.amplitude.iter().enumerate() {
            let (k, a) = spectrum
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .unwrap();
            let expected_hz = 6.0 * fall.speed_rpm[s] / 60.0;
            assert!((fall.frequencies_hz[k] - expected_hz).abs() <= 4.0);
            assert!((3.0 * 0.84..=3.0 * 1.001).contains(a), "{a} at segment {s}");
            // The static 50 is removed, not leaked.
            assert!(spectrum[0] < 1e-9, "{}", spectrum[0]);
        }
        let steady = Runup {
            speed_rpm: [3000.0, 3000.0],
            ..runup.clone()
        };
        let e = waterfall(&y, rate, &Shaft::Ramp(steady.clone()), 4.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("3000 rpm from start to end"), "{e}");
        let e = waterfall(&y, rate, &Shaft::Ramp(runup.clone()), 0.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("a resolution of 0 Hz"), "{e}");
        let e = waterfall(&y, rate, &Shaft::Ramp(runup.clone()), 0.01)
            .unwrap_err()
            .to_string();
        assert!(e.contains("a resolution of 0.01 Hz"), "{e}");
    }

    /// A shaft measured at 1 kHz — by its angle (an encoder, wrapped to ±π) or by its speed
    /// alone — gives the order cut the exact ramp gives, within 0.01 dB.
    #[test]
    fn a_measured_shaft_gives_the_ramp_s_cut() {
        let config = with_runup("b0", [1500.0, 6000.0], 4.0, &[(6.0, 10.0)]);
        let rate = config.simulation.rate_hz;
        let runup = Runup::of(&config).unwrap();
        let y = total_fz(&config, 4.0);
        let ramp = order_cut(&y, rate, &Shaft::Ramp(runup.clone()), 6.0, 4.0).unwrap();
        let times: Vec<f64> = (0..=4000).map(|i| i as f64 * 1e-3).collect();
        let angle = |t: f64| {
            let a = 2.0 * PI * runup.revolutions(t);
            (a + PI).rem_euclid(2.0 * PI) - PI
        };
        let speed = |t: f64| 2.0 * PI * runup.speed_rpm(t) / 60.0;
        let by_angle: Vec<_> = times.iter().map(|&t| (t, Some(angle(t)), None)).collect();
        let by_speed: Vec<_> = times.iter().map(|&t| (t, None, Some(speed(t)))).collect();
        for messages in [by_angle, by_speed] {
            let shaft = Shaft::Measured(MeasuredShaft::new(&messages).unwrap());
            let cut = order_cut(&y, rate, &shaft, 6.0, 4.0).unwrap();
            assert_eq!(cut.amplitude.len(), ramp.amplitude.len());
            for k in 0..cut.amplitude.len() {
                let db = crate::spectrum::to_db(cut.amplitude[k] / ramp.amplitude[k]);
                assert!(db.abs() < 0.01, "{db} dB at {} rpm", ramp.speed_rpm[k]);
                assert!((cut.speed_rpm[k] - ramp.speed_rpm[k]).abs() < 0.5);
            }
        }
        // A shaft sampled slowly (JointState at 15 Hz: 1.7 to 6.7 revolutions between messages)
        // is followed by its angle and speed together, wrapped or unwrapped (#33: re-wrapped to
        // half a turn, the cuts read 3e-4 instead of the order's level).
        let slow: Vec<f64> = (0..=60).map(|i| i as f64 / 15.0).collect();
        for unwrapped in [false, true] {
            let messages: Vec<_> = slow
                .iter()
                .map(|&t| {
                    let a = 2.0 * PI * runup.revolutions(t);
                    let a = if unwrapped {
                        a
                    } else {
                        (a + PI).rem_euclid(2.0 * PI) - PI
                    };
                    (t, Some(a), Some(speed(t)))
                })
                .collect();
            let shaft = MeasuredShaft::new(&messages).unwrap();
            for (t, revs) in slow.iter().zip(&shaft.revolutions) {
                let exact = runup.revolutions(*t) - runup.revolutions(0.0);
                assert!((revs - exact).abs() < 1e-9, "{t} s: {revs} for {exact}");
            }
        }
        // What cannot be a shaft is named by its message.
        let err =
            |m: &[(f64, Option<f64>, Option<f64>)]| MeasuredShaft::new(m).unwrap_err().to_string();
        assert!(err(&[(0.0, None, Some(1.0))]).contains("fewer than two"));
        assert!(
            err(&[(0.0, None, Some(1.0)), (0.0, None, Some(1.0))]).contains("message 1: its stamp")
        );
        assert!(err(&[(0.0, None, Some(1.0)), (1.0, None, Some(-5.0))]).contains("message 1"));
        assert!(err(&[(0.0, None, Some(1.0)), (1.0, None, None)]).contains("neither an angle"));
        assert!(err(&[(0.0, None, Some(f64::NAN)), (1.0, None, Some(1.0))]).contains("message 0"));
    }

    #[test]
    fn bad_input_is_named() {
        let runup = Runup {
            input: "torque.x".parse().unwrap(),
            speed_rpm: [1500.0, 6000.0],
            duration_s: 8.0,
            orders: vec![(6.0, 1.0)],
        };
        let y = vec![0.0; 32000];
        let err = |order: f64, revs: f64, y: &[f64]| {
            order_cut(y, 4000.0, &Shaft::Ramp(runup.clone()), order, revs)
                .unwrap_err()
                .to_string()
        };
        // 100 × 1500 rpm = 2500 Hz, above the 2000 Hz Nyquist from the start.
        assert!(err(100.0, 8.0, &y).contains("order 100 is at or above the Nyquist"));
        assert!(err(-1.0, 8.0, &y).contains("order -1"));
        assert!(err(6.0, f64::NAN, &y).contains("revolutions per window"));
        assert!(err(6.0, 8.0, &y[..10]).contains("fewer than one window"));
        let mut nan = y.clone();
        nan[17] = f64::NAN;
        assert!(err(6.0, 8.0, &nan).contains("sample 17 is NaN"));
        let mut config = builtin("b0").unwrap().unwrap();
        config.excitation.clear();
        let e = Runup::of(&config).unwrap_err().to_string();
        assert!(
            e.contains("no speed information") && e.contains("motor_runup"),
            "{e}"
        );
    }
}
