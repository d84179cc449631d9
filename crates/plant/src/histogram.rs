//! Counting lateness (and other non-negative figures) without allocating once built: what the
//! live node's tick and `mountsim floor`'s sleepers report, by one rule.

use std::sync::atomic::{AtomicU64, Ordering};

/// Lateness is counted to the µs up to 20 ms (a 4 kHz tick's period 80 times over), to 1 %
/// beyond.
pub const LATENESS_EXACT_US: usize = 20_000;

/// Each bin beyond the exact range is this much wider than the one before it.
const GROWTH: f64 = 1.01;
/// How far beyond the exact range the bins reach, as a factor: beyond, values share the last bin
/// (their maximum is still exact).
const REACH: f64 = 1e6;

/// Counts of non-negative values: one bin per unit below `exact` (µs of lateness, ticks of loop
/// latency), so that a quantile there is the value truncated to the unit; then bins 1 % wide up
/// to a million times `exact`, so that a quantile beyond is found to 1 % instead of clipped at
/// the top of the exact range. The bins are atomic: one thread adds while another reads.
pub struct Histogram {
    exact: usize,
    bins: Vec<AtomicU64>,
    max: AtomicU64,
    count: AtomicU64,
}

impl Histogram {
    /// A histogram exact to the unit below `exact` (at least 1).
    pub fn new(exact: usize) -> Histogram {
        let exact = exact.max(1);
        let wide = (REACH.ln() / GROWTH.ln()).ceil() as usize + 1;
        Histogram {
            exact,
            bins: (0..exact + wide).map(|_| AtomicU64::new(0)).collect(),
            max: AtomicU64::new(0),
            count: AtomicU64::new(0),
        }
    }

    fn bin(&self, v: f64) -> usize {
        let exact = self.exact as f64;
        if v < exact {
            v as usize
        } else {
            let wide = ((v / exact).ln() / GROWTH.ln()) as usize;
            (self.exact + wide).min(self.bins.len() - 1)
        }
    }

    /// The smallest value bin `i` holds.
    fn floor(&self, i: usize) -> f64 {
        if i < self.exact {
            i as f64
        } else {
            self.exact as f64 * GROWTH.powi((i - self.exact) as i32)
        }
    }

    /// Counts `value`; a negative one (or NaN) as 0.
    pub fn add(&self, value: f64) {
        let v = value.max(0.0);
        self.bins[self.bin(v)].fetch_add(1, Ordering::Relaxed);
        self.max.fetch_max(v.to_bits(), Ordering::Relaxed);
        self.count.fetch_add(1, Ordering::Relaxed);
    }

    pub fn count(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }

    /// The largest value counted, exactly; NaN when none was (non-negative f64 bits order like
    /// the numbers).
    pub fn max(&self) -> f64 {
        if self.count() == 0 {
            return f64::NAN;
        }
        f64::from_bits(self.max.load(Ordering::Relaxed))
    }

    /// The `p` quantile by nearest rank: the smallest value with at least ⌈p·n⌉ of the n values
    /// at or below it, to the bin (the unit below `exact`, 1 % above), never more than the
    /// maximum; NaN when nothing was counted.
    pub fn percentile(&self, p: f64) -> f64 {
        let n = self.count();
        if n == 0 {
            return f64::NAN;
        }
        let rank = ((p.clamp(0.0, 1.0) * n as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, b) in self.bins.iter().enumerate() {
            seen += b.load(Ordering::Relaxed);
            if seen >= rank {
                return self.floor(i).min(self.max());
            }
        }
        self.max()
    }

    /// How many values exceeded `threshold`, to the bin: values in the bin of `threshold` count
    /// as not above it (exact for a whole `threshold` below `exact`).
    pub fn above(&self, threshold: f64) -> u64 {
        let first = self.bin(threshold.max(0.0)) + 1;
        self.bins[first.min(self.bins.len())..]
            .iter()
            .map(|b| b.load(Ordering::Relaxed))
            .sum()
    }

    pub fn clear(&self) {
        self.bins.iter().for_each(|b| b.store(0, Ordering::Relaxed));
        self.max.store(0, Ordering::Relaxed);
        self.count.store(0, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The quantiles, counts above and maximum are those of keeping every value and sorting
    /// (nearest rank): exactly in the exact range, to 1 % beyond it, never clipped at its top.
    #[test]
    fn counting_gives_what_sorting_every_value_gives() {
        let h = Histogram::new(LATENESS_EXACT_US);
        let mut kept = Vec::new();
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for k in 0..100_000u32 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            // Mostly tens of µs, some ms, a few stalls of seconds.
            let v = match k % 1000 {
                0..=3 => 1e6 + (x % 3_000_000) as f64,
                4..=20 => (x % 50_000) as f64,
                _ => (x % 80) as f64,
            };
            h.add(v);
            kept.push(v);
        }
        kept.sort_by(f64::total_cmp);
        let n = kept.len();
        assert_eq!(h.count(), n as u64);
        assert_eq!(h.max(), kept[n - 1]);
        for p in [0.0, 0.5, 0.99, 0.999, 0.9995, 0.99999, 1.0] {
            let rank = ((p * n as f64).ceil() as usize).max(1);
            let sorted = kept[rank - 1];
            let got = h.percentile(p);
            if sorted < 20_000.0 {
                assert_eq!(got, sorted, "p = {p}");
            } else {
                assert!(
                    got <= sorted * (1.0 + 1e-12) && got > sorted / GROWTH,
                    "p = {p}: {got} for {sorted}"
                );
            }
        }
        assert!(
            h.percentile(0.9995) > 1e6,
            "a stall of seconds is seen as one"
        );
        for t in [0.0, 79.0, 250.0, 10_000.0] {
            let above = kept.iter().filter(|&&v| v > t).count() as u64;
            assert_eq!(h.above(t), above, "above {t}");
        }
    }

    #[test]
    fn an_empty_histogram_has_no_quantiles_and_clearing_empties_it() {
        let h = Histogram::new(100);
        assert!(h.percentile(0.5).is_nan() && h.max().is_nan());
        h.add(-3.0);
        h.add(f64::NAN);
        assert_eq!((h.count(), h.max(), h.percentile(1.0)), (2, 0.0, 0.0));
        h.add(1e30);
        assert_eq!(h.max(), 1e30, "beyond the last bin the maximum stays exact");
        assert!(h.percentile(1.0) <= 1e30);
        h.clear();
        assert_eq!(h.count(), 0);
        assert!(h.max().is_nan());
    }
}
