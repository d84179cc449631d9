//! The time-domain commands: run (offline) and bag info / recover.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use anyhow::Context;

use mountsim::bag::recorder::MOTION_METADATA;
use mountsim::bag::summary::summarize;
use mountsim::bag::{recover::recover, Bag, BagError, ReadMode, RUN_METADATA};
use mountsim::config::{read_text_file, yaml, Config};
use mountsim::engine::BodyMotion;
use mountsim::linear::LinearModel;
use mountsim::run::{peak_rss_mib, Ending, OfflineRun};

/// `--substeps N` or `--substeps auto`.
#[derive(Debug, Clone, Copy)]
pub enum Substeps {
    Fixed(u32),
    Auto,
}

impl Substeps {
    pub fn parse(s: &str) -> Result<Substeps, String> {
        if s == "auto" {
            return Ok(Substeps::Auto);
        }
        match s.parse::<u32>() {
            Ok(n) if (1..=1024).contains(&n) => Ok(Substeps::Fixed(n)),
            _ => Err(format!("`{s}`: expected a whole number 1–1024 or `auto`")),
        }
    }

    fn resolve(this: Option<Substeps>, config: &Config) -> Option<u32> {
        match this {
            None => Some(config.simulation.substeps),
            Some(Substeps::Fixed(n)) => Some(n),
            Some(Substeps::Auto) => None,
        }
    }
}

#[derive(Debug, clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct RunArgs {
    config: Option<String>,
    /// Run as fast as possible without ROS 2, recording to --record.
    #[arg(long)]
    offline: bool,
    /// Simulated seconds (default: 10).
    #[arg(long)]
    duration: Option<f64>,
    /// Record the run as a rosbag2 bag in this directory.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Replace an existing recording.
    #[arg(long)]
    force: bool,
    #[arg(long, value_enum, default_value_t = super::EngineArg::Rapier)]
    engine: super::EngineArg,
    /// Rapier steps per tick: a number, or `auto` to choose enough for the highest mode.
    #[arg(long, value_parser = Substeps::parse)]
    substeps: Option<Substeps>,
    /// Replace the configuration's excitation: a YAML file or inline YAML with a list of
    /// `{component, signal}` entries, as under `excitation:` in a configuration.
    #[arg(long)]
    excitation: Option<String>,
    /// Output rate, Hz (overrides simulation.rate_hz).
    #[arg(long)]
    rate: Option<f64>,
    /// Live: DDS domain (ROS_DOMAIN_ID).
    #[arg(long, env = "ROS_DOMAIN_ID", default_value_t = 0,
          value_parser = clap::value_parser!(u16).range(0..=232))]
    domain_id: u16,
    /// Live: prefix of every topic, e.g. /rig1.
    #[arg(long, default_value = "")]
    namespace: String,
    /// Live: the ROS 2 node name.
    #[arg(long, default_value = "mount_sim")]
    node_name: String,
    /// Live: excitation input topics (WrenchStamped, summed); repeatable.
    #[arg(long = "excitation-topic", default_value = mountsim::msg::topic::EXCITATION_TORQUE)]
    excitation_topics: Vec<String>,
    /// Live: drive only from the input topics, without the configuration's excitation.
    #[arg(long)]
    no_excitation: bool,
    /// Live: an input not refreshed for this long is released to zero, s.
    #[arg(long, default_value_t = mountsim::rig::DEFAULT_STALE_TIMEOUT_S)]
    stale_timeout: f64,
    /// Live: inputs with a component beyond this magnitude are rejected (N, N·m).
    #[arg(long, default_value_t = mountsim::rig::DEFAULT_INPUT_LIMIT)]
    input_limit: f64,
    /// Live: inputs stamped up to this far ahead of the current tick wait for their tick (a
    /// controller can send commands ahead of time, free of transport jitter), s.
    #[arg(long, default_value_t = mountsim::rig::DEFAULT_SCHEDULE_HORIZON_S)]
    schedule_horizon: f64,
    /// Live: SCHED_FIFO priority (1–99) for the tick thread and locked memory, when permitted.
    #[arg(long, value_parser = clap::value_parser!(i32).range(1..=99))]
    rt_priority: Option<i32>,
    /// Live: publish /mount/<name>/force (and force_ideal) per mount instead of one /mount/force.
    #[arg(long)]
    per_mount_topics: bool,
    /// Live: stamp with simulation time from 0 and publish it on /clock (for use_sim_time nodes).
    #[arg(long)]
    sim_time: bool,
    /// Live, with --sim-time: simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0, requires = "sim_time")]
    real_time_factor: f64,
    /// Live: print the final report as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// Live: lock-step with external controllers (implies --sim-time): after publishing tick k,
    /// wait for the command of every --lockstep-actuator stamped for tick k + --lockstep-delay,
    /// then step on, as fast as the loop goes.
    #[arg(long)]
    lockstep: bool,
    /// Lock-step: a mount whose actuator's controller is waited for; repeatable.
    #[arg(long = "lockstep-actuator", requires = "lockstep")]
    lockstep_actuators: Vec<String>,
    /// Lock-step: ticks from a sample to the tick its answer is for.
    #[arg(long, default_value_t = 1, requires = "lockstep")]
    lockstep_delay: u32,
    /// Lock-step: a controller silent this long stops the run with an error naming it, s.
    #[arg(long, default_value_t = 1.0, requires = "lockstep")]
    lockstep_timeout: f64,
}

