//! Signals of a recorded bag paired by header stamp ([`read_paired`]) and fed to a [`Welch`]
//! estimator, streaming.
//! Works on any rosbag2 MCAP bag with `geometry_msgs/msg/WrenchStamped` topics.

use std::collections::BTreeMap;

use super::welch::{Spectra, Welch, MAX_NPERSEG};
use mountsim_bag::bag::{Bag, BagError, FileSummary, ReadMode, RUN_METADATA};
use mountsim_bag::msg::schema::WRENCH_STAMPED;
use mountsim_bag::msg::topic::{MOUNT_FORCE, TOTAL_FORCE};
use mountsim_bag::msg::WrenchStamped;
use mountsim_model::config::{Component, Config, Signal as ExcitationSignal};
use mountsim_model::linear::LinearModel;
use mountsim_model::sensor::{Location, Sensor};

/// One scalar signal in a bag: a component of the WrenchStamped messages on a topic, optionally only
/// those with a given frame_id (the per-mount messages share `/mount/force`).
#[derive(Debug, Clone, PartialEq)]
pub struct Signal {
    pub topic: String,
    pub frame_id: Option<String>,
    pub component: Component,
}

impl Signal {
    /// What `mount` (`total` or a mount's name) transmits as `component` on `topic` (by default
    /// /mount/total_force for `total`, else /mount/force with the mount's frame_id), and the sensor
    /// the exact model reads for it.
    pub fn transmitted(mount: &str, component: Component, topic: Option<&str>) -> (Signal, Sensor) {
        let total = mount == "total";
        let signal = Signal {
            topic: topic
                .map(str::to_string)
                .unwrap_or_else(|| if total { TOTAL_FORCE } else { MOUNT_FORCE }.to_string()),
            frame_id: (!total).then(|| mount.to_string()),
            component,
        };
        let location = match total {
            true => Location::Total,
            false => Location::Mount(mount.to_string()),
        };
        (
            signal,
            Sensor {
                location,
                component,
            },
        )
    }

    fn matches(&self, topic: &str, frame_id: &str) -> bool {
        topic == self.topic && self.frame_id.as_deref().is_none_or(|f| f == frame_id)
    }
}

/// What the bag gave.
#[derive(Debug, Clone)]
pub struct BagSpectra {
    pub spectra: Spectra,
    pub rate_hz: f64,
    /// Samples paired (or output samples, without an input).
    pub samples: u64,
    /// Stamp steps that differ from the first one (gaps, duplicates).
    pub irregular_steps: u64,
    /// The configuration embedded by mountsim, if the bag has one.
    pub config: Option<Config>,
    /// What each file's pass saw (with [`ReadMode::SkipDamaged`], what it skipped).
    pub files: Vec<FileSummary>,
    /// What the reader should know about the estimate (e.g. a chirp the record cuts short).
    pub warnings: Vec<String>,
}

/// Why a band cannot be read from a bag's spectrum.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BandError {
    #[error("need 0 ≤ F0 < F1")]
    Order,
    #[error("beyond the bag's Nyquist frequency, {nyquist_hz} Hz (sampled at {rate_hz} Hz)")]
    BeyondNyquist { nyquist_hz: f64, rate_hz: f64 },
    /// Widen the band, or take longer segments for finer lines.
    #[error("holds no frequency of the spectrum (its lines are {spacing_hz} Hz apart)")]
    Empty { spacing_hz: f64 },
}

/// The lines of a bag's spectrum inside a band.
#[derive(Debug, Clone)]
pub struct InBand {
    /// `[from, to]`, Hz.
    pub band: [f64; 2],
    /// The lines' indices in the [`Spectra`].
    pub lines: Vec<usize>,
    pub frequencies_hz: Vec<f64>,
    /// |H1| with an input; else the output's amplitude spectral density √PSD.
    pub magnitude: Vec<f64>,
}

