//! The driver over a real pseudo-terminal against a scripted device on the master side: exact
//! bytes on the wire (vectors from shared/reference/sciencemode1.md), acks, NAKs, silence,
//! slowness, a vanished port, and the Stop that follows every failure.

use std::time::{Duration, Instant};

use super::*;
use crate::hw::pty_device::{Device, Reply, pty};
use crate::hw::sciencemode::{ChannelSet, ChannelUpdate, PulseMode};

const STOP: u8 = 0xC0;

fn ch(n: u8) -> Channel {
    Channel::new(n).unwrap()
}
fn set(chs: &[u8]) -> ChannelSet {
    chs.iter().map(|&n| ch(n)).collect()
}
fn cu(mode: PulseMode, us: u16, ma: u8) -> ChannelUpdate {
    ChannelUpdate {
        mode,
        pulse_width: PulseWidth::from_micros(us).unwrap(),
        current: Current::from_milliamps(ma).unwrap(),
    }
}
/// Channel 1 only, M = 38, G = 0, N = 0: 9C 00 20 00 00 26 (reference, computed vectors).
fn init_ch1() -> ChannelListInit {
    ChannelListInit::new(38, 0, 0, set(&[1]), ChannelSet::EMPTY).unwrap()
}
const INIT_CH1: [u8; 6] = [0x9C, 0x00, 0x20, 0x00, 0x00, 0x26];
/// Channel 1, single pulse, 200 us / 20 mA: BC 01 48 14.
fn update_ch1() -> Update {
    Update::new(set(&[1]), vec![(ch(1), cu(PulseMode::Single, 200, 20))]).unwrap()
}
const UPDATE_CH1: [u8; 4] = [0xBC, 0x01, 0x48, 0x14];

fn rig(script: Vec<Reply>, then: Reply, ack_ms: u64) -> (RehaStim<TTYPort>, Device) {
    let (master, slave) = pty();
    let timeouts = Timeouts {
        ack: Duration::from_millis(ack_ms),
        ..Timeouts::default()
    };
    (
        RehaStim::new(slave, timeouts),
        Device::spawn(master, script, then),
    )
}

fn concat(parts: &[&[u8]]) -> Vec<u8> {
    parts.concat()
}

#[test]
fn official_vectors_go_on_the_wire_and_acks_are_accepted() {
    let (mut stim, device) = rig(vec![], Reply::Ack, 50);
    // Official: M = 98 (50 ms), G = 7 (5 ms), N = 1, channels 1, 2, 5, low-frequency 5.
    let official = ChannelListInit::new(98, 7, 1, set(&[1, 2, 5]), set(&[5])).unwrap();
    stim.init(&official).unwrap();
    assert_eq!(stim.active(), Some(&official));
    stim.stop().unwrap();
    assert_eq!(stim.active(), None, "a Stop ends channel list mode");
    // Official: single pulse on channel 3, 200 us, 120 mA.
    let (pw, ma) = (
        PulseWidth::from_micros(200).unwrap(),
        Current::from_milliamps(120),
    );
    stim.single_pulse(ch(3), pw, ma.unwrap()).unwrap();
    stim.init(&init_ch1()).unwrap();
    stim.update(&update_ch1()).unwrap();
    let off = Update::new(set(&[1]), vec![(ch(1), cu(PulseMode::Single, 0, 0))]).unwrap();
    stim.update(&off).unwrap();
    stim.stop().unwrap();
    drop(stim);
    let log = device.finish();
    let expected = concat(&[
        &[0x94, 0x44, 0x62, 0x00, 0x70, 0x62], // official init
        &[STOP],
        &[0xE2, 0x21, 0x48, 0x78], // official single pulse
        &INIT_CH1,
        &UPDATE_CH1,
        &[0xA0, 0x00, 0x00, 0x00], // channel 1 off
        &[STOP],
    ]);
    // Nothing after the acknowledged Stop: Drop had nothing to add.
    assert_eq!(log.bytes, expected);
    assert!(log.garbage.is_empty());
}

