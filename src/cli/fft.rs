//! `mountsim fft`: frequency response (Welch H1, with coherence) or output spectrum of a recorded bag.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use serde_json::json;

use mountsim::bag::Bag;
use mountsim::config::Component;
use mountsim::msg::topic::{EXCITATION_APPLIED, MOUNT_FORCE, TOTAL_FORCE};
use mountsim::report::plot::{Curve, Figure};
use mountsim::sensor::{Location, Sensor};
use mountsim::spectrum::from_bag::{exact_response, welch_from_bag, Signal};
use mountsim::spectrum::welch::MAX_NPERSEG;
use mountsim::spectrum::{antiresonances, peaks, to_db};

/// Peaks in measured spectra must stand out by this much: estimates ripple where models do not.
const MEASURED_PROMINENCE_DB: f64 = 3.0;

#[derive(Debug, clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct FftArgs {
    /// A bag directory or .mcap file (any rosbag2 MCAP bag with WrenchStamped topics).
    bag: PathBuf,
    /// Excitation component (on --input-topic); without it, the output's spectrum alone.
    #[arg(long)]
    input: Option<Component>,
    /// Transmitted-force component: force|torque.x|y|z.
    #[arg(long, default_value = "force.z")]
    output: Component,
    /// `total` or a mount name (the frame_id on /mount/force).
    #[arg(long, default_value = "total")]
    mount: String,
    /// Band for peaks, anti-resonances and the minimum coherence, Hz.
    #[arg(long, num_args = 2, value_names = ["F0", "F1"])]
    band: Option<Vec<f64>>,
    /// Samples per Welch segment.
    #[arg(long, default_value_t = 8192)]
    nperseg: usize,
    #[arg(long, default_value = EXCITATION_APPLIED)]
    input_topic: String,
    /// Output topic (default: /mount/total_force for `total`, else /mount/force).
    #[arg(long)]
    output_topic: Option<String>,
    /// Write `frequency_hz,magnitude,phase_deg,coherence` (or `frequency_hz,psd`) here.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Plot to .png or .svg, with the analytic response of the bag's configuration overlaid.
    #[arg(long, value_parser = super::plot_path)]
    plot: Option<PathBuf>,
    #[arg(long)]
    json: bool,
    /// Skip damaged chunks (each reported with its offset) instead of failing on the first.
    #[arg(long)]
    skip_damaged: bool,
}

