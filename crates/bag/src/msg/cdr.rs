//! CDR (XCDR1) encoding of `geometry_msgs/msg/WrenchStamped`, as ROS 2 puts it on the wire and in bags.
//!
//! Encapsulation `00 01 00 00` (little endian), then each primitive aligned to its own size counted from
//! the end of the 4-byte header: `int32 sec`, `uint32 nanosec`, `uint32 len+1`, the frame id and a NUL,
//! zero padding to 8, then six `float64` (force x y z, torque x y z).

use std::borrow::Cow;

use super::{Time, WrenchStamped};

/// Why a payload could not be decoded, or a stamp not written.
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
    #[error("not a {type_name}: {reason}")]
    Malformed {
        type_name: &'static str,
        reason: String,
    },
}

/// A payload's body and byte order, from its 4-byte encapsulation header.
fn encapsulated(data: &[u8]) -> Result<(&[u8], bool), CdrError> {
    match data {
        [0x00, 0x01, _, _, body @ ..] => Ok((body, true)),
        [0x00, 0x00, _, _, body @ ..] => Ok((body, false)),
        [a, b, _, _, ..] => Err(CdrError::Encapsulation(*a, *b)),
        _ => Err(CdrError::Truncated(data.len())),
    }
}

impl super::JointState {
    /// Decodes a payload in either byte order (serde's CDR, as ros2-client reads it).
    pub fn decode_cdr(data: &[u8]) -> Result<super::JointState, CdrError> {
        let (body, little) = encapsulated(data)?;
        let decoded = match little {
            true => cdr_encoding::from_bytes::<super::JointState, byteorder::LittleEndian>(body),
            false => cdr_encoding::from_bytes::<super::JointState, byteorder::BigEndian>(body),
        };
        decoded
            .map(|(message, _)| message)
            .map_err(|e| CdrError::Malformed {
                type_name: super::schema::JOINT_STATE,
                reason: e.to_string(),
            })
    }
}

