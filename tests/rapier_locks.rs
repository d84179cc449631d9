//! The rapier engine against the linear engine (exact to round-off) in the time domain, on partial
//! locks and on random layouts: rotated mount frames, anisotropic bushings, products of inertia,
//! a centre of mass off the origin, partial locks of the drive unit and of rings, gravity on and
//! off, hysteretic and measured rubber on some bushings. Time-domain, not spectra: a slow drift of the preloads has no spectrum to speak of.

use mountsim::config::Excitation as ExcitationEntry;
use mountsim::config::{
    builtin, Component, Config, Dof, Gravity, Hysteresis, Signal, StiffnessTable,
};
use mountsim::engine::{build, EngineKind, Sample};
use mountsim::excitation::Excitation;
use mountsim::linear::LinearModel;
use nalgebra::{DMatrix, DVector, Rotation3, Vector3};

mod common;
use common::Rng;

/// A chirp of `amplitude` on `input` from 5 Hz to `f1_hz` over `ticks`.
fn chirp(
    config: &Config,
    input: Component,
    amplitude: f64,
    f1_hz: f64,
    ticks: u64,
) -> Vec<ExcitationEntry> {
    vec![ExcitationEntry {
        component: input.into(),
        signal: Signal::Chirp {
            f0_hz: 5.0,
            f1_hz,
            duration_s: ticks as f64 / config.simulation.rate_hz,
            amplitude,
        },
    }]
}

/// Largest |rapier − linear| of any mount's force, over the largest dynamic excursion of the
/// linear engine's (its force minus the preload), over `ticks` of `excitation`; and whether the
/// run stayed within the small motion the linear engine is exact for.
fn worst_relative_difference(
    config: &Config,
    excitation: &[ExcitationEntry],
    ticks: u64,
) -> (f64, bool) {
    let rate = config.simulation.rate_hz;
    let mut runs = Vec::new();
    let mut small = true;
    for kind in [EngineKind::Linear, EngineKind::Rapier] {
        let mut engine = build(kind, config, Some(config.simulation.substeps)).unwrap();
        let mut source = Excitation::new(excitation, rate);
        let mut sample = Sample::new(engine.mounts());
        let mut forces = Vec::with_capacity(ticks as usize);
        for tick in 0..ticks {
            engine.step(&source.sample(tick), &mut sample).unwrap();
            forces.push(sample.mounts.clone());
        }
        small &= engine
            .motion()
            .iter()
            .all(|m| m.small_motion_warning().is_none());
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
    (difference / excursion, small)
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
        let mut excitation = chirp(&config, input.parse().unwrap(), 10.0, 1000.0, 40_000);
        if let Signal::Chirp { f0_hz, .. } = &mut excitation[0].signal {
            *f0_hz = 1.0;
        }
        let (e, small) = worst_relative_difference(&config, &excitation, 24_000);
        assert!(small, "b0's own chirp stays within small motion");
        worst.push((locked, e));
    }
    println!("{worst:?}");
    for (locked, e) in &worst {
        assert!(
            *e < 0.02,
            "locked {locked:?}: rapier differs by {:.1} %: {worst:?}",
            100.0 * e
        );
    }
}

