//! The plant every clock steps ([`Rig`]): the actuator path against the exact model (its FRF, its
//! static reaction), commands scheduled by their stamp, and a controller in the loop offline.

use mountsim::config::{builtin, Config, Input, Signal};
use mountsim::engine::linear::DiscreteModel;
use mountsim::engine::EngineKind;
use mountsim::excitation::Excitation;
use mountsim::linear::{Damping, LinearModel};
use mountsim::rig::control::{ClosedLoop, Commands, Controller};
use mountsim::rig::schedule::{Command, Refusal, Target};
use mountsim::rig::{Rig, Scheduled};
use mountsim::sensor::{Location, Sensor};
use nalgebra::Complex;
use rustfft::FftPlanner;

const RATE: f64 = 4000.0;

fn b0() -> Config {
    builtin("b0").unwrap().unwrap()
}

fn reading(rig: &Rig, sensor: &Sensor) -> f64 {
    let c = sensor.component.index();
    match &sensor.location {
        Location::Total => rig.sample().total[c],
        Location::Mount(name) => {
            let i = name.trim_start_matches("mount_").parse::<usize>().unwrap() - 1;
            rig.sample().mounts[i][c]
        }
    }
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

/// A chirp on mount_2's actuator, configured as excitation (`component: mount_2.actuator.force.z`),
/// through the rig; per sensor, the whole-record spectra ratio against the exact ZOH response (the
/// model's FRF with its direct reaction term). Returns each sensor's worst error in dB and where,
/// over 20–1000 Hz away from ±`keep_off` (relative) of every resonance and anti-resonance.
fn actuator_chirp_errors(
    engine: EngineKind,
    amplitude: f64,
    sensors: &[&str],
    keep_off: f64,
) -> Vec<(f64, f64)> {
    let input: Input = "mount_2.actuator.force.z".parse().unwrap();
    let sensors: Vec<Sensor> = sensors.iter().map(|s| s.parse().unwrap()).collect();
    let mut config = b0();
    let chirp = Signal::Chirp {
        f0_hz: 1.0,
        f1_hz: 1000.0,
        duration_s: 10.0,
        amplitude,
    };
    config.excitation = vec![mountsim::config::Excitation {
        component: input.clone(),
        signal: chirp,
    }];
    Config::from_yaml_str(&config.to_yaml(), "actuator chirp").unwrap();
    let mut rig = Rig::builder(&config)
        .engine(engine, Some(config.simulation.substeps))
        .build()
        .unwrap();
    let mut source = Excitation::of_actuator(&config.excitation, "mount_2", RATE);
    // 10 s of chirp and 50 s of ring-down: the 0.1 %-damped rigid modes decay to 1e-5, so the ratio
    // of whole-record spectra is the response itself.
    let ticks = 60 * RATE as usize;
    let mut u = Vec::with_capacity(ticks);
    let mut ys = vec![Vec::with_capacity(ticks); sensors.len()];
    for k in 0..ticks {
        rig.step().unwrap();
        u.push(source.sample(k as u64)[2]);
        for (y, sensor) in ys.iter_mut().zip(&sensors) {
            y.push(reading(&rig, sensor));
        }
    }
    let su = fft(&u);
    let linear = LinearModel::new(&config);
    let dm = DiscreteModel::new(&linear, RATE).unwrap();
    let df = RATE / ticks as f64;
    let all: Vec<usize> = ((20.0 / df) as usize..=(1000.0 / df) as usize).collect();
    let all_freqs: Vec<f64> = all.iter().map(|&b| b as f64 * df).collect();
    let modes: Vec<f64> = linear
        .modes()
        .unwrap()
        .iter()
        .map(|m| m.frequency_hz)
        .collect();
    sensors
        .iter()
        .zip(ys.iter_mut())
        .map(|(sensor, y)| {
            let mean = y[ticks - 4000..].iter().sum::<f64>() / 4000.0;
            y.iter_mut().for_each(|v| *v -= mean);
            let sy = fft(y);
            let exact = dm.frf(&input, sensor, &all_freqs).unwrap();
            // Resonances, and the anti-resonances of this path: at a zero of |H| (a reaction and a
            // motion cancelling) any relative error of the parts is an unbounded error in dB.
            let mut special = modes.clone();
            special.extend((1..all.len() - 1).filter_map(|i| {
                let m = |j: usize| exact[j].norm();
                (m(i) < m(i - 1) && m(i) < m(i + 1)).then_some(all_freqs[i])
            }));
            let mut worst = (0.0, 0.0);
            for ((b, f), h) in all.iter().zip(&all_freqs).zip(&exact) {
                if special.iter().any(|r| (f - r).abs() <= keep_off * r) {
                    continue;
                }
                let err = (db(sy[*b] / su[*b]) - db(*h)).abs();
                if err > worst.0 {
                    worst = (err, *f);
                }
            }
            worst
        })
        .collect()
}

const SENSORS: [&str; 3] = ["mount_2.force.z", "mount_1.force.z", "total.force.z"];

#[test]
fn the_linear_engine_answers_an_actuator_chirp_as_the_exact_frf_says() {
    let errors = actuator_chirp_errors(EngineKind::Linear, 100.0, &SENSORS, 0.0);
    for (sensor, (err, at)) in SENSORS.iter().zip(errors) {
        assert!(err < 0.05, "{sensor}: worst {err:.4} dB at {at:.2} Hz");
    }
}

#[test]
fn the_rapier_engine_answers_an_actuator_chirp_within_half_a_db() {
    // Small motion, as the exact model assumes: 5 N at mount_2's 0.3 m arm is 1.5 N·m on the
    // unit, the torque the rapier FRF test of tests/engines.rs holds to the same bound.
    let errors = actuator_chirp_errors(EngineKind::Rapier, 5.0, &SENSORS, 0.01);
    for (sensor, (err, at)) in SENSORS.iter().zip(errors) {
        eprintln!("rapier, mount_2's actuator → {sensor}: worst {err:.3} dB at {at:.2} Hz");
        assert!(err < 0.5, "{sensor}: worst {err:.3} dB at {at:.2} Hz");
    }
}

#[test]
fn the_exact_actuator_frf_has_the_reaction_and_the_zoh_form_tends_to_it() {
    let config = b0();
    let linear = LinearModel::new(&config);
    let input: Input = "mount_2.actuator.force.z".parse().unwrap();
    let own: Sensor = "mount_2.force.z".parse().unwrap();
    let other: Sensor = "mount_1.force.z".parse().unwrap();
    let total: Sensor = "total.force.z".parse().unwrap();
    // Far above every mode the bodies do not move: mount_2's sensor reads the reaction alone.
    let high = linear.frf(&input, &own, &[1e6], Damping::Viscous).unwrap();
    assert!(
        (high.values[0] - Complex::new(-1.0, 0.0)).norm() < 1e-3,
        "{:?}",
        high.values[0]
    );
    let high_other = linear
        .frf(&input, &other, &[1e6], Damping::Viscous)
        .unwrap();
    assert!(high_other.values[0].norm() < 1e-3);
    // At low frequency the ZOH form is the continuous one, up to its 1.5-tick delay (half a tick
    // of hold, a tick from reading at the tick's start) on the ~1 N/N that moves through the
    // bodies: ω·1.5h = 0.005 at 5 Hz.
    let dm = DiscreteModel::new(&linear, RATE).unwrap();
    for sensor in [&own, &other, &total] {
        let zoh = dm.frf(&input, sensor, &[5.0]).unwrap()[0];
        let cont = linear
            .frf(&input, sensor, &[5.0], Damping::Viscous)
            .unwrap()
            .values[0];
        assert!((zoh - cont).norm() < 0.006, "{sensor}: {zoh} vs {cont}");
    }
    // An actuator on a mount that does not exist is named.
    let bad: Input = "mount_9.actuator.force.z".parse().unwrap();
    let e = linear
        .frf(&bad, &own, &[5.0], Damping::Viscous)
        .unwrap_err();
    assert!(e.to_string().contains("mount_9"), "{e}");
}

/// A constant actuator force, ramped in slowly (no transient), held: each mount's force changes by
/// what the statics of the exact model predict, and the total by nothing at all (the actuator acts
/// between the unit and the base).
#[test]
fn a_constant_actuator_force_moves_load_between_mounts_and_not_the_total() {
    let config = b0();
    let linear = LinearModel::new(&config);
    let input: Input = "mount_2.actuator.force.z".parse().unwrap();
    let force = 200.0;
    for (engine, tolerance) in [(EngineKind::Linear, 1e-6), (EngineKind::Rapier, 2e-3)] {
        let run = |with: bool| -> Vec<[f64; 6]> {
            let mut rig = Rig::builder(&config)
                .engine(engine, Some(config.simulation.substeps))
                .stale_timeout_s(100.0)
                .build()
                .unwrap();
            let ramp = 2.0 * RATE;
            let mut mean = vec![[0.0; 6]; 4];
            for k in 0..(4.0 * RATE) as u64 {
                if with {
                    let s = (k as f64 / ramp).min(1.0);
                    // A raised-cosine ramp: smooth, so no mode is excited.
                    let value = force * 0.5 * (1.0 - (std::f64::consts::PI * s).cos());
                    let mut wrench = [0.0; 6];
                    wrench[2] = value;
                    rig.command(&Command {
                        target: Target::Actuator(1),
                        stamp_ns: rig.stamp_ns(k),
                        wrench,
                    })
                    .unwrap();
                }
                let sample = rig.step().unwrap();
                if k >= (3.0 * RATE) as u64 {
                    for (m, w) in mean
                        .iter_mut()
                        .zip(sample.mounts.iter().chain([&sample.total]))
                    {
                        for c in 0..6 {
                            m[c] += w[c] / RATE;
                        }
                    }
                }
            }
            mean
        };
        let (off, on) = (run(false), run(true));
        for (i, name) in ["mount_1", "mount_2", "mount_3", "total"]
            .iter()
            .enumerate()
        {
            for (c, axis) in ["force.x", "force.y", "force.z"].iter().enumerate() {
                let sensor: Sensor = format!("{name}.{axis}").parse().unwrap();
                let statics = force
                    * linear
                        .frf(&input, &sensor, &[0.0], Damping::Viscous)
                        .unwrap()
                        .values[0]
                        .re;
                let change = on[i][c] - off[i][c];
                assert!(
                    (change - statics).abs() < tolerance * force,
                    "{engine:?} {sensor}: changed by {change} N, statics say {statics} N"
                );
                if *name == "total" {
                    assert!(statics.abs() < 1e-9 * force, "{sensor}: {statics}");
                }
            }
        }
    }
}

fn actuator(i: usize, stamp_ns: u64, fz: f64) -> Command {
    Command {
        target: Target::Actuator(i),
        stamp_ns,
        wrench: [0.0, 0.0, fz, 0.0, 0.0, 0.0],
    }
}

/// mount_2's force.z of a rig given `a`'s commands (before each tick) minus one given `b`'s, on
/// the exact engine. Outputs are read at a tick's start, so where two runs differ only from tick k
/// on, their difference at k is the actuator's reaction alone (exact), the motion following later.
fn difference(
    mut a: impl FnMut(u64, &mut Rig),
    mut b: impl FnMut(u64, &mut Rig),
    ticks: u64,
) -> Vec<f64> {
    let config = b0();
    let build = || {
        Rig::builder(&config)
            .engine(EngineKind::Linear, None)
            .stale_timeout_s(0.01)
            .build()
            .unwrap()
    };
    let (mut ra, mut rb) = (build(), build());
    (0..ticks)
        .map(|k| {
            a(k, &mut ra);
            b(k, &mut rb);
            ra.step().unwrap().mounts[1][2] - rb.step().unwrap().mounts[1][2]
        })
        .collect()
}

const PERIOD: u64 = 250_000;
const START: u64 = mountsim::run::OFFLINE_EPOCH_NS;

/// Sent before tick 10, stamped 0.5 s ahead: for tick 2010.
fn ahead(k: u64, rig: &mut Rig) {
    if k == 10 {
        let scheduled = rig.command(&actuator(1, START + 2010 * PERIOD, 50.0));
        assert_eq!(scheduled, Ok(Scheduled::Ahead));
    }
}

#[test]
fn a_command_stamped_ahead_applies_at_exactly_its_tick() {
    let d = difference(ahead, |_, _| {}, 2100);
    assert!(d[..2010].iter().all(|v| *v == 0.0), "nothing before");
    assert!(
        (d[2010] + 50.0).abs() < 1e-9,
        "the reaction at 2010: {}",
        d[2010]
    );
}

#[test]
fn a_command_not_refreshed_is_released_after_the_stale_timeout() {
    // The same command, refreshed each tick from 2011 in the other run: the runs part where the
    // first goes stale, 40 ticks (0.01 s) after it took effect.
    let refreshed = |k: u64, rig: &mut Rig| {
        ahead(k, rig);
        if k > 2010 {
            rig.command(&actuator(1, START + k * PERIOD, 50.0)).unwrap();
        }
    };
    let d = difference(ahead, refreshed, 2100);
    assert!(
        d[..=2050].iter().all(|v| *v == 0.0),
        "held until the timeout"
    );
    assert!(
        (d[2051] - 50.0).abs() < 1e-9,
        "released at 2051: {}",
        d[2051]
    );
}

#[test]
fn a_late_command_applies_at_the_next_tick() {
    let late = |k: u64, rig: &mut Rig| {
        if k == 2500 {
            let scheduled = rig.command(&actuator(1, START + 3 * PERIOD, 20.0));
            assert_eq!(scheduled, Ok(Scheduled::Now));
        }
    };
    let d = difference(late, |_, _| {}, 2600);
    assert!(d[..2500].iter().all(|v| *v == 0.0));
    assert!((d[2500] + 20.0).abs() < 1e-9, "{}", d[2500]);
}

#[test]
fn bad_commands_are_refused_and_two_for_one_tick_keep_the_later() {
    let config = b0();
    let mut rig = Rig::builder(&config)
        .engine(EngineKind::Linear, None)
        .input_limit(1000.0)
        .build()
        .unwrap();
    let now = rig.stamp_ns(0);
    assert_eq!(
        rig.command(&actuator(0, now, f64::NAN)),
        Err(Refusal::NonFinite)
    );
    assert_eq!(
        rig.command(&actuator(0, now, 1e4)),
        Err(Refusal::BeyondLimit)
    );
    assert_eq!(
        rig.command(&actuator(7, now, 1.0)),
        Err(Refusal::UnknownTarget)
    );
    let external = Command {
        target: Target::Excitation(0),
        stamp_ns: now,
        wrench: [0.0; 6],
    };
    assert_eq!(rig.command(&external), Err(Refusal::UnknownTarget));
    let d = difference(
        |k, rig| {
            if k == 5 {
                let at = rig.stamp_ns(0) + 8 * rig.period_ns();
                rig.command(&actuator(1, at, 10.0)).unwrap();
                rig.command(&actuator(1, at, 30.0)).unwrap();
            }
        },
        |_, _| {},
        12,
    );
    assert!((d[8] + 30.0).abs() < 1e-9, "the later one wins: {}", d[8]);
}

/// Answers sample `at` once, with `value` N on mount_2's actuator stamped with that sample.
struct Once {
    at: u64,
    value: f64,
}

impl Controller for Once {
    fn on_sample(
        &mut self,
        stamp_ns: u64,
        sample: &mountsim::engine::Sample,
        commands: &mut Commands,
    ) {
        if sample.tick == self.at {
            commands.push(actuator(1, stamp_ns, self.value));
        }
    }
}

#[test]
fn a_controller_in_the_loop_acts_exactly_its_transport_delay_later() {
    let config = b0();
    for delay in [1u32, 3] {
        let mut rig = Rig::builder(&config)
            .engine(EngineKind::Linear, None)
            .build()
            .unwrap();
        let mut plain = Rig::builder(&config)
            .engine(EngineKind::Linear, None)
            .build()
            .unwrap();
        let mut controller = Once {
            at: 100,
            value: 40.0,
        };
        let mut closed = ClosedLoop::new(&mut controller, delay, 4000.0).unwrap();
        let mut d = Vec::new();
        for k in 0..120 {
            closed.deliver(&mut rig);
            let b = rig.step().unwrap().mounts[1][2];
            closed.observe(&rig, k);
            let a = plain.step().unwrap().mounts[1][2];
            d.push(b - a);
        }
        let first = d.iter().position(|v| *v != 0.0).unwrap();
        assert_eq!(first, 100 + delay as usize, "delay {delay}");
        assert!((d[first] + 40.0).abs() < 1e-9);
        assert_eq!(closed.counts.applied_on_arrival, 1);
    }
    let mut controller = Once { at: 0, value: 0.0 };
    assert!(
        ClosedLoop::new(&mut controller, 0, 4000.0).is_err(),
        "a zero delay is refused"
    );
    // At most a second of ticks, refused before anything is allocated (10⁹ ticks asked 32 GB).
    assert!(ClosedLoop::new(&mut controller, 4000, 4000.0).is_ok());
    let refused = ClosedLoop::new(&mut controller, 4001, 4000.0)
        .err()
        .expect("a delay over a second is refused");
    assert!(
        refused.to_string().contains("at most 4000 ticks"),
        "{refused}"
    );
    assert!(ClosedLoop::new(&mut controller, 1_000_000_000, 4000.0).is_err());
}

#[test]
fn an_actuator_named_in_the_excitation_must_exist() {
    let mut config = b0();
    config.excitation[0].component = "mount_9.actuator.force.z".parse().unwrap();
    let text = Config::from_yaml_str(&config.to_yaml(), "test")
        .unwrap_err()
        .to_string();
    assert!(
        text.contains("excitation[0].component") && text.contains("mount_9"),
        "{text}"
    );
    assert!("mount_2.actuator.force.w".parse::<Input>().is_err());
    assert!(".actuator.force.z".parse::<Input>().is_err());
    assert_eq!(
        "mount_2.actuator.torque.y"
            .parse::<Input>()
            .unwrap()
            .to_string(),
        "mount_2.actuator.torque.y"
    );
}
