//! The time-domain engines against the exact linear reference built from the same configuration.

use mountsim::config::{builtin, Component, Config, Signal};
use mountsim::engine::identify::{modes as discrete_modes, step_map};
use mountsim::engine::linear::{DiscreteModel, LinearEngine};
use mountsim::engine::rapier::RapierEngine;
use mountsim::engine::{build, choose_substeps, Engine, EngineError, EngineKind, Sample};
use mountsim::excitation::Excitation;
use mountsim::linear::LinearModel;
use mountsim::sensor::{Location, Sensor};
use nalgebra::Complex;
use rustfft::FftPlanner;

fn config(name: &str) -> Config {
    builtin(name).unwrap().unwrap()
}

const RATE: f64 = 4000.0;

/// Runs `ticks` ticks with the excitation and returns (input component, sensor reading) series.
fn run(
    engine: &mut dyn Engine,
    excitation: &mut Excitation,
    ticks: usize,
    input: Component,
    sensor: &Sensor,
) -> (Vec<f64>, Vec<f64>) {
    let mut sample = Sample::new(engine.mounts());
    let mount = match &sensor.location {
        Location::Total => None,
        Location::Mount(m) => Some(m.trim_start_matches("mount_").parse::<usize>().unwrap() - 1),
    };
    let mut u = Vec::with_capacity(ticks);
    let mut y = Vec::with_capacity(ticks);
    for k in 0..ticks {
        let w = excitation.sample(k as u64);
        engine.step(&w, &mut sample).unwrap();
        u.push(sample.applied[input.index()]);
        y.push(match mount {
            None => sample.total[sensor.component.index()],
            Some(i) => sample.mounts[i][sensor.component.index()],
        });
    }
    (u, y)
}

fn fft(x: &[f64]) -> Vec<Complex<f64>> {
    let mut buf: Vec<Complex<f64>> = x.iter().map(|v| Complex::new(*v, 0.0)).collect();
    FftPlanner::new()
        .plan_fft_forward(buf.len())
        .process(&mut buf);
    buf
}

fn db(z: Complex<f64>) -> f64 {
    20.0 * z.norm().log10()
}

#[test]
fn linear_engine_impulse_response_is_the_exact_zoh_response() {
    for name in ["a1", "b0", "b0h", "b0m"] {
        let config = config(name);
        let linear = LinearModel::new(&config);
        let mut engine = LinearEngine::new(&linear, RATE).unwrap();
        let input: Component = if name == "a1" { "force.z" } else { "torque.x" }
            .parse()
            .unwrap();
        let sensor: Sensor = "total.force.z".parse().unwrap();
        // A unit pulse held over tick 0, then silence long enough for the 0.1 %-damped rigid modes to
        // decay below 1e-9: the DFT of the response is then C (zI − A_d)⁻¹ B_d on the DFT bins.
        let ticks = 1 << 18;
        let mut sample = Sample::new(engine.mounts());
        let mut y = Vec::with_capacity(ticks);
        let preload = {
            engine.step(&[0.0; 6], &mut sample).unwrap();
            sample.total[sensor.component.index()]
        };
        engine.set_state(&nalgebra::DVector::zeros(engine.state().len()));
        for k in 0..ticks {
            let mut w = [0.0; 6];
            if k == 0 {
                w[input.index()] = 1.0;
            }
            engine.step(&w, &mut sample).unwrap();
            y.push(sample.total[sensor.component.index()] - preload);
        }
        let spectrum = fft(&y);
        let df = RATE / ticks as f64;
        let bins: Vec<usize> = (1..=1000)
            .step_by(37)
            .map(|f| (f as f64 / df).round() as usize)
            .collect();
        let freqs: Vec<f64> = bins.iter().map(|&b| b as f64 * df).collect();
        let exact = engine
            .discrete_model()
            .frf(&input.into(), &sensor, &freqs)
            .unwrap();
        for ((b, f), h) in bins.iter().zip(&freqs).zip(&exact) {
            let err = (db(spectrum[*b]) - db(*h)).abs();
            assert!(
                err < 0.05,
                "{name} at {f:.2} Hz: engine {} dB, exact ZOH {} dB",
                db(spectrum[*b]),
                db(*h)
            );
        }
    }
}