/// A random but valid layout derived from b0; `None` when the draw is not a usable model.
fn random_layout(rng: &mut Rng, rubber: bool) -> Option<(Config, Component)> {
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
                // Rubber on some bushings: hysteresis (whose branches replace the dashpots) or a
                // measured table on z beside the dashpots of the other DOFs.
                let roll = if rubber { rng.next_f64() } else { 1.0 };
                if roll < 0.3 {
                    bushing.damping = Default::default();
                    bushing.loss_factor = rng.range(0.03, 0.1);
                    bushing.hysteresis = Some(Hysteresis {
                        band_hz: [5.0, 2000.0],
                        reference_hz: Some(rng.range(100.0, 1000.0)),
                    });
                } else if roll < 0.45 {
                    let k = s.z;
                    let table = vec![
                        [10.0, 0.9 * k, rng.range(0.03, 0.06)],
                        [200.0, k, rng.range(0.05, 0.08)],
                        [2000.0, 1.2 * k, rng.range(0.08, 0.12)],
                    ];
                    bushing
                        .dynamic_stiffness
                        .insert(Dof::Z, StiffnessTable { file: None, table });
                }
            }
            if rng.next_f64() < 0.2 {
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
    config.gravity = if rng.next_f64() < 0.5 {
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
    // Validated as a file would be, and a model nothing holds is refused.
    let config = LinearModel::config_from_yaml(&config.to_yaml(), "random layout").ok()?;
    Some((config, input))
}

#[test]
fn random_layouts_agree_with_the_linear_engine() {
    let mut rng = Rng(0x5eed_1234_abcd_0001);
    let mut checked = Vec::new();
    while checked.len() < 12 {
        let Some((config, input)) = random_layout(&mut rng, true) else {
            continue;
        };
        // Up to 400 Hz, below every mount mode: near a lightly damped mode a 0.1 % frequency
        // error of the integrator alone moves the response by several per cent (Q ≈ 20), which
        // the frequency-domain tests bound; here the question is drift and locks.
        let (e, small) =
            worst_relative_difference(&config, &chirp(&config, input, 10.0, 400.0, 16_000), 16_000);
        let rubber = config
            .mounts
            .iter()
            .flat_map(|m| m.bushings())
            .filter(|(_, b)| b.is_viscoelastic())
            .count();
        let summary = format!(
            "{} mounts ({rubber} rubber bushings), locked {:?}, input {input}, gravity {:?}: {:.2} %{}",
            config.mounts.len(),
            config.drive_unit.locked,
            config.gravity,
            100.0 * e,
            if small {
                ""
            } else {
                " (beyond small motion: not compared)"
            }
        );
        if small {
            checked.push((e, summary));
        } else {
            println!("{summary}");
        }
    }
    println!("{checked:#?}");
    assert!(
        checked
            .iter()
            .filter(|(_, s)| !s.contains("(0 rubber"))
            .count()
            >= 6,
        "too few layouts with rubber: {checked:#?}"
    );
    // Up to 0.9 % today (a two-mount layout's Q ≈ 500 roll mode rings through the whole run);
    // 7.8 % while the linear model ignored that gravity tilts the unit and preloads its mounts.
    let failures: Vec<_> = checked.iter().filter(|(e, _)| *e >= 0.02).collect();
    assert!(failures.is_empty(), "{failures:#?}\nall: {checked:#?}");
}

/// Under gravity each body turns by its static rotation and the mounts carry preloads; the linear
/// model is linearised about that loaded state. Its rigid-body modes (below 100 Hz) must then be
/// those rapier integrates: before the loaded state was used, a two-mount layout that tilts by
/// 4 mrad differed by 0.126 %; now 0.015 %, and what is left is second order in the tilt (a
/// quarter of it at half the gravity, down to the integrator's own 0.004 % near 90 Hz).
#[test]
fn under_gravity_the_rigid_body_modes_are_rapiers() {
    use mountsim::engine::identify::{modes, step_map};
    let mut rng = Rng(0x5eed_1234_abcd_0002);
    let mut checked = 0;
    let mut worst = (0.0f64, String::new());
    while checked < 16 {
        // Rubber aside: this is about the preloads' tilt (and rapier's branch states are a
        // substep behind its pose in a one-step map).
        let Some((mut config, _)) = random_layout(&mut rng, false) else {
            continue;
        };
        config.gravity = Gravity::Enabled(true);
        checked += 1;
        let mut found = Vec::new();
        for kind in [EngineKind::Linear, EngineKind::Rapier] {
            let mut engine = build(kind, &config, Some(config.simulation.substeps)).unwrap();
            let a = step_map(engine.as_mut(), 1e-7).unwrap();
            found.push(modes(&a, 1.0 / config.simulation.rate_hz));
        }
        for (l, r) in found[0].iter().zip(&found[1]) {
            if l.frequency_hz > 100.0 {
                break;
            }
            let e = (r.frequency_hz / l.frequency_hz - 1.0).abs();
            if e > worst.0 {
                worst = (
                    e,
                    format!(
                        "{} mounts, locked {:?}: {:.4} Hz linear, {:.4} Hz rapier",
                        config.mounts.len(),
                        config.drive_unit.locked,
                        l.frequency_hz,
                        r.frequency_hz
                    ),
                );
            }
        }
    }
    println!("worst {:.4} %: {}", 100.0 * worst.0, worst.1);
    assert!(
        worst.0 < 3e-4,
        "worst {:.4} %: {}",
        100.0 * worst.0,
        worst.1
    );
}

/// Two mounts, a locked rotation of the drive unit and gravity: the layouts where the linear
/// engine's first-order statics and its lock (which held ω_l, not the rotation-vector component)
/// showed most. The engines differed by 5.7 % here, 0.3 % without gravity.
fn locked_rotation_on_two_mounts_under_gravity(config: &Config) -> bool {
    config.mounts.len() == 2
        && config.gravity == Gravity::Enabled(true)
        && config
            .drive_unit
            .locked
            .iter()
            .any(|d| matches!(d, Dof::Rx | Dof::Ry | Dof::Rz))
}

#[test]
fn two_mounts_with_a_locked_rotation_under_gravity_agree_with_the_linear_engine() {
    let mut rng = Rng(0x5eed_1234_abcd_0001);
    let (config, input) = loop {
        if let Some((config, input)) = random_layout(&mut rng, true) {
            if locked_rotation_on_two_mounts_under_gravity(&config) {
                break (config, input);
            }
        }
    };
    let config = config.viscous();
    let (e, small) =
        worst_relative_difference(&config, &chirp(&config, input, 10.0, 400.0, 16_000), 16_000);
    println!("{:.3} %", 100.0 * e);
    assert!(small && e < 0.02, "{:.2} %", 100.0 * e);
}

/// An independent nonlinear model of a configuration, for what the engines linearise: Lagrange's
/// equations in the generalised coordinates (per body the centre of mass's translation and the
/// rotation vector, a locked component held at zero, so a lock's reaction is whatever holds it),
/// each bushing by its finite-rotation force law (the stretch between its two material points and
/// log(R_b R_aᵀ), times the relaxed stiffness), every derivative by central differences. Written
/// from the force law, not from the product's linearisation.
struct Lagrangian {
    model: mountsim::model::Model,
    coordinates: Vec<(usize, usize)>,
}

/// The rotation vector, from the half-angle's sine and cosine (an arc cosine loses small angles).
fn log(r: &Rotation3<f64>) -> Vector3<f64> {
    let skew = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) / 2.0;
    let (sin, cos) = (skew.norm(), (r.matrix().trace() - 1.0) / 2.0);
    if sin < 1e-300 {
        return skew;
    }
    skew * (sin.atan2(cos) / sin)
}

