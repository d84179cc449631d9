//! `mountsim fft`: frequency response (Welch H1, with coherence) or output spectrum of a recorded bag.

use std::path::PathBuf;

use anyhow::Context;

use mountsim::bag::Bag;
use mountsim::config::Component;
use mountsim::msg::topic::EXCITATION_APPLIED;
use mountsim::report::plot::{Curve, Figure};
use mountsim::report::response::FftReport;
use mountsim::sensor::Sensor;
use mountsim::spectrum::from_bag::{
    exact_response, welch_from_bag, BagSpectra, BandError, InBand, Signal,
};
use mountsim::spectrum::to_db;
use mountsim::spectrum::welch::{Spectra, MAX_NPERSEG};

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
    let (output, sensor) =
        Signal::transmitted(&args.mount, args.output, args.output_topic.as_deref());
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
    super::simulate::report_problems(&bag, &result.files);
    for warning in &result.warnings {
        eprintln!("warning: {warning}");
    }
    let band = args.band.as_ref().map(|b| [b[0], b[1]]);
    let lines = result.in_band(band, args.input.is_some()).map_err(|e| {
        let hint = match e {
            BandError::Empty { .. } => ": widen the band or raise --nperseg",
            _ => "",
        };
        match band {
            Some([f0, f1]) => anyhow::anyhow!("--band {f0} {f1}: {e}{hint}"),
            None => anyhow::anyhow!("the spectrum: {e}{hint}"),
        }
    })?;
    let in_band = &lines.lines;
    let report = FftReport::new(
        &args.bag.display().to_string(),
        &sensor,
        args.input,
        args.nperseg,
        &result,
        &lines,
    );
    let unit = &report.unit;

    if let Some(path) = &args.csv {
        write_csv(path, &result.spectra, in_band, args.input.is_some())?;
    }

    if let Some(path) = &args.plot {
        plot(path, args, &result, &lines, &sensor, &output, unit)?;
    }

    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_text(args, &result, &report);
    }
    Ok(())
}

/// The lines in the band: |H1|, phase and coherence with an input, else the output's PSD.
fn write_csv(
    path: &std::path::Path,
    s: &Spectra,
    in_band: &[usize],
    with_input: bool,
) -> anyhow::Result<()> {
    super::write_file(path, |out| {
        if with_input {
            writeln!(out, "frequency_hz,magnitude,phase_deg,coherence")?;
            for &k in in_band {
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
            for &k in in_band {
                writeln!(out, "{},{:e}", s.frequencies_hz[k], s.output_psd[k])?;
            }
        }
        Ok(())
    })
}

/// The spectrum in dB, with the exact model of the bag's embedded configuration over it when
/// there is an input.
fn plot(
    path: &std::path::Path,
    args: &FftArgs,
    result: &BagSpectra,
    lines: &InBand,
    sensor: &Sensor,
    output: &Signal,
    unit: &str,
) -> anyhow::Result<()> {
    let (freqs, magnitude) = (&lines.frequencies_hz, &lines.magnitude);
    let mut curves = vec![Curve::new(
        format!(
            "{} (Welch, {} segments)",
            if args.input.is_some() {
                "H1 from the bag"
            } else {
                "spectrum"
            },
            result.spectra.segments
        ),
        freqs.clone(),
        magnitude.iter().map(|m| to_db(*m)).collect(),
    )];
    if let (Some(input), Some(config)) = (args.input, &result.config) {
        let (exact, through_cell) = exact_response(
            config,
            result.rate_hz,
            &input.into(),
            sensor,
            &output.topic,
            freqs,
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
    Ok(())
}

/// The report as text: what was read, the peaks and dips, the coherence, the memory taken.
fn print_text(args: &FftArgs, result: &BagSpectra, report: &FftReport) {
    let unit = &report.unit;
    println!(
        "{}: {} samples at {:.1} Hz, {} segments of {}{}",
        args.bag.display(),
        result.samples,
        result.rate_hz,
        result.spectra.segments,
        args.nperseg,
        if result.irregular_steps > 0 {
            format!(", {} irregular stamp steps", result.irregular_steps)
        } else {
            String::new()
        }
    );
    for p in &report.peaks {
        println!(
            "  peak            {:>9.2} Hz  {:>12.5e} {unit}",
            p.frequency_hz, p.magnitude
        );
    }
    for a in &report.antiresonances {
        println!(
            "  anti-resonance  {:>9.2} Hz  {:>12.5e} {unit}",
            a.frequency_hz, a.magnitude
        );
    }
    if let Some(c) = report.coherence_min_in_band {
        let [f0, f1] = report.band;
        println!("  coherence ≥ {c:.4} over {f0}–{f1} Hz");
    }
    if let Some(rss) = mountsim::run::peak_rss_mib() {
        println!("peak RSS {rss:.1} MiB");
    }
}
