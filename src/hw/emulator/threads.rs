//! The emulator's two threads: the stimulator's read-decide-answer loop and the real-time
//! physics loop that also plays the sensor (its packets out, the host's calibration bytes in).

use std::time::{Duration, Instant};

use super::faults::{FaultKind, active};
use super::sensor::{SensorFaults, SensorStream};
use super::{Common, EmulatorConfig, Pty, ReceivedCommand, SLICE_S};
use crate::hw::imu::SensorCommand;
use crate::hw::sciencemode::{Channel, DecodeError};
use crate::model::patient::SimulatedPatient;
use crate::units::Tracking;

/// How long a blocked read waits before checking for shutdown.
const POLL: Duration = Duration::from_millis(20);

pub(super) fn stimulator(common: &Common, pty: &Pty) {
    let mut buf = [0u8; 512];
    while !common.stopping() {
        let n = match pty.read_timeout(&mut buf, POLL) {
            Ok(n) => n,
            Err(e) => {
                tracing::error!("emulator: stimulator pty read failed: {e}");
                return;
            }
        };
        let Some(bytes) = buf.get(..n).filter(|b| !b.is_empty()) else {
            continue;
        };
        let at_s = common.now_s();
        common.lock().stimulator.push(bytes);
        loop {
            let Some(outcome) = common.lock().stimulator.next(at_s, &common.faults) else {
                break;
            };
            if outcome.ack.is_some() && outcome.ack_delay_ms > 0 {
                std::thread::sleep(Duration::from_millis(u64::from(outcome.ack_delay_ms)));
            }
            // The ack is written under the lock, so that whoever reads it finds the frame in
            // the log (the write does not block).
            let mut shared = common.lock();
            let mut dropped = 0;
            let acked_at_s = outcome.ack.map(|ack| {
                match pty.write_nonblocking(&[ack]) {
                    Ok(1) => {}
                    Ok(_) => dropped = 1,
                    Err(e) => tracing::warn!("emulator: cannot write an ack: {e}"),
                }
                common.now_s()
            });
            let stats = &mut shared.stats;
            stats.dropped_bytes += dropped;
            match (&outcome.decoded, outcome.ack) {
                (Ok(_), _) => stats.commands += 1,
                (Err(_), _) => stats.decode_errors += 1,
            }
            match outcome.ack.map(|a| a & 1 == 1) {
                Some(true) => stats.acks_ok += 1,
                Some(false) => stats.acks_error += 1,
                None => stats.unanswered += 1,
            }
            if let Err(e) = &outcome.decoded
                && !matches!(e, DecodeError::NoStartByte(_))
            {
                tracing::debug!("emulator: refused {:02X?}: {e}", outcome.raw);
            }
            shared.received.push(ReceivedCommand {
                at_s,
                raw: outcome.raw,
                decoded: outcome.decoded,
                applied: outcome.applied,
                ack: outcome.ack,
                acked_at_s,
            });
        }
    }
}

/// Stimulation per profile channel from the outputs in force (and single pulses just received).
fn stimulation(
    common: &Common,
    config: &EmulatorConfig,
    patient: &SimulatedPatient,
    t_s: f64,
) -> Vec<f64> {
    let mut shared = common.lock();
    let singles = shared.stimulator.take_single_pulses();
    let electrode_off = active(&common.faults, t_s, |k| {
        (k == FaultKind::ElectrodeOff).then_some(())
    })
    .is_some();
    config
        .profile
        .channels
        .iter()
        .enumerate()
        .map(|(c, profile_channel)| {
            let Ok(output) = Channel::new(profile_channel.stimulator_channel) else {
                return 0.0;
            };
            let single = singles
                .iter()
                .filter(|(ch, _)| *ch == output)
                .map(|(_, q)| *q)
                .max()
                .unwrap_or(0);
            let charge_nc = shared.stimulator.charge_nc(output).max(single);
            if electrode_off || charge_nc == 0 {
                0.0
            } else {
                patient.stimulation_for_charge(c, f64::from(charge_nc))
            }
        })
        .collect()
}