impl Lagrangian {
    fn new(config: &Config) -> Lagrangian {
        let linear = LinearModel::new(config);
        let coordinates = linear
            .coordinates
            .iter()
            .map(|c| (c.body, c.dof.index()))
            .collect();
        Lagrangian {
            model: linear.model,
            coordinates,
        }
    }

    fn pose(&self, q: &[f64], body: usize) -> (Vector3<f64>, Rotation3<f64>) {
        let mut p = [0.0; 6];
        for (&(b, i), v) in self.coordinates.iter().zip(q) {
            if b == body {
                p[i] = *v;
            }
        }
        let x = self.model.bodies[body].center_of_mass + Vector3::new(p[0], p[1], p[2]);
        (x, Rotation3::new(Vector3::new(p[3], p[4], p[5])))
    }

    /// Net force and torque (about the centre of mass, base axes) on every body at `q`.
    fn wrenches(&self, q: &[f64]) -> Vec<(Vector3<f64>, Vector3<f64>)> {
        let bodies = &self.model.bodies;
        let mut net: Vec<_> = bodies
            .iter()
            .map(|b| (b.mass * self.model.gravity, Vector3::zeros()))
            .collect();
        for bushing in &self.model.bushings {
            let material = |body: usize| {
                let (x, r) = self.pose(q, body);
                (x, x + r * (bushing.point - bodies[body].center_of_mass), r)
            };
            let (xb, pb, rb) = material(bushing.b);
            let a = bushing.a.body();
            let (xa, pa, ra) = a.map_or(
                (bushing.point, bushing.point, Rotation3::identity()),
                material,
            );
            let k = bushing.relaxed_stiffness_matrix();
            let (stretch, twist) = (pb - pa, log(&(rb * ra.inverse())));
            let w = k * nalgebra::Vector6::new(
                stretch.x, stretch.y, stretch.z, twist.x, twist.y, twist.z,
            );
            let (force, torque) = (
                w.fixed_rows::<3>(0).into_owned(),
                w.fixed_rows::<3>(3).into_owned(),
            );
            // Stretched, it pulls side b back and side a on.
            net[bushing.b].0 -= force;
            net[bushing.b].1 -= torque + (pb - xb).cross(&force);
            if let Some(a) = a {
                net[a].0 += force;
                net[a].1 += torque + (pa - xa).cross(&force);
            }
        }
        net
    }

