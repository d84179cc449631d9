//! `mountsim sweep`: a design study over configuration values on the exact linear reference.

use std::path::PathBuf;

use anyhow::Context;

use super::DampingArg;
use mountsim::config::Input;
use mountsim::design::sweep::{show_value, Metric, Study, SweepReport, Variation};
use mountsim::design::CylindricalMount;
use mountsim::report::plot::{Curve, Figure, HeatMap};
use mountsim::sensor::Sensor;

#[derive(Debug, clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct SweepArgs {
    /// The baseline design (file or built-in name); each design is compared with it.
    config: String,
    /// `PATH=LO..HI:N` or `PATH=V1,V2,…`, e.g. `mounts.mount_2.mass=0.3..1.7:15`; repeatable.
    #[arg(long, required = true)]
    vary: Vec<Variation>,
    /// Vary all parameters together (same counts) instead of over their full grid.
    #[arg(long)]
    link: bool,
    /// What makes a design best: the widest improved band, or the lowest worst peak.
    #[arg(long, value_enum, default_value_t = MetricArg::Band)]
    metric: MetricArg,
    /// Study band, Hz.
    #[arg(long, num_args = 2, value_names = ["F0", "F1"], default_values_t = [300.0, 1000.0])]
    band: Vec<f64>,
    /// Frequency step, Hz.
    #[arg(long, default_value_t = 0.25)]
    step: f64,
    /// Excitation (default: the configuration's first excitation component).
    #[arg(long)]
    input: Option<Input>,
    #[arg(long, default_value = "total.force.z")]
    output: Sensor,
    #[arg(long, value_enum, default_value_t = DampingArg::Structural)]
    damping: DampingArg,
    /// Write every design as CSV.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Print the study and every design as JSON instead of text.
    #[arg(long, conflicts_with = "retune")]
    json: bool,
    /// Line plot (one parameter, or linked) or heat map (two), .png or .svg.
    #[arg(long, value_parser = super::plot_path)]
    plot: Option<PathBuf>,
    /// Also print the cylinder geometry (design-mount) for the best design's mount masses.
    #[arg(long)]
    retune: bool,
    /// Rubber for --retune, Pa.
    #[arg(long, default_value_t = 5.0e6)]
    youngs_modulus: f64,
    /// Rubber for --retune, kg/m³.
    #[arg(long, default_value_t = 1100.0)]
    density: f64,
    /// Inner over outer diameter for --retune.
    #[arg(long, default_value_t = 0.5)]
    alpha: f64,
}

/// `--metric`: what makes a design best ([`Metric`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum MetricArg {
    /// The widest improved-isolation band.
    Band,
    /// The lowest worst peak.
    Peak,
}

impl From<MetricArg> for Metric {
    fn from(m: MetricArg) -> Metric {
        match m {
            MetricArg::Band => Metric::Band,
            MetricArg::Peak => Metric::Peak,
        }
    }
}

pub fn run(args: &SweepArgs) -> anyhow::Result<()> {
    super::check_outputs(&[&args.csv], &[args.config.clone().into()])?;
    let baseline = super::load(Some(&args.config))?;
    let input = match args.input.clone() {
        Some(c) => c,
        None => baseline
            .excitation
            .first()
            .map(|e| e.component.clone())
            .context("the configuration has no excitation: give --input")?,
    };
    let study = Study {
        input: input.clone(),
        output: args.output.clone(),
        band: [args.band[0], args.band[1]],
        step_hz: args.step,
        damping: args.damping.into(),
        linked: args.link,
    };
    let metric = Metric::from(args.metric);
    let report = SweepReport::run(&baseline, &args.vary, &study, metric)?;
    let designs = &report.designs;
    let names: Vec<&str> = report.parameters.iter().map(String::as_str).collect();

    if let Some(path) = &args.csv {
        super::write_file(path, |out| report.write_csv(out))?;
    }

    let (label, unit) = metric.label();
    if let Some(path) = &args.plot {
        let title = format!(
            "{}: {label}, {input} → {}, {}–{} Hz",
            baseline.name, args.output, args.band[0], args.band[1]
        );
        let axis = |i: usize| format!("{} ({})", names[i], report.units[i]);
        if args.vary.len() == 2 && !args.link {
            let (xs, ys) = (args.vary[0].values.clone(), args.vary[1].values.clone());
            let values = (0..ys.len())
                .map(|iy| {
                    (0..xs.len())
                        .map(|ix| metric.of(&designs[ix * ys.len() + iy]))
                        .collect()
                })
                .collect();
            HeatMap {
                title,
                x_label: axis(0),
                y_label: axis(1),
                value_label: format!("{label} ({unit})"),
                xs,
                ys,
                values,
                overlay: Vec::new(),
            }
            .write(path)?;
        } else {
            anyhow::ensure!(
                args.vary.len() == 1 || args.link,
                "--plot draws one parameter, two as a heat map, or linked ones"
            );
            let x: Vec<f64> = designs.iter().map(|d| d.values[0]).collect();
            let y: Vec<f64> = designs.iter().map(|d| metric.of(d)).collect();
            Figure {
                title,
                x_label: Some(if args.link {
                    format!("{} (linked: {})", axis(0), names[1..].join(", "))
                } else {
                    axis(0)
                }),
                y_label: format!("{label} ({unit})"),
                curves: vec![Curve::new(label, x, y)],
                log_x: false,
            }
            .write(path)?;
        }
    }

    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    let failed = report.invalid();
    println!(
        "{} designs of {} ({input} → {}, {}–{} Hz, {:?} damping){}",
        designs.len(),
        baseline.name,
        args.output,
        args.band[0],
        args.band[1],
        args.damping,
        if failed > 0 {
            format!(", {failed} invalid (see the CSV)")
        } else {
            String::new()
        }
    );
    let best = report.best().context("no design could be evaluated")?;
    println!("best by {label}:");
    for ((name, unit), value) in names.iter().zip(&report.units).zip(&best.values) {
        println!("  {name} = {} {unit}", show_value(*value));
    }
    if best.band_width_hz > 0.0 {
        println!(
            "  below {} from {:.1} to {:.1} Hz ({:.1} Hz wide); worst peak {:.2} dB",
            baseline.name, best.band_from_hz, best.band_to_hz, best.band_width_hz, best.peak_db
        );
    } else {
        println!(
            "  nowhere below {} in the band; worst peak {:.2} dB",
            baseline.name, best.peak_db
        );
    }

    if args.retune {
        let config = mountsim::design::sweep::apply(&baseline, &args.vary, &best.values)?;
        println!(
            "cylinder geometry for the best masses (E = {} Pa, ρ = {} kg/m³, α = {}):",
            args.youngs_modulus, args.density, args.alpha
        );
        for mount in &config.mounts {
            // The mount's internal resonance with both elements at the axial (z) stiffness.
            let k = mount.unit_bushing.stiffness.z;
            let target = mountsim::design::mount_resonance_hz(k, mount.mass);
            let cylinder = CylindricalMount {
                stiffness: k,
                youngs_modulus: args.youngs_modulus,
                density: args.density,
                alpha: args.alpha,
            };
            let g = cylinder.design(target)?;
            println!(
                "  {:<10} m = {:.4} kg → {:.1} Hz: length {:.2} mm, outer Ø {:.2} mm, inner Ø {:.2} mm",
                mount.name,
                g.mass,
                g.resonance_hz,
                1e3 * g.length,
                1e3 * g.outer_diameter,
                1e3 * g.inner_diameter
            );
        }
    }
    Ok(())
}
