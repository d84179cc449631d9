//! The frequency-domain commands: check, modes, frf, design-mount.

use std::path::PathBuf;

use anyhow::Context;

use mountsim::config::Config;
use mountsim::design::CylindricalMount;
use mountsim::linear::{frequency_grid, Frf, LinearModel};
use mountsim::report::plot::{Curve, Figure};
use mountsim::report::response::{CheckReport, FitReport, FrfReport, ModesReport, Response};
use mountsim::report::write_frf_csv;

use super::{DesignArgs, FrfArgs};

pub fn check(config: &Config, as_json: bool) -> anyhow::Result<()> {
    let report = CheckReport::of(config)?;
    if as_json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    let linear = LinearModel::new(config);
    let model = &linear.model;
    println!("model {}: valid", report.model);
    if !report.description.is_empty() {
        println!("  {}", report.description);
    }
    let du = &model.bodies[0];
    println!(
        "drive unit: {:.3} kg, inertia diag ({:.4}, {:.4}, {:.4}) kg·m², centre of mass ({:.3}, {:.3}, {:.3}) m",
        du.mass,
        du.inertia[(0, 0)],
        du.inertia[(1, 1)],
        du.inertia[(2, 2)],
        du.center_of_mass.x,
        du.center_of_mass.y,
        du.center_of_mass.z
    );
    let g = report.gravity;
    println!(
        "mounts: {}, total mass {:.3} kg, {} coordinates, gravity ({:.3}, {:.3}, {:.3}) m/s²",
        model.mounts.len(),
        report.total_mass_kg,
        report.coordinates,
        g[0],
        g[1],
        g[2]
    );
    println!(
        "\n{:<12} {:>22} {:>8}  {:>32}",
        "mount", "position (m)", "mass kg", "static load on base Fx Fy Fz (N)"
    );
    for (mount, load) in model.mounts.iter().zip(&report.static_loads) {
        let ring = &model.bodies[mount.ring];
        println!(
            "{:<12} ({:>6.3}, {:>6.3}, {:>6.3}) {:>8.3}  {:>10.2} {:>10.2} {:>10.2}",
            mount.name,
            mount.position.x,
            mount.position.y,
            mount.position.z,
            ring.mass,
            load.force[0],
            load.force[1],
            load.force[2]
        );
    }
    print_fits(&report.fits);
    println!();
    print_modes(&report.modes);
    for warning in &report.warnings {
        eprintln!("warning: {warning}");
    }
    Ok(())
}