pub(super) fn physics(common: &Common, pty: &Pty, config: &EmulatorConfig) {
    let plant = config.profile.plant;
    let angle_rad = config.initial_angle_deg.to_radians();
    let mut patient = match config.patient.simulate(plant, angle_rad, config.fatigue) {
        Ok(patient) => patient,
        Err(e) => {
            tracing::error!("emulator: {e}");
            return;
        }
    };
    let crank = plant.tracking() == Tracking::Cadence;
    let mut sensor = SensorStream::new(config.seed, config.angle_noise_deg).in_mode(crank);
    let mut inits = 0;
    let slice = Duration::from_secs_f64(SLICE_S);
    let mut k: u32 = 0;
    while !common.stopping() {
        k = k.saturating_add(1);
        // Absolute deadlines: a late slice is caught up, never shifts the ones after it.
        let deadline = common.started + slice * k;
        let now = Instant::now();
        if now < deadline {
            std::thread::sleep(deadline - now);
        }
        let late = Instant::now().saturating_duration_since(deadline) > slice;
        let t_s = f64::from(k) * SLICE_S;
        let stim = stimulation(common, config, &patient, t_s);
        let inits_now = common.lock().stimulator.inits();
        if inits_now != inits {
            inits = inits_now;
            patient.push_off();
        }
        let obs = match patient.advance(&stim, SLICE_S) {
            Ok(obs) => obs,
            Err(e) => {
                tracing::error!("emulator: the simulated patient refused a slice: {e}");
                return;
            }
        };
        common.elbow_deg.store(
            obs.angle_rad.to_degrees().to_bits(),
            std::sync::atomic::Ordering::Relaxed,
        );
        let commands = match read_commands(pty, &mut sensor, obs.angle_rad.to_degrees()) {
            Ok(n) => n,
            Err(e) => {
                tracing::error!("emulator: sensor pty read failed: {e}");
                return;
            }
        };
        let in_force =
            |kind: FaultKind| active(&common.faults, t_s, |k| (k == kind).then_some(())).is_some();
        let faults = SensorFaults {
            frozen: in_force(FaultKind::SensorFrozen),
            uncalibrated: in_force(FaultKind::SensorUncalibrated),
            fault: in_force(FaultKind::SensorFault),
        };
        let sample = sensor.sample_with(&obs, u64::from(k) * 10, faults);
        let silent = in_force(FaultKind::SensorSilent).then_some(());
        let garbage = in_force(FaultKind::SensorGarbage).then_some(());
        let bytes = match (silent, garbage) {
            (Some(()), _) => Vec::new(),
            (None, Some(())) => sensor.garbage(&sample),
            (None, None) => sample.encode().to_vec(),
        };
        let written = match pty.write_nonblocking(&bytes) {
            Ok(n) => n,
            Err(e) => {
                tracing::error!("emulator: sensor pty write failed: {e}");
                return;
            }
        };
        let mut shared = common.lock();
        let stats = &mut shared.stats;
        stats.late_slices += u64::from(late);
        stats.sensor_commands += commands;
        stats.dropped_bytes += (bytes.len() - written) as u64;
        if garbage.is_some() && silent.is_none() {
            stats.sensor_garbage_bytes += written as u64;
        } else if written == bytes.len() && !bytes.is_empty() {
            stats.sensor_packets += 1;
        }
    }
}

/// Applies the calibration bytes the host has sent since the last slice (without waiting), the
/// arm at `true_deg`; other bytes are ignored, as by the firmware. Returns how many commands.
fn read_commands(pty: &Pty, sensor: &mut SensorStream, true_deg: f64) -> std::io::Result<u64> {
    let mut buf = [0u8; 64];
    let mut commands = 0;
    loop {
        let n = pty.read_timeout(&mut buf, Duration::ZERO)?;
        let Some(bytes) = buf.get(..n).filter(|b| !b.is_empty()) else {
            return Ok(commands);
        };
        for command in bytes.iter().filter_map(|&b| SensorCommand::from_byte(b)) {
            sensor.command(command, true_deg);
            commands += 1;
        }
    }
}
