//! The sensor as the emulator plays it: packets from the simulated arm's state (elbow mode) or
//! the bike's crank (crank mode), with a little seeded noise, calibrated by the host's
//! `z`/`f`/`c` and switched by `k`/`e` as the firmware is, and what a failing sensor sends
//! (garbage, a frozen angle, no calibration, the fault flag).

use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::hw::imu::{ImuFlags, ImuSample, PACKET_LEN, SensorCommand};
use crate::units::Observation;

/// Default noise on the reported angle, deg (uniform, +-): a fused IMU's jitter at rest.
pub const ANGLE_NOISE_DEG: f64 = 0.05;

/// A 90 deg mark closer than this to the zero is ignored, deg (as in the firmware).
pub const MIN_NINETY_SPAN_DEG: f64 = 30.0;

/// The sensor's calibration, as the firmware's: reported angle = wrap(wrap(true angle - zero) x
/// scale), wrap into [-180, 180) for the elbow and into [0, 360) for the crank, whose scale is
/// only a direction (+-1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    pub calibrated: bool,
    pub zero_deg: f64,
    pub scale: f64,
}

impl Default for Calibration {
    /// Calibrated at offset 0, scale 1: as if the clinician had calibrated before the start.
    fn default() -> Self {
        Self {
            calibrated: true,
            zero_deg: 0.0,
            scale: 1.0,
        }
    }
}

impl Calibration {
    /// What the firmware does with a command, the joint at `true_deg`, in crank mode or not.
    /// Choosing a mode clears the calibration, as `c` does.
    pub fn apply(&mut self, command: SensorCommand, true_deg: f64, crank: bool) {
        match command {
            SensorCommand::SetZero => {
                self.zero_deg = true_deg;
                self.calibrated = true;
            }
            SensorCommand::SetNinety => {
                let span = wrap_deg(true_deg - self.zero_deg);
                if self.calibrated && span.abs() >= MIN_NINETY_SPAN_DEG {
                    // A quarter turn of the crank says which way is forward, nothing more.
                    self.scale = if crank { span.signum() } else { 90.0 / span };
                }
            }
            SensorCommand::Clear | SensorCommand::CrankMode | SensorCommand::ElbowMode => {
                *self = Self::uncalibrated()
            }
        }
    }

    /// The angle reported for a true angle of `deg` (an inclination, or the crank's).
    pub fn report_deg(&self, deg: f64, crank: bool) -> f64 {
        let turned = wrap_deg(deg - self.zero_deg) * self.scale;
        if crank {
            turned.rem_euclid(360.0)
        } else {
            wrap_deg(turned)
        }
    }

    fn uncalibrated() -> Self {
        Self {
            calibrated: false,
            zero_deg: 0.0,
            scale: 1.0,
        }
    }
}

/// Wraps an angle into [-180, 180) deg, as the firmware does before sending.
pub fn wrap_deg(deg: f64) -> f64 {
    (deg + 180.0).rem_euclid(360.0) - 180.0
}

/// The sensor faults in force for one sample.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SensorFaults {
    /// Repeat the last angle and velocity sent before the fault.
    pub frozen: bool,
    /// Clear the CALIBRATED flag.
    pub uncalibrated: bool,
    /// Set SENSOR_FAULT, angle and velocity 0.
    pub fault: bool,
}

#[derive(Debug)]
pub struct SensorStream {
    rng: ChaCha8Rng,
    sequence: u8,
    angle_noise_deg: f64,
    calibration: Calibration,
    /// Crank mode (`k`): packets carry the crank, flagged CRANK.
    crank: bool,
    /// Angle and velocity (rad, rad/s) of the last healthy sample: what a frozen sensor repeats.
    last: Option<(f64, f64)>,
    /// The values held while `frozen` is in force.
    held: Option<(f64, f64)>,
}