/// `mountsim bushing`: one bushing's targets against their fits, per DOF, 10 points per decade
/// printed (and 50 per decade in the CSV).
pub fn bushing(
    config: &Config,
    mount: &str,
    side: &str,
    csv: Option<&std::path::Path>,
    plot: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    use mountsim::model::viscoelastic::{fits, log_grid};
    use mountsim::report::plot::{Curve, Figure, Panels};
    let known: Vec<&str> = config.mounts.iter().map(|m| m.name.as_str()).collect();
    anyhow::ensure!(
        config.mount(mount).is_some(),
        "--mount: no mount named `{mount}` (mounts: {})",
        known.join(", ")
    );
    let name = format!("{mount}.{side}_bushing");
    let fitted: Vec<_> = fits(config)
        .into_iter()
        .filter(|f| f.bushing == name)
        .collect();
    anyhow::ensure!(
        !fitted.is_empty(),
        "{name} is viscous (no `hysteresis` or `dynamic_stiffness`): its dynamic stiffness is \
         k + iωc, nothing is fitted"
    );
    let mut rows = String::from(
        "dof,frequency_hz,target_storage,target_loss_factor,fit_storage,fit_loss_factor\n",
    );
    for f in &fitted {
        let (dof, band, fit) = (f.dof, f.band, &f.fit);
        println!(
            "{name} {dof}: k0 {:.4e}, {} branches, worst storage error {:.3} %, worst loss-factor \
             error {:.2} % over {}–{} Hz",
            fit.relaxed,
            fit.branches.len(),
            100.0 * f.quality.storage_error,
            100.0 * f.quality.loss_factor_error,
            band[0],
            band[1]
        );
        if let Some(warning) = f.miss() {
            eprintln!("warning: {warning}");
        }
        println!(
            "  {:>10} {:>14} {:>8} {:>14} {:>8}",
            "f (Hz)", "target k'", "η", "fit k'", "η"
        );
        for freq in log_grid(band, 50.0) {
            let (storage, eta) = f.target.at(freq);
            let k = fit.at(freq);
            rows.push_str(&format!(
                "{dof},{freq},{storage},{eta},{},{}\n",
                k.re,
                k.im / k.re
            ));
        }
        for freq in log_grid(band, 10.0) {
            let (storage, eta) = f.target.at(freq);
            let k = fit.at(freq);
            println!(
                "  {freq:>10.2} {storage:>14.5e} {eta:>8.4} {:>14.5e} {:>8.4}",
                k.re,
                k.im / k.re
            );
        }
    }
    if let Some(path) = csv {
        std::fs::write(path, rows).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = plot {
        // Storage relative to the target's at the band's geometric middle, so that translations
        // (N/m) and rotations (N·m/rad) share an axis.
        let (mut storage, mut loss) = (Vec::new(), Vec::new());
        for (color, f) in fitted.iter().enumerate() {
            let grid = log_grid(f.band, 50.0);
            let middle = f.target.at((f.band[0] * f.band[1]).sqrt()).0;
            let target: Vec<(f64, f64)> = grid.iter().map(|&x| f.target.at(x)).collect();
            let fit: Vec<_> = grid.iter().map(|&x| f.fit.at(x)).collect();
            let percent = |k: f64| 100.0 * k / middle;
            let dof = f.dof.name();
            storage.push(
                Curve::new(
                    format!("{dof} target"),
                    grid.clone(),
                    target.iter().map(|t| percent(t.0)).collect(),
                )
                .color(color),
            );
            storage.push(
                Curve::new(
                    format!("{dof} fit ({} branches)", f.fit.branches.len()),
                    grid.clone(),
                    fit.iter().map(|k| percent(k.re)).collect(),
                )
                .dashed()
                .color(color),
            );
            loss.push(
                Curve::new(
                    format!("{dof} target"),
                    grid.clone(),
                    target.iter().map(|t| t.1).collect(),
                )
                .color(color),
            );
            loss.push(
                Curve::new(
                    format!("{dof} fit"),
                    grid,
                    fit.iter().map(|k| k.im / k.re).collect(),
                )
                .dashed()
                .color(color),
            );
        }
        Panels(vec![
            Figure {
                title: format!("{name}: storage stiffness, target and fit"),
                x_label: None,
                y_label: "k' (% of the target's at the band's middle)".into(),
                curves: storage,
                log_x: true,
            },
            Figure {
                title: format!("{name}: loss factor, target and fit"),
                x_label: None,
                y_label: "η".into(),
                curves: loss,
                log_x: true,
            },
        ])
        .write(path)?;
    }
    Ok(())
}

/// The fit of every bushing DOF that is not viscous.
fn print_fits(fits: &[FitReport]) {
    if fits.is_empty() {
        return;
    }
    println!(
        "\n{:<24} {:>3} {:>9} {:>13} {:>9} {:>12} {:>16}",
        "rubber bushing",
        "dof",
        "source",
        "band (Hz)",
        "branches",
        "storage err",
        "loss-factor err"
    );
    for f in fits {
        println!(
            "{:<24} {:>3} {:>9} {:>6}–{:<6} {:>9} {:>11.3}% {:>15.2}%",
            f.bushing,
            f.dof.name(),
            if f.measured { "measured" } else { "η" },
            f.band_hz[0],
            f.band_hz[1],
            f.branches,
            100.0 * f.quality.storage_error,
            100.0 * f.quality.loss_factor_error
        );
    }
}

/// The damped modes of a configuration with fitted rubber, `None` for a viscous one (whose
/// undamped modes are what its users compare with the paper).
fn print_modes(report: &ModesReport) {
    let damped = report.damped_modes.as_deref();
    let damped_header = if damped.is_some() {
        format!(" {:>14} {:>8}", "damped (Hz)", "ζ (%)")
    } else {
        String::new()
    };
    println!(
        "{:>4} {:>12}  {:<16} {:>8}{damped_header}",
        "mode", "freq (Hz)", "moves most", "share"
    );
    for (i, mode) in report.modes.iter().enumerate() {
        let damped = match damped.and_then(|d| d.get(i)) {
            Some(d) => format!(" {:>14.3} {:>8.3}", d.frequency_hz, 100.0 * d.damping_ratio),
            None => String::new(),
        };
        println!(
            "{:>4} {:>12.3}  {:<16} {:>7.1}%{damped}",
            i + 1,
            mode.frequency_hz,
            mode.label,
            100.0 * mode.participation
        );
    }
    if damped.is_some() {
        println!(
            "damped: the time engines' system (relaxed springs and the rubber's Maxwell branches), \
             its modes in ascending order beside the undamped ones at `stiffness`"
        );
    }
}

pub fn modes(config: &Config, as_json: bool) -> anyhow::Result<()> {
    let report = ModesReport::of(config)?;
    if as_json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("model {}", config.name);
        print_modes(&report);
    }
    Ok(())
}