/// The configuration with the command line's overrides applied and validated again.
fn effective_config(args: &RunArgs) -> anyhow::Result<Config> {
    let config = super::load(args.config.as_deref())?;
    let excitation = match &args.excitation {
        Some(spec) => {
            let path = std::path::Path::new(spec);
            let looks_like_a_path = !spec.contains(['\n', '{', '[', ':'])
                || spec.ends_with(".yaml")
                || spec.ends_with(".yml");
            Some(if path.exists() || looks_like_a_path {
                read_text_file(path, yaml::MAX_BYTES)
                    .map_err(|e| anyhow::anyhow!("--excitation {spec}: {e}"))?
            } else {
                spec.clone()
            })
        }
        None => None,
    };
    let origin = match &args.excitation {
        Some(_) => "--excitation",
        None => "command line",
    };
    Ok(LinearModel::overridden(
        &config,
        excitation.as_deref(),
        args.rate,
        origin,
    )?)
}

/// Each body's largest motion, and a warning where the small-motion assumption breaks.
fn print_motion(motion: &[BodyMotion]) {
    let list: Vec<String> = motion
        .iter()
        .map(|m| {
            format!(
                "{} {:.4} mm {:.5} rad",
                m.body,
                m.translation_m * 1e3,
                m.rotation_rad
            )
        })
        .collect();
    println!("largest motion: {}", list.join(", "));
    for warning in motion.iter().filter_map(BodyMotion::small_motion_warning) {
        eprintln!("warning: {warning}");
    }
}

/// A flag that SIGINT and SIGTERM set: every long-running command stops cleanly on it.
pub fn stop_on_signals() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("installing the signal handler")?;
    }
    Ok(stop)
}

pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let config = effective_config(args)?;
    let misses = mountsim::model::viscoelastic::misses(&config);
    if let Some(first) = misses.first() {
        eprintln!("warning: {first}");
        if misses.len() > 1 {
            eprintln!(
                "warning: and {} more rubber fits miss their targets (`mountsim check` lists them)",
                misses.len() - 1
            );
        }
    }
    let stop = stop_on_signals()?;
    if !args.offline {
        return live(args, &config, stop);
    }
    let run = OfflineRun {
        config: &config,
        engine: args.engine.into(),
        substeps: Substeps::resolve(args.substeps, &config),
        duration_s: args.duration.unwrap_or(10.0),
        record: args.record.as_deref(),
        overwrite: args.force,
    };
    if let Some(dir) = &args.record {
        let bytes = mountsim::run::estimated_bag_bytes(&config, run.ticks()?);
        eprintln!(
            "recording about {:.1} MB to {}",
            bytes as f64 / 1e6,
            dir.display()
        );
    }
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} ticks ({eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let result = run.run(&stop, |tick, total| {
        bar.set_length(total);
        bar.set_position(tick);
    });
    bar.finish_and_clear();
    let report = result.map_err(|e| {
        let exists = matches!(&e, mountsim::run::RunError::Bag(BagError::Exists(_)));
        force_hint(e.into(), exists)
    })?;
    let substeps = report
        .substeps
        .map_or(String::new(), |n| format!(", {n} substeps"));
    println!(
        "{}: {} ticks ({:.3} s simulated) with the {} engine{substeps} in {:.3} s: {:.1}× real time{}",
        config.name,
        report.ticks,
        report.simulated_s,
        report.engine.name(),
        report.wall.as_secs_f64(),
        report.real_time_factor(),
        if report.ending == Ending::Interrupted { " (interrupted)" } else { "" }
    );
    print_motion(&report.motion);
    if let Some(caveat) = &report.caveat {
        eprintln!("note: {caveat}");
    }
    if let Some(dir) = &args.record {
        println!("recorded {} messages to {}", report.messages, dir.display());
    }
    if let Some(rss) = peak_rss_mib() {
        println!("peak RSS {rss:.1} MiB");
    }
    Ok(())
}

/// A recording refused because its folder is taken: say which flag replaces it.
fn force_hint(e: anyhow::Error, exists: bool) -> anyhow::Error {
    if exists {
        anyhow::anyhow!("{e:#}; pass --force to replace it")
    } else {
        e
    }
}

fn live(args: &RunArgs, config: &Config, stop: Arc<AtomicBool>) -> anyhow::Result<()> {
    let builder = mountsim::ros::LiveOptions::builder(config)
        .engine(args.engine.into(), Substeps::resolve(args.substeps, config))
        .duration_s(args.duration)
        .record(args.record.as_deref(), args.force)
        .domain_id(args.domain_id)
        .namespace(args.namespace.clone())
        .node_name(args.node_name.clone())
        .excitation_topics(args.excitation_topics.clone())
        .stale_timeout_s(args.stale_timeout)
        .input_limit(args.input_limit)
        .schedule_horizon_s(args.schedule_horizon)
        .rt_priority(args.rt_priority)
        .builtin_excitation(!args.no_excitation)
        .per_mount_topics(args.per_mount_topics)
        .lockstep(args.lockstep.then(|| mountsim::ros::LockstepOptions {
            actuators: args.lockstep_actuators.clone(),
            delay_ticks: args.lockstep_delay,
            timeout_s: args.lockstep_timeout,
        }));
    let options = if args.sim_time || args.lockstep {
        builder.sim_time(args.real_time_factor)
    } else {
        builder.wall_time(args.real_time_factor)
    }
    .build()?;
    let ticks = args
        .duration
        .map(|d| mountsim::run::ticks_for(d, config.simulation.rate_hz))
        .transpose()
        .context("--duration")?;
    if let Some(dir) = &args.record {
        match ticks {
            Some(n) => {
                mountsim::run::check_free_space(dir, mountsim::run::estimated_bag_bytes(config, n))?
            }
            None => eprintln!(
                "recording to {} grows by about {:.1} MB a minute",
                dir.display(),
                mountsim::run::estimated_bag_bytes(
                    config,
                    (60.0 * config.simulation.rate_hz) as u64
                ) as f64
                    / 1e6
            ),
        }
    }
    let ns = args.namespace.trim_end_matches('/');
    let forces = if args.per_mount_topics {
        format!("{ns}/mount/<name>/force")
    } else {
        format!("{ns}/mount/force")
    };
    let ideal = if config.has_load_cells() {
        ", force_ideal"
    } else {
        ""
    };
    let clock = if args.sim_time || args.lockstep {
        ", /clock"
    } else {
        ""
    };
    eprintln!(
        "{}: node {ns}/{} on domain {}, publishing {{{forces}{ideal}, {ns}/mount/total_force, {ns}/excitation/applied{clock}}} \
         at {} Hz; Ctrl-C stops",
        config.name, args.node_name, args.domain_id, config.simulation.rate_hz
    );
    let r = mountsim::ros::live::run_live(&options, stop).map_err(|e| {
        let exists = matches!(&e, mountsim::ros::live::LiveError::Bag(BagError::Exists(_)));
        force_hint(e.into(), exists)
    })?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        if let Some(e) = r.recording_error {
            anyhow::bail!("the recording failed: {e}");
        }
        return Ok(());
    }
    println!(
        "{}: {} ticks (the last stamped {} ns) in {:.3} s ({:.1} Hz); lateness p50 {:.0} µs, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs; \
         {} overruns, {} dropped; {} messages published, {} undelivered, handed to DDS p99 {:.0} µs, max {:.0} µs \
         after their tick; inputs {} accepted, {} rejected, {} dropped{}{}{}",
        config.name,
        r.ticks,
        r.last_stamp_ns,
        r.wall_s,
        r.ticks as f64 / r.wall_s.max(1e-9),
        r.lateness_p50_us,
        r.lateness_p99_us,
        r.lateness_p999_us,
        r.lateness_max_us,
        r.overruns,
        r.dropped,
        r.published,
        r.undelivered,
        r.publish_p99_us,
        r.publish_max_us,
        r.inputs_accepted,
        r.inputs_rejected,
        r.inputs_dropped,
        if r.loop_latency_samples > 0 {
            format!(
                "; actuator loop latency p50 {:.0}, p99 {:.0}, max {:.0} ticks over {} commands",
                r.loop_latency_p50_ticks, r.loop_latency_p99_ticks, r.loop_latency_max_ticks, r.loop_latency_samples
            )
        } else {
            String::new()
        },
        if r.slips > 0 {
            format!(
                "; simulation time held back after {} stalls, {:.1} ms in all",
                r.slips, r.slipped_ms
            )
        } else {
            String::new()
        },
        match (r.rt_enabled, r.publishing_rt) {
            (true, true) => "; SCHED_FIFO, publishing one priority below",
            (true, false) => "; SCHED_FIFO (publishing at the ordinary policy: not permitted)",
            _ => "",
        }
    );
    if args.lockstep {
        println!(
            "lock-step: {:.0} ticks per second with its controllers; {} commands late (applied at \
             the next tick), {} replaced by a later one for the same tick",
            r.ticks as f64 / r.wall_s.max(1e-9),
            r.lockstep_late,
            r.lockstep_replaced
        );
    }
    if !r.acknowledged {
        // With the summary: what a reader of it needs to judge a subscriber's missing tail.
        println!("note: {}", unacknowledged(&r.unacknowledged));
    }
    print_motion(&r.motion);
    if let Some(n) = r.recorded {
        println!(
            "recorded {n} messages to {}",
            args.record
                .as_deref()
                .map(|p| p.display().to_string())
                .unwrap_or_default()
        );
    }
    if let Some(e) = r.recording_error {
        anyhow::bail!("the recording failed: {e}");
    }
    Ok(())
}