#[test]
fn zoh_response_approaches_the_continuous_one_at_low_frequency() {
    let linear = LinearModel::new(&config("a0"));
    let dm = DiscreteModel::new(&linear, RATE).unwrap();
    let input: Component = "force.z".parse().unwrap();
    let sensor: Sensor = "total.force.z".parse().unwrap();
    let grid = [10.0, 100.0, 300.0];
    let zoh = dm.frf(&input.into(), &sensor, &grid).unwrap();
    let cont = linear
        .frf(
            &input.into(),
            &sensor,
            &grid,
            mountsim::linear::Damping::Viscous,
        )
        .unwrap();
    for ((f, a), b) in grid.iter().zip(&zoh).zip(&cont.values) {
        // The ZOH adds a half-tick delay and a sinc droop: both vanish as f·h → 0.
        let err = (db(*a) - db(*b)).abs();
        assert!(err < 0.2 * (f / 300.0), "at {f} Hz: {err} dB");
    }
}

#[test]
fn rapier_modes_match_the_exact_model_within_0_1_percent_at_each_configs_substeps() {
    for name in ["a0", "a1", "b0", "c1"] {
        let config = config(name);
        let linear = LinearModel::new(&config);
        let exact: Vec<f64> = linear
            .modes()
            .unwrap()
            .iter()
            .map(|m| m.frequency_hz)
            .collect();
        let mut engine = RapierEngine::new(&linear, RATE, config.simulation.substeps).unwrap();
        let a = step_map(&mut engine, 1e-7).unwrap();
        let identified = discrete_modes(&a, 1.0 / RATE);
        assert_eq!(
            identified.len(),
            exact.len(),
            "{name}: one discrete mode per coordinate"
        );
        for (m, f) in identified.iter().zip(&exact) {
            let err = (m.frequency_hz - f).abs() / f;
            assert!(
                err < 1e-3,
                "{name} at {} substeps: engine {} Hz vs exact {f} Hz ({:.4} %)",
                config.simulation.substeps,
                m.frequency_hz,
                100.0 * err
            );
        }
    }
}

#[test]
fn rapier_chirp_frf_is_within_half_a_db_of_the_analytic_zoh_frf() {
    // Seconds of ring-down after the 10 s chirp: until the least damped mode has decayed to
    // 1e-5 (viscous: ζ ≈ 0.1 %, 50 s; b0h's rubber holds ζ ≈ 2.5 % down to 30 Hz: 2.5 s).
    // Each configuration on its own thread: this is the suite's longest test.
    let cases = [
        ("a0", "force.z", "total.force.z", 50),
        ("a1", "force.z", "total.force.z", 50),
        ("b0", "torque.x", "total.force.z", 50),
        ("b0h", "torque.x", "total.force.z", 4),
        ("c1", "torque.x", "total.force.y", 50),
    ];
    let worst = std::thread::scope(|scope| {
        let runs: Vec<_> = cases
            .iter()
            .map(|&case| scope.spawn(move || rapier_chirp_worst_db(case)))
            .collect();
        runs.into_iter()
            .map(|run| run.join().unwrap())
            .collect::<Vec<_>>()
    });
    for (name, (db, f)) in cases.iter().map(|c| c.0).zip(worst) {
        assert!(db < 0.5, "{name}: worst {db:.3} dB at {f:.2} Hz");
    }
}