impl BagSpectra {
    /// The lines within `band` (by default 1 Hz to Nyquist); `with_input` reads |H1|, else the
    /// output's √PSD.
    pub fn in_band(&self, band: Option<[f64; 2]>, with_input: bool) -> Result<InBand, BandError> {
        let s = &self.spectra;
        let nyquist_hz = 0.5 * self.rate_hz;
        let [f0, f1] = band.unwrap_or([1.0, nyquist_hz]);
        if !(f0.is_finite() && f1.is_finite() && 0.0 <= f0 && f0 < f1) {
            return Err(BandError::Order);
        }
        if f1 > nyquist_hz {
            return Err(BandError::BeyondNyquist {
                nyquist_hz,
                rate_hz: self.rate_hz,
            });
        }
        let lines = super::lines_in(&s.frequencies_hz, f0, f1);
        if lines.is_empty() {
            let spacing_hz = match s.frequencies_hz[..] {
                [a, b, ..] => b - a,
                _ => self.rate_hz,
            };
            return Err(BandError::Empty { spacing_hz });
        }
        let magnitude = lines
            .iter()
            .map(|&k| match with_input {
                true => s.h1[k].norm(),
                false => s.output_psd[k].sqrt(),
            })
            .collect();
        Ok(InBand {
            band: [f0, f1],
            frequencies_hz: lines.iter().map(|&k| s.frequencies_hz[k]).collect(),
            lines,
            magnitude,
        })
    }
}

