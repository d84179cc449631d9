//! Reading spectra: peaks, anti-resonances, and the bands where one response is below another;
//! Welch averaging of recorded runs ([`welch`]) and the pairing of a bag's signals ([`from_bag`]).
//! Peak finding is shared by the analytic FRF and the FFT of recorded runs.

pub mod from_bag;
pub mod runup;
pub mod welch;

use serde::{Deserialize, Serialize};

pub use mountsim_model::signal::to_db;

/// A local extremum of a magnitude curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Extremum {
    pub frequency_hz: f64,
    pub magnitude: f64,
}

/// Local extrema that stand out from their surroundings by at least `prominence_db` on both sides.
/// With `maxima = false`, minima (anti-resonances).
fn extrema(
    frequencies: &[f64],
    magnitude: &[f64],
    prominence_db: f64,
    maxima: bool,
) -> Vec<Extremum> {
    let n = magnitude.len().min(frequencies.len());
    let sign = if maxima { 1.0 } else { -1.0 };
    let db: Vec<f64> = magnitude[..n].iter().map(|m| sign * to_db(*m)).collect();
    let mut found = Vec::new();
    for i in 1..n.saturating_sub(1) {
        if !(db[i] > db[i - 1] && db[i] >= db[i + 1]) {
            continue;
        }
        // Prominence: how far the curve falls on each side before it rises above this point again.
        let side = |range: &mut dyn Iterator<Item = usize>| {
            let mut lowest = db[i];
            for j in range {
                if db[j] > db[i] {
                    break;
                }
                lowest = lowest.min(db[j]);
            }
            db[i] - lowest
        };
        let left = side(&mut (0..i).rev());
        let right = side(&mut (i + 1..n));
        if left.min(right) >= prominence_db {
            found.push(Extremum {
                frequency_hz: frequencies[i],
                magnitude: magnitude[i],
            });
        }
    }
    found
}

/// Default prominence for listing peaks and anti-resonances, dB.
pub const DEFAULT_PROMINENCE_DB: f64 = 1.0;

/// Peaks in measured spectra must stand out by this much: estimates ripple where models do not.
pub const MEASURED_PROMINENCE_DB: f64 = 3.0;

/// Resonance peaks of a magnitude curve.
pub fn peaks(frequencies: &[f64], magnitude: &[f64], prominence_db: f64) -> Vec<Extremum> {
    extrema(frequencies, magnitude, prominence_db, true)
}

/// Anti-resonances (deep minima) of a magnitude curve.
pub fn antiresonances(frequencies: &[f64], magnitude: &[f64], prominence_db: f64) -> Vec<Extremum> {
    extrema(frequencies, magnitude, prominence_db, false)
}

/// The [`peaks`] inside [lo, hi] (Hz, ends included), ascending in frequency.
pub fn peaks_in(
    frequencies: &[f64],
    magnitude: &[f64],
    prominence_db: f64,
    [lo, hi]: [f64; 2],
) -> Vec<Extremum> {
    let mut found = peaks(frequencies, magnitude, prominence_db);
    found.retain(|p| p.frequency_hz >= lo && p.frequency_hz <= hi);
    found
}

/// The largest of the [`peaks_in`] [lo, hi].
pub fn highest_peak_in(
    frequencies: &[f64],
    magnitude: &[f64],
    prominence_db: f64,
    band: [f64; 2],
) -> Option<Extremum> {
    peaks_in(frequencies, magnitude, prominence_db, band)
        .into_iter()
        .max_by(|a, b| a.magnitude.total_cmp(&b.magnitude))
}

/// The indices of the `frequencies` inside [lo, hi] (Hz), ends included.
pub fn lines_in(frequencies: &[f64], lo: f64, hi: f64) -> Vec<usize> {
    (0..frequencies.len())
        .filter(|&k| frequencies[k] >= lo && frequencies[k] <= hi)
        .collect()
}

/// A frequency band, Hz.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Band {
    pub from_hz: f64,
    pub to_hz: f64,
}

