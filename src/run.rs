//! An offline run: step an engine as fast as it goes and record every tick as a bag.
//!
//! Per tick the bag gets one `/mount/force` message per mount (frame_id = mount name), one
//! `/mount/total_force` (frame `base`) and one `/excitation/applied` (frame `drive_unit`), all with the
//! tick's stamp: start + tick × period, exactly. When a mount has a load-cell model, `/mount/force`
//! is what the load cells read and `/mount/force_ideal` (same layout) keeps the ideal wrench.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::bag::{
    BagError, BagWriter, TopicId, EXCITATION_APPLIED, MOUNT_FORCE, MOUNT_FORCE_IDEAL, RUN_METADATA,
    TOTAL_FORCE,
};
use crate::config::Config;
use crate::engine::{BodyMotion, EngineError, EngineKind, Sample};
use crate::model::{BASE_FRAME, DRIVE_UNIT_FRAME};
use crate::rig::control::{ClosedLoop, Controller, LoopCounts};
use crate::rig::Rig;

/// Offline runs start at this stamp (2023-11-14T22:13:20Z) so that the same run gives the same bag.
pub const OFFLINE_EPOCH_NS: u64 = 1_700_000_000_000_000_000;

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error(transparent)]
    Bag(#[from] BagError),
    #[error("{0}")]
    Invalid(String),
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// The requested duration was simulated.
    Completed,
    /// A stop was requested (SIGINT/SIGTERM); the bag was finished properly.
    Interrupted,
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunReport {
    pub ending: Ending,
    pub ticks: u64,
    pub simulated_s: f64,
    pub wall: Duration,
    pub messages: u64,
    pub engine: EngineKind,
    pub substeps: Option<u32>,
    /// Each body's largest motion over the run.
    pub motion: Vec<BodyMotion>,
    /// With a controller in the loop: what became of its commands.
    pub commands: Option<LoopCounts>,
}

impl RunReport {
    /// Simulated seconds per wall-clock second.
    pub fn real_time_factor(&self) -> f64 {
        self.simulated_s / self.wall.as_secs_f64().max(1e-12)
    }
}

/// The recording side of a run: topics of the bag contract and a writer.
pub struct Recorder {
    writer: BagWriter,
    mount_topic: TopicId,
    total_topic: TopicId,
    applied_topic: TopicId,
    /// `/mount/force_ideal`, when the load cells make `/mount/force` differ from it.
    ideal_topic: Option<TopicId>,
    mount_names: Vec<String>,
}

impl Recorder {
    /// Creates the bag for a run of `engine` on `config`: it records the effective configuration
    /// (with the engine's substeps) and the run settings (engine, rate, substeps, then `extra`).
    pub fn create(
        dir: &Path,
        overwrite: bool,
        config: &Config,
        engine: EngineKind,
        substeps: Option<u32>,
        extra: &[(&str, String)],
    ) -> Result<Recorder, BagError> {
        let mut effective = config.clone();
        if let Some(n) = substeps {
            effective.simulation.substeps = n;
        }
        let config = &effective;
        let mut settings = BTreeMap::from([
            ("engine".to_string(), engine.name().to_string()),
            ("rate_hz".to_string(), config.simulation.rate_hz.to_string()),
            (
                "substeps".to_string(),
                substeps.map_or("-".to_string(), |n| n.to_string()),
            ),
        ]);
        settings.extend(extra.iter().map(|(k, v)| (k.to_string(), v.clone())));
        let mut writer = BagWriter::create(dir, overwrite)?;
        let mount_topic = writer.add_topic(MOUNT_FORCE)?;
        let total_topic = writer.add_topic(TOTAL_FORCE)?;
        let applied_topic = writer.add_topic(EXCITATION_APPLIED)?;
        let ideal_topic = if config.has_load_cells() {
            Some(writer.add_topic(MOUNT_FORCE_IDEAL)?)
        } else {
            None
        };
        let mut entries = settings;
        entries.insert("config".into(), config.to_yaml());
        entries.insert("config_name".into(), config.name.clone());
        entries.insert("mountsim_version".into(), env!("CARGO_PKG_VERSION").into());
        writer.add_metadata(RUN_METADATA, entries)?;
        writer.add_metadata(
            "rosbag2",
            BTreeMap::from([("ROS_DISTRO".to_string(), "humble".to_string())]),
        )?;
        Ok(Recorder {
            writer,
            mount_topic,
            total_topic,
            applied_topic,
            ideal_topic,
            mount_names: config.mounts.iter().map(|m| m.name.clone()).collect(),
        })
    }

    /// Writes one tick's messages.
    pub fn record(&mut self, stamp_ns: u64, sample: &Sample) -> Result<(), BagError> {
        for (name, wrench) in self.mount_names.iter().zip(&sample.mounts) {
            self.writer
                .write_wrench(self.mount_topic, stamp_ns, name, wrench)?;
        }
        if let Some(topic) = self.ideal_topic {
            for (name, wrench) in self.mount_names.iter().zip(&sample.ideal) {
                self.writer.write_wrench(topic, stamp_ns, name, wrench)?;
            }
        }
        self.writer
            .write_wrench(self.total_topic, stamp_ns, BASE_FRAME, &sample.total)?;
        self.writer.write_wrench(
            self.applied_topic,
            stamp_ns,
            DRIVE_UNIT_FRAME,
            &sample.applied,
        )
    }

    pub fn message_count(&self) -> u64 {
        self.writer.message_count()
    }

    pub fn finish(self) -> Result<crate::bag::metadata::BagInfo, BagError> {
        self.writer.finish()
    }
}

/// A [`Recorder`] on its own thread, fed through a pool of preallocated blocks of samples: the
/// stepping thread only copies each sample into the current block and hands over full blocks, so
/// recording neither allocates nor does I/O there, and the threads meet once per block, not per tick.
/// When the writer falls behind by the whole pool, `record` waits (offline runs lose nothing); if the
/// writer fails, `record` returns its error.
pub struct RecorderThread {
    /// Wait for a free block (offline) or fail at once (live: the caller must not stall).
    blocking: bool,
    block: Block,
    to_writer: Option<std::sync::mpsc::SyncSender<Block>>,
    free: std::sync::mpsc::Receiver<Block>,
    writer: Option<std::thread::JoinHandle<Result<crate::bag::metadata::BagInfo, BagError>>>,
    /// Metadata records the writer adds just before it finishes the bag (what the run measured).
    closing: std::sync::mpsc::Sender<(String, BTreeMap<String, String>)>,
}

/// Name of the MCAP metadata record holding each body's largest motion over the run
/// (`body: "translation_m,rotation_rad"`), written when the run ends.
pub const MOTION_METADATA: &str = "mountsim_motion";

/// A [`MOTION_METADATA`] record of `motion`.
pub fn motion_record(motion: &[BodyMotion]) -> (String, BTreeMap<String, String>) {
    (
        MOTION_METADATA.to_string(),
        motion
            .iter()
            .map(|m| (m.body.clone(), m.to_record()))
            .collect(),
    )
}

/// Ticks per block handed to the writer (64 ms at 4 kHz).
const BLOCK_TICKS: usize = 256;
/// Blocks in the pool: one second at 4 kHz in flight.
const POOL_BLOCKS: usize = 16;

/// Stamps and samples of consecutive ticks; `len` of them are filled.
struct Block {
    stamps: Vec<u64>,
    samples: Vec<Sample>,
    len: usize,
}

impl Block {
    fn new(mounts: usize) -> Block {
        Block {
            stamps: vec![0; BLOCK_TICKS],
            samples: vec![Sample::new(mounts); BLOCK_TICKS],
            len: 0,
        }
    }
}

impl RecorderThread {
    /// A recorder that makes `record` wait when the writer is a whole pool behind.
    pub fn start(recorder: Recorder, mounts: usize) -> RecorderThread {
        RecorderThread::spawn(recorder, mounts, true)
    }

    /// A recorder whose `record` fails instead of waiting when the writer is a pool behind (a
    /// stalled disk): live runs stop recording then and keep publishing.
    pub fn start_nonblocking(recorder: Recorder, mounts: usize) -> RecorderThread {
        RecorderThread::spawn(recorder, mounts, false)
    }

    fn spawn(mut recorder: Recorder, mounts: usize, blocking: bool) -> RecorderThread {
        let (to_writer, from_ticks) = std::sync::mpsc::sync_channel::<Block>(POOL_BLOCKS);
        let (to_free, free) = std::sync::mpsc::sync_channel::<Block>(POOL_BLOCKS);
        let (closing, closing_records) =
            std::sync::mpsc::channel::<(String, BTreeMap<String, String>)>();
        for _ in 1..POOL_BLOCKS {
            // Cannot fail: the pool channel has room for every block.
            let _ = to_free.send(Block::new(mounts));
        }
        let writer = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                for mut block in from_ticks {
                    for (stamp, sample) in block.stamps.iter().zip(&block.samples).take(block.len) {
                        recorder.record(*stamp, sample)?;
                    }
                    block.len = 0;
                    // The stepping side may be gone already (it stopped): then the block is dropped.
                    let _ = to_free.send(block);
                }
                for (name, entries) in closing_records.try_iter() {
                    recorder.writer.add_metadata(&name, entries)?;
                }
                recorder.finish()
            })
            .ok();
        RecorderThread {
            blocking,
            block: Block::new(mounts),
            to_writer: Some(to_writer),
            free,
            writer,
            closing,
        }
    }

    /// Queues one tick for the writer.
    pub fn record(&mut self, stamp_ns: u64, sample: &Sample) -> Result<(), BagError> {
        let i = self.block.len;
        self.block.stamps[i] = stamp_ns;
        self.block.samples[i].clone_from(sample);
        self.block.len += 1;
        if self.block.len == BLOCK_TICKS {
            self.hand_over()?;
        }
        Ok(())
    }

    /// Sends the current block and takes a free one.
    fn hand_over(&mut self) -> Result<(), BagError> {
        let free = if self.blocking {
            self.free.recv().ok()
        } else {
            match self.free.try_recv() {
                Ok(block) => Some(block),
                Err(std::sync::mpsc::TryRecvError::Empty) => {
                    // Do not wait for the writer: it is stuck on the disk, and so would the caller
                    // be. Closing its queue lets it write what it holds and finish the bag on its
                    // own if the disk recovers; if the process ends first, `bag recover` keeps
                    // every complete chunk.
                    self.to_writer = None;
                    self.writer = None;
                    return Err(BagError::Message(
                        "the recording fell a second behind (is the disk stalled or full?); the \
                         writer finishes what it holds if the disk recovers, else `mountsim bag \
                         recover` keeps every complete chunk"
                            .into(),
                    ));
                }
                Err(std::sync::mpsc::TryRecvError::Disconnected) => None,
            }
        };
        let sent = match (&self.to_writer, free) {
            (Some(to_writer), Some(empty)) => {
                let full = std::mem::replace(&mut self.block, empty);
                to_writer.send(full).is_ok()
            }
            _ => false,
        };
        if sent {
            Ok(())
        } else {
            // The writer stopped: its error says why.
            Err(self
                .join()
                .err()
                .unwrap_or(BagError::Message("the recorder stopped".into())))
        }
    }

    fn join(&mut self) -> Result<crate::bag::metadata::BagInfo, BagError> {
        self.to_writer = None;
        match self.writer.take() {
            Some(handle) => handle.join().unwrap_or(Err(BagError::Message(
                "the recorder thread panicked".into(),
            ))),
            None => Err(BagError::Message(
                "the recorder thread could not be started".into(),
            )),
        }
    }

    /// Writes everything still queued, then `closing` metadata records, and finishes the bag.
    pub fn finish_with(
        self,
        closing: (String, BTreeMap<String, String>),
    ) -> Result<crate::bag::metadata::BagInfo, BagError> {
        // Sent before the queue closes, so the writer sees it when its loop ends.
        let _ = self.closing.send(closing);
        self.finish()
    }

    /// Writes everything still queued and finishes the bag.
    pub fn finish(mut self) -> Result<crate::bag::metadata::BagInfo, BagError> {
        if self.block.len > 0 {
            if let Some(to_writer) = &self.to_writer {
                let last = std::mem::replace(
                    &mut self.block,
                    Block {
                        stamps: Vec::new(),
                        samples: Vec::new(),
                        len: 0,
                    },
                );
                // A failed send means the writer already stopped; join() reports why.
                let _ = to_writer.send(last);
            }
        }
        self.join()
    }
}

