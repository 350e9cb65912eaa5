//! The serial frame from the VCU to the car's radio module (e.g. `/dev/rfcomm0`, a Bluetooth
//! serial port bound to the car), for firmware authors.
//!
//! # Frame, 8 bytes
//!
//! | offset | size | field | value |
//! |---:|---:|---|---|
//! | 0 | 1 | start | `A5` ([`FRAME_START`]) |
//! | 1 | 1 | sequence | `u8`, +1 per frame, wrapping 255 -> 0 |
//! | 2 | 2 | steering | `i16` little-endian, calibrated counts (below) |
//! | 4 | 2 | throttle | `i16` little-endian, calibrated counts; 0 = motor off |
//! | 6 | 2 | CRC-16 | little-endian, CRC-16/CCITT-FALSE over bytes 1..=5 |
//!
//! CRC-16/CCITT-FALSE: polynomial `0x1021`, initial value `0xFFFF`, no reflection, no final
//! xor; the check value of ASCII `"123456789"` is `0x29B1` ([`crc16_ccitt_false`]).
//!
//! **Counts.** `steering = round(trim + counts_per_rad * steering_rad)` clamped to
//! `[-steering_limit, steering_limit]`; `throttle = round(counts_per_duty * duty_cycle)`
//! clamped to `[-32767, 32767]`. Positive steering turns left; positive throttle drives
//! forward. The calibration lives in the VCU's config ([`Calibration`]), so the firmware only
//! forwards the counts to its servo and motor drivers.
//!
//! **Receiver.** Scan for `A5`, read 7 more bytes, check the CRC; on a mismatch drop the `A5`
//! and rescan from the next byte ([`FrameScanner`] does this). Apply each valid frame at once.
//! The sequence lets the firmware count lost frames; it must not wait for a missing one. If no
//! valid frame arrives for the failsafe time (e.g. 200 ms), cut the motor.

/// First byte of every frame.
pub const FRAME_START: u8 = 0xA5;
/// Bytes per frame.
pub const FRAME_LEN: usize = 8;

/// CRC-16/CCITT-FALSE of `bytes`.
pub fn crc16_ccitt_false(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in bytes {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// How physical commands map to the counts in a frame. Every key is optional in a config
/// (a missing one keeps its [`Default`] value); [`Calibration::validate`] says which values
/// make sense.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Calibration {
    /// Steering counts at zero steering angle (servo trim).
    pub steering_trim: f64,
    /// Steering counts per radian (negative if the servo turns the other way).
    pub steering_counts_per_rad: f64,
    /// Largest steering magnitude in counts.
    pub steering_limit: i16,
    /// Throttle counts per unit duty cycle.
    pub throttle_counts_per_duty: f64,
}

impl Default for Calibration {
    /// Full scale: 0.4 rad is 1000 counts, duty 1 is 1000 counts.
    fn default() -> Self {
        Calibration {
            steering_trim: 0.0,
            steering_counts_per_rad: 2500.0,
            steering_limit: 1000,
            throttle_counts_per_duty: 1000.0,
        }
    }
}

impl Calibration {
    /// The ranges a car can have: `(key, reason)` of the first value outside them.
    ///
    /// - `steering_limit` in 1..=32767 counts;
    /// - `steering_counts_per_rad` finite with 1 <= |value| <= 1e5 (0 would send every
    ///   steering angle as the trim: the car could not steer);
    /// - `steering_trim` finite, within ±`steering_limit`;
    /// - `throttle_counts_per_duty` finite in [1, 32767]: duty 1 must map inside the frame's
    ///   i16 range, or every duty cycle above a small one would be sent as full throttle.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let c = self;
        if !(1..=i16::MAX).contains(&c.steering_limit) {
            return Err((
                "steering_limit",
                format!("must be in 1..=32767 counts, got {}", c.steering_limit),
            ));
        }
        let k = c.steering_counts_per_rad;
        if !(k.is_finite() && (1.0..=1e5).contains(&k.abs())) {
            return Err((
                "steering_counts_per_rad",
                format!("must be finite with 1 <= |value| <= 100000 counts/rad, got {k}"),
            ));
        }
        let lim = f64::from(c.steering_limit);
        if !(c.steering_trim.is_finite() && c.steering_trim.abs() <= lim) {
            return Err((
                "steering_trim",
                format!(
                    "must be finite and within +-steering_limit ({lim} counts), got {}",
                    c.steering_trim
                ),
            ));
        }
        let t = c.throttle_counts_per_duty;
        if !(t.is_finite() && (1.0..=32767.0).contains(&t)) {
            return Err((
                "throttle_counts_per_duty",
                format!("must be in [1, 32767] counts per unit duty cycle, got {t}"),
            ));
        }
        Ok(())
    }

    /// Steering and throttle counts of a command; non-finite values give 0 (straight, motor
    /// off), which is the safe reading of a command that means nothing.
    pub fn counts(&self, steering_rad: f64, duty_cycle: f64) -> (i16, i16) {
        let lim = f64::from(self.steering_limit.max(0));
        let s = self.steering_trim + self.steering_counts_per_rad * steering_rad;
        let t = self.throttle_counts_per_duty * duty_cycle;
        let steer = if s.is_finite() {
            s.round().clamp(-lim, lim) as i16
        } else {
            0
        };
        let throttle = if t.is_finite() {
            t.round().clamp(-32767.0, 32767.0) as i16
        } else {
            0
        };
        (steer, throttle)
    }
}

