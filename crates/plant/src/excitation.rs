//! Excitation generators: time signals on wrench components at the drive unit's centre of mass.
//!
//! A [`Excitation`] is built once from the configuration (all buffers allocated then) and sampled
//! once per tick without allocating. The input is held over each tick (zero-order hold), so the value
//! of tick k is the signal at t_k = k·h.

use std::f64::consts::PI;

use mountsim_model::config::{self, Component, Signal};
use mountsim_model::signal::{Biquad, Gaussian};

/// A wrench in (force N, torque N·m) order, base axes.
pub type Wrench = [f64; 6];

/// Gaussian noise through a 4th-order Butterworth band-pass (two high-pass and two low-pass
/// sections), scaled so its stationary RMS is the requested one.
#[derive(Debug, Clone)]
struct BandNoise {
    source: Gaussian,
    sections: Vec<Biquad>,
    gain: f64,
}

impl BandNoise {
    fn new(band: [f64; 2], rms: f64, seed: u64, fs: f64) -> Self {
        let nyquist = 0.49 * fs;
        let mut sections = Vec::with_capacity(4);
        if band[0] > 0.0 {
            let f = band[0].min(nyquist);
            sections.push(Biquad::butterworth(f, fs, true));
            sections.push(Biquad::butterworth(f, fs, true));
        }
        if band[1] < nyquist {
            sections.push(Biquad::butterworth(band[1], fs, false));
            sections.push(Biquad::butterworth(band[1], fs, false));
        }
        // The filter's noise gain is the energy of its impulse response (white input of unit variance).
        let mut probe = sections.clone();
        let mut energy = 0.0;
        for i in 0..(20.0 * fs) as usize {
            let mut v = if i == 0 { 1.0 } else { 0.0 };
            for s in probe.iter_mut() {
                v = s.process(v);
            }
            energy += v * v;
        }
        let gain = if energy > 0.0 {
            rms / energy.sqrt()
        } else {
            0.0
        };
        BandNoise {
            source: Gaussian::new(seed),
            sections,
            gain,
        }
    }

    fn sample(&mut self) -> f64 {
        let mut v = self.source.sample();
        for s in self.sections.iter_mut() {
            v = s.process(v);
        }
        self.gain * v
    }
}

/// One signal's generator. Deterministic signals are closed-form in t; noise carries state and must be
/// sampled once per tick in order.
#[derive(Debug, Clone)]
enum Generator {
    Chirp {
        f0: f64,
        f1: f64,
        duration: f64,
        amplitude: f64,
    },
    Tones(Vec<(f64, f64, f64)>),
    Noise(BandNoise),
    Runup {
        rev_per_s: [f64; 2],
        duration: f64,
        orders: Vec<(f64, f64)>,
    },
}

impl Generator {
    fn new(signal: &Signal, fs: f64) -> Self {
        match signal {
            Signal::Chirp {
                f0_hz,
                f1_hz,
                duration_s,
                amplitude,
            } => Generator::Chirp {
                f0: *f0_hz,
                f1: *f1_hz,
                duration: *duration_s,
                amplitude: *amplitude,
            },
            Signal::Sine {
                frequency_hz,
                amplitude,
                phase_deg,
            } => Generator::Tones(vec![(*frequency_hz, *amplitude, phase_deg.to_radians())]),
            Signal::MultiSine { tones } => Generator::Tones(
                tones
                    .iter()
                    .map(|t| (t.frequency_hz, t.amplitude, t.phase_deg.to_radians()))
                    .collect(),
            ),
            Signal::Noise { band_hz, rms, seed } => {
                Generator::Noise(BandNoise::new(*band_hz, *rms, *seed, fs))
            }
            Signal::MotorRunup {
                speed_rpm,
                duration_s,
                orders,
            } => Generator::Runup {
                rev_per_s: [speed_rpm[0] / 60.0, speed_rpm[1] / 60.0],
                duration: *duration_s,
                orders: orders.iter().map(|o| (o.order, o.amplitude)).collect(),
            },
        }
    }

    fn sample(&mut self, t: f64) -> f64 {
        match self {
            Generator::Chirp {
                f0,
                f1,
                duration,
                amplitude,
            } => {
                if t > *duration {
                    0.0
                } else {
                    let phase = 2.0 * PI * (*f0 * t + (*f1 - *f0) * t * t / (2.0 * *duration));
                    *amplitude * phase.sin()
                }
            }
            Generator::Tones(tones) => tones
                .iter()
                .map(|(f, a, p)| a * (2.0 * PI * f * t + p).sin())
                .sum(),
            Generator::Noise(noise) => noise.sample(),
            Generator::Runup {
                rev_per_s,
                duration,
                orders,
            } => {
                if t > *duration {
                    return 0.0;
                }
                let revs = runup_revolutions(*rev_per_s, *duration, t);
                orders
                    .iter()
                    .map(|(order, a)| a * (2.0 * PI * order * revs).sin())
                    .sum()
            }
        }
    }
}

/// The shaft's revolutions at `t` s into a run-up from `rev_per_s[0]` to `rev_per_s[1]` over
/// `duration` s: the integral of a linear speed ramp (what a tachometer would give a controller).
pub fn runup_revolutions(rev_per_s: [f64; 2], duration: f64, t: f64) -> f64 {
    rev_per_s[0] * t + (rev_per_s[1] - rev_per_s[0]) * t * t / (2.0 * duration)
}

