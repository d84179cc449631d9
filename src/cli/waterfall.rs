//! `mountsim waterfall`: a recorded run-up as a waterfall against shaft speed with the orders and
//! the model's modes over it (a Campbell diagram), and order cuts beside the exact model.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;

use mountsim::bag::Bag;
use mountsim::config::Component;
use mountsim::report::plot::{Curve, Figure, HeatMap};
use mountsim::report::runup::RunupReport;
use mountsim::spectrum::runup::read_runup;
use mountsim::spectrum::to_db;

#[derive(Debug, clap::Args)]
pub struct WaterfallArgs {
    /// A bag of a run-up (`motor_runup` excitation) recorded by mountsim: the shaft's speed is
    /// taken from the configuration it embeds.
    bag: PathBuf,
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
    let (signal, sensor) =
        super::fft::output_signal(&args.mount, args.output, args.output_topic.as_deref());
    let recorded = read_runup(&bag, &signal, super::simulate::read_mode(args.skip_damaged))
        .with_context(|| format!("reading {}", args.bag.display()))?;
    super::simulate::report_damage(&recorded.files, &bag.files);
    let orders: Vec<f64> = match args.orders.is_empty() {
        true => recorded.runup.orders.iter().map(|(o, _)| *o).collect(),
        false => args.orders.clone(),
    };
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
        campbell(&report, &recorded.config.name).write(path)?;
    }
    if let Some(path) = &args.orders_plot {
        order_cuts(&report, &recorded.config.name).write(path)?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_text(&report);
    }
    Ok(())
}

fn write_csv(path: &std::path::Path, report: &RunupReport) -> anyhow::Result<()> {
    let mut out = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
    );
    writeln!(
        out,
        "order,speed_rpm,frequency_hz,amplitude,exact,phase_deg"
    )?;
    for o in &report.orders {
        let c = &o.cut;
        for k in 0..c.amplitude.len() {
            writeln!(
                out,
                "{},{},{},{:e},{:e},{}",
                c.order,
                c.speed_rpm[k],
                c.frequency_hz[k],
                c.amplitude[k],
                o.exact[k],
                c.phase_deg[k]
            )?;
        }
    }
    out.flush()?;
    Ok(())
}

/// The waterfall in dB over speed and frequency, the orders as lines through the origin and
/// the model's modes across (dashed).
fn campbell(report: &RunupReport, model: &str) -> HeatMap {
    let fall = &report.waterfall;
    let values = (0..fall.frequencies_hz.len())
        .map(|line| fall.amplitude.iter().map(|s| to_db(s[line])).collect())
        .collect();
    let (lo, hi) = (
        report.speed_rpm[0].min(report.speed_rpm[1]),
        report.speed_rpm[0].max(report.speed_rpm[1]),
    );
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
            "{model}: {} in a run-up on {}, {:.0}–{:.0} rpm (Hann, {:.2} Hz lines)",
            report.output,
            report.input,
            report.speed_rpm[0],
            report.speed_rpm[1],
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
        if o.input_amplitude > 0.0 {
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

fn print_text(report: &RunupReport) {
    let fall = &report.waterfall;
    println!(
        "{}: {} in a run-up on {}, {:.0}–{:.0} rpm over {} s",
        report.bag,
        report.output,
        report.input,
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
                "; peak {:.4e} {} at {:.0} rpm ({:.1} Hz, ±{:.0} rpm), exact model {:.4e}",
                p.amplitude,
                report.unit,
                p.speed_rpm,
                p.frequency_hz,
                0.5 * p.speed_span_rpm,
                p.exact
            );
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
