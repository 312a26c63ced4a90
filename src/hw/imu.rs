//! The elbow and crank sensor's wire protocol (firmware: assets/firmware/stimloop_imu/,
//! docs/SENSOR.md) and the host parser: resynchronises after garbage, rejects bad checksums, and
//! a watchdog says when the sensor has gone stale or silent.
//!
//! Packet, 12 bytes, little-endian, sent at 100 Hz:
//!
//! | byte | field |
//! |---|---|
//! | 0, 1 | sync 0xA5 0x5A |
//! | 2 | sequence number (wraps at 256) |
//! | 3, 4 | elbow angle, i16, 0.01 deg; in crank mode the crank angle, u16, 0.01 deg, 0..=35999 |
//! | 5, 6 | elbow angular velocity, i16, 0.1 deg/s; in crank mode the crank rate, forward positive |
//! | 7, 8 | device time, u16, ms (wraps) |
//! | 9 | flags, see below |
//! | 10, 11 | CRC-16/CCITT-FALSE of bytes 2..=9 |
//!
//! | flag bit | meaning |
//! |---|---|
//! | 0 (1) | calibrated: the zero ('z') has been set since power-up |
//! | 1 (2) | gyroscope saturated |
//! | 2 (4) | accelerometer disturbed (or no fresh data this period): gyro only |
//! | 3 (8) | sensor fault: the IMU did not start or cannot be read, or the fusion produced a non-finite value; angle and velocity are sent as 0 |
//! | 4 (16) | crank mode: the packet carries the crank (forward from the right pedal's top dead centre), not the elbow |
//! | 5 (32) | in crank mode, the angle comes from a quadrature encoder, not the IMU |
//!
//! A bad checksum costs one byte, not a packet: the parser looks for the next sync one byte on,
//! so a sync pattern inside garbage cannot hide the real packet behind it.
//!
//! The host sends one byte to calibrate ([`SensorCommand`]): `z` zero (full extension; the right
//! crank arm up), `f` the 90 deg mark (on the crank: a quarter turn forward, which sets the
//! sign), `c` clear; and to choose what it measures: `k` crank mode, `e` elbow mode (the
//! power-up default). Choosing a mode, even the one in force, clears the calibration.

pub const PACKET_LEN: usize = 12;
const SYNC: [u8; 2] = [0xA5, 0x5A];

/// Sensor state flags sent with every sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ImuFlags(pub u8);

impl ImuFlags {
    pub const CALIBRATED: u8 = 1;
    pub const GYRO_SATURATED: u8 = 2;
    pub const ACCEL_DISTURBED: u8 = 4;
    pub const SENSOR_FAULT: u8 = 8;
    pub const CRANK: u8 = 16;
    pub const ENCODER: u8 = 32;

    /// The packet carries the crank (crank mode), not the elbow.
    pub fn crank(self) -> bool {
        self.0 & Self::CRANK != 0
    }

    pub fn calibrated(self) -> bool {
        self.0 & Self::CALIBRATED != 0
    }

    /// The sensor cannot measure (IMU missing or unreadable, non-finite fusion): the angle
    /// carries no information.
    pub fn fault(self) -> bool {
        self.0 & Self::SENSOR_FAULT != 0
    }

    /// The fusion cannot be trusted for this sample.
    pub fn degraded(self) -> bool {
        self.0 & (Self::GYRO_SATURATED | Self::ACCEL_DISTURBED) != 0
    }
}

/// A calibration command, one byte from the host to the sensor (the firmware's `z`/`f`/`c`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SensorCommand {
    /// `z`: the current inclination is 0 deg (elbow fully extended); sets CALIBRATED.
    SetZero,
    /// `f`: the current inclination is 90 deg (forearm horizontal); sets the scale and sign.
    /// Ignored before a zero, or less than 30 deg from it.
    SetNinety,
    /// `c`: clears the calibration (CALIBRATED off, offset 0, scale 1).
    Clear,
    /// `k`: measure the crank (FES cycling); clears the calibration.
    CrankMode,
    /// `e`: measure the elbow (the power-up default); clears the calibration.
    ElbowMode,
}

impl SensorCommand {
    pub const ALL: [Self; 5] = [
        Self::SetZero,
        Self::SetNinety,
        Self::Clear,
        Self::CrankMode,
        Self::ElbowMode,
    ];

