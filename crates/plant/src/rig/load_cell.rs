//! Load cells: what a real force sensor at each mount would read of its ideal transmitted wrench.
//!
//! Per mount and component: a 2nd-order Butterworth low-pass (bilinear, pre-warped, so the gain at
//! `bandwidth_hz` is exactly −3.01 dB), then a constant bias, then white Gaussian noise. Each mount
//! draws from its own stream, seeded from `simulation.seed`, so a run is reproducible and adding a
//! sensor to one mount does not change another's noise.

use crate::engine::Sample;
use crate::excitation::Wrench;
use mountsim_model::config::{Config, LoadCell};
use mountsim_model::signal::{Biquad, Gaussian, SplitMix64};

/// One mount's sensor state.
#[derive(Debug, Clone)]
struct Cell {
    filters: Option<[Biquad; 6]>,
    settled: bool,
    bias: Wrench,
    noise_std: Wrench,
    noise: Gaussian,
}

impl Cell {
    fn new(cell: &LoadCell, rate_hz: f64, seed: u64) -> Cell {
        let [fx, fy, fz] = cell.bias.force;
        let [tx, ty, tz] = cell.bias.torque;
        let (f, t) = (cell.noise_std.force, cell.noise_std.torque);
        Cell {
            filters: cell
                .bandwidth_hz
                .map(|fc| [Biquad::butterworth(fc, rate_hz, false); 6]),
            settled: false,
            bias: [fx, fy, fz, tx, ty, tz],
            noise_std: [f, f, f, t, t, t],
            noise: Gaussian::new(seed),
        }
    }

    fn measure(&mut self, ideal: &Wrench, out: &mut Wrench, noise: bool) {
        for c in 0..6 {
            let mut v = ideal[c];
            if let Some(filters) = self.filters.as_mut() {
                if !self.settled {
                    // Start at the first sample's level: the static preload is not a step.
                    filters[c].settle(v);
                }
                v = filters[c].process(v);
            }
            v += self.bias[c];
            if noise && self.noise_std[c] > 0.0 {
                v += self.noise_std[c] * self.noise.sample();
            }
            out[c] = v;
        }
        self.settled = true;
    }
}

/// Every mount's load cell; mounts without a `sensor` read the ideal wrench.
#[derive(Debug, Clone)]
pub struct LoadCells {
    cells: Vec<Option<Cell>>,
    /// White noise on (the default) or off; filters and biases always apply.
    noise: bool,
}

impl LoadCells {
    pub fn new(config: &Config) -> LoadCells {
        let mut seeds = SplitMix64(config.simulation.seed);
        let cells = config
            .mounts
            .iter()
            .map(|m| {
                // One stream per mount, by position: drawing the seed keeps the streams independent.
                let seed = seeds.next_u64();
                m.sensor
                    .as_ref()
                    .map(|cell| Cell::new(cell, config.simulation.rate_hz, seed))
            })
            .collect();
        LoadCells { cells, noise: true }
    }

    /// Turns the cells' white noise on or off (the live node's `load_cells.noise` parameter).
    pub fn set_noise(&mut self, on: bool) {
        self.noise = on;
    }

    /// Keeps the engine's wrenches in `sample.ideal` and replaces `sample.mounts` by what the
    /// load cells read. Allocates nothing. Without any load cell it does nothing (`ideal` is then
    /// not written: `mounts` is the ideal wrench).
    pub fn measure(&mut self, sample: &mut Sample) {
        if self.cells.iter().all(Option::is_none) {
            return;
        }
        sample.ideal.copy_from_slice(&sample.mounts);
        for ((cell, ideal), out) in self
            .cells
            .iter_mut()
            .zip(&sample.ideal)
            .zip(sample.mounts.iter_mut())
        {
            if let Some(cell) = cell {
                cell.measure(ideal, out, self.noise);
            }
        }
    }

