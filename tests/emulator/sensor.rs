//! The emulated sensor's faults and calibration through the host's own `SensorPort` over the
//! pty: what a real session would see.

use std::path::Path;
use std::time::{Duration, Instant};

use stimloop::hw::emulator::{AppliedOutput, Emulator, EmulatorConfig, EmulatorHandle};
use stimloop::hw::imu::SensorCommand;
use stimloop::hw::sensor_port::{SensorPort, SensorSnapshot};
use stimloop::model::patient::PatientParams;
use stimloop::profile::Profile;

use super::{DEMO, REST_DEG, exchange, init_35hz, open, start, update};

fn sensor_port(emulator: &EmulatorHandle) -> SensorPort {
    SensorPort::open(emulator.sensor_path().to_str().expect("utf-8 path")).expect("sensor opens")
}

/// Seconds since the emulator started of the newest sample's arrival.
fn arrival_s(emulator: &EmulatorHandle, snap: &SensorSnapshot) -> f64 {
    let (_, at) = snap.newest.expect("a sample");
    at.duration_since(emulator.started()).as_secs_f64()
}

fn wait_for(sensor: &SensorPort, what: &str, pred: impl Fn(&SensorSnapshot) -> bool) {
    let deadline = Instant::now() + Duration::from_secs(2);
    while !pred(&sensor.snapshot()) {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn angle_deg(snap: &SensorSnapshot) -> f64 {
    snap.newest.expect("a sample").0.angle_rad.to_degrees()
}

#[test]
fn frozen_uncalibrated_and_faulty_sensors_seen_through_the_sensor_port() {
    let emulator = start(&[
        "sensor-frozen@0.5:1",
        "sensor-uncalibrated@2:0.5",
        "sensor-fault@3:0.5",
    ]);
    let sensor = sensor_port(&emulator);
    let mut seen = Vec::new();
    while emulator.started().elapsed() < Duration::from_secs(4) {
        let snap = sensor.snapshot();
        if snap.newest.is_some() {
            seen.push((arrival_s(&emulator, &snap), snap));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let within = |a: f64, b: f64| seen.iter().filter(move |(t, _)| (a..b).contains(t));
    let unchanged_s = |snap: &SensorSnapshot| {
        let (_, at) = snap.newest.expect("a sample");
        snap.unchanged_for(at).expect("since").as_secs_f64()
    };

    // Frozen: fresh sequence numbers and device times, one angle and velocity, and
    // unchanged_since fixed at the last healthy sample's arrival, so its age passes 300 ms.
    let frozen: Vec<&SensorSnapshot> = within(0.6, 1.45).map(|(_, s)| s).collect();
    assert!(frozen.len() >= 50, "{}", frozen.len());
    let (first, _) = frozen[0].newest.expect("a sample");
    let (last, _) = frozen[frozen.len() - 1].newest.expect("a sample");
    assert!(last.sequence != first.sequence && last.device_ms > first.device_ms);
    assert!(last.flags.calibrated() && !last.flags.fault());
    for s in &frozen {
        let (sample, _) = s.newest.expect("a sample");
        assert_eq!(sample.angle_rad.to_bits(), first.angle_rad.to_bits());
        assert_eq!(
            sample.velocity_rad_s.to_bits(),
            first.velocity_rad_s.to_bits()
        );
        assert_eq!(s.unchanged_since, frozen[0].unchanged_since);
    }
    let since_s = frozen[0]
        .unchanged_since
        .expect("since")
        .duration_since(emulator.started())
        .as_secs_f64();
    assert!((0.4..0.56).contains(&since_s), "run began at {since_s} s");
    assert!(unchanged_s(frozen[frozen.len() - 1]) > 0.8);
    assert_eq!(
        sensor.snapshot().stats.lost_packets,
        0,
        "valid packets all along"
    );

    // A live angle changes within a few samples (the sensor's noise), before and after.
    for (t, s) in within(0.1, 0.45)
        .chain(within(1.6, 2.95))
        .chain(within(3.6, 4.0))
    {
        assert!(
            unchanged_s(s) < 0.1,
            "{t:.2} s: unchanged for {}",
            unchanged_s(s)
        );
    }

    // Uncalibrated only while in force.
    for (t, s) in &seen {
        let flags = s.newest.expect("a sample").0.flags;
        if (2.05..2.45).contains(t) {
            assert!(!flags.calibrated(), "{t:.2} s");
        } else if !(1.95..2.55).contains(t) {
            assert!(flags.calibrated(), "{t:.2} s");
        }
    }

    // Fault: the flag, angle 0 (which then does not change either).
    let faulty: Vec<&SensorSnapshot> = within(3.05, 3.45).map(|(_, s)| s).collect();
    assert!(faulty.len() >= 20);
    for s in &faulty {
        let (sample, _) = s.newest.expect("a sample");
        assert!(sample.flags.fault() && sample.flags.calibrated());
        assert_eq!((sample.angle_rad, sample.velocity_rad_s), (0.0, 0.0));
    }
    assert!(unchanged_s(faulty[faulty.len() - 1]) > 0.3);
    assert!(
        within(0.0, 2.95)
            .chain(within(3.55, 4.0))
            .all(|(_, s)| { !s.newest.expect("a sample").0.flags.fault() })
    );
}

/// Waits until the emulator has taken `n` sensor commands and a sample after them arrived.
fn applied(emulator: &EmulatorHandle, sensor: &SensorPort, n: u64) -> SensorSnapshot {
    let deadline = Instant::now() + Duration::from_secs(2);
    while emulator.stats().sensor_commands < n {
        assert!(Instant::now() < deadline, "command {n} not taken");
        std::thread::sleep(Duration::from_millis(2));
    }
    let taken = Instant::now();
    wait_for(sensor, "a sample after the command", |s| {
        s.newest
            .is_some_and(|(_, at)| at > taken + Duration::from_millis(15))
    });
    sensor.snapshot()
}

#[test]
fn calibration_commands_sent_by_the_sensor_port_change_what_the_emulator_reports() {
    let profile = Profile::load(Path::new(DEMO)).expect("demo profile");
    let mut config = EmulatorConfig::new(profile, PatientParams::typical());
    config.initial_angle_deg = REST_DEG;
    // A steady flexion to take the 90 deg mark at.
    config.fatigue = false;
    let emulator = Emulator::start(config).expect("emulator starts");
    let sensor = sensor_port(&emulator);
    wait_for(&sensor, "a sample", |s| s.newest.is_some());
    let snap = sensor.snapshot();
    assert!(
        snap.newest.expect("a sample").0.flags.calibrated(),
        "starts calibrated"
    );
    assert!(
        (angle_deg(&snap) - emulator.elbow_deg()).abs() < 0.3,
        "offset 0, scale 1"
    );

    sensor.send(SensorCommand::Clear).expect("clear");
    let snap = applied(&emulator, &sensor, 1);
    assert!(!snap.newest.expect("a sample").0.flags.calibrated());
    sensor.send(SensorCommand::SetNinety).expect("90");
    let snap = applied(&emulator, &sensor, 2);
    assert!(
        (angle_deg(&snap) - emulator.elbow_deg()).abs() < 0.3,
        "no mark before a zero"
    );

    sensor.send(SensorCommand::SetZero).expect("zero");
    let snap = applied(&emulator, &sensor, 3);
    let zero_deg = emulator.elbow_deg();
    assert!(snap.newest.expect("a sample").0.flags.calibrated());
    assert!(angle_deg(&snap).abs() < 0.3, "zeroed: {}", angle_deg(&snap));
    sensor.send(SensorCommand::SetNinety).expect("90 at zero");
    let snap = applied(&emulator, &sensor, 4);
    assert!(
        angle_deg(&snap).abs() < 0.3,
        "a mark at the zero is ignored"
    );

    // Flex the elbow and hold it: the 90 deg mark.
    let mut stim = open(emulator.stimulator_path());
    assert!(!emulator.stimulating());
    assert_eq!(exchange(&mut stim, &init_35hz()), Some(0x01));
    assert_eq!(exchange(&mut stim, &update(50, 300)), Some(0x41));
    assert!(emulator.stimulating());
    assert_eq!(
        emulator.outputs(),
        [AppliedOutput {
            output: 1,
            current_ma: 50,
            pulse_width_us: 300
        }]
    );
    let deadline = Instant::now() + Duration::from_secs(6);
    let mut previous = emulator.elbow_deg();
    loop {
        std::thread::sleep(Duration::from_millis(200));
        let now = emulator.elbow_deg();
        if now - zero_deg > 35.0 && (now - previous).abs() < 0.3 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "elbow at {now} deg, zero {zero_deg}"
        );
        previous = now;
    }
    let mark_deg = emulator.elbow_deg();
    sensor.send(SensorCommand::SetNinety).expect("90");
    let snap = applied(&emulator, &sensor, 5);
    eprintln!("zero {zero_deg:.1} deg, 90 deg mark at {mark_deg:.1} deg");
    assert!(
        (angle_deg(&snap) - 90.0).abs() < 1.0,
        "{}",
        angle_deg(&snap)
    );

    // Relaxing: the reported angle follows (true - zero) x 90 / span.
    assert_eq!(exchange(&mut stim, &[0xC0]), Some(0x81));
    assert!(!emulator.stimulating() && emulator.outputs().is_empty());
    std::thread::sleep(Duration::from_millis(1500));
    let snap = sensor.snapshot();
    let expected = (emulator.elbow_deg() - zero_deg) * 90.0 / (mark_deg - zero_deg);
    assert!(
        (angle_deg(&snap) - expected).abs() < 1.5,
        "{} vs {expected}",
        angle_deg(&snap)
    );

    sensor.send(SensorCommand::Clear).expect("clear");
    let snap = applied(&emulator, &sensor, 6);
    assert!(!snap.newest.expect("a sample").0.flags.calibrated());
    assert!((angle_deg(&snap) - emulator.elbow_deg()).abs() < 0.5);
}