/// Why a bag could not be analysed.
#[derive(Debug, thiserror::Error)]
pub enum FftError {
    #[error(transparent)]
    Bag(#[from] BagError),
    #[error("{0}")]
    Signals(String),
}

/// The largest magnitude a sample may have: a segment's FFT sums up to `MAX_NPERSEG` of them and
/// squares the sum, which must stay finite (f64 reaches 1.8e308). No physical force is near it.
pub const MAX_ANALYSABLE: f64 = 1e150;

/// Pending samples waiting for their partner are bounded: two signals whose stamps never meet
/// are an error, not a memory leak.
const MAX_PENDING: usize = 1 << 20;

/// Pairs `input` and `output` by stamp and averages `nperseg`-sample segments. Without `input`, only
/// the output's spectrum is meaningful.
pub fn welch_from_bag(
    bag: &Bag,
    input: Option<&Signal>,
    output: &Signal,
    nperseg: usize,
    mode: ReadMode,
) -> Result<BagSpectra, FftError> {
    if !(16..=MAX_NPERSEG).contains(&nperseg) {
        return Err(FftError::Signals(format!(
            "{nperseg} samples per segment: must be 16 to {MAX_NPERSEG}"
        )));
    }
    // Buffers are sized by the segment: refuse one longer than the bag's signal before allocating.
    let recorded = bag.info.as_ref().and_then(|info| {
        info.topics_with_message_count
            .iter()
            .find(|t| t.topic_metadata.name == output.topic)
            .map(|t| t.message_count)
    });
    if let Some(count) = recorded.filter(|&c| (c as usize) < nperseg) {
        return Err(FftError::Signals(format!(
            "{} holds {count} messages (metadata.yaml): fewer than one segment of {nperseg}",
            output.topic
        )));
    }
    let mut welch = Welch::new(nperseg);
    let read = read_paired(bag, input, output, mode, |_, u, y| welch.push(u, y))?;
    if welch.segments() == 0 {
        return Err(FftError::Signals(format!(
            "{} samples: fewer than one segment of {nperseg}",
            read.samples
        )));
    }
    welch.finish();
    let mut warnings = read.warnings;
    if let Some(config) = &read.config {
        warnings.extend(uncovered_sweeps(config, read.samples as f64 / read.rate_hz));
    }
    let spectra = welch.spectra(read.rate_hz);
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !(finite(&spectra.output_psd)
        && finite(&spectra.coherence)
        && spectra
            .h1
            .iter()
            .all(|h| h.re.is_finite() && h.im.is_finite()))
    {
        // Every sample was bounded; a spectrum that is still not finite is a bug, never a result.
        return Err(FftError::Signals(format!(
            "the spectrum of {} is not finite although every sample is within ±{MAX_ANALYSABLE:e}",
            output.topic
        )));
    }
    Ok(BagSpectra {
        spectra,
        rate_hz: read.rate_hz,
        samples: read.samples,
        irregular_steps: read.irregular_steps,
        config: read.config,
        files: read.files,
        warnings,
    })
}

/// Every message of `bag` to `visit`. The visitor's own error ends the pass (as
/// `BagError::Stopped` inside the reader) and is returned as itself, never confused with the
/// bag's.
pub(crate) fn visit_messages<E: From<BagError>>(
    bag: &Bag,
    mode: ReadMode,
    mut visit: impl FnMut(&mountsim_bag::bag::reader::MessageRef<'_>) -> Result<(), E>,
) -> Result<Vec<FileSummary>, E> {
    let mut failure: Option<E> = None;
    let summaries = bag.for_each_message_in(mode, |m| {
        visit(&m).map_err(|e| {
            failure = Some(e);
            BagError::Stopped
        })
    });
    match failure {
        Some(failure) => Err(failure),
        None => Ok(summaries?),
    }
}

/// What [`read_paired`] read besides the samples it handed on.
#[derive(Debug, Clone)]
pub struct PairedRead {
    /// Samples paired (or output samples, without an input).
    pub samples: u64,
    /// From the first stamp step.
    pub rate_hz: f64,
    /// Stamp steps that differ from the first one (gaps, duplicates).
    pub irregular_steps: u64,
    /// The configuration embedded by mountsim, if the bag has one that parses.
    pub config: Option<Config>,
    /// What each file's pass saw (with [`ReadMode::SkipDamaged`], what it skipped).
    pub files: Vec<FileSummary>,
    /// An embedded configuration that does not parse, for one.
    pub warnings: Vec<String>,
}

/// Streams the samples of `output` through a bag, each paired by header stamp with `input`'s
/// sample of the same stamp (0 without an input), to `each(stamp_ns, u, y)` in the order they
/// pair. A value that is not finite or beyond [`MAX_ANALYSABLE`] is refused by its message; so
/// are messages of another type, stamps that never pair, and fewer than two samples.
pub fn read_paired(
    bag: &Bag,
    input: Option<&Signal>,
    output: &Signal,
    mode: ReadMode,
    mut each: impl FnMut(u64, f64, f64),
) -> Result<PairedRead, FftError> {
    let mut pending_u: BTreeMap<u64, f64> = BTreeMap::new();
    let mut pending_y: BTreeMap<u64, f64> = BTreeMap::new();
    let mut samples = 0u64;
    let mut first_step: Option<u64> = None;
    let mut last_stamp: Option<u64> = None;
    let mut irregular = 0u64;
    let mut seen_output = false;
    // Messages of each signal so far: a bad value is named by its index.
    let (mut input_messages, mut output_messages) = (0u64, 0u64);

    let mut backwards: Option<(u64, u64, u64)> = None;
    let mut push = |stamp: u64, u: f64, y: f64| {
        if let Some(last) = last_stamp {
            if stamp < last && backwards.is_none() {
                backwards = Some((samples, stamp, last));
            }
            let step = stamp.wrapping_sub(last);
            match first_step {
                None => first_step = Some(step),
                Some(s) if s != step => irregular += 1,
                _ => {}
            }
        }
        last_stamp = Some(stamp);
        each(stamp, u, y);
        samples += 1;
    };

    let summaries = visit_messages(bag, mode, |m| -> Result<(), FftError> {
        let is_input = input.is_some_and(|s| s.topic == m.topic());
        let is_output = output.topic == m.topic();
        if !(is_input || is_output) {
            return Ok(());
        }
        if m.type_name() != WRENCH_STAMPED || m.channel.message_encoding != "cdr" {
            return Err(FftError::Signals(format!(
                "{}: type {} ({}), expected {WRENCH_STAMPED} (cdr)",
                m.topic(),
                m.type_name(),
                m.channel.message_encoding
            )));
        }
        let msg = WrenchStamped::decode_cdr(m.data).map_err(|e| {
            FftError::Signals(format!("{} at log time {} ns: {e}", m.topic(), m.log_time))
        })?;
        let stamp = msg.stamp_ns();
        let value = |signal: &Signal, index: u64| {
            let v = msg.wrench[signal.component.index()];
            analysable(v).map_err(|why| {
                FftError::Signals(format!(
                    "{} message {index} (stamp {stamp} ns, log time {} ns): {} is {v}: {why}",
                    m.topic(),
                    m.log_time,
                    signal.component
                ))
            })
        };
        if let Some(s) = input.filter(|s| s.matches(m.topic(), &msg.frame_id)) {
            let u = value(s, input_messages)?;
            input_messages += 1;
            match pending_y.remove(&stamp) {
                Some(y) => push(stamp, u, y),
                None => {
                    pending_u.insert(stamp, u);
                }
            }
        }
        if output.matches(m.topic(), &msg.frame_id) {
            seen_output = true;
            let y = value(output, output_messages)?;
            output_messages += 1;
            match input {
                None => push(stamp, 0.0, y),
                Some(_) => match pending_u.remove(&stamp) {
                    Some(u) => push(stamp, u, y),
                    None => {
                        pending_y.insert(stamp, y);
                    }
                },
            }
        }
        if pending_u.len().max(pending_y.len()) > MAX_PENDING {
            return Err(FftError::Signals(
                "the input and output stamps do not line up (over a million unmatched samples)"
                    .into(),
            ));
        }
        Ok(())
    })?;
    if !seen_output {
        let frame = output
            .frame_id
            .as_deref()
            .map(|f| format!(" with frame_id `{f}`"))
            .unwrap_or_default();
        return Err(FftError::Signals(format!(
            "no {} messages on {}{frame}",
            WRENCH_STAMPED, output.topic
        )));
    }
    if let Some((index, stamp, last)) = backwards {
        // Messages logged out of time order: a spectrum of them would be of another signal (it
        // used to fail on "need 0 ≤ F0 < F1", naming nothing).
        return Err(FftError::Signals(format!(
            "{}: sample {index} is stamped {stamp} ns, before the one read before it ({last} ns): \
             the messages are not logged in time order",
            output.topic
        )));
    }
    let step = first_step.ok_or_else(|| FftError::Signals("fewer than two samples".into()))?;
    if step == 0 {
        return Err(FftError::Signals(
            "samples share one stamp: no sample rate".into(),
        ));
    }
    let (config, mut warnings) = embedded_config(&summaries);
    // A stamp that pairs with nothing (one flipped bit in it, a message lost on one topic) is a
    // sample left out: said, never silent (#33: 9 999 of 10 000 pairs analysed, exit 0).
    if !(pending_u.is_empty() && pending_y.is_empty()) {
        let first = pending_u
            .keys()
            .chain(pending_y.keys())
            .min()
            .copied()
            .unwrap_or(0);
        warnings.push(format!(
            "{} input and {} output samples had no sample of the same stamp on the other topic \
             and were left out (the first stamped {first} ns)",
            pending_u.len(),
            pending_y.len()
        ));
    }
    Ok(PairedRead {
        samples,
        rate_hz: 1e9 / step as f64,
        irregular_steps: irregular,
        config,
        files: summaries,
        warnings,
    })
}

/// `v`, or why no analysis may take it: not finite, or beyond [`MAX_ANALYSABLE`].
fn analysable(v: f64) -> Result<f64, String> {
    if !v.is_finite() {
        Err("a spectrum of it would be meaningless".to_string())
    } else if v.abs() > MAX_ANALYSABLE {
        Err(format!(
            "beyond ±{MAX_ANALYSABLE:e}, where its spectrum overflows"
        ))
    } else {
        Ok(v)
    }
}

/// One topic's messages of one frame_id, in the order recorded.
#[derive(Debug, Clone, Default)]
pub struct FrameSeries {
    pub topic: String,
    pub frame_id: String,
    /// Header stamps, ns.
    pub stamps_ns: Vec<u64>,
    /// Force (N) then torque (N·m), as the messages carry them.
    pub wrenches: Vec<[f64; 6]>,
}

/// Every `geometry_msgs/msg/WrenchStamped` message of a bag ([`read_wrenches`]).
#[derive(Debug, Clone)]
pub struct WrenchSeries {
    /// By topic, then frame_id, in the order each first appears.
    pub series: Vec<FrameSeries>,
    /// The configuration embedded by mountsim, if the bag has one that parses.
    pub config: Option<Config>,
    pub files: Vec<FileSummary>,
    /// An embedded configuration that does not parse, for one.
    pub warnings: Vec<String>,
}

/// The most messages [`read_wrenches`] holds in memory (56 bytes each: 5.6 GB): a larger bag
/// is read by topic with [`read_paired`], streaming.
pub const MAX_SERIES_MESSAGES: u64 = 100_000_000;

/// Reads every WrenchStamped message of `bag` into memory, by topic and frame_id. A value that is
/// not finite or beyond [`MAX_ANALYSABLE`] is refused by its message, as the spectra refuse it.
pub fn read_wrenches(bag: &Bag, mode: ReadMode) -> Result<WrenchSeries, FftError> {
    let mut series: Vec<FrameSeries> = Vec::new();
    let mut messages = 0u64;
    let files = visit_messages(bag, mode, |m| -> Result<(), FftError> {
        // Topics of other types are left out.
        if m.type_name() != WRENCH_STAMPED || m.channel.message_encoding != "cdr" {
            return Ok(());
        }
        messages += 1;
        if messages > MAX_SERIES_MESSAGES {
            return Err(FftError::Signals(format!(
                "more than {MAX_SERIES_MESSAGES} WrenchStamped messages: too many to hold in \
                 memory; analyse the bag by topic (fft) instead"
            )));
        }
        let msg = WrenchStamped::decode_cdr(m.data).map_err(|e| {
            FftError::Signals(format!("{} at log time {} ns: {e}", m.topic(), m.log_time))
        })?;
        let at = match series
            .iter()
            .position(|s| s.topic == m.topic() && s.frame_id == msg.frame_id)
        {
            Some(at) => at,
            None => {
                series.push(FrameSeries {
                    topic: m.topic().to_string(),
                    frame_id: msg.frame_id.to_string(),
                    ..FrameSeries::default()
                });
                series.len() - 1
            }
        };
        let s = &mut series[at];
        for (c, v) in msg.wrench.iter().enumerate() {
            analysable(*v).map_err(|why| {
                FftError::Signals(format!(
                    "{} message {} (frame_id `{}`, stamp {} ns): {} is {v}: {why}",
                    m.topic(),
                    s.stamps_ns.len(),
                    msg.frame_id,
                    msg.stamp_ns(),
                    Component::ALL[c]
                ))
            })?;
        }
        s.stamps_ns.push(msg.stamp_ns());
        s.wrenches.push(msg.wrench);
        Ok(())
    })?;
    let (config, warnings) = embedded_config(&files);
    Ok(WrenchSeries {
        series,
        config,
        files,
        warnings,
    })
}

/// The configuration mountsim embedded in the bag's first file, if any, or why it does not parse.
fn embedded_config(files: &[FileSummary]) -> (Option<Config>, Vec<String>) {
    let yaml = files
        .first()
        .and_then(|s| s.metadata.get(RUN_METADATA))
        .and_then(|run| run.get("config"));
    match yaml.map(|text| LinearModel::config_from_yaml(text, "the bag's embedded configuration")) {
        Some(Ok(config)) => (Some(config), Vec::new()),
        Some(Err(e)) => (None, vec![format!("no model overlay: {e}")]),
        None => (None, Vec::new()),
    }
}

/// Sweeping excitations of `config` that the analysed `seconds` cut short: the response above the
/// frequency they reached is not excited in the record.
fn uncovered_sweeps(config: &Config, seconds: f64) -> Vec<String> {
    config
        .excitation
        .iter()
        .filter_map(|e| match &e.signal {
            ExcitationSignal::Chirp {
                f0_hz,
                f1_hz,
                duration_s,
                ..
            } if *duration_s > seconds => {
                let reached = f0_hz + (f1_hz - f0_hz) * seconds / duration_s;
                Some(format!(
                    "the {} chirp of {f0_hz}–{f1_hz} Hz over {duration_s} s reaches only \
                     {reached:.0} Hz in the {seconds:.3} s analysed: above it the estimate is not excited",
                    e.component
                ))
            }
            ExcitationSignal::MotorRunup { duration_s, .. } if *duration_s > seconds => Some(format!(
                "the {} run-up lasts {duration_s} s, the record {seconds:.3} s: its last orders are not in the record",
                e.component
            )),
            _ => None,
        })
        .collect()
}

/// What the exact model says a recorded response is: the ZOH response of `config` at `rate_hz`
/// from `input` to `sensor` at `frequencies_hz` (magnitudes), times the load cell's low-pass where
/// `topic` is what a mount's load cell read (`/mount/force` of a mount with a `sensor:`). Returns
/// the magnitudes and whether the load cell is in them.
pub fn exact_response(
    config: &Config,
    rate_hz: f64,
    input: &mountsim_model::config::Input,
    sensor: &mountsim_model::sensor::Sensor,
    topic: &str,
    frequencies_hz: &[f64],
) -> Result<(Vec<f64>, bool), mountsim_model::linear::LinearError> {
    let exact = mountsim_plant::engine::linear::DiscreteModel::new(
        &mountsim_model::linear::LinearModel::new(config),
        rate_hz,
    )?
    .frf(input, sensor, frequencies_hz)?;
    let cell = match &sensor.location {
        mountsim_model::sensor::Location::Mount(name)
            if topic == mountsim_bag::msg::topic::MOUNT_FORCE =>
        {
            config
                .mounts
                .iter()
                .position(|m| &m.name == name && m.sensor.is_some())
        }
        _ => None,
    };
    let cells = mountsim_plant::rig::LoadCells::new(config);
    let gain = |f: f64| cell.map_or(1.0, |i| cells.gain(i, f, rate_hz));
    let magnitude = exact
        .iter()
        .zip(frequencies_hz)
        .map(|(h, f)| h.norm() * gain(*f))
        .collect();
    Ok((magnitude, cell.is_some()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Complex;

    /// Lines every 10 Hz to Nyquist (100 Hz at 200 Hz), |H1| = the frequency, PSD = 4.
    fn spectra() -> BagSpectra {
        let frequencies_hz: Vec<f64> = (0..=10).map(|k| 10.0 * k as f64).collect();
        BagSpectra {
            spectra: Spectra {
                h1: frequencies_hz
                    .iter()
                    .map(|&f| Complex::new(0.0, f))
                    .collect(),
                coherence: vec![1.0; 11],
                output_psd: vec![4.0; 11],
                frequencies_hz,
                segments: 3,
            },
            rate_hz: 200.0,
            samples: 600,
            irregular_steps: 0,
            config: None,
            files: Vec::new(),
            warnings: Vec::new(),
        }
    }

    #[test]
    fn a_band_reads_its_lines_or_says_why_it_cannot() {
        let s = spectra();
        let h1 = s.in_band(Some([15.0, 40.0]), true).unwrap();
        assert_eq!(h1.lines, [2, 3, 4]);
        assert_eq!(h1.magnitude, [20.0, 30.0, 40.0]);
        let psd = s.in_band(None, false).unwrap();
        assert_eq!(psd.band, [1.0, 100.0]);
        assert_eq!(
            psd.lines.len(),
            10,
            "1 Hz to Nyquist leaves out the 0 Hz line"
        );
        assert!(psd.magnitude.iter().all(|&m| m == 2.0), "√PSD");
        assert_eq!(
            s.in_band(Some([40.0, 15.0]), true).unwrap_err(),
            BandError::Order
        );
        assert_eq!(
            s.in_band(Some([f64::NAN, 15.0]), true).unwrap_err(),
            BandError::Order
        );
        assert!(matches!(
            s.in_band(Some([50.0, 100.5]), true),
            Err(BandError::BeyondNyquist {
                nyquist_hz: 100.0,
                ..
            })
        ));
        assert_eq!(
            s.in_band(Some([11.0, 19.0]), true).unwrap_err(),
            BandError::Empty { spacing_hz: 10.0 }
        );
    }
}
