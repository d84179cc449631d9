//! An active-control prototype against mountsim: an adaptive notch (LMS) that cancels a tonal
//! transmitted force at one mount through that mount's actuator input.
//!
//! It subscribes to `/mount/force`, keeps one mount's samples, and answers each sample at stamp t
//! with the command for t + lead, **stamped t + lead**: the node applies a command stamped ahead at
//! exactly its tick, so the transport's jitter (milliseconds over DDS) does not reach the loop as
//! long as it stays below the lead. The command is u = w·[sin ωt, cos ωt] along one axis; the
//! actuator's reaction on the base is part of that mount's transmitted force (e = d − u, a
//! secondary path of −1 up to the unit's tiny response), so the weights follow w += μ e x(t).
//!
//! ```sh
//! mountsim run b0 --excitation '[{component: torque.x, signal: {type: sine, frequency_hz: 300, amplitude: 10}}]' &
//! cargo run --release --example active_notch -- --mount mount_1 --frequency 300 --duration 10
//! ```
//!
//! It prints the tonal force (amplitude at ω, by projection over each second) with control off for
//! the first `--off` seconds, then on, and the reduction.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use futures::StreamExt;

use mountsim::ros::messages::WrenchStamped;
use mountsim::ros::node::{create_node, next_within, wrench_publisher, wrench_subscription};

struct Args {
    mount: String,
    frequency_hz: f64,
    axis: usize,
    mu: f64,
    lead_s: f64,
    off_s: f64,
    duration_s: f64,
    domain_id: u16,
}

fn parse() -> Result<Args, String> {
    let mut args = Args {
        mount: "mount_1".into(),
        frequency_hz: 300.0,
        axis: 2,
        mu: 0.01,
        lead_s: 0.01,
        off_s: 2.0,
        duration_s: 10.0,
        domain_id: std::env::var("ROS_DOMAIN_ID")
            .ok()
            .and_then(|d| d.parse().ok())
            .unwrap_or(0),
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        let number = |v: String| {
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| format!("{flag}: `{v}` is not a finite number"))
        };
        match flag.as_str() {
            "--mount" => args.mount = value()?,
            "--frequency" => args.frequency_hz = number(value()?)?,
            "--axis" => {
                args.axis = match value()?.as_str() {
                    "x" => 0,
                    "y" => 1,
                    "z" => 2,
                    other => return Err(format!("--axis {other}: expected x, y or z")),
                }
            }
            "--mu" => args.mu = number(value()?)?,
            "--lead" => args.lead_s = number(value()?)?,
            "--off" => args.off_s = number(value()?)?,
            "--duration" => args.duration_s = number(value()?)?,
            "--domain-id" => args.domain_id = number(value()?)? as u16,
            other => return Err(format!("unknown option {other}")),
        }
    }
    if args.lead_s < 0.0 || args.mu <= 0.0 || args.frequency_hz <= 0.0 {
        return Err("--lead must be ≥ 0, --mu and --frequency positive".into());
    }
    Ok(args)
}

fn main() {
    let args = match parse() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    if let Err(e) = run(&args) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

/// The tone's amplitude in one second of samples, by projection on sin and cos.
#[derive(Default)]
struct Tone {
    s: f64,
    c: f64,
    n: usize,
}

impl Tone {
    fn add(&mut self, phase: f64, v: f64) {
        self.s += v * phase.sin();
        self.c += v * phase.cos();
        self.n += 1;
    }

    fn amplitude(&self) -> f64 {
        2.0 * self.s.hypot(self.c) / self.n.max(1) as f64
    }
}

fn run(args: &Args) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Debug| format!("{e:?}");
    let mut node = create_node(
        args.domain_id,
        "active_notch",
        ros2_client::NodeOptions::new().enable_rosout(false),
    )
    .map_err(|e| err(&e))?;
    let subscription = wrench_subscription(&mut node, "", "/mount/force").map_err(|e| err(&e))?;
    let actuator = format!("/mount/{}/actuator", args.mount);
    let publisher = wrench_publisher(&mut node, "", &actuator).map_err(|e| err(&e))?;
    let spinner = node.spinner().map_err(|e| err(&e))?;
    std::thread::spawn(move || {
        let _ = smol::block_on(spinner.spin());
    });
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).map_err(|e| err(&e))?;
    }

    let omega = 2.0 * std::f64::consts::PI * args.frequency_hz;
    let lead_ns = (args.lead_s * 1e9) as u64;
    let (mut ws, mut wc) = (0.0, 0.0);
    // The static preload is removed with a slow running mean (the tone is far above it).
    let mut mean: Option<f64> = None;
    let mut second = Tone::default();
    let (mut first_stamp, mut last_second) = (None, 0u64);
    let (mut baseline, mut last) = (None, None);
    let start = Instant::now();
    let mut arrivals = subscription.async_stream().boxed().fuse();
    smol::block_on(async {
        while start.elapsed().as_secs_f64() < args.duration_s && !stop.load(Ordering::Relaxed) {
            let next = next_within(&mut arrivals, Duration::from_millis(100)).await;
            let Some(Ok((msg, _))) = next else { continue };
            if msg.header.frame_id != args.mount {
                continue;
            }
            let stamp = msg.header.stamp.to_ns();
            let t0 = *first_stamp.get_or_insert(stamp);
            let t = (stamp - t0) as f64 * 1e-9;
            let y = msg.to_array()[args.axis];
            let m = mean.get_or_insert(y);
            *m += 0.0005 * (y - *m);
            let e = y - *m;
            let phase = omega * stamp as f64 * 1e-9;
            second.add(phase, e);
            let on = t >= args.off_s;
            if on {
                // The command in force at this sample was w·x(t): the gradient of e² is −2 e x(t).
                ws += args.mu * e * phase.sin();
                wc += args.mu * e * phase.cos();
                let due = stamp + lead_ns;
                let ahead = omega * due as f64 * 1e-9;
                let mut command = [0.0; 6];
                command[args.axis] = ws * ahead.sin() + wc * ahead.cos();
                let _ = publisher.publish(WrenchStamped::new(due, &args.mount, &command));
            }
            if t as u64 > last_second {
                last_second = t as u64;
                let a = second.amplitude();
                second = Tone::default();
                if !on {
                    baseline = Some(a);
                }
                last = Some(a);
                let reduction = baseline.map(|b| 20.0 * (b / a).log10()).unwrap_or(0.0);
                println!(
                    "{t:>5.1} s: control {}; {:.1} Hz force at {} {:.4e} N ({reduction:+.1} dB removed); weights {ws:.3}, {wc:.3}",
                    if on { "on " } else { "off" },
                    args.frequency_hz,
                    args.mount,
                    a,
                );
            }
        }
    });
    match (baseline, last) {
        (Some(b), Some(a)) => println!(
            "tonal force at {}: {b:.4e} N with control off, {a:.4e} N at the end: {:.1} dB removed",
            args.mount,
            20.0 * (b / a).log10()
        ),
        _ => {
            return Err("no samples of the mount arrived: is `mountsim run` on this domain?".into())
        }
    }
    Ok(())
}