#[test]
fn nak_is_named_and_followed_by_stop() {
    let (mut stim, device) = rig(vec![Reply::Ack, Reply::Nak], Reply::Ack, 50);
    stim.init(&init_ch1()).unwrap();
    let err = stim.update(&update_ch1()).unwrap_err();
    assert_eq!(
        err,
        StimulatorError::Refused {
            command: Ident::Update,
            refusal: Refusal::Nak(0x40),
            stop: StopOutcome::Acknowledged,
        }
    );
    assert!(!err.is_link());
    let text = err.to_string();
    assert!(
        text.contains("NAK") && text.contains("Stop sent and acknowledged"),
        "{text}"
    );
    assert_eq!(stim.active(), None);
    drop(stim);
    let log = device.finish();
    assert_eq!(log.bytes, concat(&[&INIT_CH1, &UPDATE_CH1, &[STOP]]));
}

#[test]
fn an_ack_for_another_command_is_a_refusal() {
    // 0x01 is Init's OK ack, sent in answer to an Update.
    let (mut stim, device) = rig(vec![Reply::Ack, Reply::Byte(0x01)], Reply::Ack, 50);
    stim.init(&init_ch1()).unwrap();
    let err = stim.update(&update_ch1()).unwrap_err();
    let refusal = Refusal::WrongAck {
        byte: 0x01,
        acked: Ident::Init,
    };
    assert!(
        matches!(&err, StimulatorError::Refused { refusal: r, stop: StopOutcome::Acknowledged, .. } if *r == refusal),
        "{err}"
    );
    drop(stim);
    assert_eq!(
        device.finish().bytes,
        concat(&[&INIT_CH1, &UPDATE_CH1, &[STOP]])
    );
}

#[test]
fn silence_times_out_within_the_timeout_and_stop_goes_on_the_wire() {
    let (mut stim, device) = rig(vec![Reply::Ack, Reply::Silent], Reply::Ack, 50);
    stim.init(&init_ch1()).unwrap();
    let t0 = Instant::now();
    let err = stim.update(&update_ch1()).unwrap_err();
    let elapsed = t0.elapsed();
    let StimulatorError::Link {
        command: Ident::Update,
        cause: LinkError::Timeout { waited_ms },
        stop: StopOutcome::Acknowledged,
    } = err
    else {
        panic!("{err}");
    };
    // The timeout plus an acknowledged Stop, with a margin for a busy 2-core machine.
    assert!((50..300).contains(&waited_ms), "waited {waited_ms} ms");
    assert!(elapsed >= Duration::from_millis(50), "{elapsed:?}");
    assert!(elapsed < Duration::from_millis(300), "{elapsed:?}");
    drop(stim);
    assert_eq!(
        device.finish().bytes,
        concat(&[&INIT_CH1, &UPDATE_CH1, &[STOP]])
    );
}

#[test]
fn a_dead_device_gets_its_stop_retried_once() {
    let (mut stim, device) = rig(vec![Reply::Ack], Reply::Silent, 30);
    stim.init(&init_ch1()).unwrap();
    let err = stim.update(&update_ch1()).unwrap_err();
    assert!(err.is_link());
    assert!(
        matches!(&err, StimulatorError::Link { stop: StopOutcome::Unconfirmed(why), .. } if why.contains("no ack")),
        "{err}"
    );
    // An explicit Stop that fails is attempted once more; Drop tries again as nothing confirmed.
    let err = stim.stop().unwrap_err();
    assert!(
        matches!(
            &err,
            StimulatorError::Link {
                command: Ident::Stop,
                ..
            }
        ),
        "{err}"
    );
    drop(stim);
    assert_eq!(
        device.finish().bytes,
        concat(&[&INIT_CH1, &UPDATE_CH1, &[STOP], &[STOP, STOP], &[STOP]])
    );
}