    /// The command that makes the sensor measure what a plant tracking `tracking` needs.
    pub fn mode_for(tracking: crate::units::Tracking) -> Self {
        match tracking {
            crate::units::Tracking::ElbowAngle => Self::ElbowMode,
            crate::units::Tracking::Cadence => Self::CrankMode,
        }
    }

    /// The byte on the wire.
    pub fn byte(self) -> u8 {
        match self {
            Self::SetZero => b'z',
            Self::SetNinety => b'f',
            Self::Clear => b'c',
            Self::CrankMode => b'k',
            Self::ElbowMode => b'e',
        }
    }

    /// The command a byte stands for (other bytes are ignored by the sensor).
    pub fn from_byte(byte: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.byte() == byte)
    }
}

impl std::fmt::Display for SensorCommand {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::SetZero => "set zero",
            Self::SetNinety => "set 90 deg",
            Self::Clear => "clear calibration",
            Self::CrankMode => "crank mode",
            Self::ElbowMode => "elbow mode",
        })
    }
}

/// One sample from the sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    pub sequence: u8,
    pub angle_rad: f64,
    pub velocity_rad_s: f64,
    pub device_ms: u16,
    pub flags: ImuFlags,
}

/// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection): "123456789" -> 0x29B1.
pub fn crc16(bytes: &[u8]) -> u16 {
    bytes.iter().fold(0xFFFF, |mut crc: u16, &b| {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
        crc
    })
}

impl ImuSample {
    /// The packet for this sample (angle and velocity saturate at the field limits; a crank
    /// angle is wrapped into 0..360 deg).
    pub fn encode(&self) -> [u8; PACKET_LEN] {
        let centi_deg = (self.angle_rad.to_degrees() * 100.0).round();
        let angle = if self.flags.crank() {
            // 359.996 deg rounds to 36000: that is 0 again.
            (centi_deg.rem_euclid(36_000.0) as u16 % 36_000).to_le_bytes()
        } else {
            (centi_deg.clamp(-32768.0, 32767.0) as i16).to_le_bytes()
        };
        let velocity = (self.velocity_rad_s.to_degrees() * 10.0)
            .round()
            .clamp(-32768.0, 32767.0) as i16;
        let mut p = [0u8; PACKET_LEN];
        p[..2].copy_from_slice(&SYNC);
        p[2] = self.sequence;
        p[3..5].copy_from_slice(&angle);
        p[5..7].copy_from_slice(&velocity.to_le_bytes());
        p[7..9].copy_from_slice(&self.device_ms.to_le_bytes());
        p[9] = self.flags.0;
        let crc = crc16(&p[2..10]);
        p[10..].copy_from_slice(&crc.to_le_bytes());
        p
    }

    fn decode(p: &[u8; PACKET_LEN]) -> Self {
        let i16_at = |i: usize| i16::from_le_bytes([p[i], p[i + 1]]);
        let flags = ImuFlags(p[9]);
        let centi_deg = if flags.crank() {
            f64::from(u16::from_le_bytes([p[3], p[4]]))
        } else {
            f64::from(i16_at(3))
        };
        Self {
            sequence: p[2],
            angle_rad: (centi_deg / 100.0).to_radians(),
            velocity_rad_s: (f64::from(i16_at(5)) / 10.0).to_radians(),
            device_ms: u16::from_le_bytes([p[7], p[8]]),
            flags,
        }
    }
}

/// What the parser threw away, for diagnostics and the session record.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ParserStats {
    pub packets: u64,
    pub bad_checksums: u64,
    /// Bytes skipped while looking for a sync pattern.
    pub skipped_bytes: u64,
    /// Samples missing according to the sequence numbers.
    pub lost_packets: u64,
}

/// Turns a byte stream into samples. Feed it whatever the serial port returns.
#[derive(Debug, Default)]
pub struct ImuParser {
    pending: Vec<u8>,
    last_sequence: Option<u8>,
    stats: ParserStats,
}

impl ImuParser {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn stats(&self) -> ParserStats {
        self.stats
    }

