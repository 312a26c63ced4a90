//! The hardware rig over two real pseudo-terminals: a scripted stimulator and a sensor fed by
//! the test.

use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};

use serialport::TTYPort;

use super::*;
use crate::hw::imu::{ImuFlags, ImuSample};
use crate::hw::pty_device::{Device, Reply, pty};
use crate::hw::rehastim::Timeouts;
use crate::hw::sciencemode::Command;
use crate::profile::ChannelProfile;
use crate::units::{Level, Plant};

const STOP: u8 = 0xC0;

fn demo() -> Profile {
    Profile::from_toml(
        Path::new("demo.toml"),
        include_str!("../../../profiles/demo.toml"),
    )
    .unwrap()
}

/// The demo's table for biceps on output 3 and triceps on output 1: profile order is not
/// output order.
fn two_channels() -> Profile {
    let mut p = demo();
    p.plant = Plant::HorizontalArm;
    let biceps = ChannelProfile {
        stimulator_channel: 3,
        ..p.channels[0].clone()
    };
    let triceps = ChannelProfile {
        group: MuscleGroup::Triceps,
        stimulator_channel: 1,
        ..p.channels[0].clone()
    };
    p.channels = vec![biceps, triceps];
    assert_eq!(p.problem(), None);
    p
}

struct Bench {
    rig: HardwareRig<TTYPort>,
    device: Device,
    sensor: TTYPort,
}

fn bench(profile: &Profile, script: Vec<Reply>) -> Bench {
    let (stim_master, stim_slave) = pty();
    let (sensor_master, sensor_slave) = pty();
    let stim = RehaStim::new(stim_slave, Timeouts::default());
    let sensor = SensorPort::spawn(sensor_slave).unwrap();
    Bench {
        rig: HardwareRig::new(profile, stim, sensor).unwrap(),
        device: Device::spawn(stim_master, script, Reply::Ack),
        sensor: sensor_master,
    }
}

fn level(p: &Profile, channel: usize, level: usize) -> Stimulus {
    Stimulus::Pulse {
        level: Level::new(level as u8).unwrap(),
        intensity: p.channels[channel].levels[level - 1],
        sublevel: 0.0,
    }
}

#[test]
fn start_apply_stop_put_the_profile_on_the_wire() {
    let p = demo();
    let Bench {
        mut rig,
        device,
        sensor: _sensor,
    } = bench(&p, vec![]);
    assert_eq!(rig.channels(), &[MuscleGroup::Biceps]);
    assert!((rig.init_command().frequency_hz() - 35.09).abs() < 0.01);
    rig.start().unwrap();
    rig.apply(&[level(&p, 0, 1)], 0.1).unwrap();
    rig.apply(&[Stimulus::Off], 0.1).unwrap();
    rig.stop().unwrap();
    drop(rig);
    let expected: Vec<u8> = [
        // Init: C = (N 0 + S 1 + L 0 + G 0 + M 55) % 8 = 0 | S = channel 1 | M = 55 (28.5 ms)
        &[0x80, 0x00, 0x20, 0x00, 0x00, 0x37][..],
        // Level 1 = 12 mA / 200 us: C = 212 % 32 = 20 | P8 P7 = 01 | P = 72 | I = 12
        &[0xB4, 0x01, 0x48, 0x0C],
        // Off: 0 us / 0 mA
        &[0xA0, 0x00, 0x00, 0x00],
        &[STOP],
    ]
    .concat();
    // The acknowledged Stop leaves Drop nothing to send.
    assert_eq!(device.finish().bytes, expected);
}

#[test]
fn updates_follow_output_order_with_idle_channels_at_zero() {
    let p = two_channels();
    let Bench {
        mut rig,
        device,
        sensor: _sensor,
    } = bench(&p, vec![]);
    rig.start().unwrap();
    // Biceps (profile channel 0, output 3) at level 5; triceps (output 1) off.
    rig.apply(&[level(&p, 0, 5), Stimulus::Off], 0.1).unwrap();
    drop(rig);
    let log = device.finish();
    let Command::Init(init) = &log.frames[0].command else {
        panic!("{:?}", log.frames[0]);
    };
    assert_eq!(init.channels().bits(), 0b101);
    // Two channels on module A: t2 >= 3 ms, so G = 3.
    assert_eq!((init.main_time_m(), init.group_time_g()), (55, 3));
    // Level 5 = 20 mA / 200 us; C = (0 + 0 + 0) + (0 + 200 + 20) = 220 % 32 = 28.
    assert_eq!(
        log.frames[1].bytes,
        [0xBC, 0x00, 0x00, 0x00, 0x01, 0x48, 0x14],
        "output 1 (triceps, off) first, then output 3 (biceps, 200 us = 0x01 0x48, 20 mA)"
    );
    assert_eq!(log.frames[2].bytes, [STOP], "Drop stops");
}