/// The worst |rapier − exact ZOH| (dB) of a chirp and its ring-down, and where (Hz).
fn rapier_chirp_worst_db(
    (name, input, output, ring_down): (&str, &str, &str, usize),
) -> (f64, f64) {
    {
        let config = config(name);
        let linear = LinearModel::new(&config);
        let input: Component = input.parse().unwrap();
        let sensor: Sensor = output.parse().unwrap();
        let mut engine = build(
            EngineKind::Rapier,
            &config,
            Some(config.simulation.substeps),
        )
        .unwrap();
        // Small motion, as the linear reference assumes: 1 N·m sweeping through the 0.1 %-damped roll
        // mode already rolls the unit by ~1 mrad; at 100 N·m the geometric nonlinearity of finite
        // rotations (which rapier has and the linear model has not) puts a 2nd harmonic of the roll
        // mode 7 dB above the linear response at 149 Hz.
        let amplitude = if input.kind == mountsim::config::WrenchKind::Torque {
            1.0
        } else {
            100.0
        };
        let chirp = Signal::Chirp {
            f0_hz: 1.0,
            f1_hz: 1000.0,
            duration_s: 10.0,
            amplitude,
        };
        let mut excitation = Excitation::single(input, chirp, RATE);
        // 10 s of chirp and the ring-down: the ratio of whole-record spectra is then the response
        // itself, with no window and no leakage.
        let ticks = (10 + ring_down) * RATE as usize;
        let (u, mut y) = run(engine.as_mut(), &mut excitation, ticks, input, &sensor);
        let preload = DiscreteModel::new(&linear, RATE).unwrap();
        let offset = preload_of(&preload, &sensor);
        y.iter_mut().for_each(|v| *v -= offset);
        let (su, sy) = (fft(&u), fft(&y));
        let df = RATE / ticks as f64;
        // Where the response peaks: with rubber, the damped modes (b0h's rigid-body ones sit
        // 5 % below the undamped frequencies at `stiffness`).
        let resonances: Vec<f64> = if config.has_rubber() {
            let modes = linear.damped_modes().unwrap();
            modes.iter().map(|m| m.frequency_hz).collect()
        } else {
            let modes = linear.modes().unwrap();
            modes.iter().map(|m| m.frequency_hz).collect()
        };
        let bins: Vec<usize> = ((20.0 / df) as usize..=(1000.0 / df) as usize)
            .filter(|b| {
                resonances
                    .iter()
                    .all(|r| (*b as f64 * df - r).abs() > 0.01 * r)
            })
            .collect();
        let freqs: Vec<f64> = bins.iter().map(|&b| b as f64 * df).collect();
        let exact = preload.frf(&input.into(), &sensor, &freqs).unwrap();
        let mut worst = (0.0, 0.0);
        for ((b, f), h) in bins.iter().zip(&freqs).zip(&exact) {
            let err = (db(sy[*b] / su[*b]) - db(*h)).abs();
            if err > worst.0 {
                worst = (err, *f);
            }
        }
        worst
    }
}

/// Rapier's response agrees with the exact zero-order hold in phase, not only in magnitude (#34:
/// it led by half a substep, +2.25° at 400 Hz and about 5° at the mount resonance at 8 substeps,
/// so a feedforward designed on the exact model cancelled no better than 21 dB in a rapier run).
/// A sine dwell on each engine, the steady tone's phasor of total.force.z compared at several
/// frequencies and substep counts; the engines start from the same state, so whatever the
/// start-up leaves ringing rings alike in both and the phasor is read after it has decayed.
#[test]
fn rapier_agrees_with_the_exact_hold_in_phase_at_every_substep_count() {
    let sensor: Sensor = "total.force.z".parse().unwrap();
    let input: Component = "torque.x".parse().unwrap();
    let cases: Vec<(&str, f64, u32)> = vec![
        ("b0", 100.0, 8),
        ("b0", 400.0, 8),
        ("b0", 656.0, 8),
        ("b0", 400.0, 16),
        ("b0", 656.0, 16),
        ("b0", 656.0, 4),
        ("b0h", 400.0, 8),
        ("b0h", 656.0, 8),
    ];
    let results = std::thread::scope(|scope| {
        let runs: Vec<_> = cases
            .iter()
            .map(|&(name, f, substeps)| {
                let sensor = sensor.clone();
                scope.spawn(move || {
                    let config = config(name);
                    let tone = Signal::Sine {
                        frequency_hz: f,
                        amplitude: 1.0,
                        phase_deg: 0.0,
                    };
                    // b0's least damped mode holds ζ ≈ 0.1 %: 2 s leaves the start-up's ringing
                    // alike in both engines; the phasor is taken over the last 0.25 s.
                    let ticks = 2 * RATE as usize;
                    let window = RATE as usize / 4;
                    let phasor = |kind: EngineKind| {
                        let mut engine = build(kind, &config, Some(substeps)).unwrap();
                        let mut excitation = Excitation::single(input, tone.clone(), RATE);
                        let (_, y) = run(engine.as_mut(), &mut excitation, ticks, input, &sensor);
                        let mean = y[ticks - window..].iter().sum::<f64>() / window as f64;
                        (ticks - window..ticks).fold(Complex::new(0.0, 0.0), |z, k| {
                            let t = k as f64 / RATE;
                            z + Complex::from_polar(
                                y[k] - mean,
                                -2.0 * std::f64::consts::PI * f * t,
                            )
                        })
                    };
                    let ratio = phasor(EngineKind::Rapier) / phasor(EngineKind::Linear);
                    (ratio.arg().to_degrees(), db(ratio))
                })
            })
            .collect();
        runs.into_iter()
            .map(|r| r.join().unwrap())
            .collect::<Vec<_>>()
    });
    for ((name, f, substeps), (phase, gain)) in cases.iter().zip(results) {
        // Half a substep at 8 substeps was 2.25° at 400 Hz. What is left is the integrator's
        // second-order frequency error, (ωh)²/24 (0.07 % at 652 Hz and 8 substeps), which only
        // near a mode's resonance turns into phase (2Q times it: 1.4°), and falls fourfold with
        // twice the substeps.
        let h = 1.0 / (RATE * f64::from(*substeps));
        let warp = (2.0 * std::f64::consts::PI * 652.0 * h).powi(2) / 24.0;
        let bound = if (*f - 652.0).abs() < 20.0 {
            (2.0 * 20.0 * warp * 1.5).to_degrees()
        } else {
            0.05
        };
        println!(
            "{name} {f} Hz, {substeps} substeps: {phase:+.3}° (bound {bound:.3}°), {gain:+.4} dB"
        );
        assert!(
            phase.abs() < bound && gain.abs() < 0.1,
            "{name} at {f} Hz, {substeps} substeps: rapier {phase:+.3}°, {gain:+.4} dB from the exact hold"
        );
    }
}

