//! CDR (XCDR1) encoding of `geometry_msgs/msg/WrenchStamped`, as ROS 2 puts it on the wire and in bags.
//!
//! Encapsulation `00 01 00 00` (little endian), then each primitive aligned to its own size counted from
//! the end of the 4-byte header: `int32 sec`, `uint32 nanosec`, `uint32 len+1`, the frame id and a NUL,
//! zero padding to 8, then six `float64` (force x y z, torque x y z).

use crate::excitation::Wrench;

/// A decoded message, borrowing its frame id from the payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WrenchStamped<'a> {
    pub sec: i32,
    pub nanosec: u32,
    pub frame_id: &'a str,
    pub wrench: Wrench,
}

impl WrenchStamped<'_> {
    /// The header stamp in ns since the epoch (negative stamps clamp to 0).
    pub fn stamp_ns(&self) -> u64 {
        join_stamp(self.sec, self.nanosec)
    }
}

/// Why a payload could not be decoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CdrError {
    #[error("payload of {0} bytes is too short for a WrenchStamped")]
    Truncated(usize),
    #[error(
        "unsupported CDR encapsulation {0:02x} {1:02x} (only plain CDR, big or little endian)"
    )]
    Encapsulation(u8, u8),
    #[error("frame_id is not valid UTF-8 or lacks its NUL terminator")]
    FrameId,
    #[error("stamp {0} ns does not fit builtin_interfaces/Time")]
    Stamp(u64),
}

/// ns since the epoch of a `builtin_interfaces/Time` (stamps before the epoch clamp to 0).
pub fn join_stamp(sec: i32, nanosec: u32) -> u64 {
    (i64::from(sec) * 1_000_000_000 + i64::from(nanosec)).max(0) as u64
}

/// The last stamp a `builtin_interfaces/Time` holds (its `int32 sec` ends in January 2038), ns.
pub const MAX_STAMP_NS: u64 = i32::MAX as u64 * 1_000_000_000 + 999_999_999;

/// Splits ns since the epoch into (sec, nanosec): an error beyond [`MAX_STAMP_NS`].
pub fn split_stamp(stamp_ns: u64) -> Result<(i32, u32), CdrError> {
    let sec = i32::try_from(stamp_ns / 1_000_000_000).map_err(|_| CdrError::Stamp(stamp_ns))?;
    Ok((sec, (stamp_ns % 1_000_000_000) as u32))
}

/// Encodes into `buf` (cleared first; no allocation once `buf` has grown to the message size).
pub fn encode_wrench_stamped(
    buf: &mut Vec<u8>,
    stamp_ns: u64,
    frame_id: &str,
    wrench: &Wrench,
) -> Result<(), CdrError> {
    let (sec, nanosec) = split_stamp(stamp_ns)?;
    buf.clear();
    buf.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
    buf.extend_from_slice(&sec.to_le_bytes());
    buf.extend_from_slice(&nanosec.to_le_bytes());
    buf.extend_from_slice(&((frame_id.len() + 1) as u32).to_le_bytes());
    buf.extend_from_slice(frame_id.as_bytes());
    buf.push(0);
    while (buf.len() - 4) % 8 != 0 {
        buf.push(0);
    }
    for v in wrench {
        buf.extend_from_slice(&v.to_le_bytes());
    }
    Ok(())
}

/// Encoded size for a frame id of `len` bytes: 4 + ceil8(12 + len + 1) + 48.
pub fn encoded_len(len: usize) -> usize {
    4 + (12 + len + 1).div_ceil(8) * 8 + 48
}

