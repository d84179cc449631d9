//! `mountsim waterfall`: a recorded run-up as a waterfall against shaft speed with the orders and
//! the model's modes over it (a Campbell diagram), and order cuts beside the exact model.

use std::path::PathBuf;

use anyhow::Context;

use mountsim::bag::Bag;
use mountsim::config::Component;
use mountsim::report::plot::{Curve, Figure, HeatMap};
use mountsim::report::runup::RunupReport;
use mountsim::spectrum::runup::{read_runup, ShaftTopic};
use mountsim::spectrum::to_db;

#[derive(Debug, clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct WaterfallArgs {
    /// A bag of a run-up: recorded by mountsim (the shaft is the `motor_runup` of the
    /// configuration it embeds), or any rosbag2 bag with a shaft topic (--shaft-topic).
    bag: PathBuf,
    /// The shaft from this topic's `sensor_msgs/msg/JointState` messages instead: the angle
    /// (`position`, rad) where every message has one, else the speed (`velocity`, rad/s)
    /// integrated; their header stamps on the signal's clock.
    #[arg(long, visible_alias = "speed-topic")]
    shaft_topic: Option<String>,
    /// With --shaft-topic: the joint by name (default: each message's first).
    #[arg(long, requires = "shaft_topic")]
    joint: Option<String>,
    /// Transmitted-force component: force|torque.x|y|z.
    #[arg(long, default_value = "force.z")]
    output: Component,
    /// `total` or a mount name (the frame_id on /mount/force).
    #[arg(long, default_value = "total")]
    mount: String,
    /// Output topic (default: /mount/total_force for `total`, else /mount/force).
    #[arg(long)]
    output_topic: Option<String>,
    /// The waterfall's line spacing, Hz (Hann segments of rate/resolution samples, half overlap).
    #[arg(long, default_value_t = 2.0)]
    resolution_hz: f64,
    /// Orders to cut (default: the run-up's own).
    #[arg(long, value_delimiter = ',')]
    orders: Vec<f64>,
    /// Shaft revolutions per order-cut window (the order resolution is 1/this).
    #[arg(long, default_value_t = 8.0)]
    revolutions: f64,
    /// The waterfall with the order lines and the model's modes over it, to .png or .svg.
    #[arg(long, value_parser = super::plot_path)]
    plot: Option<PathBuf>,
    /// The order cuts beside the exact model's order response, to .png or .svg.
    #[arg(long, value_parser = super::plot_path)]
    orders_plot: Option<PathBuf>,
    /// Write the order cuts: `order,speed_rpm,frequency_hz,amplitude,exact,phase_deg`.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Print the report (waterfall included) as JSON.
    #[arg(long)]
    json: bool,
    /// Skip damaged chunks (each reported with its offset) instead of failing on the first.
    #[arg(long)]
    skip_damaged: bool,
}

pub fn waterfall(args: &WaterfallArgs) -> anyhow::Result<()> {
    let bag = Bag::open(&args.bag)?;
    let mut inputs = bag.files.clone();
    inputs.push(args.bag.join("metadata.yaml"));
    super::check_outputs(&[&args.csv, &args.plot, &args.orders_plot], &inputs)?;
    let (signal, sensor) = mountsim::spectrum::from_bag::Signal::transmitted(
        &args.mount,
        args.output,
        args.output_topic.as_deref(),
    );
    let shaft_topic = args.shaft_topic.as_ref().map(|topic| ShaftTopic {
        topic: topic.clone(),
        joint: args.joint.clone(),
    });
    let recorded = read_runup(
        &bag,
        &signal,
        shaft_topic.as_ref(),
        super::simulate::read_mode(args.skip_damaged),
    )
    .with_context(|| format!("reading {}", args.bag.display()))?;
    super::simulate::report_problems(&bag, &recorded.files);
    let orders: Vec<f64> = match (args.orders.is_empty(), &recorded.runup) {
        (false, _) => args.orders.clone(),
        (true, Some(runup)) => runup.orders.iter().map(|(o, _)| *o).collect(),
        (true, None) => {
            anyhow::bail!("--orders: the bag names no orders of its own; say which to cut")
        }
    };
    let model = recorded
        .config
        .as_ref()
        .map_or_else(|| args.bag.display().to_string(), |c| c.name.clone());
    let report = RunupReport::new(
        &args.bag.display().to_string(),
        &recorded,
        &sensor,
        &signal,
        &orders,
        args.revolutions,
        args.resolution_hz,
    )
    .map_err(|e| match e {
        mountsim::spectrum::runup::OrderError::BadResolution { .. } => {
            anyhow::anyhow!("--resolution-hz: {e}")
        }
        mountsim::spectrum::runup::OrderError::BadWindow { .. } => {
            anyhow::anyhow!("--revolutions: {e}")
        }
        _ => anyhow::Error::new(e),
    })
    .with_context(|| format!("analysing {}", args.bag.display()))?;

    if let Some(path) = &args.csv {
        write_csv(path, &report)?;
    }
    if let Some(path) = &args.plot {
        campbell(&report, &model).write(path)?;
    }
    if let Some(path) = &args.orders_plot {
        order_cuts(&report, &model).write(path)?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_text(&report);
    }
    Ok(())
}