fn preload_of(model: &DiscreteModel, sensor: &Sensor) -> f64 {
    let c = sensor.component.index();
    match &sensor.location {
        Location::Total => model
            .preload
            .iter()
            .zip(&model.positions)
            .map(|(w, p)| {
                (mountsim::model::wrench_shift(p) * nalgebra::Vector6::from_column_slice(w))[c]
            })
            .sum(),
        Location::Mount(m) => {
            model.preload[model.mount_names.iter().position(|n| n == m).unwrap()][c]
        }
    }
}

#[test]
fn gravity_run_starts_at_static_equilibrium() {
    let config = config("b0");
    let mut engine = build(EngineKind::Rapier, &config, None).unwrap();
    let dm = DiscreteModel::new(&LinearModel::new(&config), RATE).unwrap();
    let mut sample = Sample::new(3);
    let mut worst: f64 = 0.0;
    for _ in 0..4000 {
        engine.step(&[0.0; 6], &mut sample).unwrap();
        for (w, p) in sample.mounts.iter().zip(&dm.preload) {
            for c in 0..3 {
                worst = worst.max((w[c] - p[c]).abs());
            }
        }
    }
    // The static preload is ~600–1000 N per mount; no drop transient (which would swing by ~1 kN).
    assert!(
        worst < 0.5,
        "largest deviation from the static load over 1 s: {worst} N"
    );
}

#[test]
fn runs_are_bit_identical() {
    let config = config("c1");
    let mut outputs = Vec::new();
    for _ in 0..2 {
        let mut engine = build(EngineKind::Rapier, &config, None).unwrap();
        let mut excitation = Excitation::new(&config.excitation, RATE);
        let mut sample = Sample::new(4);
        let mut bits = Vec::new();
        for k in 0..2000 {
            engine.step(&excitation.sample(k), &mut sample).unwrap();
            bits.extend(sample.mounts.iter().flatten().map(|v| v.to_bits()));
        }
        outputs.push(bits);
    }
    assert_eq!(outputs[0], outputs[1]);
}

/// b0 with a tiny ring inertia: the rotational bushing stiffness then puts a mode far above the band.
fn too_stiff() -> Config {
    let text = include_str!("../launch_configs/b0.yaml").replace(
        "{xx: 7.0e-4, yy: 7.0e-4, zz: 1.0e-3}",
        "{xx: 7.0e-9, yy: 7.0e-9, zz: 1.0e-8}",
    );
    Config::from_yaml_str(&text, "too_stiff.yaml").unwrap()
}

#[test]
fn a_too_stiff_configuration_is_refused_or_given_enough_substeps() {
    let config = too_stiff();
    let linear = LinearModel::new(&config);
    match build(EngineKind::Rapier, &config, Some(8)) {
        Err(EngineError::TooStiff { needed, label, .. }) => {
            assert!(needed > 8);
            assert!(label.starts_with("mount_"), "names the stiff mode: {label}");
        }
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("a ring mode above 30 kHz must not run at 8 substeps"),
    }
    let message = build(EngineKind::Rapier, &config, Some(8))
        .err()
        .unwrap()
        .to_string();
    // The remedy in the library's terms; the command line adds its flags (tests/cli.rs).
    assert!(
        message.contains("substeps or more") && !message.contains("--"),
        "{message}"
    );
    let auto = choose_substeps(&linear, RATE, None).unwrap();
    assert!(auto > 8);
    // What auto chooses actually runs stably.
    let mut engine = RapierEngine::new(&linear, RATE, auto).unwrap();
    let mut sample = Sample::new(3);
    let mut excitation = Excitation::new(&config.excitation, RATE);
    for k in 0..400 {
        engine.step(&excitation.sample(k), &mut sample).unwrap();
    }
    assert!(sample.total.iter().all(|v| v.is_finite() && v.abs() < 1e5));
}