#[test]
fn a_slow_ack_within_the_timeout_is_fine() {
    let late = Reply::Late(Duration::from_millis(20));
    let (mut stim, device) = rig(vec![Reply::Ack, late], Reply::Ack, 50);
    stim.init(&init_ch1()).unwrap();
    let t0 = Instant::now();
    stim.update(&update_ch1()).unwrap();
    assert!(t0.elapsed() >= Duration::from_millis(20));
    drop(stim);
    // Not stopped: Drop sends the Stop.
    assert_eq!(
        device.finish().bytes,
        concat(&[&INIT_CH1, &UPDATE_CH1, &[STOP]])
    );
}

#[test]
fn a_late_ack_is_discarded_before_the_next_command() {
    // The Update is never answered; the Stop after it is answered 60 ms late (after its 50 ms
    // timeout). That 0x81 sits unread when the next Init goes out; had it not been discarded,
    // it would be taken for the Init's answer (a wrong ack).
    let late = Reply::Late(Duration::from_millis(60));
    let (mut stim, device) = rig(vec![Reply::Ack, Reply::Silent, late], Reply::Ack, 50);
    stim.init(&init_ch1()).unwrap();
    let err = stim.update(&update_ch1()).unwrap_err();
    assert!(
        matches!(
            &err,
            StimulatorError::Link {
                cause: LinkError::Timeout { .. },
                stop: StopOutcome::Unconfirmed(_),
                ..
            }
        ),
        "{err}"
    );
    // Long enough for the late ack to have arrived even on a busy machine.
    std::thread::sleep(Duration::from_millis(150));
    stim.init(&init_ch1()).unwrap();
    stim.stop().unwrap();
    drop(stim);
    assert_eq!(
        device.finish().bytes,
        concat(&[&INIT_CH1, &UPDATE_CH1, &[STOP], &INIT_CH1, &[STOP]])
    );
}

#[test]
fn a_vanished_port_is_a_link_error() {
    let (mut stim, device) = rig(vec![Reply::Ack, Reply::Hangup], Reply::Ack, 50);
    stim.init(&init_ch1()).unwrap();
    let err = stim.update(&update_ch1()).unwrap_err();
    assert!(err.is_link(), "{err}");
    assert!(
        matches!(
            &err,
            StimulatorError::Link {
                cause: LinkError::Gone(_),
                stop: StopOutcome::Unconfirmed(_),
                ..
            }
        ),
        "{err}"
    );
    // The next command cannot even be written.
    let err = stim.init(&init_ch1()).unwrap_err();
    assert!(err.to_string().contains("port gone"), "{err}");
    drop(stim);
    assert_eq!(device.finish().bytes, concat(&[&INIT_CH1, &UPDATE_CH1]));
}

#[test]
fn drop_sends_stop() {
    let (mut stim, device) = rig(vec![], Reply::Ack, 50);
    stim.init(&init_ch1()).unwrap();
    stim.update(&update_ch1()).unwrap();
    drop(stim);
    assert_eq!(
        device.finish().bytes,
        concat(&[&INIT_CH1, &UPDATE_CH1, &[STOP]])
    );
}

