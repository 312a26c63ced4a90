//! The elbow sensor as the emulator plays it: packets from the simulated arm's state, with a
//! little seeded noise, and the garbage a failing sensor sends.

use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::hw::imu::{ImuFlags, ImuSample, PACKET_LEN};
use crate::limb::Observation;

/// Default noise on the reported angle, deg (uniform, +-): a fused IMU's jitter at rest.
pub const ANGLE_NOISE_DEG: f64 = 0.05;

#[derive(Debug)]
pub struct SensorStream {
    rng: ChaCha8Rng,
    sequence: u8,
    angle_noise_deg: f64,
}

impl SensorStream {
    pub fn new(seed: u64, angle_noise_deg: f64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            sequence: 0,
            angle_noise_deg: angle_noise_deg.abs(),
        }
    }

    /// The sample for `obs` at device time `elapsed_ms`. The sequence number counts every
    /// sample period, sent or not, so a client sees silence as lost packets, as with the
    /// firmware.
    pub fn sample(&mut self, obs: &Observation, elapsed_ms: u64) -> ImuSample {
        let noise_deg = if self.angle_noise_deg > 0.0 {
            self.rng
                .random_range(-self.angle_noise_deg..=self.angle_noise_deg)
        } else {
            0.0
        };
        let sample = ImuSample {
            sequence: self.sequence,
            angle_rad: obs.angle_rad + noise_deg.to_radians(),
            velocity_rad_s: obs.velocity_rad_s,
            device_ms: (elapsed_ms % 65_536) as u16,
            flags: ImuFlags(ImuFlags::CALIBRATED),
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
}