#[test]
fn a_diverging_run_stops_with_the_body_and_time() {
    // Bypass the stiffness check on purpose: the explicit scheme diverges and must say so.
    let linear = LinearModel::new(&too_stiff());
    let mut engine = RapierEngine::new(&linear, RATE, 1).unwrap();
    let mut sample = Sample::new(3);
    let mut excitation = Excitation::new(&too_stiff().excitation, RATE);
    let mut error = None;
    for k in 0..100_000 {
        if let Err(e) = engine.step(&excitation.sample(k), &mut sample) {
            error = Some(e);
            break;
        }
    }
    match error {
        Some(EngineError::NonFinite { body, tick, .. })
        | Some(EngineError::Diverged { body, tick, .. }) => {
            assert!(body.starts_with("mount_") || body == "drive_unit", "{body}");
            assert!(tick > 0);
        }
        other => panic!("expected a divergence stop, got {other:?}"),
    }
    assert!(
        sample.mounts.iter().flatten().all(|v| v.is_finite()),
        "no NaN leaves the engine"
    );
}

#[test]
fn the_bench_layouts_hold_and_the_mode_error_measure_tells_the_engines_apart() {
    let base = config("b0");
    for count in [2, 3, 4, 6, 8] {
        let layout = mountsim::design::ring_layout(&base, count);
        let checked = Config::from_yaml_str(&layout.to_yaml(), "ring layout").unwrap();
        assert_eq!(checked.mounts.len(), count);
        assert!(LinearModel::new(&checked).modes().is_ok(), "{count} mounts");
    }
    let linear = LinearModel::new(&base);
    let mut exact = LinearEngine::new(&linear, RATE).unwrap();
    let e = mountsim::engine::identify::mode_error(&mut exact, &linear).unwrap();
    assert!(e.all < 1e-8, "the exact engine: {e:?}");
    let mut rapier = RapierEngine::new(&linear, RATE, base.simulation.substeps).unwrap();
    let e = mountsim::engine::identify::mode_error(&mut rapier, &linear).unwrap();
    assert!(
        e.mounts > 1e-5 && e.mounts < 1e-3,
        "rapier at its substeps: {e:?}"
    );
}

/// The modal form the linear engine steps (O(n) per tick) against x ← A_d x + B_d u itself: the
/// same mount forces and motion to round-off on every launch config and on b0's unit on rings of
/// 2-8 identical mounts (repeated eigenvalues), over a chirp and the ringing after it (where a
/// mode left alone decays towards subnormal numbers).
#[test]
fn the_linear_engines_modal_form_is_the_dense_update_to_round_off() {
    let launch = ["a0", "a1", "b0", "b1", "c0", "c1"].map(config);
    let rings = [2, 4, 6, 8].map(|n| mountsim::design::ring_layout(&config("b0"), n));
    for config in launch.iter().chain(&rings) {
        let name = format!("{} ({} mounts)", config.name, config.mounts.len());
        let config = config.clone();
        let linear = LinearModel::new(&config);
        let mut engine = LinearEngine::new(&linear, RATE).unwrap();
        assert!(
            engine.form().starts_with("modal"),
            "{name}: {}",
            engine.form()
        );
        let model = engine.discrete_model().clone();
        let mut excitation = Excitation::new(&config.excitation, RATE);
        let mut sample = Sample::new(engine.mounts());
        let n2 = model.ad.nrows();
        let mut x = nalgebra::DVector::zeros(n2);
        let (mut worst, mut largest) = (0.0f64, 0.0f64);
        let statics = linear.static_equilibrium().unwrap().displacement;
        let mut moved = vec![[0.0f64; 2]; linear.model.bodies.len()];
        for k in 0..12_000u64 {
            // The dense state's largest motion: each body's translation and rotation lengths.
            let mut squares = vec![[0.0f64; 2]; moved.len()];
            for (i, c) in linear.coordinates.iter().enumerate() {
                let q = statics[i] + x[i];
                squares[c.body][usize::from(c.dof.index() >= 3)] += q * q;
            }
            for (m, s) in moved.iter_mut().zip(&squares) {
                *m = [m[0].max(s[0].sqrt()), m[1].max(s[1].sqrt())];
            }
            // 2 s of the configured chirp, then the free ringing.
            let u = if k < 8_000 {
                excitation.sample(k)
            } else {
                [0.0; 6]
            };
            engine.step(&u, &mut sample).unwrap();
            let y = &model.output * &x;
            for (i, w) in sample.mounts.iter().enumerate() {
                for c in 0..6 {
                    worst = worst.max((w[c] - model.preload[i][c] - y[6 * i + c]).abs());
                    largest = largest.max(y[6 * i + c].abs());
                }
            }
            x = &model.ad * &x + &model.bd * nalgebra::DVector::from_column_slice(&u);
        }
        assert!(largest > 0.0, "{name}: nothing moved");
        assert!(
            worst <= 1e-11 * largest,
            "{name}: modal and dense differ by {worst:.3e} N against {largest:.3e} N"
        );
        let state = engine.state();
        assert!(
            // Round-off of 12 000 steps either way: 1.07e-11 on b0 measured.
            (&state - &x).amax() <= 3e-11 * x.amax().max(1e-30),
            "{name}: the physical state differs by {:.3e} of {:.3e}",
            (&state - &x).amax(),
            x.amax()
        );
        for (body, (m, dense)) in engine.motion().iter().zip(&moved).enumerate() {
            for (got, want) in [(m.translation_m, dense[0]), (m.rotation_rad, dense[1])] {
                assert!(
                    (got - want).abs() <= 1e-11 * want.max(1e-30),
                    "{name}: body {body}'s largest motion {got:e}, dense {want:e}"
                );
            }
        }
    }
}

