//! The physics as a library, without DDS: this program uses `mountsim-model` and
//! `mountsim-plant` only. It asks the exact model of Model B0 for its modes and for the force
//! a 300 Hz torque transmits, then steps the plant in time with that torque and measures the
//! same force from the samples. They agree within 0.1 dB; most of the difference is the held
//! input's sinc(πf/f_s), −0.08 dB at 300 Hz and 4 kHz (the tests hold the engines to the exact
//! model; this shows how to ask).
//!
//! `cargo run --release --example first_steps [-- CONFIG]`

use std::error::Error;
use std::f64::consts::PI;

use mountsim_model::config::{Excitation, Input, Signal};
use mountsim_model::linear::{Damping, LinearModel};
use mountsim_model::sensor::Sensor;
use mountsim_plant::engine::EngineKind;
use mountsim_plant::rig::Rig;

#[path = "support/args.rs"]
mod args;

const FREQUENCY_HZ: f64 = 300.0;
/// N·m about x at the drive unit's centre of mass: inside the small-motion range.
const AMPLITUDE: f64 = 10.0;

/// The exact model's modes and 300 Hz force, then the same force measured from the plant in time.
#[derive(clap::Parser)]
#[command(name = "first_steps")]
struct Args {
    /// The model: a YAML file or a built-in name.
    #[arg(default_value = "b0")]
    config: String,
}

fn main() -> Result<(), Box<dyn Error>> {
    let args = <Args as clap::Parser>::parse();
    let mut config = LinearModel::resolve_config(&args.config)?;

    // The exact model: modes and the frequency response, from the configuration alone.
    let model = LinearModel::new(&config);
    println!("{}: the lowest modes", config.name);
    for mode in model.modes()?.iter().take(6) {
        println!("  {:8.2} Hz  {}", mode.frequency_hz, mode.label);
    }
    let input: Input = "torque.x".parse()?;
    let sensor: Sensor = "total.force.z".parse()?;
    // `Model` damping: what the time-domain engines step (dashpots, or the rubber's fit).
    let frf = model.frf(&input, &sensor, &[FREQUENCY_HZ], Damping::Model)?;
    let predicted = frf.magnitude()[0] * AMPLITUDE;

    // The plant in time: the exact zero-order hold of the same model, one tick per call.
    config.excitation = vec![Excitation {
        component: input,
        signal: Signal::Sine {
            frequency_hz: FREQUENCY_HZ,
            amplitude: AMPLITUDE,
            phase_deg: 0.0,
        },
    }];
    let mut rig = Rig::builder(&config)
        .engine(EngineKind::Linear, None)
        .build()?;
    let rate = config.simulation.rate_hz;
    let settle = (2.0 * rate) as u64;
    let measure = (1.0 * rate) as u64;
    // The force's 300 Hz component over the last second: a lock-in against sine and cosine.
    let (mut s, mut c) = (0.0, 0.0);
    for tick in 0..settle + measure {
        let sample = rig.step()?;
        if tick >= settle {
            let phase = 2.0 * PI * FREQUENCY_HZ * tick as f64 / rate;
            s += sample.total[2] * phase.sin();
            c += sample.total[2] * phase.cos();
        }
    }
    let measured = 2.0 * s.hypot(c) / measure as f64;
    println!(
        "{AMPLITUDE} N·m at {FREQUENCY_HZ} Hz about x: total F_z {measured:.4} N in time, \
         {predicted:.4} N from the exact model ({:+.3} dB)",
        20.0 * (measured / predicted).log10()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn it_explains_itself() {
        super::args::assert_explains_itself::<super::Args>("CONFIG");
    }
}