fn write_csv(path: &std::path::Path, report: &RunupReport) -> anyhow::Result<()> {
    super::write_file(path, |out| {
        writeln!(
            out,
            "order,speed_rpm,frequency_hz,amplitude,exact,phase_deg"
        )?;
        for o in &report.orders {
            let c = &o.cut;
            for k in 0..c.amplitude.len() {
                // Without the bag's configuration there is no exact model: the column is empty.
                let exact = o.exact.get(k).map(|e| format!("{e:e}")).unwrap_or_default();
                writeln!(
                    out,
                    "{},{},{},{:e},{exact},{}",
                    c.order, c.speed_rpm[k], c.frequency_hz[k], c.amplitude[k], c.phase_deg[k]
                )?;
            }
        }
        Ok(())
    })
}

/// The colour scale of the waterfall plot, dB below its highest line.
const DYNAMIC_RANGE_DB: f64 = 80.0;

/// The waterfall in dB over speed and frequency, the orders as lines through the origin and
/// the model's modes across (dashed).
fn campbell(report: &RunupReport, model: &str) -> HeatMap {
    let fall = &report.waterfall;
    // 80 dB below the highest line, as a waterfall is read: deeper is round-off.
    let top = fall
        .amplitude
        .iter()
        .flatten()
        .fold(f64::NEG_INFINITY, |a, &b| a.max(to_db(b)));
    let values = (0..fall.frequencies_hz.len())
        .map(|line| {
            fall.amplitude
                .iter()
                .map(|s| to_db(s[line]).max(top - DYNAMIC_RANGE_DB))
                .collect()
        })
        .collect();
    let [lo, hi] = report.speed_rpm;
    let mut overlay: Vec<Curve> = report
        .orders
        .iter()
        .map(|o| {
            let order = o.cut.order;
            Curve::new(
                format!("{order}"),
                vec![lo, hi],
                vec![order * lo / 60.0, order * hi / 60.0],
            )
        })
        .collect();
    let mut shown: Vec<f64> = Vec::new();
    for &mode in &report.modes_hz {
        // Modes within 1 % of one already drawn would draw the same line.
        if shown.iter().all(|m| (mode - m).abs() > 0.01 * m) {
            shown.push(mode);
            overlay
                .push(Curve::new(format!("{mode:.0} Hz"), vec![lo, hi], vec![mode, mode]).dashed());
        }
    }
    HeatMap {
        title: format!(
            "{model}: {} in a run-up{}, {:.0}–{:.0} rpm (Hann, {:.2} Hz lines)",
            report.output,
            on_input(report),
            lo,
            hi,
            fall.resolution_hz
        ),
        x_label: "shaft speed (rpm)".into(),
        y_label: "frequency (Hz)".into(),
        value_label: format!("amplitude (dB re 1 {})", report.unit),
        xs: fall.speed_rpm.clone(),
        ys: fall.frequencies_hz.clone(),
        values,
        overlay,
    }
}

/// Each order's cut in dB against speed, its exact order response dashed in the same colour.
fn order_cuts(report: &RunupReport, model: &str) -> Figure {
    let mut curves = Vec::new();
    for (i, o) in report.orders.iter().enumerate() {
        let c = &o.cut;
        let db = |v: &[f64]| v.iter().map(|x| to_db(*x)).collect::<Vec<_>>();
        curves.push(
            Curve::new(
                format!("order {} (R = {} rev)", c.order, c.revolutions),
                c.speed_rpm.clone(),
                db(&c.amplitude),
            )
            .color(i),
        );
        if o.input_amplitude > 0.0 && !o.exact.is_empty() {
            curves.push(
                Curve::new(
                    format!("order {}: exact model × {}", c.order, o.input_amplitude),
                    c.speed_rpm.clone(),
                    db(&o.exact),
                )
                .dashed()
                .color(i),
            );
        }
    }
    Figure {
        title: format!(
            "{model}: order cuts of {} against the exact model",
            report.output
        ),
        x_label: Some("shaft speed (rpm)".into()),
        y_label: format!("amplitude (dB re 1 {})", report.unit),
        curves,
        log_x: false,
    }
}

/// ` on torque.x`: the run-up's input, where the bag names one.
fn on_input(report: &RunupReport) -> String {
    report
        .input
        .as_ref()
        .map(|i| format!(" on {i}"))
        .unwrap_or_default()
}

fn print_text(report: &RunupReport) {
    let fall = &report.waterfall;
    println!(
        "{}: {} in a run-up{}, {:.0}–{:.0} rpm over {:.3} s",
        report.bag,
        report.output,
        on_input(report),
        report.speed_rpm[0],
        report.speed_rpm[1],
        report.duration_s
    );
    println!(
        "waterfall: {} segments of {} samples (Hann, half overlap), lines {:.3} Hz apart",
        fall.time_s.len(),
        fall.nperseg,
        fall.resolution_hz
    );
    for o in &report.orders {
        let c = &o.cut;
        print!(
            "order {}: {} windows of {} revolutions (resolution {:.3} orders)",
            c.order,
            c.amplitude.len(),
            c.revolutions,
            1.0 / c.revolutions
        );
        if let Some(p) = &o.peak {
            print!(
                "; peak {:.4e} {} at {:.0} rpm ({:.1} Hz, ±{:.0} rpm)",
                p.amplitude,
                report.unit,
                p.speed_rpm,
                p.frequency_hz,
                0.5 * p.speed_span_rpm,
            );
            if let Some(exact) = p.exact {
                print!(", exact model {exact:.4e}");
            }
        }
        match o.worst_db_off_resonance {
            Some(db) => println!(
                "; within {:.2} dB of the exact model more than 2 % from every mode",
                db.abs()
            ),
            None => println!(),
        }
    }
}