impl Band {
    pub fn width_hz(&self) -> f64 {
        self.to_hz - self.from_hz
    }
}

/// The bands where `a` is below `b` (both magnitudes on the same grid); edges are interpolated in dB
/// between grid points. A band touching the grid's end stops there.
pub fn bands_below(frequencies: &[f64], a: &[f64], b: &[f64]) -> Vec<Band> {
    let n = frequencies.len().min(a.len()).min(b.len());
    let diff: Vec<f64> = (0..n).map(|i| to_db(a[i]) - to_db(b[i])).collect();
    let crossing = |i: usize| {
        // Between i−1 and i, where diff changes sign.
        let (d0, d1) = (diff[i - 1], diff[i]);
        let t = if d1 != d0 { d0 / (d0 - d1) } else { 0.5 };
        frequencies[i - 1] + t * (frequencies[i] - frequencies[i - 1])
    };
    let mut bands = Vec::new();
    let mut start: Option<f64> = None;
    for (i, d) in diff.iter().enumerate() {
        let below = *d < 0.0;
        match (below, start) {
            (true, None) => start = Some(if i == 0 { frequencies[0] } else { crossing(i) }),
            (false, Some(from)) => {
                bands.push(Band {
                    from_hz: from,
                    to_hz: crossing(i),
                });
                start = None;
            }
            _ => {}
        }
    }
    if let (Some(from), Some(&last)) = (start, frequencies[..n].last()) {
        bands.push(Band {
            from_hz: from,
            to_hz: last,
        });
    }
    bands
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_crossings_by_interpolation() {
        let f = [0.0, 1.0, 2.0, 3.0, 4.0];
        let a = [1.0, 1.0, 0.1, 1.0, 1.0];
        let b = [0.5, 0.5, 0.5, 0.5, 0.5];
        let bands = bands_below(&f, &a, &b);
        assert_eq!(bands.len(), 1);
        // a crosses b where the dB difference (6.02 → −13.98) changes sign: t = 6.02/20.
        let t = to_db(2.0) / (to_db(2.0) - to_db(0.2));
        assert!((bands[0].from_hz - (1.0 + t)).abs() < 1e-12);
        assert!((bands[0].to_hz - (3.0 - t)).abs() < 1e-12);
    }

    #[test]
    fn peaks_in_a_band_and_the_highest() {
        let f: Vec<f64> = (0..9).map(f64::from).collect();
        let m = [1.0, 5.0, 1.0, 1.0, 9.0, 1.0, 1.0, 7.0, 1.0];
        let at = |p: Vec<Extremum>| p.iter().map(|p| p.frequency_hz).collect::<Vec<_>>();
        assert_eq!(at(peaks_in(&f, &m, 1.0, [0.0, 8.0])), [1.0, 4.0, 7.0]);
        assert_eq!(
            at(peaks_in(&f, &m, 1.0, [4.0, 7.0])),
            [4.0, 7.0],
            "ends included"
        );
        assert_eq!(at(peaks_in(&f, &m, 1.0, [5.0, 6.0])), Vec::<f64>::new());
        let highest = |band| highest_peak_in(&f, &m, 1.0, band).map(|p| p.frequency_hz);
        assert_eq!(highest([0.0, 8.0]), Some(4.0));
        assert_eq!(highest([5.0, 8.0]), Some(7.0));
        assert_eq!(highest([5.0, 6.0]), None);
    }

    #[test]
    fn peaks_need_prominence() {
        let f: Vec<f64> = (0..7).map(f64::from).collect();
        let m = [1.0, 2.0, 1.9, 1.8, 10.0, 1.0, 1.0];
        let p = peaks(&f, &m, 3.0);
        assert_eq!(p.len(), 1);
        assert_eq!(p[0].frequency_hz, 4.0);
        let p = peaks(&f, &m, 0.1);
        assert_eq!(p.len(), 2);
        let a = antiresonances(&f, &m, 0.5);
        assert_eq!(a.len(), 1);
        assert_eq!(a[0].frequency_hz, 3.0);
    }
}
