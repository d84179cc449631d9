//! An offline run: step the rig as fast as it goes and record every tick as a bag.
//!
//! Per tick the bag gets one `/mount/force` message per mount (frame_id = mount name), one
//! `/mount/total_force` (frame `base`) and one `/excitation/applied` (frame `drive_unit`), all with the
//! tick's stamp: start + tick × period, exactly. When a mount has a load-cell model, `/mount/force`
//! is what the load cells read and `/mount/force_ideal` (same layout) keeps the ideal wrench.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use crate::bag::recorder::{motion_record, Recorder, RecorderThread};
use crate::bag::BagError;
use mountsim_model::config::Config;
use mountsim_plant::engine::{BodyMotion, EngineError, EngineKind};
use mountsim_plant::rig::clock::UntimedClock;
use mountsim_plant::rig::control::{ClosedLoop, Controller, DelayError, LoopCounts};
use mountsim_plant::rig::runtime::{Runtime, Stage, Timing};
use mountsim_plant::rig::Rig;

pub use mountsim_plant::rig::OFFLINE_EPOCH_NS;

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error(transparent)]
    Bag(#[from] BagError),
    #[error("the duration must be a positive number of seconds, got {0}")]
    NotADuration(f64),
    #[error("a duration of {0:e} s is beyond the limit of {limit} s", limit = MAX_DURATION_S)]
    TooLong(f64),
    #[error("a duration of {duration_s} s is less than one tick at {rate_hz} Hz")]
    UnderOneTick { duration_s: f64, rate_hz: f64 },
    /// The recording would not fit: bytes needed and free where it goes.
    #[error(
        "{}: the recording needs about {:.1} MB and the file system has {:.1} MB free; \
         record a shorter run or elsewhere",
        .dir.display(), *.needed as f64 / 1e6, *.free as f64 / 1e6
    )]
    NoSpace {
        dir: PathBuf,
        needed: u64,
        free: u64,
    },
    #[error(transparent)]
    Delay(#[from] DelayError),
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
    /// What the engine said about how it stepped this model ([`mountsim_plant::engine::Engine::caveat`]).
    pub caveat: Option<String>,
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
        return Err(RunError::NoSpace {
            dir: dir.to_path_buf(),
            needed: bytes,
            free,
        });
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
        return Err(RunError::NotADuration(duration_s));
    }
    if duration_s > MAX_DURATION_S {
        return Err(RunError::TooLong(duration_s));
    }
    let ticks = (duration_s * rate_hz).round() as u64;
    if ticks == 0 {
        return Err(RunError::UnderOneTick {
            duration_s,
            rate_hz,
        });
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
        self.run_with(stop, progress, None, None)
    }

    /// [`OfflineRun::run`] with `controller` in the loop, `delay` ticks of transport away: it
    /// sees each tick's sample and its commands reach the rig `delay` ticks later, through the
    /// live node's scheduling rule (see [`mountsim_plant::rig::control`]).
    pub fn run_controlled(
        &self,
        stop: &AtomicBool,
        progress: impl FnMut(u64, u64),
        controller: &mut dyn Controller,
        delay: u32,
    ) -> Result<RunReport, RunError> {
        self.run_with(stop, progress, Some((controller, delay)), None)
    }

    /// [`OfflineRun::run`] with, when given, a controller in the loop `delay` ticks away (as
    /// [`OfflineRun::run_controlled`]) and `sink` shown each tick after the recorder (what keeps
    /// a run's samples in memory, for one).
    pub fn run_with(
        &self,
        stop: &AtomicBool,
        mut progress: impl FnMut(u64, u64),
        controller: Option<(&mut dyn Controller, u32)>,
        sink: Option<&mut dyn Stage<RunError>>,
    ) -> Result<RunReport, RunError> {
        let mut closed = match controller {
            Some((controller, delay)) => Some(ClosedLoop::new(
                controller,
                delay,
                self.config.simulation.rate_hz,
            )?),
            None => None,
        };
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
        let caveat = rig.engine_caveat();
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
        let result = {
            let mut recording = recorder.as_mut().map(Recording);
            let mut reporting = Progress {
                report: &mut progress,
                total,
            };
            let mut stages: Vec<&mut dyn Stage<RunError>> = Vec::with_capacity(4);
            if let Some(c) = closed.as_mut() {
                stages.push(c);
            }
            if let Some(r) = recording.as_mut() {
                stages.push(r);
            }
            if let Some(s) = sink {
                stages.push(s);
            }
            stages.push(&mut reporting);
            Runtime::new(&mut UntimedClock::new(), stop)
                .until_tick(Some(total))
                .run(&mut rig, &mut stages)
        };
        // An engine error stops the run; the bag is finished first, then it is returned.
        let (tick, ending, failure) = match result {
            Ok(r) if r.stopped => (r.ticks, Ending::Interrupted, None),
            Ok(r) => (r.ticks, Ending::Completed, None),
            Err(RunError::Engine(e)) => (rig.tick(), Ending::Completed, Some(e)),
            Err(other) => return Err(other),
        };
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
            caveat,
            motion,
            commands: closed.map(|c| c.counts),
        })
    }
}

/// The recorder as a stage of the run: each tick recorded at its stamp.
struct Recording<'r>(&'r mut RecorderThread);

impl Stage<RunError> for Recording<'_> {
    fn after_tick(&mut self, tick: u64, rig: &Rig, _: &Timing) -> Result<(), RunError> {
        Ok(self.0.record(rig.stamp_ns(tick), rig.sample())?)
    }
}

/// Reports progress every 4096 ticks.
struct Progress<'p> {
    report: &'p mut dyn FnMut(u64, u64),
    total: u64,
}

impl Stage<RunError> for Progress<'_> {
    fn after_tick(&mut self, tick: u64, _: &Rig, _: &Timing) -> Result<(), RunError> {
        let done = tick + 1;
        if done.is_multiple_of(4096) {
            (self.report)(done, self.total);
        }
        Ok(())
    }
}

/// Peak resident memory of this process in MiB (Linux; `None` elsewhere).
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}