/// The longest run accepted, s (115 days): longer is a typo, not an experiment.
pub const MAX_DURATION_S: f64 = 1e7;
/// What one recorded message costs on disk, bytes: a 76-byte WrenchStamped, its record header and
/// index entry, after zstd level 1 (measured: 53 bytes on b0; rounded up).
pub const BAG_BYTES_PER_MESSAGE: u64 = 64;

/// The bag size a run of `ticks` ticks of `config` will write, bytes (an estimate).
pub fn estimated_bag_bytes(config: &Config, ticks: u64) -> u64 {
    let mounts = config.mounts.len() as u64;
    let per_tick = mounts * if config.has_load_cells() { 2 } else { 1 } + 2;
    ticks
        .saturating_mul(per_tick)
        .saturating_mul(BAG_BYTES_PER_MESSAGE)
}

/// Refuses a recording of `bytes` into `dir` that the file system there cannot hold.
pub fn check_free_space(dir: &Path, bytes: u64) -> Result<(), RunError> {
    // The nearest existing folder: the bag's own may not exist yet.
    let mut at = dir;
    while !at.exists() {
        match at.parent() {
            Some(p) if !p.as_os_str().is_empty() => at = p,
            _ => {
                at = Path::new(".");
                break;
            }
        }
    }
    let Some(free) = free_bytes(at) else {
        return Ok(());
    };
    if bytes > free {
        return Err(RunError::Invalid(format!(
            "{}: the recording needs about {:.1} MB and the file system has {:.1} MB free; \
             record a shorter run or elsewhere",
            dir.display(),
            bytes as f64 / 1e6,
            free as f64 / 1e6
        )));
    }
    Ok(())
}