#[test]
fn pulses_outside_the_profile_never_reach_the_wire() {
    let p = demo();
    let Bench {
        mut rig,
        device,
        sensor: _sensor,
    } = bench(&p, vec![]);
    rig.start().unwrap();
    // Level 10 is 30 mA x 200 us (6000 nC), level 11 32 mA x 200 us (6400 nC): with the demo's
    // pulse-width resolution 30 mA goes up to 213 us (6390 nC), never to 214 us (6420 nC).
    let between = |pulse_width_us| Stimulus::Pulse {
        level: Level::new(10).unwrap(),
        intensity: Intensity {
            current_ma: 30,
            pulse_width_us,
        },
        sublevel: 0.5,
    };
    rig.apply(&[between(213)], 0.1).unwrap();
    let err = rig.apply(&[between(214)], 0.1).unwrap_err();
    assert!(err.to_string().contains("not an allowed pulse"), "{err}");
    rig.start().unwrap();
    let not_a_level = Stimulus::Pulse {
        level: Level::new(5).unwrap(),
        intensity: Intensity {
            current_ma: 31,
            pulse_width_us: 200,
        },
        sublevel: 0.0,
    };
    let err = rig.apply(&[not_a_level], 0.1).unwrap_err();
    assert!(err.to_string().contains("not an allowed pulse"), "{err}");
    // Level 19 is in the table but above the demo's max_level of 18.
    rig.start().unwrap();
    let err = rig.apply(&[level(&p, 0, 19)], 0.1).unwrap_err();
    assert!(err.to_string().contains("not an allowed pulse"), "{err}");
    rig.start().unwrap();
    let err = rig.apply(&[Stimulus::Off, Stimulus::Off], 0.1).unwrap_err();
    assert_eq!(
        err,
        RigFault::ChannelCount {
            expected: 1,
            got: 2
        }
    );
    // The top allowed level passes.
    rig.start().unwrap();
    rig.apply(&[level(&p, 0, 18)], 0.1).unwrap();
    rig.stop().unwrap();
    drop(rig);
    let log = device.finish();
    let kinds: Vec<&str> = log
        .frames
        .iter()
        .map(|f| match f.command {
            Command::Init(_) => "init",
            Command::Update(_) => "update",
            Command::Stop => "stop",
            Command::SinglePulse { .. } => "pulse",
        })
        .collect();
    let refused = ["init", "stop"];
    assert_eq!(
        kinds,
        [
            &["init", "update", "stop"][..],
            &refused,
            &refused,
            &refused,
            &["init", "update", "stop"]
        ]
        .concat()
    );
    // The interpolated pulse went on the wire as it is: 30 mA, 213 us.
    let Command::Update(update) = &log.frames[1].command else {
        panic!("{:?}", log.frames[1].command)
    };
    let pulses: Vec<(u8, u16)> = update
        .entries()
        .iter()
        .map(|(_, u)| (u.current.milliamps(), u.pulse_width.micros()))
        .collect();
    assert_eq!(pulses, [(30, 213)]);
}

#[test]
fn apply_before_start_is_refused_with_a_stop() {
    let p = demo();
    let Bench {
        mut rig,
        device,
        sensor: _sensor,
    } = bench(&p, vec![]);
    let err = rig.apply(&[level(&p, 0, 1)], 0.1).unwrap_err();
    assert!(err.to_string().contains("before start"), "{err}");
    drop(rig);
    assert_eq!(device.finish().bytes, [STOP]);
}

#[test]
fn a_nak_becomes_a_stimulator_fault() {
    let p = demo();
    let Bench {
        mut rig,
        device,
        sensor: _sensor,
    } = bench(&p, vec![Reply::Ack, Reply::Nak]);
    rig.start().unwrap();
    let err = rig.apply(&[level(&p, 0, 2)], 0.1).unwrap_err();
    assert!(
        matches!(&err, RigFault::Refused(why) if why.contains("NAK") && why.contains("Stop sent and acknowledged")),
        "{err}"
    );
    drop(rig);
    let log = device.finish();
    assert_eq!(log.frames.len(), 3);
    assert_eq!(log.frames[2].bytes, [STOP]);
}