    /// The exact gain of mount `i`'s sensor at `f` Hz (magnitude of its low-pass; 1 without one).
    pub fn gain(&self, i: usize, f: f64, rate_hz: f64) -> f64 {
        match self
            .cells
            .get(i)
            .and_then(Option::as_ref)
            .and_then(|c| c.filters.as_ref())
        {
            Some(filters) => {
                let (re, im) = filters[0].response(f, rate_hz);
                re.hypot(im)
            }
            None => 1.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config_with(cell: LoadCell, seed: u64) -> Config {
        let mut config = mountsim_model::config::builtin("b0").unwrap().unwrap();
        config.mounts[0].sensor = Some(cell);
        config.simulation.seed = seed;
        config
    }

    fn run(cells: &mut LoadCells, input: impl Fn(usize) -> f64, n: usize) -> Vec<Wrench> {
        let mut sample = Sample::new(3);
        (0..n)
            .map(|k| {
                sample.mounts = vec![[input(k); 6]; 3];
                cells.measure(&mut sample);
                assert_eq!(sample.ideal[0], [input(k); 6]);
                assert_eq!(sample.mounts[1], sample.ideal[1], "mount_2 has no sensor");
                sample.mounts[0]
            })
            .collect()
    }

    #[test]
    fn noise_and_bias_have_the_configured_statistics_and_are_seeded() {
        let cell = LoadCell {
            noise_std: mountsim_model::config::ForceTorque {
                force: 2.0,
                torque: 0.05,
            },
            bias: mountsim_model::config::ForceTorque {
                force: [0.0, 0.0, 5.0],
                torque: [0.0, -0.3, 0.0],
            },
            ..LoadCell::default()
        };
        let n = 200_000;
        let a = run(&mut LoadCells::new(&config_with(cell, 7)), |_| 100.0, n);
        let b = run(&mut LoadCells::new(&config_with(cell, 7)), |_| 100.0, n);
        let c = run(&mut LoadCells::new(&config_with(cell, 8)), |_| 100.0, n);
        assert_eq!(a, b, "same seed, same readings");
        assert_ne!(a, c, "another seed, other readings");
        let expected_bias = [0.0, 0.0, 5.0, 0.0, -0.3, 0.0];
        let expected_std = [2.0, 2.0, 2.0, 0.05, 0.05, 0.05];
        for comp in 0..6 {
            let mean = a.iter().map(|w| w[comp] - 100.0).sum::<f64>() / n as f64;
            let var = a
                .iter()
                .map(|w| (w[comp] - 100.0 - mean).powi(2))
                .sum::<f64>()
                / n as f64;
            // Standard errors: σ/√n for the mean, σ/√(2n) for the std (0.16 %); allow 5 of them.
            let s = expected_std[comp];
            assert!(
                (mean - expected_bias[comp]).abs() < 5.0 * s / (n as f64).sqrt(),
                "bias {comp}: {mean}"
            );
            assert!(
                (var.sqrt() / s - 1.0).abs() < 5.0 / (2.0 * n as f64).sqrt(),
                "std {comp}: {}",
                var.sqrt()
            );
        }
        // Components are independent: the correlation of x and y noise is at the 1/√n level.
        let r = a
            .iter()
            .map(|w| (w[0] - 100.0) * (w[1] - 100.0))
            .sum::<f64>()
            / n as f64
            / 4.0;
        assert!(r.abs() < 5.0 / (n as f64).sqrt(), "x–y correlation {r}");
    }

    #[test]
    fn low_pass_gain_matches_the_exact_butterworth_response() {
        let rate = 4000.0;
        let cell = LoadCell {
            bandwidth_hz: Some(800.0),
            ..LoadCell::default()
        };
        let config = config_with(cell, 0);
        let reference = LoadCells::new(&config);
        assert!((reference.gain(0, 800.0, rate) - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
        assert_eq!(reference.gain(1, 800.0, rate), 1.0);
        for f in [50.0, 300.0, 650.0, 800.0, 1500.0] {
            let mut cells = LoadCells::new(&config);
            let w = 2.0 * std::f64::consts::PI * f / rate;
            let n = 40_000;
            // A preload plus a sine: the preload must pass without a transient, the sine by |H(f)|.
            let out = run(&mut cells, |k| 785.0 + (w * k as f64).sin(), n);
            assert!(
                (out[0][2] - 785.0).abs() < 1e-9,
                "first sample {}",
                out[0][2]
            );
            // Amplitude of the steady tail by projection on sin and cos over whole cycles.
            let tail = &out[n / 2..];
            let (mut s, mut c) = (0.0, 0.0);
            for (j, v) in tail.iter().enumerate() {
                let phase = w * (j + n / 2) as f64;
                s += (v[2] - 785.0) * phase.sin();
                c += (v[2] - 785.0) * phase.cos();
            }
            let amplitude = 2.0 * s.hypot(c) / tail.len() as f64;
            let exact = reference.gain(0, f, rate);
            assert!(
                (amplitude / exact - 1.0).abs() < 2e-3,
                "{f} Hz: {amplitude} vs {exact}"
            );
        }
    }
}
