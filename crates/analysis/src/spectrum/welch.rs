//! Welch-averaged spectra from a stream of paired samples: Hann windows, 50 % overlap, mean removed
//! per segment; the H1 estimate S_uy/S_uu of the frequency response, its coherence, and the output's
//! power spectral density. Memory is fixed by the segment length, not by the stream's.

use std::sync::Arc;

use nalgebra::Complex;
use rustfft::{Fft, FftPlanner};

/// The longest segment accepted, samples (2^20: 16 MiB per buffer; 262 s at 4 kHz).
pub const MAX_NPERSEG: usize = 1 << 20;

/// The periodic Hann window of `n` samples, the one every segment of ours is weighted by.
pub fn hann(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / n as f64).cos())
        .collect()
}

/// Accumulates segments as samples arrive.
pub struct Welch {
    n: usize,
    hop: usize,
    window: Vec<f64>,
    ring_u: Vec<f64>,
    ring_y: Vec<f64>,
    next: usize,
    filled: usize,
    since_segment: usize,
    fft: Arc<dyn Fft<f64>>,
    buf_u: Vec<Complex<f64>>,
    buf_y: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
    suu: Vec<f64>,
    syy: Vec<f64>,
    suy: Vec<Complex<f64>>,
    segments: usize,
}

/// The averaged spectra on the one-sided grid k·fs/n, k = 0…n/2.
#[derive(Debug, Clone)]
pub struct Spectra {
    pub frequencies_hz: Vec<f64>,
    /// H1 = S_uy / S_uu (output unit per input unit).
    pub h1: Vec<Complex<f64>>,
    /// |S_uy|² / (S_uu S_yy), 0–1.
    pub coherence: Vec<f64>,
    /// One-sided power spectral density of the output, unit²/Hz.
    pub output_psd: Vec<f64>,
    pub segments: usize,
}

impl Welch {
    /// `nperseg` samples per segment (16 to [`MAX_NPERSEG`]).
    pub fn new(nperseg: usize) -> Welch {
        let n = nperseg.clamp(16, MAX_NPERSEG);
        let window = hann(n);
        let bins = n / 2 + 1;
        let fft = FftPlanner::new().plan_fft_forward(n);
        let scratch = vec![Complex::new(0.0, 0.0); fft.get_inplace_scratch_len()];
        Welch {
            n,
            hop: n / 2,
            window,
            ring_u: vec![0.0; n],
            ring_y: vec![0.0; n],
            next: 0,
            filled: 0,
            since_segment: 0,
            fft,
            buf_u: vec![Complex::new(0.0, 0.0); n],
            buf_y: vec![Complex::new(0.0, 0.0); n],
            scratch,
            suu: vec![0.0; bins],
            syy: vec![0.0; bins],
            suy: vec![Complex::new(0.0, 0.0); bins],
            segments: 0,
        }
    }

    /// Adds one (input, output) pair.
    pub fn push(&mut self, u: f64, y: f64) {
        self.ring_u[self.next] = u;
        self.ring_y[self.next] = y;
        self.next = (self.next + 1) % self.n;
        self.filled = (self.filled + 1).min(self.n);
        self.since_segment += 1;
        if self.filled == self.n && (self.segments == 0 || self.since_segment >= self.hop) {
            self.segment();
            self.since_segment = 0;
        }
    }

    fn segment(&mut self) {
        let n = self.n;
        let mean = |ring: &[f64]| ring.iter().sum::<f64>() / n as f64;
        let (mu, my) = (mean(&self.ring_u), mean(&self.ring_y));
        for i in 0..n {
            // Oldest sample first: the ring's write position.
            let j = (self.next + i) % n;
            self.buf_u[i] = Complex::new((self.ring_u[j] - mu) * self.window[i], 0.0);
            self.buf_y[i] = Complex::new((self.ring_y[j] - my) * self.window[i], 0.0);
        }
        self.fft
            .process_with_scratch(&mut self.buf_u, &mut self.scratch);
        self.fft
            .process_with_scratch(&mut self.buf_y, &mut self.scratch);
        for k in 0..self.suu.len() {
            let (u, y) = (self.buf_u[k], self.buf_y[k]);
            self.suu[k] += u.norm_sqr();
            self.syy[k] += y.norm_sqr();
            self.suy[k] += u.conj() * y;
        }
        self.segments += 1;
    }

    /// Ends the stream: when samples arrived after the last segment, one more segment ending on
    /// the last sample is averaged (overlapping its predecessor by more than half), so the whole
    /// record is analysed and a chirp's last frequencies are not dropped.
    pub fn finish(&mut self) {
        if self.filled == self.n && self.since_segment > 0 {
            self.segment();
            self.since_segment = 0;
        }
    }

    /// Segments averaged so far.
    pub fn segments(&self) -> usize {
        self.segments
    }

    /// The averages so far, for samples taken at `rate_hz`.
    pub fn spectra(&self, rate_hz: f64) -> Spectra {
        let bins = self.suu.len();
        let df = rate_hz / self.n as f64;
        let power: f64 = self.window.iter().map(|w| w * w).sum();
        let scale = 2.0 / (rate_hz * power * self.segments.max(1) as f64);
        let h1 = (0..bins)
            .map(|k| {
                if self.suu[k] > 0.0 {
                    self.suy[k] / self.suu[k]
                } else {
                    Complex::new(0.0, 0.0)
                }
            })
            .collect();
        let coherence = (0..bins)
            .map(|k| {
                let d = self.suu[k] * self.syy[k];
                if d > 0.0 {
                    (self.suy[k].norm_sqr() / d).min(1.0)
                } else {
                    0.0
                }
            })
            .collect();
        Spectra {
            frequencies_hz: (0..bins).map(|k| k as f64 * df).collect(),
            h1,
            coherence,
            output_psd: self.syy.iter().map(|s| s * scale).collect(),
            segments: self.segments,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_known_filter_and_a_tone_power() {
        // y[k] = 0.5 u[k] + 0.25 u[k-1] with white-ish u: H(f) = 0.5 + 0.25 e^{-iωh}.
        let rate = 1000.0;
        let mut welch = Welch::new(256);
        let mut g = mountsim_model::signal::Gaussian::new(3);
        let mut last = 0.0;
        for _ in 0..100_000 {
            let u = g.sample();
            welch.push(u, 0.5 * u + 0.25 * last);
            last = u;
        }
        let s = welch.spectra(rate);
        for (k, f) in s.frequencies_hz.iter().enumerate().skip(1).step_by(17) {
            let w = 2.0 * std::f64::consts::PI * f / rate;
            let exact = Complex::new(0.5, 0.0) + Complex::from_polar(0.25, -w);
            assert!(
                (s.h1[k] - exact).norm() < 0.01,
                "at {f} Hz: {} vs {exact}",
                s.h1[k]
            );
            assert!(s.coherence[k] > 0.99);
        }
        // A unit-amplitude tone carries 0.5 unit² of power: the PSD integrates to it.
        let mut welch = Welch::new(1024);
        for k in 0..50_000 {
            let t = k as f64 / rate;
            welch.push(0.0, (2.0 * std::f64::consts::PI * 125.0 * t).sin());
        }
        let s = welch.spectra(rate);
        let df = rate / 1024.0;
        let power: f64 = s.output_psd.iter().sum::<f64>() * df;
        assert!((power - 0.5).abs() < 0.01, "{power}");
    }
}