impl SensorStream {
    pub fn new(seed: u64, angle_noise_deg: f64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            sequence: 0,
            angle_noise_deg: angle_noise_deg.abs(),
            calibration: Calibration::default(),
            crank: false,
            last: None,
            held: None,
        }
    }

    /// The same stream starting in crank mode (`crank`) or elbow mode, calibrated at offset 0:
    /// as if the clinician had chosen the mode and calibrated before the start.
    pub fn in_mode(mut self, crank: bool) -> Self {
        self.crank = crank;
        self
    }

    pub fn calibration(&self) -> Calibration {
        self.calibration
    }

    /// Whether the stream is in crank mode.
    pub fn crank(&self) -> bool {
        self.crank
    }

    /// A command from the host, the joint at `true_deg` (without noise).
    pub fn command(&mut self, command: SensorCommand, true_deg: f64) {
        match command {
            SensorCommand::CrankMode => self.crank = true,
            SensorCommand::ElbowMode => self.crank = false,
            _ => {}
        }
        self.calibration.apply(command, true_deg, self.crank);
    }

    /// The healthy sample for `obs` at device time `elapsed_ms`.
    pub fn sample(&mut self, obs: &Observation, elapsed_ms: u64) -> ImuSample {
        self.sample_with(obs, elapsed_ms, SensorFaults::default())
    }

    /// The sample for `obs` at device time `elapsed_ms` under `faults`. The sequence number
    /// counts every sample period, sent or not, so a client sees silence as lost packets, as
    /// with the firmware.
    pub fn sample_with(
        &mut self,
        obs: &Observation,
        elapsed_ms: u64,
        faults: SensorFaults,
    ) -> ImuSample {
        let noise_deg = if self.angle_noise_deg > 0.0 {
            self.rng
                .random_range(-self.angle_noise_deg..=self.angle_noise_deg)
        } else {
            0.0
        };
        let cal = self.calibration;
        let measured = (
            cal.report_deg(obs.angle_rad.to_degrees() + noise_deg, self.crank)
                .to_radians(),
            obs.velocity_rad_s * cal.scale,
        );
        let (angle_rad, velocity_rad_s) = if faults.fault {
            (0.0, 0.0)
        } else if faults.frozen {
            *self.held.get_or_insert(self.last.unwrap_or(measured))
        } else {
            self.held = None;
            self.last = Some(measured);
            measured
        };
        let mut flags = 0;
        if cal.calibrated && !faults.uncalibrated {
            flags |= ImuFlags::CALIBRATED;
        }
        if faults.fault {
            flags |= ImuFlags::SENSOR_FAULT;
        }
        if self.crank {
            flags |= ImuFlags::CRANK;
        }
        let sample = ImuSample {
            sequence: self.sequence,
            angle_rad,
            velocity_rad_s,
            device_ms: (elapsed_ms % 65_536) as u16,
            flags: ImuFlags(flags),
        };
        self.sequence = self.sequence.wrapping_add(1);
        sample
    }

    /// What a broken sensor sends instead of `sample`: the packet with its checksum spoiled,
    /// then a few random bytes (the parser must reject all of it).
    pub fn garbage(&mut self, sample: &ImuSample) -> Vec<u8> {
        let mut bytes = sample.encode().to_vec();
        if let Some(crc) = bytes.get_mut(PACKET_LEN - 1) {
            *crc ^= 1 + self.rng.random_range(0..255u8);
        }
        let extra = self.rng.random_range(1..8usize);
        bytes.extend((0..extra).map(|_| self.rng.next_u32() as u8));
        bytes
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hw::imu::ImuParser;

    #[test]
    fn samples_carry_the_arm_state_and_garbage_never_parses() {
        let mut s = SensorStream::new(3, ANGLE_NOISE_DEG);
        let obs = Observation {
            time_s: 0.0,
            angle_rad: 0.5,
            velocity_rad_s: -0.25,
        };
        let mut parser = ImuParser::new();
        let mut bad = 0;
        for k in 0..300u64 {
            let sample = s.sample(&obs, 10 * k);
            assert_eq!(sample.sequence, k as u8);
            let garbage = s.garbage(&sample);
            bad += 1;
            assert!(parser.push(&garbage).is_empty(), "garbage {k} parsed");
            let got = parser.push(&sample.encode());
            assert_eq!(got.len(), 1);
            assert!((got[0].angle_rad.to_degrees() - 0.5f64.to_degrees()).abs() <= 0.06);
            assert!(got[0].flags.calibrated());
        }
        assert!(parser.stats().bad_checksums >= bad, "{:?}", parser.stats());
    }

    fn obs(deg: f64) -> Observation {
        Observation {
            time_s: 0.0,
            angle_rad: deg.to_radians(),
            velocity_rad_s: 0.1,
        }
    }

    fn deg(s: &ImuSample) -> f64 {
        s.angle_rad.to_degrees()
    }

    /// Crank mode, as the firmware's: `k`/`e` choose it and clear the calibration; the zero is
    /// the right crank arm up, a quarter turn forward sets the direction only, and the angle is
    /// sent in 0..360 deg, flagged CRANK.
    #[test]
    fn the_crank_mode_calibrates_like_the_firmware() {
        let mut s = SensorStream::new(1, 0.0).in_mode(true);
        let first = s.sample(&obs(300.0), 0);
        assert!(first.flags.crank() && first.flags.calibrated());
        assert!((deg(&first) - 300.0).abs() < 1e-9);
        s.command(SensorCommand::ElbowMode, 300.0);
        let elbow = s.sample(&obs(20.0), 10);
        assert!(!elbow.flags.crank() && !elbow.flags.calibrated());
        s.command(SensorCommand::CrankMode, 20.0);
        assert!(
            !s.sample(&obs(20.0), 20).flags.calibrated(),
            "a mode clears it"
        );
        s.command(SensorCommand::SetZero, 100.0);
        assert!(deg(&s.sample(&obs(100.0), 30)).abs() < 1e-9);
        assert!(
            (deg(&s.sample(&obs(90.0), 40)) - 350.0).abs() < 1e-9,
            "wrapped to 0..360"
        );
        // Turned the other way round: the quarter turn says so, and nothing else changes.
        s.command(SensorCommand::SetNinety, 10.0);
        assert_eq!(s.calibration().scale, -1.0);
        assert!((deg(&s.sample(&obs(10.0), 50)) - 90.0).abs() < 1e-9);
        assert!((s.sample(&obs(10.0), 60).velocity_rad_s + 0.1).abs() < 1e-9);
        let packet = s.sample(&obs(40.0), 70);
        let got = ImuParser::new().push(&packet.encode());
        assert!((got[0].angle_rad.to_degrees() - 60.0).abs() < 0.006);
        assert!(got[0].flags.crank());
    }

    #[test]
    fn commands_calibrate_like_the_firmware() {
        let mut s = SensorStream::new(1, 0.0);
        assert!(
            s.sample(&obs(20.0), 0).flags.calibrated(),
            "starts calibrated"
        );
        assert!(
            (deg(&s.sample(&obs(20.0), 10)) - 20.0).abs() < 1e-9,
            "offset 0, scale 1"
        );
        s.command(SensorCommand::Clear, 20.0);
        let cleared = s.sample(&obs(20.0), 20);
        assert!(!cleared.flags.calibrated());
        s.command(SensorCommand::SetNinety, 80.0);
        assert_eq!(s.calibration().scale, 1.0, "no 90 deg mark before a zero");
        s.command(SensorCommand::SetZero, 20.0);
        let zeroed = s.sample(&obs(20.0), 30);
        assert!(zeroed.flags.calibrated() && deg(&zeroed).abs() < 1e-9);
        s.command(SensorCommand::SetNinety, 45.0);
        assert_eq!(s.calibration().scale, 1.0, "25 deg from zero: ignored");
        s.command(SensorCommand::SetNinety, 80.0);
        assert!((deg(&s.sample(&obs(80.0), 40)) - 90.0).abs() < 1e-9);
        assert!(
            (deg(&s.sample(&obs(50.0), 50)) - 45.0).abs() < 1e-9,
            "scale 1.5"
        );
        // A mark on the other side flips the sign.
        s.command(SensorCommand::SetNinety, -40.0);
        assert!((deg(&s.sample(&obs(-40.0), 60)) - 90.0).abs() < 1e-9);
        assert!((s.sample(&obs(-40.0), 60).velocity_rad_s + 0.15).abs() < 1e-9);
    }

    #[test]
    fn reported_angle_wraps_into_half_open_circle() {
        assert_eq!(wrap_deg(180.0), -180.0);
        assert_eq!(wrap_deg(-180.0), -180.0);
        assert!((wrap_deg(190.0) + 170.0).abs() < 1e-9);
        assert!((wrap_deg(-190.0) - 170.0).abs() < 1e-9);
        let mut s = SensorStream::new(1, 0.0);
        s.command(SensorCommand::SetZero, -170.0);
        // 30 deg on from a zero at -170: (20 - -170) = 190 would be sent as -170.
        assert!((deg(&s.sample(&obs(20.0), 0)) + 170.0).abs() < 1e-9);
    }

    #[test]
    fn faults_freeze_uncalibrate_and_flag() {
        let mut s = SensorStream::new(5, ANGLE_NOISE_DEG);
        let before = s.sample(&obs(30.0), 0);
        let frozen = SensorFaults {
            frozen: true,
            ..SensorFaults::default()
        };
        for k in 1..50u64 {
            let f = s.sample_with(&obs(30.0 + k as f64), 10 * k, frozen);
            assert_eq!(f.angle_rad.to_bits(), before.angle_rad.to_bits());
            assert_eq!(f.velocity_rad_s.to_bits(), before.velocity_rad_s.to_bits());
            assert_eq!((f.sequence, f.device_ms), (k as u8, 10 * k as u16));
            assert!(f.flags.calibrated() && !f.flags.fault());
        }
        let thawed = s.sample(&obs(90.0), 500);
        assert!(
            (deg(&thawed) - 90.0).abs() <= ANGLE_NOISE_DEG + 1e-9,
            "live again"
        );
        let uncal = SensorFaults {
            uncalibrated: true,
            ..SensorFaults::default()
        };
        assert!(!s.sample_with(&obs(90.0), 510, uncal).flags.calibrated());
        assert!(
            s.sample(&obs(90.0), 520).flags.calibrated(),
            "only while in force"
        );
        let fault = SensorFaults {
            fault: true,
            frozen: true,
            ..SensorFaults::default()
        };
        let f = s.sample_with(&obs(90.0), 530, fault);
        assert!(f.flags.fault() && f.flags.calibrated());
        assert_eq!((f.angle_rad, f.velocity_rad_s), (0.0, 0.0));
    }
}
