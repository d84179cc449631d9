//! The rapier engine against the linear engine (exact to round-off) in the time domain, on partial
//! locks and on random layouts: rotated mount frames, anisotropic bushings, products of inertia,
//! a centre of mass off the origin, partial locks of the drive unit and of rings, gravity on and
//! off. Time-domain, not spectra: a slow drift of the preloads has no spectrum to speak of.

use mountsim::config::Excitation as ExcitationEntry;
use mountsim::config::{builtin, Component, Config, Dof, Gravity, Signal};
use mountsim::engine::{build, EngineKind, Sample};
use mountsim::excitation::Excitation;

/// A chirp of `amplitude` on `input` over `ticks`.
fn chirp(config: &Config, input: Component, amplitude: f64, ticks: u64) -> Vec<ExcitationEntry> {
    vec![ExcitationEntry {
        component: input,
        signal: Signal::Chirp {
            f0_hz: 5.0,
            f1_hz: 1000.0,
            duration_s: ticks as f64 / config.simulation.rate_hz,
            amplitude,
        },
    }]
}

/// Largest |rapier − linear| of any mount's force, over the largest dynamic excursion of the
/// linear engine's (its force minus the preload), over `ticks` of `excitation`.
fn worst_relative_difference(config: &Config, excitation: &[ExcitationEntry], ticks: u64) -> f64 {
    let rate = config.simulation.rate_hz;
    let mut runs = Vec::new();
    for kind in [EngineKind::Linear, EngineKind::Rapier] {
        let mut engine = build(kind, config, Some(config.simulation.substeps)).unwrap();
        let mut source = Excitation::new(excitation, rate);
        let mut sample = Sample::new(engine.mounts());
        let mut forces = Vec::with_capacity(ticks as usize);
        for tick in 0..ticks {
            engine.step(&source.sample(tick), &mut sample).unwrap();
            forces.push(sample.mounts.clone());
        }
        runs.push(forces);
    }
    let (linear, rapier) = (&runs[0], &runs[1]);
    let (mut excursion, mut difference) = (0.0f64, 0.0f64);
    for (l, r) in linear.iter().zip(rapier) {
        for m in 0..l.len() {
            for c in 0..3 {
                excursion = excursion.max((l[m][c] - linear[0][m][c]).abs());
                difference = difference.max((r[m][c] - l[m][c]).abs());
            }
        }
    }
    difference / excursion
}

#[test]
fn partial_locks_of_the_drive_unit_agree_with_the_linear_engine() {
    let mut worst = Vec::new();
    for locked in [
        vec![],
        vec![Dof::Rz],
        vec![Dof::Rx],
        vec![Dof::Ry, Dof::Rz],
        vec![Dof::X, Dof::Rz],
    ] {
        let mut config = builtin("b0").unwrap().unwrap();
        config.drive_unit.locked = locked.clone();
        // b0's own 10 N·m chirp over 6 s of its 10 (about the free axis nearest to x): the
        // attitude drift grows with the motion and with time.
        let input = if locked.contains(&Dof::Rx) {
            "torque.y"
        } else {
            "torque.x"
        };
        let mut excitation = chirp(&config, input.parse().unwrap(), 10.0, 40_000);
        if let Signal::Chirp { f0_hz, .. } = &mut excitation[0].signal {
            *f0_hz = 1.0;
        }
        let e = worst_relative_difference(&config, &excitation, 24_000);
        worst.push((locked, e));
    }
    println!("{worst:?}");
    for (locked, e) in &worst {
        assert!(
            *e < 0.05,
            "locked {locked:?}: rapier differs by {:.1} %: {worst:?}",
            100.0 * e
        );
    }
}

/// A small seeded generator (xorshift64*).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() * n as f64) as usize % n
    }
}