    /// The angular velocity of `body` per unit rate of coordinate `j` at `q`: ω = Ṙ Rᵀ.
    fn spin(&self, q: &[f64], body: usize, j: usize) -> Vector3<f64> {
        let h = 1e-7;
        let mut plus = q.to_vec();
        let mut minus = q.to_vec();
        plus[j] += h;
        minus[j] -= h;
        let (_, rp) = self.pose(&plus, body);
        let (_, rm) = self.pose(&minus, body);
        log(&(rp * rm.inverse())) / (2.0 * h)
    }

    /// Generalised forces Q_j = Σ F·∂x/∂q_j + τ·∂θ/∂q_j.
    fn generalised_forces(&self, q: &[f64]) -> DVector<f64> {
        let net = self.wrenches(q);
        DVector::from_iterator(
            q.len(),
            self.coordinates.iter().enumerate().map(|(j, &(body, i))| {
                if i < 3 {
                    net[body].0[i]
                } else {
                    net[body].1.dot(&self.spin(q, body, j))
                }
            }),
        )
    }

    fn stiffness(&self, q: &[f64]) -> DMatrix<f64> {
        let n = q.len();
        let mut k = DMatrix::zeros(n, n);
        for j in 0..n {
            let h = 1e-8;
            let mut plus = q.to_vec();
            let mut minus = q.to_vec();
            plus[j] += h;
            minus[j] -= h;
            let column =
                (self.generalised_forces(&minus) - self.generalised_forces(&plus)) / (2.0 * h);
            k.set_column(j, &column);
        }
        k
    }

    fn equilibrium(&self) -> Vec<f64> {
        let n = self.coordinates.len();
        let mut q = vec![0.0; n];
        for _ in 0..12 {
            let step = self
                .stiffness(&q)
                .lu()
                .solve(&self.generalised_forces(&q))
                .unwrap();
            q.iter_mut().zip(step.iter()).for_each(|(q, s)| *q += s);
        }
        q
    }

    fn mass(&self, q: &[f64]) -> DMatrix<f64> {
        let n = q.len();
        let mut m = DMatrix::zeros(n, n);
        for (body, b) in self.model.bodies.iter().enumerate() {
            let (_, r) = self.pose(q, body);
            let inertia = r * b.inertia * r.inverse().matrix();
            let columns: Vec<(usize, Vector3<f64>, Vector3<f64>)> = self
                .coordinates
                .iter()
                .enumerate()
                .filter(|(_, &(c, _))| c == body)
                .map(|(j, &(_, i))| {
                    let v = if i < 3 {
                        Vector3::ith(i, 1.0)
                    } else {
                        Vector3::zeros()
                    };
                    let w = if i < 3 {
                        Vector3::zeros()
                    } else {
                        self.spin(q, body, j)
                    };
                    (j, v, w)
                })
                .collect();
            for (j, vj, wj) in &columns {
                for (k, vk, wk) in &columns {
                    m[(*j, *k)] += b.mass * vj.dot(vk) + wj.dot(&(inertia * wk));
                }
            }
        }
        m
    }

