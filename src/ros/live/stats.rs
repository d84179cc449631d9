//! Histograms the live node keeps without allocating once built.

use std::sync::atomic::{AtomicU64, Ordering};

/// Counts in bins of one unit (µs of lateness, ticks of loop latency), the last bin open-ended.
/// Atomic bins: the tick thread adds, the publisher thread reads percentiles for diagnostics.
pub(crate) struct Histogram {
    bins: Vec<AtomicU64>,
    max: AtomicU64,
    count: AtomicU64,
}

impl Histogram {
    pub(crate) fn new(bins: usize) -> Histogram {
        Histogram {
            bins: (0..bins).map(|_| AtomicU64::new(0)).collect(),
            max: AtomicU64::new(0),
            count: AtomicU64::new(0),
        }
    }

    pub(crate) fn add(&self, value: f64) {
        let v = value.max(0.0);
        let i = (v as usize).min(self.bins.len() - 1);
        self.bins[i].fetch_add(1, Ordering::Relaxed);
        self.max.fetch_max(v.to_bits(), Ordering::Relaxed);
        self.count.fetch_add(1, Ordering::Relaxed);
    }

    pub(crate) fn count(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }

    /// Largest value added (non-negative f64 bits order like the numbers).
    pub(crate) fn max(&self) -> f64 {
        f64::from_bits(self.max.load(Ordering::Relaxed))
    }

    /// The smallest bin value at or below which a fraction `p` of the counts lie.
    pub(crate) fn percentile(&self, p: f64) -> f64 {
        let target = ((p * self.count() as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, n) in self.bins.iter().enumerate() {
            seen += n.load(Ordering::Relaxed);
            if seen >= target {
                return i as f64;
            }
        }
        self.max()
    }

    /// How many values exceeded `threshold` (to the bin: values in the bin of `threshold` count
    /// as not above it).
    pub(crate) fn above(&self, threshold: f64) -> u64 {
        let first = (threshold.max(0.0) as usize + 1).min(self.bins.len());
        self.bins[first..]
            .iter()
            .map(|n| n.load(Ordering::Relaxed))
            .sum()
    }

    pub(crate) fn clear(&self) {
        self.bins.iter().for_each(|b| b.store(0, Ordering::Relaxed));
        self.max.store(0, Ordering::Relaxed);
        self.count.store(0, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_count_from_the_bottom() {
        let h = Histogram::new(100);
        for v in 0..100 {
            h.add(v as f64 + 0.5);
        }
        h.add(1e9);
        assert_eq!(h.count(), 101);
        assert_eq!(h.percentile(0.5), 50.0);
        assert_eq!(h.percentile(0.99), 99.0);
        assert_eq!(h.max(), 1e9);
        assert_eq!(h.above(97.0), 3);
        h.clear();
        assert_eq!((h.count(), h.max()), (0, 0.0));
    }
}