#[test]
fn samples_come_from_the_sensor_port() {
    let p = demo();
    let Bench {
        mut rig,
        device,
        mut sensor,
    } = bench(&p, vec![]);
    assert_eq!(rig.sample(), None);
    let before = Instant::now();
    let packet = ImuSample {
        sequence: 4,
        angle_rad: 72.5f64.to_radians(),
        velocity_rad_s: (-30.0f64).to_radians(),
        device_ms: 40,
        flags: ImuFlags(ImuFlags::CALIBRATED | ImuFlags::ACCEL_DISTURBED),
    }
    .encode();
    sensor.write_all(&packet).unwrap();
    let deadline = Instant::now() + Duration::from_secs(2);
    let sample = loop {
        if let Some(s) = rig.sample() {
            break s;
        }
        assert!(Instant::now() < deadline, "no sample");
        std::thread::sleep(Duration::from_millis(1));
    };
    assert!((sample.angle_deg - 72.5).abs() < 0.006);
    assert!((sample.velocity_deg_s + 30.0).abs() < 0.06);
    assert!(sample.calibrated && !sample.fault);
    assert_eq!(
        sample.degraded_since,
        Some(sample.received),
        "degraded from this one on"
    );
    assert_eq!(sample.unchanged_since, sample.received, "a new angle");
    assert!(sample.received >= before);
    // The same angle again, degraded again: the runs go on from the first sample.
    let again = ImuSample {
        sequence: 5,
        angle_rad: 72.5f64.to_radians(),
        velocity_rad_s: 0.0,
        device_ms: 50,
        flags: ImuFlags(ImuFlags::CALIBRATED | ImuFlags::ACCEL_DISTURBED | ImuFlags::SENSOR_FAULT),
    }
    .encode();
    sensor.write_all(&again).unwrap();
    let later = loop {
        match rig.sample() {
            Some(s) if s.received > sample.received => break s,
            _ => std::thread::sleep(Duration::from_millis(1)),
        }
        assert!(Instant::now() < deadline, "no second sample");
    };
    assert!(later.fault);
    assert_eq!(later.unchanged_since, sample.received);
    assert_eq!(later.degraded_since, Some(sample.received));
    let reading = later.reading(later.received + Duration::from_millis(400));
    assert_eq!(reading.age_ms, 400);
    assert!(reading.unchanged_ms >= 400 && reading.degraded_ms >= 400);
    drop(rig);
    device.finish();
}

#[test]
fn a_closed_sensor_port_stops_stimulation() {
    let p = demo();
    let Bench {
        mut rig,
        device,
        sensor,
    } = bench(&p, vec![]);
    rig.start().unwrap();
    rig.apply(&[level(&p, 0, 3)], 0.1).unwrap();
    drop(sensor);
    let deadline = Instant::now() + Duration::from_secs(2);
    while rig.sensor().ended().is_none() {
        assert!(Instant::now() < deadline, "reader did not end");
        std::thread::sleep(Duration::from_millis(1));
    }
    let err = rig.apply(&[level(&p, 0, 3)], 0.1).unwrap_err();
    assert!(matches!(err, RigFault::Sensor(_)), "{err}");
    drop(rig);
    let log = device.finish();
    assert_eq!(log.frames.len(), 3, "init, one update, stop");
    assert_eq!(log.frames[2].bytes, [STOP]);
}

#[test]
fn a_panicking_thread_holding_the_rig_sends_stop() {
    let p = demo();
    let Bench {
        rig,
        device,
        sensor: _sensor,
    } = bench(&p, vec![]);
    let intensity = level(&p, 0, 4);
    let thread = std::thread::spawn(move || {
        let mut rig = rig;
        rig.start().unwrap();
        rig.apply(&[intensity], 0.1).unwrap();
        panic!("controller bug while stimulating (expected by this test)");
    });
    assert!(thread.join().is_err(), "the thread panicked");
    let log = device.finish();
    assert_eq!(log.frames.len(), 3);
    assert!(matches!(log.frames[1].command, Command::Update(_)));
    assert_eq!(log.frames[2].bytes, [STOP], "unwinding dropped the rig");
}