impl WrenchStamped<'_> {
    /// Encodes into `buf` (cleared first; no allocation once `buf` has grown to the message size).
    /// The same bytes as serde's CDR form, which DDS sends (a test holds them equal).
    pub fn encode_cdr(&self, buf: &mut Vec<u8>) {
        let Time { sec, nanosec } = self.stamp;
        let frame_id = &*self.frame_id;
        buf.clear();
        buf.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
        buf.extend_from_slice(&sec.to_le_bytes());
        buf.extend_from_slice(&nanosec.to_le_bytes());
        buf.extend_from_slice(&((frame_id.len() + 1) as u32).to_le_bytes());
        buf.extend_from_slice(frame_id.as_bytes());
        buf.push(0);
        while !(buf.len() - 4).is_multiple_of(8) {
            buf.push(0);
        }
        for v in &self.wrench {
            buf.extend_from_slice(&v.to_le_bytes());
        }
    }

    /// Size of [`encode_cdr`](Self::encode_cdr)'s bytes: 4 + ceil8(12 + frame id + 1) + 48.
    pub fn cdr_len(&self) -> usize {
        4 + (12 + self.frame_id.len() + 1).div_ceil(8) * 8 + 48
    }

    /// Decodes a payload in either byte order, borrowing the frame id from it.
    pub fn decode_cdr(data: &[u8]) -> Result<WrenchStamped<'_>, CdrError> {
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
            stamp: Time { sec, nanosec },
            frame_id: Cow::Borrowed(frame_id),
            wrench,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The byte layout in the reference notes (identical to rosbags' serialize_cdr).
    #[test]
    fn matches_the_reference_layout() {
        let mut buf = Vec::new();
        let wrench = [0.0, 0.0, 1.5, 0.25, 0.0, 0.0];
        WrenchStamped::new(1_700_000_000 * 1_000_000_000 + 250_000, "mount_a", wrench)
            .unwrap()
            .encode_cdr(&mut buf);
        let head = [
            0x00, 0x01, 0x00, 0x00, 0x00, 0xf1, 0x53, 0x65, 0x90, 0xd0, 0x03, 0x00, 0x08, 0x00,
            0x00, 0x00, 0x6d, 0x6f, 0x75, 0x6e, 0x74, 0x5f, 0x61, 0x00, 0x00, 0x00, 0x00, 0x00,
        ];
        assert_eq!(&buf[..28], &head);
        assert_eq!(buf.len(), 76);
        assert_eq!(&buf[28 + 16..28 + 24], &[0, 0, 0, 0, 0, 0, 0xf8, 0x3f]);
        assert_eq!(&buf[28 + 24..28 + 32], &[0, 0, 0, 0, 0, 0, 0xd0, 0x3f]);
        let back = WrenchStamped::decode_cdr(&buf).unwrap();
        assert_eq!(back.frame_id, "mount_a");
        assert_eq!(back.wrench, wrench);
        assert_eq!(back.stamp_ns(), 1_700_000_000 * 1_000_000_000 + 250_000);
    }

    #[test]
    fn sizes_follow_the_alignment_rule() {
        let mut buf = Vec::new();
        for len in 0..20 {
            let frame = "x".repeat(len);
            let message = WrenchStamped::new(0, frame.as_str(), [0.0; 6]).unwrap();
            message.encode_cdr(&mut buf);
            assert_eq!(buf.len(), message.cdr_len(), "frame id of {len}");
            assert_eq!(WrenchStamped::decode_cdr(&buf).unwrap().frame_id, frame);
        }
        let sized = |frame: &str| WrenchStamped::new(0, frame, [0.0; 6]).unwrap().cdr_len();
        assert_eq!(sized("abc"), 68);
        assert_eq!(sized("abcd"), 76);
    }

    #[test]
    fn rejects_damaged_payloads() {
        let mut buf = Vec::new();
        WrenchStamped::new(5, "base", [1.0; 6])
            .unwrap()
            .encode_cdr(&mut buf);
        assert!(WrenchStamped::decode_cdr(&buf[..buf.len() - 1]).is_err());
        let mut bad = buf.clone();
        bad[1] = 0x07;
        assert_eq!(
            WrenchStamped::decode_cdr(&bad),
            Err(CdrError::Encapsulation(0, 7))
        );
        let mut bad = buf.clone();
        bad[12] = 200; // a frame id longer than the payload
        assert!(WrenchStamped::decode_cdr(&bad).is_err());
    }

    /// The bags' codec and serde's CDR form (what ros2-client sends and takes) are one format: the
    /// same bytes out, the same message back, for every padding a frame id can need.
    #[test]
    fn is_the_serde_cdr_form_dds_uses() {
        let mut buf = Vec::new();
        for len in 0..17 {
            let frame = "m".repeat(len);
            let message = WrenchStamped::new(
                1_765_000_000_123_456_789,
                frame.as_str(),
                [1.0, -2.5, 3e3, 4e-6, 5.0, f64::MAX],
            )
            .unwrap();
            message.encode_cdr(&mut buf);
            let serde = cdr_encoding::to_vec::<_, byteorder::LittleEndian>(&message).unwrap();
            assert_eq!(&buf[..4], &[0x00, 0x01, 0x00, 0x00]);
            assert_eq!(&buf[4..], &serde[..], "frame id of {len}");
            let (back, _) =
                cdr_encoding::from_bytes::<WrenchStamped, byteorder::LittleEndian>(&buf[4..])
                    .unwrap();
            assert_eq!(back, message);
            assert_eq!(WrenchStamped::decode_cdr(&buf).unwrap(), message);
        }
    }

    #[test]
    fn a_stamp_past_2038_is_refused_not_truncated() {
        let last = Time::MAX.to_ns();
        assert_eq!(Time::from_ns(last), Ok(Time::MAX));
        assert_eq!(Time::from_ns(last + 1), Err(CdrError::Stamp(last + 1)));
        assert!(WrenchStamped::new(u64::MAX, "base", [0.0; 6]).is_err());
        assert_eq!(
            Time {
                sec: -1,
                nanosec: 5
            }
            .to_ns(),
            0
        );
    }
}