pub fn fft(args: &FftArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        (16..=MAX_NPERSEG).contains(&args.nperseg),
        "--nperseg {}: samples per segment must be 16 to {MAX_NPERSEG}",
        args.nperseg
    );
    let bag = Bag::open(&args.bag)?;
    let mut inputs = bag.files.clone();
    inputs.push(args.bag.join("metadata.yaml"));
    super::check_outputs(&[&args.csv, &args.plot], &inputs)?;
    let total = args.mount == "total";
    let output = Signal {
        topic: args
            .output_topic
            .clone()
            .unwrap_or_else(|| if total { TOTAL_FORCE } else { MOUNT_FORCE }.to_string()),
        frame_id: (!total).then(|| args.mount.clone()),
        component: args.output,
    };
    let input = args.input.map(|component| Signal {
        topic: args.input_topic.clone(),
        frame_id: None,
        component,
    });
    let result = welch_from_bag(
        &bag,
        input.as_ref(),
        &output,
        args.nperseg,
        super::simulate::read_mode(args.skip_damaged),
    )
    .with_context(|| format!("reading {}", args.bag.display()))?;
    super::simulate::report_damage(&result.files, &bag.files);
    for warning in &result.warnings {
        eprintln!("warning: {warning}");
    }
    let s = &result.spectra;
    let nyquist = 0.5 * result.rate_hz;
    let (f0, f1) = match &args.band {
        Some(b) => (b[0], b[1]),
        None => (1.0, nyquist),
    };
    anyhow::ensure!(
        f0.is_finite() && f1.is_finite() && 0.0 <= f0 && f0 < f1,
        "--band {f0} {f1}: need 0 ≤ F0 < F1"
    );
    anyhow::ensure!(
        f1 <= nyquist,
        "--band {f0} {f1}: beyond the bag's Nyquist frequency, {nyquist} Hz (sampled at {} Hz)",
        result.rate_hz
    );
    let in_band: Vec<usize> = (0..s.frequencies_hz.len())
        .filter(|&k| s.frequencies_hz[k] >= f0 && s.frequencies_hz[k] <= f1)
        .collect();
    anyhow::ensure!(
        !in_band.is_empty(),
        "--band {f0} {f1}: holds no frequency of the spectrum (its lines are {} Hz apart: widen the \
         band or raise --nperseg)",
        result.rate_hz / args.nperseg as f64
    );
    let freqs: Vec<f64> = in_band.iter().map(|&k| s.frequencies_hz[k]).collect();
    let (magnitude, unit): (Vec<f64>, String) = match args.input {
        Some(input) => (
            in_band.iter().map(|&k| s.h1[k].norm()).collect(),
            format!("{}/{}", args.output.unit(), input.unit()),
        ),
        None => (
            in_band.iter().map(|&k| s.output_psd[k].sqrt()).collect(),
            format!("{}/√Hz", args.output.unit()),
        ),
    };
    let found_peaks = peaks(&freqs, &magnitude, MEASURED_PROMINENCE_DB);
    let found_anti = antiresonances(&freqs, &magnitude, MEASURED_PROMINENCE_DB);
    let coherence_min = args.input.map(|_| {
        in_band
            .iter()
            .map(|&k| s.coherence[k])
            .fold(f64::INFINITY, f64::min)
    });

    if let Some(path) = &args.csv {
        let mut out = std::io::BufWriter::new(
            std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
        );
        if args.input.is_some() {
            writeln!(out, "frequency_hz,magnitude,phase_deg,coherence")?;
            for &k in &in_band {
                let h = s.h1[k];
                writeln!(
                    out,
                    "{},{:e},{},{}",
                    s.frequencies_hz[k],
                    h.norm(),
                    h.arg().to_degrees(),
                    s.coherence[k]
                )?;
            }
        } else {
            writeln!(out, "frequency_hz,psd")?;
            for &k in &in_band {
                writeln!(out, "{},{:e}", s.frequencies_hz[k], s.output_psd[k])?;
            }
        }
        out.flush()?;
    }

    let sensor = Sensor {
        location: if total {
            Location::Total
        } else {
            Location::Mount(args.mount.clone())
        },
        component: args.output,
    };
    if let Some(path) = &args.plot {
        let mut curves = vec![Curve::new(
            format!(
                "{} (Welch, {} segments)",
                if args.input.is_some() {
                    "H1 from the bag"
                } else {
                    "spectrum"
                },
                s.segments
            ),
            freqs.clone(),
            magnitude.iter().map(|m| to_db(*m)).collect(),
        )];
        if let (Some(input), Some(config)) = (args.input, &result.config) {
            let (exact, through_cell) = exact_response(
                config,
                result.rate_hz,
                &input.into(),
                &sensor,
                &output.topic,
                &freqs,
            )?;
            curves.push(
                Curve::new(
                    format!(
                        "exact model of {} (viscous, ZOH){}",
                        config.name,
                        if through_cell { " × load cell" } else { "" }
                    ),
                    freqs.clone(),
                    exact.iter().map(|m| to_db(*m)).collect(),
                )
                .dashed(),
            );
        }
        let name = result
            .config
            .as_ref()
            .map(|c| c.name.clone())
            .unwrap_or_else(|| args.bag.display().to_string());
        let (title, y_label) = match args.input {
            Some(input) => (
                format!("{name}: {input} → {sensor}, from the recorded run"),
                format!("|{sensor} / {input}| (dB re 1 {unit})"),
            ),
            None => (
                format!("{name}: spectrum of {sensor}"),
                format!("{sensor} (dB re 1 {unit})"),
            ),
        };
        Figure {
            x_label: None,
            title,
            y_label,
            curves,
            log_x: false,
        }
        .write(path)?;
    }

    if args.json {
        let out = json!({
            "bag": args.bag.display().to_string(),
            "output": sensor.to_string(),
            "input": args.input.map(|c| c.to_string()),
            "unit": unit,
            "sample_rate_hz": result.rate_hz,
            "samples": result.samples,
            "segments": s.segments,
            "nperseg": args.nperseg,
            "irregular_steps": result.irregular_steps,
            "band": [f0, f1],
            "peaks": found_peaks,
            "antiresonances": found_anti,
            "coherence_min_in_band": coherence_min,
            "warnings": result.warnings,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!(
        "{}: {} samples at {:.1} Hz, {} segments of {}{}",
        args.bag.display(),
        result.samples,
        result.rate_hz,
        s.segments,
        args.nperseg,
        if result.irregular_steps > 0 {
            format!(", {} irregular stamp steps", result.irregular_steps)
        } else {
            String::new()
        }
    );
    for p in &found_peaks {
        println!(
            "  peak            {:>9.2} Hz  {:>12.5e} {unit}",
            p.frequency_hz, p.magnitude
        );
    }
    for a in &found_anti {
        println!(
            "  anti-resonance  {:>9.2} Hz  {:>12.5e} {unit}",
            a.frequency_hz, a.magnitude
        );
    }
    if let Some(c) = coherence_min {
        println!("  coherence ≥ {c:.4} over {f0}–{f1} Hz");
    }
    if let Some(rss) = mountsim::run::peak_rss_mib() {
        println!("peak RSS {rss:.1} MiB");
    }
    Ok(())
}