/// What a node says when it ended before every reliable subscriber acknowledged its last samples.
fn unacknowledged(writers: &[String]) -> String {
    format!(
        "not every reliable subscriber acknowledged the last samples within {} s of the end (one \
         that died without a goodbye never does; one still waiting for repair lost the end of the stream): {}",
        mountsim::ros::node::LINGER.as_secs_f64(),
        writers.join("; ")
    )
}

#[derive(Debug, clap::Subcommand)]
pub enum BagCommand {
    /// Topics, counts, duration, rate and the embedded configuration's name; every CRC is checked.
    Info {
        bag: PathBuf,
        /// Skip damaged chunks (each reported with its offset) instead of failing on the first.
        #[arg(long)]
        skip_damaged: bool,
    },
    /// Rebuild a damaged or unfinished bag into a new one; the original is never modified.
    ///
    /// Every chunk that verifies is kept, including those after a damaged one; what was dropped is
    /// reported with its offset. The new bag is read back and compared before it is put in place.
    Recover {
        bag: PathBuf,
        /// Where to write the rebuilt bag (default: NAME-recovered beside the input). It must not
        /// exist.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

pub fn bag(command: &BagCommand) -> anyhow::Result<()> {
    match command {
        BagCommand::Info { bag, skip_damaged } => info(bag, read_mode(*skip_damaged)),
        BagCommand::Recover { bag, out } => {
            let r = recover(bag, out.as_deref())?;
            if let Some(why) = &r.metadata_not_used {
                println!(
                    "{}: metadata.yaml not used ({why}): its files were found by their .mcap names",
                    bag.display()
                );
            }
            for file in &r.files {
                let source = file.source.display();
                if let Some(why) = &file.not_read {
                    println!("{source}: not read: {why}");
                    continue;
                }
                let expected = match file.expected_messages {
                    Some(n) => format!(
                        " of the {n} its statistics count ({} lost)",
                        n.saturating_sub(file.messages)
                    ),
                    None if file.complete => String::new(),
                    None => " (the file has no summary: it was not finished)".to_string(),
                };
                let chunks = if file.chunks > 0 {
                    format!(" in {} chunks", file.chunks)
                } else {
                    String::new()
                };
                println!(
                    "{source}: kept {} messages{chunks}{expected}{}",
                    file.messages,
                    file.output
                        .as_ref()
                        .map(|o| format!(" -> {o}"))
                        .unwrap_or_default()
                );
                for damage in &file.damage {
                    match (damage.offset, damage.bytes) {
                        (0, 0) => println!("  noticed: {damage}"),
                        (_, 0) => println!("  noticed at {damage}"),
                        _ => println!("  dropped at {damage}"),
                    }
                }
                if file.orphaned_messages > 0 {
                    println!(
                        "  dropped {} messages whose channel record did not survive",
                        file.orphaned_messages
                    );
                }
            }
            println!(
                "wrote {} with {} messages, verified by reading it back; {} was not modified",
                r.output.display(),
                r.messages,
                bag.display()
            );
            info(&r.output, ReadMode::Strict)
        }
    }
}

/// `--skip-damaged` as a read mode.
pub fn read_mode(skip_damaged: bool) -> ReadMode {
    if skip_damaged {
        ReadMode::SkipDamaged
    } else {
        ReadMode::Strict
    }
}

/// Prints what a pass over `bag` should tell its reader: what it skipped, where the bag
/// disagrees with its metadata.yaml.
pub fn report_problems(bag: &Bag, summaries: &[mountsim::bag::FileSummary]) {
    for problem in bag.problems(summaries) {
        eprintln!("warning: {problem}");
    }
}

fn info(path: &std::path::Path, mode: ReadMode) -> anyhow::Result<()> {
    let bag = Bag::open(path)?;
    let summary = summarize(&bag, mode)?;
    report_problems(&bag, &summary.files);
    println!("bag:       {}", path.display());
    println!(
        "files:     {}",
        bag.files
            .iter()
            .map(|f| f.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    if let Some(first) = summary.files.first() {
        println!(
            "profile:   {} (written by {})",
            first.profile, first.library
        );
        if let Some(run) = first.metadata.get(RUN_METADATA) {
            let get = |k: &str| run.get(k).map(String::as_str).unwrap_or("?");
            println!(
                "config:    {} (engine {}, {} Hz, substeps {})",
                get("config_name"),
                get("engine"),
                get("rate_hz"),
                get("substeps")
            );
        }
        if let Some(record) = first.metadata.get(MOTION_METADATA) {
            let motion: Vec<BodyMotion> = record
                .iter()
                .filter_map(|(body, text)| BodyMotion::from_record(body, text))
                .collect();
            print_motion(&motion);
        }
    }
    println!("duration:  {:.6} s", summary.duration_s);
    println!("messages:  {}", summary.messages);
    println!(
        "{:<24} {:<36} {:>10} {:>7} {:>12}",
        "topic", "type", "count", "frames", "rate (Hz)"
    );
    for (topic, t) in &summary.topics {
        println!(
            "{topic:<24} {:<36} {:>10} {:>7} {:>12.1}",
            t.type_name,
            t.count,
            t.frames,
            t.rate_hz(summary.duration_s)
        );
    }
    Ok(())
}

#[derive(Debug, clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct ReplayArgs {
    /// A bag directory or .mcap file (any rosbag2 MCAP bag with WrenchStamped topics).
    bag: PathBuf,
    /// Playback speed (2 = twice as fast).
    #[arg(long, default_value_t = 1.0)]
    rate: f64,
    /// Start again at the end, until Ctrl-C.
    #[arg(long = "loop")]
    looped: bool,
    /// Only these topics.
    #[arg(long, num_args = 1..)]
    topics: Vec<String>,
    #[arg(long, env = "ROS_DOMAIN_ID", default_value_t = 0,
          value_parser = clap::value_parser!(u16).range(0..=232))]
    domain_id: u16,
    #[arg(long, default_value = "")]
    namespace: String,
    #[arg(long, default_value = "mount_sim_replay")]
    node_name: String,
    /// Wait until every replayed topic has this many subscribers before the first message (a
    /// reader that joins later misses what was sent before); 0 waits 1.5 s for discovery.
    #[arg(long, default_value_t = 0)]
    wait_for_subscribers: usize,
}

pub fn replay(args: &ReplayArgs) -> anyhow::Result<()> {
    let stop = stop_on_signals()?;
    let options = mountsim::ros::replay::ReplayOptions {
        bag: &args.bag,
        rate: args.rate,
        looped: args.looped,
        topics: args.topics.clone(),
        domain_id: args.domain_id,
        namespace: args.namespace.clone(),
        node_name: args.node_name.clone(),
        wait_for_subscribers: args.wait_for_subscribers,
    };
    let r = mountsim::ros::replay::replay(&options, &stop)?;
    if !r.acknowledged {
        eprintln!("note: {}", unacknowledged(&r.unacknowledged));
    }
    println!(
        "replayed {} messages from {} ({} pass{}), last message {:.1} ms behind the recorded timing",
        r.published,
        args.bag.display(),
        r.passes,
        if r.passes == 1 { "" } else { "es" },
        r.final_lag_ms
    );
    anyhow::ensure!(
        r.undelivered == 0,
        "{} messages were not delivered: a reliable subscriber did not acknowledge for 5 s",
        r.undelivered
    );
    Ok(())
}
