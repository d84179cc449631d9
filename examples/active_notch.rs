//! An active-control prototype against mountsim: an adaptive notch (LMS) that cancels a tonal
//! transmitted force at one mount through that mount's actuator input.
//!
//! It subscribes to `/mount/force`, keeps the samples of one mount, and publishes
//! `/mount/<mount>/actuator` with a force along one axis: u = w_s sin(ωt') + w_c cos(ωt'), where t' is
//! the sample's stamp advanced by the expected loop latency. The actuator's reaction on the base is
//! part of that mount's transmitted force, so the error is the measured force itself and the weights
//! follow w += μ e x (the LMS gradient for a secondary path of about −1).
//!
//! ```sh
//! mountsim run b0 --no-excitation --excitation '[{component: torque.x, signal: {type: sine, frequency_hz: 300, amplitude: 10}}]' &
//! cargo run --release --example active_notch -- --mount mount_1 --frequency 300 --duration 10
//! ```

use std::time::{Duration, Instant};

use ros2_client::qos::{History, WhenFull};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, NodeName, NodeOptions, QosProfile,
};

use mountsim::ros::messages::WrenchStamped;

struct Args {
    mount: String,
    frequency_hz: f64,
    axis: usize,
    mu: f64,
    latency_s: f64,
    duration_s: f64,
    domain_id: u16,
}

fn parse() -> Result<Args, String> {
    let mut args = Args {
        mount: "mount_1".into(),
        frequency_hz: 300.0,
        axis: 2,
        mu: 0.02,
        latency_s: 0.0005,
        duration_s: 10.0,
        domain_id: 0,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        let number = |v: String| {
            v.parse::<f64>()
                .map_err(|_| format!("{flag}: `{v}` is not a number"))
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
            "--latency" => args.latency_s = number(value()?)?,
            "--duration" => args.duration_s = number(value()?)?,
            "--domain-id" => args.domain_id = number(value()?)? as u16,
            other => return Err(format!("unknown option {other}")),
        }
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

fn run(args: &Args) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Debug| format!("{e:?}");
    let context = Context::with_options(ContextOptions::new().domain_id(args.domain_id))
        .map_err(|e| err(&e))?;
    let mut node = context
        .new_node(
            NodeName::new("/", "active_notch").map_err(|e| err(&e))?,
            NodeOptions::new().enable_rosout(false),
        )
        .map_err(|e| err(&e))?;
    let ty = MessageTypeName::new("geometry_msgs", "WrenchStamped");
    let sensor_qos = QosProfile::subscription_default()
        .reliability_best_effort()
        .history(History::KeepLast { depth: 1000 });
    let command_qos = QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Wait(Duration::from_millis(5)))
        .history(History::KeepLast { depth: 100 });
    let forces = node
        .create_topic(
            &Name::new("/mount", "force").map_err(|e| err(&e))?,
            ty.clone(),
            &sensor_qos,
        )
        .map_err(|e| err(&e))?;
    let actuator = node
        .create_topic(
            &Name::new(&format!("/mount/{}", args.mount), "actuator").map_err(|e| err(&e))?,
            ty,
            &command_qos,
        )
        .map_err(|e| err(&e))?;
    let subscription = node
        .create_subscription::<WrenchStamped>(&forces, None)
        .map_err(|e| err(&e))?;
    let publisher = node
        .create_publisher::<WrenchStamped>(&actuator, None)
        .map_err(|e| err(&e))?;
    let spinner = node.spinner().map_err(|e| err(&e))?;
    std::thread::spawn(move || {
        let _ = smol::block_on(spinner.spin());
    });

    let omega = 2.0 * std::f64::consts::PI * args.frequency_hz;
    let (mut ws, mut wc) = (0.0, 0.0);
    // The static preload is removed with a slow running mean (the tone is far above it).
    let mut mean: Option<f64> = None;
    let mut window = (0.0, 0usize);
    let mut first_rms = None;
    let start = Instant::now();
    let mut last_report = Instant::now();
    while start.elapsed().as_secs_f64() < args.duration_s {
        let mut idle = true;
        while let Ok(Some((msg, _))) = subscription.take() {
            idle = false;
            if msg.header.frame_id != args.mount {
                continue;
            }
            let w = msg.to_array();
            let y = w[args.axis];
            let m = mean.get_or_insert(y);
            *m += 0.001 * (y - *m);
            let e = y - *m;
            window = (window.0 + e * e, window.1 + 1);
            let t = msg.header.stamp.to_ns() as f64 * 1e-9;
            // The error was measured with the reference at t − latency.
            let (s_past, c_past) = (
                (omega * (t - args.latency_s)).sin(),
                (omega * (t - args.latency_s)).cos(),
            );
            ws += args.mu * e * s_past;
            wc += args.mu * e * c_past;
            // The command lands one latency later.
            let ahead = t + args.latency_s;
            let u = ws * (omega * ahead).sin() + wc * (omega * ahead).cos();
            let mut command = [0.0; 6];
            command[args.axis] = u;
            let _ = publisher.publish(WrenchStamped::new(
                msg.header.stamp.to_ns(),
                &args.mount,
                &command,
            ));
        }
        if last_report.elapsed() >= Duration::from_secs(1) && window.1 > 0 {
            let rms = (window.0 / window.1 as f64).sqrt();
            let first = *first_rms.get_or_insert(rms);
            println!(
                "{:>5.1} s: tonal force at {} {:.3} N rms ({:+.1} dB against the first second); weights {ws:.3}, {wc:.3}",
                start.elapsed().as_secs_f64(),
                args.mount,
                rms,
                20.0 * (rms / first).log10()
            );
            window = (0.0, 0);
            last_report = Instant::now();
        }
        if idle {
            std::thread::sleep(Duration::from_micros(50));
        }
    }
    Ok(())
}