    /// Appends bytes and returns every complete, valid sample they finish.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<ImuSample> {
        self.pending.extend_from_slice(bytes);
        let mut samples = Vec::new();
        let mut start = 0;
        while self.pending.len() - start >= PACKET_LEN {
            if self.pending[start..start + 2] != SYNC {
                start += 1;
                self.stats.skipped_bytes += 1;
                continue;
            }
            let mut packet = [0u8; PACKET_LEN];
            packet.copy_from_slice(&self.pending[start..start + PACKET_LEN]);
            let crc = u16::from_le_bytes([packet[10], packet[11]]);
            if crc16(&packet[2..10]) != crc {
                // A sync pattern inside garbage or a corrupted packet: look again one byte on.
                self.stats.bad_checksums += 1;
                start += 1;
                continue;
            }
            let sample = ImuSample::decode(&packet);
            if let Some(last) = self.last_sequence {
                self.stats.lost_packets +=
                    u64::from(sample.sequence.wrapping_sub(last).wrapping_sub(1));
            }
            self.last_sequence = Some(sample.sequence);
            self.stats.packets += 1;
            samples.push(sample);
            start += PACKET_LEN;
        }
        self.pending.drain(..start);
        samples
    }
}

/// Declares the sensor stale when no valid sample has arrived for `timeout_ns` (300 ms by the
/// safety rules). Time is passed in (monotonic nanoseconds), never read here.
#[derive(Debug, Clone, Copy)]
pub struct SensorWatchdog {
    timeout_ns: u64,
    last_sample_ns: Option<u64>,
}

impl SensorWatchdog {
    pub fn new(timeout_ns: u64) -> Self {
        Self {
            timeout_ns,
            last_sample_ns: None,
        }
    }

    pub fn fed(&mut self, now_ns: u64) {
        self.last_sample_ns = Some(now_ns);
    }

