//! A run's recording: the bag contract's topics written from each tick's [`Sample`], on a thread
//! of its own fed through a pool of preallocated blocks (no allocation or I/O on the stepping
//! thread).

use std::collections::BTreeMap;
use std::path::Path;

use super::{BagError, BagWriter, TopicId, RUN_METADATA};
use crate::msg::topic::{EXCITATION_APPLIED, MOUNT_FORCE, MOUNT_FORCE_IDEAL, TOTAL_FORCE};
use mountsim_model::config::Config;
use mountsim_model::model::{BASE_FRAME, DRIVE_UNIT_FRAME};
use mountsim_plant::engine::{BodyMotion, EngineKind, Sample};

/// The distribution this build speaks to (its `humble` or `jazzy` feature), as `ros2 bag record`
/// notes it in the bag.
const ROS_DISTRO: &str = if cfg!(feature = "humble") {
    "humble"
} else {
    "jazzy"
};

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
            BTreeMap::from([("ROS_DISTRO".to_string(), ROS_DISTRO.to_string())]),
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

    /// Writes one tick's messages: all of them, or none once the disk is full (so that a bag
    /// ended early still holds whole ticks).
    pub fn record(&mut self, stamp_ns: u64, sample: &Sample) -> Result<(), BagError> {
        self.writer.ensure_space()?;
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

    /// Ends the recording after `cause` made a write fail: a bag whose reserve ran out (a full
    /// disk) is closed at its last message and stays readable; any other failure leaves it
    /// unfinished, and the error says how to rebuild it.
    pub fn end_early(self, cause: BagError) -> BagError {
        let dir = self.writer.dir().to_path_buf();
        let clean = matches!(cause, BagError::DiskFull { .. });
        let cause = cause.to_string();
        if !clean {
            return BagError::Unfinished { dir, cause };
        }
        match self.writer.finish() {
            Ok(info) => BagError::EndedEarly {
                dir,
                cause,
                messages: info.message_count,
                seconds: info.duration.nanoseconds as f64 * 1e-9,
            },
            Err(e) => BagError::Unfinished {
                dir,
                cause: format!("{cause}, and closing it failed: {e}"),
            },
        }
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
                        if let Err(e) = recorder.record(*stamp, sample) {
                            return Err(recorder.end_early(e));
                        }
                    }
                    block.len = 0;
                    // The stepping side may be gone already (it stopped): then the block is dropped.
                    let _ = to_free.send(block);
                }
                for (name, entries) in closing_records.try_iter() {
                    if let Err(e) = recorder.writer.add_metadata(&name, entries) {
                        return Err(recorder.end_early(e));
                    }
                }
                let dir = recorder.writer.dir().to_path_buf();
                recorder.finish().map_err(|e| BagError::Unfinished {
                    dir,
                    cause: e.to_string(),
                })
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