/// Decodes a payload in either byte order.
pub fn decode_wrench_stamped(data: &[u8]) -> Result<WrenchStamped<'_>, CdrError> {
    if data.len() < 4 + 12 {
        return Err(CdrError::Truncated(data.len()));
    }
    let little = match (data[0], data[1]) {
        (0x00, 0x01) => true,
        (0x00, 0x00) => false,
        (a, b) => return Err(CdrError::Encapsulation(a, b)),
    };
    let body = &data[4..];
    let u32_at = |at: usize| -> Result<u32, CdrError> {
        let bytes: [u8; 4] = body
            .get(at..at + 4)
            .and_then(|b| b.try_into().ok())
            .ok_or(CdrError::Truncated(data.len()))?;
        Ok(if little {
            u32::from_le_bytes(bytes)
        } else {
            u32::from_be_bytes(bytes)
        })
    };
    let sec = u32_at(0)? as i32;
    let nanosec = u32_at(4)?;
    let len = u32_at(8)? as usize;
    let text = body
        .get(12..12 + len)
        .ok_or(CdrError::Truncated(data.len()))?;
    let frame_id = match text.split_last() {
        Some((0, s)) => std::str::from_utf8(s).map_err(|_| CdrError::FrameId)?,
        _ => return Err(CdrError::FrameId),
    };
    let mut at = (12 + len).div_ceil(8) * 8;
    let mut wrench = [0.0; 6];
    for v in wrench.iter_mut() {
        let bytes: [u8; 8] = body
            .get(at..at + 8)
            .and_then(|b| b.try_into().ok())
            .ok_or(CdrError::Truncated(data.len()))?;
        *v = if little {
            f64::from_le_bytes(bytes)
        } else {
            f64::from_be_bytes(bytes)
        };
        at += 8;
    }
    Ok(WrenchStamped {
        sec,
        nanosec,
        frame_id,
        wrench,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The byte layout in the reference notes (identical to rosbags' serialize_cdr).
    #[test]
    fn matches_the_reference_layout() {
        let mut buf = Vec::new();
        let wrench = [0.0, 0.0, 1.5, 0.25, 0.0, 0.0];
        encode_wrench_stamped(
            &mut buf,
            1_700_000_000 * 1_000_000_000 + 250_000,
            "mount_a",
            &wrench,
        )
        .unwrap();
        let head = [
            0x00, 0x01, 0x00, 0x00, 0x00, 0xf1, 0x53, 0x65, 0x90, 0xd0, 0x03, 0x00, 0x08, 0x00,
            0x00, 0x00, 0x6d, 0x6f, 0x75, 0x6e, 0x74, 0x5f, 0x61, 0x00, 0x00, 0x00, 0x00, 0x00,
        ];
        assert_eq!(&buf[..28], &head);
        assert_eq!(buf.len(), 76);
        assert_eq!(&buf[28 + 16..28 + 24], &[0, 0, 0, 0, 0, 0, 0xf8, 0x3f]);
        assert_eq!(&buf[28 + 24..28 + 32], &[0, 0, 0, 0, 0, 0, 0xd0, 0x3f]);
        let back = decode_wrench_stamped(&buf).unwrap();
        assert_eq!(back.frame_id, "mount_a");
        assert_eq!(back.wrench, wrench);
        assert_eq!(back.stamp_ns(), 1_700_000_000 * 1_000_000_000 + 250_000);
    }

    #[test]
    fn sizes_follow_the_alignment_rule() {
        let mut buf = Vec::new();
        for len in 0..20 {
            let frame = "x".repeat(len);
            encode_wrench_stamped(&mut buf, 0, &frame, &[0.0; 6]).unwrap();
            assert_eq!(buf.len(), encoded_len(len), "frame id of {len}");
            assert_eq!(decode_wrench_stamped(&buf).unwrap().frame_id, frame);
        }
        assert_eq!(encoded_len(3), 68);
        assert_eq!(encoded_len(4), 76);
    }

    #[test]
    fn rejects_damaged_payloads() {
        let mut buf = Vec::new();
        encode_wrench_stamped(&mut buf, 5, "base", &[1.0; 6]).unwrap();
        assert!(decode_wrench_stamped(&buf[..buf.len() - 1]).is_err());
        let mut bad = buf.clone();
        bad[1] = 0x07;
        assert_eq!(
            decode_wrench_stamped(&bad),
            Err(CdrError::Encapsulation(0, 7))
        );
        let mut bad = buf.clone();
        bad[12] = 200; // a frame id longer than the payload
        assert!(decode_wrench_stamped(&bad).is_err());
    }
}