/// The linear engine reads the coordinates for the largest motion only when a bound on the modal
/// amplitudes does not rule out a new largest one: the same motion as reading them every tick,
/// bit for bit, and the same mount forces with the motion off (the bench compares like with
/// like). On every launch config and on b0's unit on a ring of 6, over a chirp and its ringing.
#[test]
fn the_linear_engines_bounded_motion_reads_are_reading_every_tick() {
    let mut configs = ["a0", "a1", "b0", "b1", "c0", "c1"].map(config).to_vec();
    configs.push(mountsim::design::ring_layout(&config("b0"), 6));
    for config in &configs {
        let linear = LinearModel::new(config);
        let mut bounded = LinearEngine::new(&linear, RATE).unwrap();
        let mut every = LinearEngine::new(&linear, RATE)
            .unwrap()
            .reading_motion_every_tick();
        let mut without = LinearEngine::new(&linear, RATE).unwrap().without_motion();
        let mut excitation = Excitation::new(&config.excitation, RATE);
        let mounts = bounded.mounts();
        let mut samples = [0; 3].map(|_| Sample::new(mounts));
        let ticks = 12_000u64;
        for k in 0..ticks {
            let u = if k < 8_000 {
                excitation.sample(k)
            } else {
                [0.0; 6]
            };
            for (engine, sample) in [&mut bounded, &mut every, &mut without]
                .into_iter()
                .zip(&mut samples)
            {
                engine.step(&u, sample).unwrap();
            }
            assert_eq!(
                samples[0].mounts, samples[1].mounts,
                "{}: tick {k}",
                config.name
            );
            assert_eq!(
                samples[0].mounts, samples[2].mounts,
                "{}: tick {k}",
                config.name
            );
        }
        let name = &config.name;
        assert_eq!(bounded.motion(), every.motion(), "{name}");
        assert!(
            every.motion().iter().all(|m| m.translation_m > 0.0),
            "{name}"
        );
        assert!(
            without.motion().iter().all(|m| m.translation_m == 0.0),
            "{name}"
        );
        assert_eq!(every.motion_reads(), ticks, "{name}");
        assert_eq!(without.motion_reads(), 0, "{name}");
        // What makes the bound worth having: on the paper's models most ticks are ruled out.
        // (b0's layouts ring in several rigid-body modes at once after their resonances, and a
        // sum of amplitudes stays above the largest motion for the whole 3 s.)
        let share = bounded.motion_reads() as f64 / ticks as f64;
        println!(
            "{name}: coordinates read on {:.1} % of ticks",
            100.0 * share
        );
        if name.starts_with('a') {
            assert!(
                share < 0.5,
                "{name}: read on {:.1} % of ticks",
                100.0 * share
            );
        }
    }
}