/// One decoded frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    /// Sequence number.
    pub seq: u8,
    /// Steering counts.
    pub steering: i16,
    /// Throttle counts.
    pub throttle: i16,
}

impl Frame {
    /// The 8 bytes on the wire.
    pub fn to_bytes(&self) -> [u8; FRAME_LEN] {
        let mut b = [0u8; FRAME_LEN];
        b[0] = FRAME_START;
        b[1] = self.seq;
        b[2..4].copy_from_slice(&self.steering.to_le_bytes());
        b[4..6].copy_from_slice(&self.throttle.to_le_bytes());
        let crc = crc16_ccitt_false(&b[1..6]);
        b[6..8].copy_from_slice(&crc.to_le_bytes());
        b
    }

    /// Parse 8 bytes; `None` if the start byte or the CRC is wrong.
    pub fn from_bytes(b: &[u8; FRAME_LEN]) -> Option<Frame> {
        if b[0] != FRAME_START || crc16_ccitt_false(&b[1..6]).to_le_bytes() != [b[6], b[7]] {
            return None;
        }
        Some(Frame {
            seq: b[1],
            steering: i16::from_le_bytes([b[2], b[3]]),
            throttle: i16::from_le_bytes([b[4], b[5]]),
        })
    }
}

/// A streaming frame parser, as firmware (or a test) runs it on received bytes.
#[derive(Debug, Clone, Default)]
pub struct FrameScanner {
    buf: [u8; FRAME_LEN],
    len: usize,
    /// Bytes skipped while looking for a valid frame.
    pub skipped: u64,
}

impl FrameScanner {
    /// Feed one byte; returns a frame when one completes.
    pub fn push(&mut self, byte: u8) -> Option<Frame> {
        if self.len == 0 && byte != FRAME_START {
            self.skipped += 1;
            return None;
        }
        self.buf[self.len] = byte;
        self.len += 1;
        if self.len < FRAME_LEN {
            return None;
        }
        if let Some(f) = Frame::from_bytes(&self.buf) {
            self.len = 0;
            return Some(f);
        }
        // Bad frame: drop its start byte and rescan the rest.
        self.skipped += 1;
        let rest = self.buf;
        self.len = 0;
        let mut found = None;
        for &b in &rest[1..] {
            if let Some(f) = self.push(b) {
                found = Some(f);
            }
        }
        found
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_check_value() {
        assert_eq!(crc16_ccitt_false(b"123456789"), 0x29B1);
    }

    #[test]
    fn frame_round_trip_and_layout() {
        let f = Frame {
            seq: 200,
            steering: -1000,
            throttle: 512,
        };
        let b = f.to_bytes();
        assert_eq!(&b[..6], &[0xA5, 200, 0x18, 0xFC, 0x00, 0x02]);
        assert_eq!(Frame::from_bytes(&b), Some(f));
        for i in 0..FRAME_LEN {
            for bit in 0..8 {
                let mut c = b;
                c[i] ^= 1 << bit;
                assert_eq!(Frame::from_bytes(&c), None, "flip byte {i} bit {bit}");
            }
        }
    }

    #[test]
    fn calibration_clamps_and_zeroes_nonsense() {
        let c = Calibration {
            steering_trim: 12.0,
            ..Default::default()
        };
        assert_eq!(c.counts(0.1, 0.5), (262, 500));
        assert_eq!(c.counts(1.0, 2.0), (1000, 2000));
        assert_eq!(c.counts(-1.0, 0.0), (-1000, 0));
        assert_eq!(c.counts(f64::NAN, f64::INFINITY), (0, 0));
    }

    #[test]
    fn scanner_resynchronises_after_garbage_and_a_broken_frame() {
        let good = [
            Frame {
                seq: 1,
                steering: 5,
                throttle: 6,
            }
            .to_bytes(),
            Frame {
                seq: 2,
                steering: -5,
                throttle: 0,
            }
            .to_bytes(),
        ];
        let mut broken = good[0];
        broken[4] ^= 0xFF;
        let mut stream = vec![0x00, 0xA5, 0x13];
        stream.extend_from_slice(&broken);
        stream.extend_from_slice(&good[0]);
        stream.extend_from_slice(&good[1]);
        let mut s = FrameScanner::default();
        let frames: Vec<Frame> = stream.iter().filter_map(|&b| s.push(b)).collect();
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[0].seq, 1);
        assert_eq!(
            frames[1],
            Frame {
                seq: 2,
                steering: -5,
                throttle: 0
            }
        );
    }
}