#[test]
fn updates_the_device_would_misread_are_not_sent() {
    let (mut stim, device) = rig(vec![], Reply::Ack, 50);
    let err = stim.update(&update_ch1()).unwrap_err();
    assert!(
        matches!(&err, StimulatorError::NotSent { why, .. } if why.contains("no Channel List Mode Init")),
        "{err}"
    );
    // An Update for channels 1 and 2 under an Init for channel 1 alone.
    stim.init(&init_ch1()).unwrap();
    let two = Update::new(
        set(&[1, 2]),
        vec![
            (ch(1), cu(PulseMode::Single, 200, 20)),
            (ch(2), cu(PulseMode::Single, 200, 20)),
        ],
    )
    .unwrap();
    let err = stim.update(&two).unwrap_err();
    assert!(
        matches!(&err, StimulatorError::NotSent { why, .. } if why.contains("differ")),
        "{err}"
    );
    // Official timing: t1 = 16.5 ms and t2 = 6 ms cannot fit a triplet (3 * 6 + 1.5 ms).
    let official = ChannelListInit::new(31, 9, 2, set(&[2, 3, 6, 8]), set(&[2, 3])).unwrap();
    stim.init(&official).unwrap();
    let triplet = Update::new(
        set(&[2, 3, 6, 8]),
        [2, 3, 6, 8]
            .iter()
            .map(|&n| (ch(n), cu(PulseMode::Triplet, 200, 54)))
            .collect(),
    )
    .unwrap();
    let err = stim.update(&triplet).unwrap_err();
    assert!(
        matches!(&err, StimulatorError::NotSent { why, .. } if why.contains("main time")),
        "{err}"
    );
    drop(stim);
    assert_eq!(
        device.finish().bytes,
        concat(&[
            &[STOP],
            &INIT_CH1,
            &[STOP],
            &[0x99, 0x29, 0x40, 0x61, 0x10, 0x1F], // the official second init
            &[STOP],
        ])
    );
}

/// Round trip of one Update (write + ack) on a pty with a device that answers at once; the
/// control step is 100 ms and the ack timeout 50 ms, so p99 must be well inside the timeout.
#[test]
fn update_round_trip_on_a_pty() {
    let (mut stim, device) = rig(vec![], Reply::Ack, 50);
    stim.init(&init_ch1()).unwrap();
    let update = update_ch1();
    let mut us: Vec<u128> = (0..1000)
        .map(|_| {
            let t0 = Instant::now();
            stim.update(&update).unwrap();
            t0.elapsed().as_micros()
        })
        .collect();
    us.sort_unstable();
    let (p50, p99, max) = (us[500], us[990], us[999]);
    println!("update round trip on a pty, 1000 updates: p50 {p50} us, p99 {p99} us, max {max} us");
    assert!(p99 < 50_000, "p99 {p99} us");
    drop(stim);
    let log = device.finish();
    assert_eq!(log.frames.len(), 1 + 1000 + 1);
}

/// A port whose device holds CTS off: what is written queues in the port and nothing is
/// answered; `flowing` later says what the device would receive once CTS comes back.
#[derive(Default)]
struct HeldOff {
    queued: Vec<u8>,
}

impl std::io::Write for HeldOff {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.queued.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl std::io::Read for HeldOff {
    fn read(&mut self, _buf: &mut [u8]) -> io::Result<usize> {
        std::thread::sleep(Duration::from_millis(1));
        Err(io::ErrorKind::TimedOut.into())
    }
}

impl StimPort for HeldOff {
    fn set_timeout(&mut self, _timeout: Duration) -> io::Result<()> {
        Ok(())
    }
    fn discard_input(&mut self) -> io::Result<()> {
        Ok(())
    }
    fn discard_output(&mut self) -> io::Result<()> {
        self.queued.clear();
        Ok(())
    }
}

#[test]
fn the_failure_stop_does_not_queue_behind_stale_updates() {
    let timeouts = Timeouts {
        ack: Duration::from_millis(5),
        write: Duration::from_millis(5),
    };
    let mut stim = RehaStim::new(HeldOff::default(), timeouts);
    // The Init queues up unanswered and times out; the driver sends Stop.
    let err = stim.init(&init_ch1()).unwrap_err();
    assert!(err.to_string().contains("no ack"), "{err}");
    // When CTS comes back the device gets only Stop: the stale Init was dropped before the
    // failure Stop was written, so nothing can follow the Stop.
    let queued = &stim.port.queued;
    assert!(queued.iter().all(|&b| b == STOP), "{queued:02X?}");
    assert!(!queued.is_empty());
}