/// The shaft speed at `t` s into the same run-up, rev/s.
pub fn runup_speed(rev_per_s: [f64; 2], duration: f64, t: f64) -> f64 {
    rev_per_s[0] + (rev_per_s[1] - rev_per_s[0]) * t / duration
}

/// The sum of signals on wrench components, sampled per tick.
#[derive(Debug, Clone)]
pub struct Excitation {
    terms: Vec<(usize, Generator)>,
    period: f64,
}

impl Excitation {
    /// Generators for the configured excitation of the drive unit at `rate_hz` samples per second
    /// (terms on actuators are left to [`Excitation::of_actuator`]).
    pub fn new(excitation: &[config::Excitation], rate_hz: f64) -> Self {
        Excitation::acting_on(excitation, None, rate_hz)
    }

    /// Generators for the configured excitation of one mount's actuator.
    pub fn of_actuator(excitation: &[config::Excitation], mount: &str, rate_hz: f64) -> Self {
        Excitation::acting_on(excitation, Some(mount), rate_hz)
    }

    fn acting_on(excitation: &[config::Excitation], actuator: Option<&str>, rate_hz: f64) -> Self {
        Excitation {
            terms: excitation
                .iter()
                .filter(|e| e.component.actuator.as_deref() == actuator)
                .map(|e| {
                    (
                        e.component.component.index(),
                        Generator::new(&e.signal, rate_hz),
                    )
                })
                .collect(),
            period: 1.0 / rate_hz,
        }
    }

    /// Whether any term drives this excitation's target.
    pub fn is_silent(&self) -> bool {
        self.terms.is_empty()
    }

    /// No excitation at all (external inputs only).
    pub fn none(rate_hz: f64) -> Self {
        Excitation::new(&[], rate_hz)
    }

    /// One signal on one component.
    pub fn single(component: Component, signal: Signal, rate_hz: f64) -> Self {
        let component = component.into();
        Excitation::new(&[config::Excitation { component, signal }], rate_hz)
    }

    /// The wrench of tick `tick`. Call with consecutive ticks: noise is a stream.
    pub fn sample(&mut self, tick: u64) -> Wrench {
        let t = tick as f64 * self.period;
        let mut w = [0.0; 6];
        for (i, g) in self.terms.iter_mut() {
            w[*i] += g.sample(t);
        }
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mountsim_model::config::{Order, Tone};

    #[test]
    fn noise_has_the_requested_rms_and_is_reproducible() {
        let signal = Signal::Noise {
            band_hz: [100.0, 1000.0],
            rms: 3.0,
            seed: 7,
        };
        let component: Component = "torque.x".parse().unwrap();
        let mut a = Excitation::single(component, signal.clone(), 4000.0);
        let mut b = Excitation::single(component, signal, 4000.0);
        let n = 400_000;
        let mut sum2 = 0.0;
        for k in 0..n {
            let (x, y) = (a.sample(k)[3], b.sample(k)[3]);
            assert_eq!(x.to_bits(), y.to_bits());
            sum2 += x * x;
        }
        let rms = (sum2 / n as f64).sqrt();
        assert!((rms - 3.0).abs() < 0.05, "rms {rms}");
    }

    #[test]
    fn chirp_and_runup_follow_their_frequency_laws() {
        // Instantaneous frequency from the phase increment between two close samples.
        let fs = 1e6;
        let mut chirp = Excitation::single(
            "force.z".parse().unwrap(),
            Signal::Chirp {
                f0_hz: 1.0,
                f1_hz: 1001.0,
                duration_s: 10.0,
                amplitude: 1.0,
            },
            fs,
        );
        // At t = 5 s the chirp is at 501 Hz: one period is ~1996 samples at 1 MHz. Count upward zero
        // crossings over 0.1 s around it.
        let start = (4.95 * fs) as u64;
        let cycles = |e: &mut Excitation, component: usize| -> i64 {
            let mut crossings = 0;
            let mut last = e.sample(start)[component];
            for k in start + 1..start + (0.1 * fs) as u64 {
                let v = e.sample(k)[component];
                if last <= 0.0 && v > 0.0 {
                    crossings += 1;
                }
                last = v;
            }
            crossings
        };
        let crossings = cycles(&mut chirp, 2);
        assert!(
            (crossings - 50).abs() <= 1,
            "{crossings} cycles in 0.1 s at 501 Hz"
        );
        assert_eq!(
            chirp.sample((10.5 * fs) as u64)[2],
            0.0,
            "silent after the sweep"
        );

        let mut runup = Excitation::single(
            "torque.x".parse().unwrap(),
            Signal::MotorRunup {
                speed_rpm: [0.0, 6000.0],
                duration_s: 10.0,
                orders: vec![Order {
                    order: 8.0,
                    amplitude: 1.0,
                }],
            },
            fs,
        );
        // At t = 5 s: 3000 rpm = 50 rev/s, 8th order = 400 Hz → 40 cycles in 0.1 s.
        let crossings = cycles(&mut runup, 3);
        assert!((crossings - 40).abs() <= 1, "{crossings}");

        let mut tones = Excitation::single(
            "force.x".parse().unwrap(),
            Signal::MultiSine {
                tones: vec![
                    Tone {
                        frequency_hz: 10.0,
                        amplitude: 1.0,
                        phase_deg: 90.0,
                    },
                    Tone {
                        frequency_hz: 20.0,
                        amplitude: 2.0,
                        phase_deg: 0.0,
                    },
                ],
            },
            fs,
        );
        assert!((tones.sample(0)[0] - 1.0).abs() < 1e-12);
    }
}