/// Bytes an unprivileged writer may still use on the file system holding `path`.
fn free_bytes(path: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).ok()?;
    // SAFETY: statvfs writes into the zeroed struct we own; the path is NUL-terminated.
    let mut stat: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut stat) } != 0 {
        return None;
    }
    Some((stat.f_bavail as u64).saturating_mul(stat.f_frsize as u64))
}

/// The ticks a run of `duration_s` at `rate_hz` simulates: an error unless the duration is a
/// positive number of seconds of at least one tick and at most [`MAX_DURATION_S`].
pub fn ticks_for(duration_s: f64, rate_hz: f64) -> Result<u64, RunError> {
    if !(duration_s.is_finite() && duration_s > 0.0) {
        return Err(RunError::Invalid(format!(
            "the duration must be a positive number of seconds, got {duration_s}"
        )));
    }
    if duration_s > MAX_DURATION_S {
        return Err(RunError::Invalid(format!(
            "a duration of {duration_s} s is beyond the limit of {MAX_DURATION_S} s"
        )));
    }
    let ticks = (duration_s * rate_hz).round() as u64;
    if ticks == 0 {
        return Err(RunError::Invalid(format!(
            "a duration of {duration_s} s is less than one tick at {rate_hz} Hz"
        )));
    }
    Ok(ticks)
}