    /// Undamped natural frequencies about the equilibrium, Hz, ascending.
    fn frequencies(&self) -> Vec<f64> {
        let q = self.equilibrium();
        let a = self.mass(&q).lu().solve(&self.stiffness(&q)).unwrap();
        let mut f: Vec<f64> = mountsim::linear::eigen::eigenvalues(&a)
            .unwrap()
            .iter()
            .map(|l| l.re.sqrt() / std::f64::consts::TAU)
            .collect();
        f.sort_by(f64::total_cmp);
        f
    }
}

/// Under gravity, with rotations of the drive unit and of mounts locked, the linear model's
/// undamped modes are those of the independent Lagrangian about its own equilibrium, and the
/// rapier engine's (from its one-step map) are the linear engine's. Before the statics solved the
/// finite-rotation law and the coordinates turned with the attitude, the linear model was 2e-4 off
/// the Lagrangian on a two-mount layout with ry locked (first order in the load) and rapier's lock
/// 1e-4; what is left is second order in the load (2e-7 there) and the integrator's own.
#[test]
fn under_gravity_with_locks_both_engines_linearise_as_the_lagrangian() {
    use mountsim::engine::identify::{modes, step_map};
    let mut rng = Rng(0x5eed_1234_abcd_0003);
    let (mut lagrangian, mut engines, mut checked) =
        ((0.0f64, String::new()), (0.0f64, String::new()), 0);
    while checked < 6 {
        let Some((mut config, _)) = random_layout(&mut rng, false) else {
            continue;
        };
        if !config
            .drive_unit
            .locked
            .iter()
            .any(|d| matches!(d, Dof::Rx | Dof::Ry | Dof::Rz))
        {
            continue;
        }
        config.gravity = Gravity::Enabled(true);
        checked += 1;
        let what = format!(
            "{} mounts, locked {:?}",
            config.mounts.len(),
            config.drive_unit.locked
        );
        let exact = Lagrangian::new(&config).frequencies();
        let undamped = LinearModel::new(&config).modes().unwrap();
        assert_eq!(undamped.len(), exact.len(), "{what}");
        for (u, x) in undamped.iter().zip(&exact) {
            let e = (u.frequency_hz / x - 1.0).abs();
            if e > lagrangian.0 {
                lagrangian = (
                    e,
                    format!(
                        "{what}: {:.6} Hz linear, {x:.6} Hz Lagrangian",
                        u.frequency_hz
                    ),
                );
            }
        }
        let mut found = Vec::new();
        for kind in [EngineKind::Linear, EngineKind::Rapier] {
            let mut engine = build(kind, &config, Some(64)).unwrap();
            let a = step_map(engine.as_mut(), 1e-8).unwrap();
            found.push(modes(&a, 1.0 / config.simulation.rate_hz));
        }
        for (l, r) in found[0]
            .iter()
            .zip(&found[1])
            .take_while(|(l, _)| l.frequency_hz < 100.0)
        {
            let e = (r.frequency_hz / l.frequency_hz - 1.0).abs();
            if e > engines.0 {
                engines = (
                    e,
                    format!(
                        "{what}: {:.5} Hz linear, {:.5} Hz rapier",
                        l.frequency_hz, r.frequency_hz
                    ),
                );
            }
        }
    }
    println!(
        "linear against the Lagrangian: worst {:.1e}: {}",
        lagrangian.0, lagrangian.1
    );
    println!(
        "rapier against the linear engine, below 100 Hz: worst {:.1e}: {}",
        engines.0, engines.1
    );
    assert!(
        lagrangian.0 < 2e-6,
        "linear against the Lagrangian: {lagrangian:?}"
    );
    assert!(
        engines.0 < 3e-5,
        "rapier against the linear engine: {engines:?}"
    );
}
