//! The sensor reader over a real pseudo-terminal: the master plays the sensor.

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use serialport::SerialPort;

use super::*;
use crate::hw::imu::{ImuFlags, SensorCommand};
use crate::hw::pty_device::pty;

fn packet(sequence: u8, deg: f64) -> [u8; crate::hw::imu::PACKET_LEN] {
    ImuSample {
        sequence,
        angle_rad: deg.to_radians(),
        velocity_rad_s: 0.0,
        device_ms: u16::from(sequence) * 10,
        flags: ImuFlags(ImuFlags::CALIBRATED),
    }
    .encode()
}

fn wait_until(timeout: Duration, what: &str, pred: impl Fn() -> bool) {
    let deadline = Instant::now() + timeout;
    while !pred() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn streaming_packets_give_the_newest_sample_and_its_age() {
    let (mut master, slave) = pty();
    // The real open path, by the slave's device name; the pair's own slave stays unread.
    let path = slave.name().unwrap();
    let sensor = SensorPort::open(&path).unwrap();
    let timeout = Duration::from_millis(300);
    assert_eq!(sensor.status(Instant::now(), timeout), SensorStatus::Silent);
    for seq in 0..10u8 {
        master
            .write_all(&packet(seq, 30.0 + f64::from(seq)))
            .unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    let sent_last = Instant::now();
    wait_until(Duration::from_secs(2), "ten packets", || {
        sensor.snapshot().stats.packets == 10
    });
    let snap = sensor.snapshot();
    let (newest, at) = snap.newest.unwrap();
    assert_eq!(newest.sequence, 9);
    assert!((newest.angle_rad.to_degrees() - 39.0).abs() < 0.006);
    assert_eq!(snap.stats.lost_packets, 0);
    // Arrival time is when the reader got it: not before the write, and recent.
    assert!(at <= Instant::now() && at + Duration::from_millis(50) >= sent_last);
    assert!(
        matches!(sensor.status(Instant::now(), timeout), SensorStatus::Fresh { age } if age < timeout)
    );
    drop(slave);
}

#[test]
fn silence_makes_the_sample_age_until_stale() {
    let (mut master, slave) = pty();
    let sensor = SensorPort::spawn(slave).unwrap();
    master.write_all(&packet(1, 45.0)).unwrap();
    wait_until(Duration::from_secs(2), "one packet", || {
        sensor.snapshot().newest.is_some()
    });
    let (_, at) = sensor.snapshot().newest.unwrap();
    std::thread::sleep(Duration::from_millis(120));
    let now = Instant::now();
    match sensor.status(now, Duration::from_millis(100)) {
        SensorStatus::Stale { age } => {
            assert!(age >= Duration::from_millis(120), "{age:?}");
            assert_eq!(age, now - at);
        }
        other => panic!("expected stale, got {other:?}"),
    }
    // The same sample is fresh under a longer timeout: nothing new arrived.
    assert!(matches!(
        sensor.status(now, Duration::from_secs(1)),
        SensorStatus::Fresh { .. }
    ));
    assert_eq!(sensor.snapshot().stats.packets, 1);
}

#[test]
fn garbage_is_counted_and_the_packet_after_it_kept() {
    let (mut master, slave) = pty();
    let sensor = SensorPort::spawn(slave).unwrap();
    let mut corrupt = packet(2, 10.0);
    corrupt[4] ^= 0x01;
    // 5 bytes of noise, then a packet with a bad checksum, then a good packet.
    master.write_all(&[0x00, 0xFF, 0xA5, 0x13, 0x5A]).unwrap();
    master.write_all(&corrupt).unwrap();
    master.write_all(&packet(3, 20.0)).unwrap();
    wait_until(Duration::from_secs(2), "the good packet", || {
        sensor.snapshot().stats.packets == 1
    });
    let snap = sensor.snapshot();
    assert_eq!(snap.newest.unwrap().0.sequence, 3);
    // Every one of the 5 + 12 bytes before the good packet was skipped or failed a checksum.
    assert_eq!(
        snap.stats.skipped_bytes + snap.stats.bad_checksums,
        17,
        "{:?}",
        snap.stats
    );
    assert!(snap.stats.bad_checksums >= 1);
}

#[test]
fn a_closed_port_ends_the_reader_with_a_reason() {
    let (master, slave) = pty();
    let sensor = SensorPort::spawn(slave).unwrap();
    drop(master);
    wait_until(Duration::from_secs(2), "the reader to end", || {
        sensor.ended().is_some()
    });
    let status = sensor.status(Instant::now(), Duration::from_millis(300));
    assert!(
        matches!(&status, SensorStatus::Ended(why) if why.contains("sensor port")),
        "{status:?}"
    );
}

#[test]
fn end_of_file_ends_the_reader() {
    let bytes = packet(7, 12.5).to_vec();
    let sensor = SensorPort::spawn(std::io::Cursor::new(bytes)).unwrap();
    wait_until(Duration::from_secs(2), "end of file", || {
        sensor.ended().is_some()
    });
    assert_eq!(sensor.snapshot().newest.unwrap().0.sequence, 7);
    assert!(sensor.ended().unwrap().contains("end of file"));
}

#[test]
fn unchanged_since_holds_over_identical_angles_and_resets_on_a_change() {
    let (mut master, slave) = pty();
    let sensor = SensorPort::spawn(slave).unwrap();
    let wait_for = |packets: u64| {
        wait_until(Duration::from_secs(2), "the packets", || {
            sensor.snapshot().stats.packets == packets
        });
    };
    assert_eq!(sensor.snapshot().unchanged_since, None);
    master.write_all(&packet(0, 30.0)).unwrap();
    wait_for(1);
    let first = sensor.snapshot();
    let since = first.unchanged_since.unwrap();
    assert_eq!(Some(since), first.newest.map(|(_, at)| at), "first sample");
    // Five more identical angles, fresh sequence numbers and device times: a frozen sensor.
    for seq in 1..6u8 {
        std::thread::sleep(Duration::from_millis(10));
        let p = ImuSample {
            sequence: seq,
            angle_rad: 30f64.to_radians(),
            // A changing velocity does not make a changing angle.
            velocity_rad_s: f64::from(seq),
            device_ms: u16::from(seq) * 10,
            flags: ImuFlags(ImuFlags::CALIBRATED),
        };
        master.write_all(&p.encode()).unwrap();
    }
    wait_for(6);
    let frozen = sensor.snapshot();
    let (newest, at) = frozen.newest.unwrap();
    assert_eq!(newest.sequence, 5);
    assert_eq!(frozen.unchanged_since, Some(since), "held over the run");
    assert!(at - since >= Duration::from_millis(50), "{:?}", at - since);
    let now = Instant::now();
    assert_eq!(frozen.unchanged_for(now), Some(now - since));
    // One step of 0.01 deg, the wire's resolution, is a change.
    master.write_all(&packet(6, 30.01)).unwrap();
    wait_for(7);
    let changed = sensor.snapshot();
    let (_, at6) = changed.newest.unwrap();
    assert_eq!(
        changed.unchanged_since,
        Some(at6),
        "reset to the new value's arrival"
    );
    std::thread::sleep(Duration::from_millis(10));
    master.write_all(&packet(7, 30.01)).unwrap();
    wait_for(8);
    let held = sensor.snapshot();
    assert_eq!(held.unchanged_since, Some(at6));
    assert!(held.newest.unwrap().1 > at6);
}

#[test]
fn commands_go_out_on_the_opened_port() {
    let (mut master, slave) = pty();
    let path = slave.name().unwrap();
    let sensor = SensorPort::open(&path).unwrap();
    for c in SensorCommand::ALL {
        sensor.send(c).unwrap();
    }
    master.set_timeout(Duration::from_millis(500)).unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 8];
    while got.len() < SensorCommand::ALL.len() {
        let n = master.read(&mut buf).unwrap();
        got.extend_from_slice(&buf[..n]);
    }
    assert_eq!(got, b"zfcke");
    // Reading goes on beside the writes.
    master.write_all(&packet(1, 5.0)).unwrap();
    wait_until(Duration::from_secs(2), "a packet", || {
        sensor.snapshot().newest.is_some()
    });
    drop(slave);
}

#[test]
fn a_reader_without_a_port_cannot_send() {
    let sensor = SensorPort::spawn(std::io::Cursor::new(Vec::new())).unwrap();
    assert_eq!(
        sensor.send(SensorCommand::SetZero),
        Err(SensorError::ReadOnly)
    );
    assert!(
        SensorError::ReadOnly
            .to_string()
            .contains("cannot be written")
    );
}