    /// True once the sensor has been silent for longer than the timeout; also true before the
    /// first sample, so nothing is ever stimulated on a sensor that never spoke.
    pub fn expired(&self, now_ns: u64) -> bool {
        self.last_sample_ns
            .is_none_or(|last| now_ns.saturating_sub(last) > self.timeout_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sample(sequence: u8, deg: f64) -> ImuSample {
        ImuSample {
            sequence,
            angle_rad: deg.to_radians(),
            velocity_rad_s: 0.5,
            device_ms: 1234,
            flags: ImuFlags(ImuFlags::CALIBRATED),
        }
    }

    #[test]
    fn flags_and_commands() {
        let f = ImuFlags(ImuFlags::CALIBRATED | ImuFlags::SENSOR_FAULT);
        assert!(f.calibrated() && f.fault() && !f.degraded());
        assert!(!ImuFlags(ImuFlags::CALIBRATED | ImuFlags::ACCEL_DISTURBED).fault());
        let bytes: Vec<u8> = SensorCommand::ALL.iter().map(|c| c.byte()).collect();
        assert_eq!(bytes, b"zfcke");
        for c in SensorCommand::ALL {
            assert_eq!(SensorCommand::from_byte(c.byte()), Some(c));
        }
        assert_eq!(SensorCommand::from_byte(b'x'), None);
    }

    /// A crank packet's angle is unsigned: 0..=35999 hundredths of a degree, 359.996 deg wraps
    /// to 0, and past 327.67 deg (beyond an i16) it still reads.
    #[test]
    fn crank_packets_carry_0_to_360_deg() {
        let crank = |deg: f64| ImuSample {
            sequence: 1,
            angle_rad: deg.to_radians(),
            velocity_rad_s: 210f64.to_radians(),
            device_ms: 0,
            flags: ImuFlags(ImuFlags::CALIBRATED | ImuFlags::CRANK),
        };
        let p = crank(350.25).encode();
        assert_eq!(u16::from_le_bytes([p[3], p[4]]), 35_025);
        assert_eq!(i16::from_le_bytes([p[5], p[6]]), 2100);
        assert_eq!(p[9], 17);
        for (deg, read) in [
            (350.25, 350.25),
            (359.996, 0.0),
            (-90.0, 270.0),
            (720.5, 0.5),
        ] {
            let got = ImuParser::new().push(&crank(deg).encode());
            assert!((got[0].angle_rad.to_degrees() - read).abs() < 1e-9, "{deg}");
            assert!(got[0].flags.crank());
        }
        assert_eq!(
            SensorCommand::from_byte(b'k'),
            Some(SensorCommand::CrankMode)
        );
        assert_eq!(SensorCommand::ElbowMode.byte(), b'e');
    }

    #[test]
    fn crc_check_value() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    #[test]
    fn packet_bytes_by_hand() {
        let p = ImuSample {
            sequence: 7,
            angle_rad: 45f64.to_radians(),
            velocity_rad_s: (-12.5f64).to_radians(),
            device_ms: 0x0102,
            flags: ImuFlags(1),
        }
        .encode();
        assert_eq!(&p[..2], &[0xA5, 0x5A], "sync");
        assert_eq!(p[2], 7, "sequence");
        assert_eq!(&p[3..5], &4500i16.to_le_bytes(), "45.00 deg");
        assert_eq!(&p[5..7], &(-125i16).to_le_bytes(), "-12.5 deg/s");
        assert_eq!(&p[7..9], &[0x02, 0x01], "device ms, little-endian");
        assert_eq!(p[9], 1, "calibrated");
        assert_eq!(u16::from_le_bytes([p[10], p[11]]), crc16(&p[2..10]));
    }

    #[test]
    fn resynchronises_after_garbage_and_split_reads() {
        let mut stream = vec![0x00, 0xA5, 0x13, 0x5A, 0xA5];
        stream.extend_from_slice(&sample(1, 30.0).encode());
        stream.extend_from_slice(&[0xA5, 0x5A, 0x01]);
        stream.extend_from_slice(&sample(2, 31.0).encode());
        let mut parser = ImuParser::new();
        let mut got = Vec::new();
        for chunk in stream.chunks(5) {
            got.extend(parser.push(chunk));
        }
        assert_eq!(got.len(), 2);
        assert!((got[1].angle_rad.to_degrees() - 31.0).abs() < 0.01);
        assert_eq!(parser.stats().lost_packets, 0);
        // Each of the 8 garbage bytes was skipped or began a packet that failed its checksum.
        let stats = parser.stats();
        assert_eq!(stats.skipped_bytes + stats.bad_checksums, 8, "{stats:?}");
    }

    #[test]
    fn rejects_bad_checksums_and_counts_lost_packets() {
        let mut bad = sample(1, 30.0).encode();
        bad[4] ^= 0x40;
        let mut parser = ImuParser::new();
        assert!(parser.push(&bad).is_empty());
        assert_eq!(parser.stats().bad_checksums, 1);
        parser.push(&sample(10, 30.0).encode());
        parser.push(&sample(13, 30.0).encode());
        assert_eq!(parser.stats().lost_packets, 2);
        assert_eq!(parser.stats().packets, 2);
    }

    #[test]
    fn watchdog_expires_after_silence_and_before_any_sample() {
        let mut dog = SensorWatchdog::new(300_000_000);
        assert!(dog.expired(0), "never spoke");
        dog.fed(1_000_000_000);
        assert!(!dog.expired(1_300_000_000));
        assert!(dog.expired(1_300_000_001));
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic_and_valid_packets_survive_noise(
            noise in prop::collection::vec(any::<u8>(), 0..200),
            deg in -180.0..180.0f64,
            split in 1usize..20,
        ) {
            let mut parser = ImuParser::new();
            parser.push(&noise);
            // A valid packet after the noise is found, whatever the noise left pending.
            let mut stream = sample(3, deg).encode().to_vec();
            stream.extend_from_slice(&sample(4, deg).encode());
            let got: Vec<ImuSample> = stream.chunks(split).flat_map(|c| parser.push(c)).collect();
            prop_assert!(got.iter().any(|s| s.sequence == 4 && (s.angle_rad.to_degrees() - deg).abs() < 0.006));
        }

        #[test]
        fn round_trip(seq in any::<u8>(), deg in -300.0..300.0f64, vel in -3000.0..3000.0f64, ms in any::<u16>(), flags in any::<u8>()) {
            let s = ImuSample { sequence: seq, angle_rad: deg.to_radians(), velocity_rad_s: vel.to_radians(), device_ms: ms, flags: ImuFlags(flags) };
            let got = ImuParser::new().push(&s.encode());
            prop_assert_eq!(got.len(), 1);
            // A crank angle comes back in 0..360 deg: the same angle on the circle.
            let expected = if ImuFlags(flags).crank() { deg.rem_euclid(360.0) } else { deg };
            let error = (got[0].angle_rad.to_degrees() - expected + 180.0).rem_euclid(360.0) - 180.0;
            prop_assert!(error.abs() < 0.0051, "{} deg for {}", got[0].angle_rad.to_degrees(), expected);
            prop_assert!(ImuFlags(flags).crank() || (got[0].angle_rad - s.angle_rad).abs() < 0.0051f64.to_radians());
            prop_assert!(!ImuFlags(flags).crank() || (0.0..360.0).contains(&got[0].angle_rad.to_degrees()));
            prop_assert!((got[0].velocity_rad_s - s.velocity_rad_s).abs() < 0.051f64.to_radians());
            prop_assert_eq!((got[0].sequence, got[0].device_ms, got[0].flags), (seq, ms, ImuFlags(flags)));
        }
    }
}