pub fn frf(args: &FrfArgs) -> anyhow::Result<()> {
    let inputs = [&args.config, &args.compare]
        .map(|spec| spec.iter().map(PathBuf::from).collect::<Vec<_>>())
        .concat();
    super::check_outputs(&[&args.csv, &args.plot], &inputs)?;
    let config = super::load(args.config.as_deref())?;
    let grid = frequency_grid(args.from, args.to, args.step)
        .map_err(|e| anyhow::anyhow!("--from/--to/--step: {e}"))?;
    // In parts, so that a long grid shows its progress on a terminal (each part in parallel).
    let compute = |config: &Config| -> anyhow::Result<Frf> {
        let linear = LinearModel::new(config);
        let bar = indicatif::ProgressBar::new(grid.len() as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} frequencies ({eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let mut values = Vec::with_capacity(grid.len());
        let mut unit = String::new();
        for part in grid.chunks((grid.len() / 100).max(256)) {
            let frf = linear
                .frf(&args.input, &args.output, part, args.damping.into())
                .with_context(|| format!("model {}", config.name))?;
            values.extend(frf.values);
            unit = frf.unit;
            bar.inc(part.len() as u64);
        }
        bar.finish_and_clear();
        Ok(Frf {
            frequencies_hz: grid.clone(),
            values,
            unit,
        })
    };
    let frf = compute(&config)?;
    let other = match &args.compare {
        Some(spec) => {
            let other = super::load(Some(spec))?;
            let response = compute(&other)?;
            Some((other, response))
        }
        None => None,
    };
    let report = FrfReport::new(
        &config.name,
        &args.input,
        &args.output,
        args.damping.into(),
        &frf,
        other.as_ref().map(|(c, r)| (c.name.as_str(), r)),
    );

    if let Some(path) = &args.csv {
        write_frf_csv(path, &frf).with_context(|| format!("writing {}", path.display()))?;
        if let Some((other, response)) = &other {
            let path = path.with_file_name(format!(
                "{}_{}.csv",
                path.file_stem().and_then(|s| s.to_str()).unwrap_or("frf"),
                other.name
            ));
            write_frf_csv(&path, response)
                .with_context(|| format!("writing {}", path.display()))?;
        }
    }
    if let Some(path) = &args.plot {
        let mut curves = vec![Curve::new(
            config.name.clone(),
            grid.clone(),
            frf.magnitude_db(),
        )];
        if let Some((other, response)) = &other {
            curves.push(Curve::new(
                other.name.clone(),
                grid.clone(),
                response.magnitude_db(),
            ));
        }
        let names: Vec<&str> = curves.iter().map(|c| c.label.as_str()).collect();
        Figure {
            x_label: None,
            title: format!(
                "{} → {} ({}, {:?} damping)",
                args.input,
                args.output,
                names.join(" vs "),
                args.damping
            ),
            y_label: format!("|{} / {}| (dB re 1 {})", args.output, args.input, frf.unit),
            curves,
            log_x: false,
        }
        .write(path)?;
    }

    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }

    println!(
        "{}: {} → {} ({} points, {}–{} Hz, {:?} damping, {})",
        config.name,
        args.input,
        args.output,
        grid.len(),
        args.from,
        args.to,
        args.damping,
        frf.unit
    );
    print_extrema(&report.response, &report.unit);
    if let Some(compare) = &report.compare {
        let other = &compare.response.model;
        print_extrema(&compare.response, &report.unit);
        if compare.bands_below.is_empty() {
            println!("{other} is nowhere below {} in this range", config.name);
        }
        for band in &compare.bands_below {
            println!(
                "{other} below {} from {:.1} to {:.1} Hz ({:.1} Hz wide)",
                config.name,
                band.from_hz,
                band.to_hz,
                band.width_hz()
            );
        }
    }
    Ok(())
}

fn print_extrema(response: &Response, unit: &str) {
    let name = &response.model;
    for p in &response.peaks {
        println!(
            "  {name} peak            {:>9.2} Hz  {:>12.5e} {unit}",
            p.frequency_hz, p.magnitude
        );
    }
    for a in &response.antiresonances {
        println!(
            "  {name} anti-resonance  {:>9.2} Hz  {:>12.5e} {unit}",
            a.frequency_hz, a.magnitude
        );
    }
}

pub fn design_mount(args: &DesignArgs) -> anyhow::Result<()> {
    let mount = CylindricalMount {
        stiffness: args.stiffness,
        youngs_modulus: args.youngs_modulus,
        density: args.density,
        alpha: args.alpha,
    };
    let geometry = mount.design(args.target_hz)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&geometry)?);
    } else {
        println!(
            "mount retuned to {:.2} Hz at k = {:.6e} N/m:",
            geometry.resonance_hz, args.stiffness
        );
        println!("  mass ring       {:.6} kg", geometry.mass);
        println!("  length          {:.6} m", geometry.length);
        println!("  outer diameter  {:.6} m", geometry.outer_diameter);
        println!("  inner diameter  {:.6} m", geometry.inner_diameter);
        println!("  area            {:.6e} m²", geometry.area);
    }
    Ok(())
}
