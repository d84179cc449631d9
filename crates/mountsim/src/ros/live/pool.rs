//! The samples between the tick thread and the publisher: preallocated buffers passed round two
//! lock-free single-producer, single-consumer rings (`rtrb`), filled ones to the publisher, empty
//! ones back. Neither side locks or allocates. A std channel has a mutex inside: its waker, taken
//! by a send when the receiver had blocked, so the tick's progress rested on the publisher never
//! blocking in `recv`; here there is nothing to hold. A tick whose publisher is a whole pool
//! behind drops its sample (counted) instead of waiting.

use std::time::Instant;

use crate::engine::Sample;

/// One tick's sample on its way to the publisher: stamp, wake-up lateness (µs), the tick's
/// deadline, values.
pub(super) type Outgoing = (u64, f64, Instant, Sample);

/// The tick thread's end of the pool.
pub(super) struct TickSide {
    to_publisher: rtrb::Producer<Outgoing>,
    free: rtrb::Consumer<Sample>,
}

/// The publisher's end of the pool.
pub(super) struct PublisherSide {
    samples: rtrb::Consumer<Outgoing>,
    to_free: rtrb::Producer<Sample>,
}

/// What the publisher finds in the pool.
pub(super) enum Next {
    Sample(Outgoing),
    /// Nothing yet.
    Empty,
    /// The tick thread has ended and everything it sent has been taken.
    Ended,
}

/// A pool of `size` buffers shaped like `template` (sized for every mount, so copying a sample
/// into one never allocates).
pub(super) fn pool(size: usize, template: &Sample) -> (TickSide, PublisherSide) {
    let (to_publisher, samples) = rtrb::RingBuffer::new(size);
    let (mut to_free, free) = rtrb::RingBuffer::new(size);
    for _ in 0..size {
        let _ = to_free.push(template.clone());
    }
    (
        TickSide { to_publisher, free },
        PublisherSide { samples, to_free },
    )
}

impl TickSide {
    /// Copies `sample` into a free buffer and hands it over; false (the sample dropped) when
    /// every buffer is with the publisher or the publisher has gone.
    pub fn send(&mut self, stamp: u64, late_us: f64, deadline: Instant, sample: &Sample) -> bool {
        let Ok(mut buffer) = self.free.pop() else {
            return false;
        };
        buffer.clone_from(sample);
        // Never full: there are as many slots as buffers.
        self.to_publisher
            .push((stamp, late_us, deadline, buffer))
            .is_ok()
            && !self.to_publisher.is_abandoned()
    }
}

impl PublisherSide {
    pub fn next(&mut self) -> Next {
        if let Ok(outgoing) = self.samples.pop() {
            return Next::Sample(outgoing);
        }
        if !self.samples.is_abandoned() {
            return Next::Empty;
        }
        // Abandoned after its last push: one more look takes anything that arrived meanwhile.
        match self.samples.pop() {
            Ok(outgoing) => Next::Sample(outgoing),
            Err(_) => Next::Ended,
        }
    }

    /// Returns a buffer to the tick thread.
    pub fn give_back(&mut self, sample: Sample) {
        let _ = self.to_free.push(sample);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_go_round_and_an_exhausted_pool_drops_instead_of_waiting() {
        let template = Sample::new(3);
        let (mut tick, mut publisher) = pool(2, &template);
        let mut sample = Sample::new(3);
        let now = Instant::now();
        for k in 0..2 {
            sample.mounts[0][2] = k as f64;
            assert!(tick.send(k, 0.0, now, &sample));
        }
        assert!(
            !tick.send(2, 0.0, now, &sample),
            "both buffers are with the publisher"
        );
        let Next::Sample((stamp, _, _, first)) = publisher.next() else {
            panic!("a sample was sent")
        };
        assert_eq!((stamp, first.mounts[0][2]), (0, 0.0));
        publisher.give_back(first);
        assert!(tick.send(3, 0.0, now, &sample), "a buffer came back");
        drop(tick);
        let mut stamps = Vec::new();
        loop {
            match publisher.next() {
                Next::Sample((stamp, ..)) => stamps.push(stamp),
                Next::Empty => panic!("the tick side has ended: nothing more can come"),
                Next::Ended => break,
            }
        }
        assert_eq!(
            stamps,
            [1, 3],
            "what was sent before the tick side ended is taken"
        );
    }
}