/// A random but valid layout derived from b0; `None` when the draw is not a usable model.
fn random_layout(rng: &mut Rng) -> Option<(Config, Component)> {
    let mut config = builtin("b0").unwrap().unwrap();
    let template = config.mounts[0].clone();
    let n = 2 + rng.below(5);
    config.mounts = (0..n)
        .map(|i| {
            let mut m = template.clone();
            m.name = format!("m{i}");
            // Spread around the unit so that every layout holds it.
            let angle = std::f64::consts::TAU * (i as f64 + rng.range(-0.2, 0.2)) / n as f64;
            let radius = rng.range(0.2, 0.35);
            m.position = [
                radius * angle.cos(),
                radius * angle.sin(),
                rng.range(-0.15, 0.05),
            ];
            m.orientation_deg = [
                rng.range(-30.0, 30.0),
                rng.range(-30.0, 30.0),
                rng.range(-30.0, 30.0),
            ];
            m.mass = rng.range(0.5, 1.5);
            for bushing in [&mut m.base_bushing, &mut m.unit_bushing] {
                let s = &mut bushing.stiffness;
                s.x = 8.4e6 * rng.range(0.5, 1.5);
                s.y = 8.4e6 * rng.range(0.5, 1.5);
                s.z = 8.4e6 * rng.range(0.5, 1.5);
                // Two mounts leave a roll about their line to the bushings' rotational stiffness.
                let rot = if n == 2 { 2.0e4 } else { 200.0 };
                (s.rx, s.ry, s.rz) = (rot, rot, rot);
                let d = &mut bushing.damping;
                (d.x, d.y, d.z) = (s.x * 1.333e-5, s.y * 1.333e-5, s.z * 1.333e-5);
                (d.rx, d.ry, d.rz) = (rot * 1.325e-5, rot * 1.325e-5, rot * 1.325e-5);
            }
            if rng.next() < 0.2 {
                m.locked = vec![[Dof::Rx, Dof::Ry, Dof::Rz][rng.below(3)]];
            }
            m
        })
        .collect();
    let du = &mut config.drive_unit;
    du.inertia.xy = rng.range(-0.5, 0.5);
    du.inertia.xz = rng.range(-0.5, 0.5);
    du.inertia.yz = rng.range(-0.5, 0.5);
    du.center_of_mass = [
        rng.range(-0.05, 0.05),
        rng.range(-0.05, 0.05),
        rng.range(-0.05, 0.05),
    ];
    let dofs = [Dof::X, Dof::Y, Dof::Z, Dof::Rx, Dof::Ry, Dof::Rz];
    du.locked = (0..rng.below(3)).map(|_| dofs[rng.below(6)]).collect();
    du.locked.sort();
    du.locked.dedup();
    config.gravity = if rng.next() < 0.5 {
        Gravity::Enabled(true)
    } else {
        Gravity::Enabled(false)
    };
    let free: Vec<&str> = [
        "force.x", "force.y", "force.z", "torque.x", "torque.y", "torque.z",
    ]
    .into_iter()
    .zip(dofs)
    .filter(|(_, d)| !du.locked.contains(d))
    .map(|(c, _)| c)
    .collect();
    let input = free[rng.below(free.len())].parse().unwrap();
    // Validated as a file would be (this also rejects a model nothing holds).
    let config = Config::from_yaml_str(&config.to_yaml(), "random layout").ok()?;
    Some((config, input))
}

#[test]
fn random_layouts_agree_with_the_linear_engine() {
    let mut rng = Rng(0x5eed_1234_abcd_0001);
    let mut checked = Vec::new();
    while checked.len() < 12 {
        let Some((config, input)) = random_layout(&mut rng) else {
            continue;
        };
        let e = worst_relative_difference(&config, &chirp(&config, input, 10.0, 16_000), 16_000);
        let summary = format!(
            "{} mounts, locked {:?}, input {input}, gravity {:?}: {:.2} %",
            config.mounts.len(),
            config.drive_unit.locked,
            config.gravity,
            100.0 * e
        );
        checked.push((e, summary));
    }
    println!("{checked:#?}");
    let failures: Vec<_> = checked.iter().filter(|(e, _)| *e >= 0.05).collect();
    assert!(failures.is_empty(), "{failures:#?}\nall: {checked:#?}");
}