/// Settings of an offline run.
#[derive(Debug, Clone)]
pub struct OfflineRun<'a> {
    pub config: &'a Config,
    pub engine: EngineKind,
    /// `None` chooses enough substeps for the highest mode (`--substeps auto`).
    pub substeps: Option<u32>,
    pub duration_s: f64,
    pub record: Option<&'a Path>,
    pub overwrite: bool,
}

impl OfflineRun<'_> {
    /// The ticks the run will simulate (see [`ticks_for`]).
    pub fn ticks(&self) -> Result<u64, RunError> {
        ticks_for(self.duration_s, self.config.simulation.rate_hz)
    }

    /// Runs to the end, or until `stop` is set, calling `progress(tick, total_ticks)` now and then.
    /// An engine error stops the run after finishing the bag, then is returned.
    pub fn run(
        &self,
        stop: &AtomicBool,
        progress: impl FnMut(u64, u64),
    ) -> Result<RunReport, RunError> {
        self.run_looped(stop, progress, None)
    }

    /// [`OfflineRun::run`] with `controller` in the loop, `delay` ticks of transport away: it
    /// sees each tick's sample and its commands reach the rig `delay` ticks later, through the
    /// live node's scheduling rule (see [`crate::rig::control`]).
    pub fn run_controlled(
        &self,
        stop: &AtomicBool,
        progress: impl FnMut(u64, u64),
        controller: &mut dyn Controller,
        delay: u32,
    ) -> Result<RunReport, RunError> {
        let closed = ClosedLoop::new(controller, delay).map_err(RunError::Invalid)?;
        self.run_looped(stop, progress, Some(closed))
    }

    fn run_looped(
        &self,
        stop: &AtomicBool,
        mut progress: impl FnMut(u64, u64),
        mut closed: Option<ClosedLoop<'_>>,
    ) -> Result<RunReport, RunError> {
        let total = self.ticks()?;
        if let Some(dir) = self.record {
            check_free_space(dir, estimated_bag_bytes(self.config, total))?;
        }
        let rate = self.config.simulation.rate_hz;
        let mut rig = Rig::builder(self.config)
            .engine(self.engine, self.substeps)
            .start_ns(OFFLINE_EPOCH_NS)
            .build()?;
        let substeps = rig.substeps();
        let mut recorder = match self.record {
            Some(dir) => {
                let start = [("start_ns", OFFLINE_EPOCH_NS.to_string())];
                let recorder = Recorder::create(
                    dir,
                    self.overwrite,
                    self.config,
                    self.engine,
                    substeps,
                    &start,
                )?;
                Some(RecorderThread::start(recorder, rig.mounts()))
            }
            None => None,
        };
        let started = Instant::now();
        let mut ending = Ending::Completed;
        let mut failure = None;
        let mut tick = 0;
        while tick < total {
            if stop.load(Ordering::Relaxed) {
                ending = Ending::Interrupted;
                break;
            }
            if let Some(c) = closed.as_mut() {
                c.deliver(&mut rig);
            }
            if let Err(e) = rig.step() {
                failure = Some(e);
                break;
            }
            if let Some(c) = closed.as_mut() {
                c.observe(&rig, tick);
            }
            if let Some(r) = recorder.as_mut() {
                r.record(rig.stamp_ns(tick), rig.sample())?;
            }
            tick += 1;
            if tick % 4096 == 0 {
                progress(tick, total);
            }
        }
        progress(tick, total);
        let motion = rig.motion().to_vec();
        let messages = match recorder {
            Some(r) => r.finish_with(motion_record(&motion))?.message_count,
            None => 0,
        };
        if let Some(e) = failure {
            return Err(e.into());
        }
        Ok(RunReport {
            ending,
            ticks: tick,
            simulated_s: tick as f64 / rate,
            wall: started.elapsed(),
            messages,
            engine: self.engine,
            substeps,
            motion,
            commands: closed.map(|c| c.counts),
        })
    }
}

/// Peak resident memory of this process in MiB (Linux; `None` elsewhere).
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}
