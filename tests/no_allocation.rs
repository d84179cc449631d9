//! The stepping thread must not allocate: after warm-up, an engine step plus the load cells, and a
//! whole rig tick (actuators, scheduled commands, a controller in the loop), allocate nothing, on
//! either engine. Counted with a global allocator that tallies this thread's allocations.
//!
//! (rapier's pipeline allocated 2 to 3 times per substep; the rapier engine no longer runs it, see
//! `engine::rapier`.)

use mountsim::config::{builtin, Excitation, ForceTorque, LoadCell, Signal};
use mountsim::engine::{build, EngineKind, Sample};
use mountsim::rig::control::{ClosedLoop, Commands, Controller};
use mountsim::rig::schedule::{Command, Target};
use mountsim::rig::LoadCells;
use mountsim::rig::Rig;

#[global_allocator]
static GLOBAL: mountsim_testkit::CountingAllocator = mountsim_testkit::CountingAllocator;

use mountsim_testkit::allocations;

const SUBSTEPS: u32 = 8;

/// b0h (b0 with rubber: Maxwell branches on every bushing) with a noisy, filtered load cell on
/// mount_1.
fn b0_with_a_load_cell() -> mountsim::config::Config {
    let mut config = builtin("b0h").unwrap().unwrap();
    config.mounts[0].sensor = Some(LoadCell {
        bandwidth_hz: Some(800.0),
        noise_std: ForceTorque {
            force: 0.1,
            torque: 0.0,
        },
        bias: ForceTorque::default(),
    });
    config
}
const TICKS: u64 = 1000;

fn allocations_in_steps(engine: EngineKind) -> u64 {
    let config = b0_with_a_load_cell();
    let mut engine = build(engine, &config, Some(SUBSTEPS)).unwrap();
    let mut cells = LoadCells::new(&config);
    let mut sample = Sample::new(engine.mounts());
    let input = [0.0, 0.0, 0.0, 10.0, 0.0, 0.0];
    for _ in 0..100 {
        engine.step(&input, &mut sample).unwrap();
        cells.measure(&mut sample);
    }
    let before = allocations();
    for _ in 0..TICKS {
        engine.step(&input, &mut sample).unwrap();
        cells.measure(&mut sample);
    }
    allocations() - before
}

#[test]
fn the_linear_engine_and_load_cells_step_without_allocating() {
    assert_eq!(allocations_in_steps(EngineKind::Linear), 0);
}

#[test]
fn the_rapier_engine_and_load_cells_step_without_allocating() {
    assert_eq!(allocations_in_steps(EngineKind::Rapier), 0);
}

/// Answers every sample with a command on each actuator: one for now, one stamped 10 ticks ahead.
struct Busy;

impl Controller for Busy {
    fn on_sample(&mut self, stamp_ns: u64, sample: &Sample, commands: &mut Commands) {
        for i in 0..sample.mounts.len() {
            let mut wrench = [0.0; 6];
            wrench[2] = -1e-3 * sample.mounts[i][2];
            for stamp in [stamp_ns, stamp_ns + 10 * 250_000] {
                commands.push(Command {
                    target: Target::Actuator(i),
                    stamp_ns: stamp,
                    wrench,
                });
            }
        }
    }
}

/// A rig with a load cell, an actuator signal in its excitation, an external excitation input and
/// a controller in the loop (commands applied on arrival and scheduled ahead).
fn allocations_in_rig_ticks(engine: EngineKind) -> u64 {
    let mut config = b0_with_a_load_cell();
    config.excitation.push(Excitation {
        component: "mount_3.actuator.force.y".parse().unwrap(),
        signal: Signal::Sine {
            frequency_hz: 300.0,
            amplitude: 1.0,
            phase_deg: 0.0,
        },
    });
    let mut rig = Rig::builder(&config)
        .engine(engine, Some(SUBSTEPS))
        .external_excitations(1)
        .build()
        .unwrap();
    let mut controller = Busy;
    let mut closed = ClosedLoop::new(&mut controller, 2, 4000.0).unwrap();
    let tick = |rig: &mut Rig, closed: &mut ClosedLoop<'_>| {
        let k = rig.tick();
        rig.command(&Command {
            target: Target::Excitation(0),
            stamp_ns: rig.stamp_ns(k),
            wrench: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
        })
        .unwrap();
        closed.deliver(rig);
        rig.step().unwrap();
        closed.observe(rig, k);
    };
    for _ in 0..100 {
        tick(&mut rig, &mut closed);
    }
    let before = allocations();
    for _ in 0..TICKS {
        tick(&mut rig, &mut closed);
    }
    let allocated = allocations() - before;
    assert_eq!(closed.counts.refused, 0);
    assert!(closed.counts.applied_at_stamp > 0 && closed.counts.applied_on_arrival > 0);
    allocated
}

#[test]
fn the_rig_on_the_linear_engine_ticks_without_allocating() {
    assert_eq!(allocations_in_rig_ticks(EngineKind::Linear), 0);
}

#[test]
fn the_rig_on_rapier_ticks_without_allocating() {
    assert_eq!(allocations_in_rig_ticks(EngineKind::Rapier), 0);
}
