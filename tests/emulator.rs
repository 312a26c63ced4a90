//! The emulator end to end: a client opens both pseudo-terminals with `serialport`, exactly as
//! the driver will (115200 8N2, RTS/CTS), sends real ScienceMode bytes and parses the real
//! sensor stream. Every test runs in real time for a few seconds.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;
use std::process::{Command as Process, Stdio};
use std::time::{Duration, Instant};

use serialport::{ClearBuffer, DataBits, FlowControl, Parity, SerialPort, StopBits, TTYPort};
use stimloop::hw::emulator::{Emulator, EmulatorConfig, EmulatorHandle, Fault};
use stimloop::hw::imu::{ImuParser, ImuSample, ParserStats};
use stimloop::hw::sciencemode::{
    Channel, ChannelListInit, ChannelSet, ChannelUpdate, Command, Current, DecodeError, PulseMode,
    PulseWidth, RangeError, Update,
};
use stimloop::model::patient::PatientParams;
use stimloop::profile::Profile;

#[path = "emulator/sensor.rs"]
mod sensor;

const REST_DEG: f64 = 20.0;
const DEMO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/profiles/demo.toml");

/// The vertical arm of a typical patient, starting near its passive rest (about 20 deg: the
/// muscles' passive forces hold it there against gravity).
fn start(faults: &[&str]) -> EmulatorHandle {
    let profile = Profile::load(Path::new(DEMO)).expect("demo profile");
    let mut config = EmulatorConfig::new(profile, PatientParams::typical());
    config.initial_angle_deg = REST_DEG;
    config.faults = faults
        .iter()
        .map(|f| f.parse::<Fault>().expect("fault spec"))
        .collect();
    Emulator::start(config).expect("emulator starts")
}

/// Opens a slave as the driver will, and drops whatever the emulator queued before.
fn open(path: &Path) -> TTYPort {
    let port = serialport::new(path.to_str().expect("utf-8 path"), 115_200)
        .data_bits(DataBits::Eight)
        .parity(Parity::None)
        .stop_bits(StopBits::Two)
        .flow_control(FlowControl::Hardware)
        .timeout(Duration::from_millis(50))
        .open_native()
        .expect("serialport opens the pty slave");
    port.clear(ClearBuffer::All).expect("tcflush");
    port
}

fn send(port: &mut TTYPort, bytes: &[u8]) {
    port.write_all(bytes).expect("write");
    port.flush().expect("flush");
}

/// The next byte within `timeout`, if any.
fn ack_within(port: &mut TTYPort, timeout: Duration) -> Option<u8> {
    port.set_timeout(timeout).expect("timeout");
    let mut b = [0u8];
    match port.read(&mut b) {
        Ok(1) => Some(b[0]),
        _ => None,
    }
}

fn exchange(port: &mut TTYPort, bytes: &[u8]) -> Option<u8> {
    send(port, bytes);
    ack_within(port, Duration::from_millis(200))
}

fn ch1() -> Channel {
    Channel::new(1).expect("channel 1")
}

/// Init for the demo profile's output 1 at 35 Hz.
fn init_35hz() -> Vec<u8> {
    let set = ChannelSet::EMPTY.with(ch1());
    Command::Init(ChannelListInit::at_frequency(35.0, set).expect("35 Hz")).encode()
}

/// Update of output 1 to `current_ma` x `pulse_width_us`, single pulses.
fn update(current_ma: u8, pulse_width_us: u16) -> Vec<u8> {
    let settings = ChannelUpdate {
        mode: PulseMode::Single,
        pulse_width: PulseWidth::from_micros(pulse_width_us).expect("pulse width"),
        current: Current::from_milliamps(current_ma).expect("current"),
    };
    let set = ChannelSet::EMPTY.with(ch1());
    Command::Update(Update::new(set, vec![(ch1(), settings)]).expect("update")).encode()
}

/// Reads the sensor port on a thread until `until` (measured from the emulator's start);
/// returns each sample with its arrival time (s since the emulator started).
fn read_sensor(
    emulator: &EmulatorHandle,
    until_s: f64,
) -> std::thread::JoinHandle<(Vec<(f64, ImuSample)>, ParserStats)> {
    let mut port = open(emulator.sensor_path());
    let started = emulator.started();
    std::thread::spawn(move || {
        let mut parser = ImuParser::new();
        let mut samples = Vec::new();
        let mut buf = [0u8; 256];
        while started.elapsed().as_secs_f64() < until_s {
            if let Ok(n) = port.read(&mut buf) {
                let t = started.elapsed().as_secs_f64();
                samples.extend(parser.push(&buf[..n]).into_iter().map(|s| (t, s)));
            }
        }
        (samples, parser.stats())
    })
}

/// Sleeps until `t_s` after the emulator started.
fn at(emulator: &EmulatorHandle, t_s: f64) {
    let deadline = emulator.started() + Duration::from_secs_f64(t_s);
    if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
        std::thread::sleep(wait);
    }
}

fn angle_deg_near(samples: &[(f64, ImuSample)], t_s: f64) -> f64 {
    samples
        .iter()
        .min_by(|a, b| (a.0 - t_s).abs().total_cmp(&(b.0 - t_s).abs()))
        .map(|(_, s)| s.angle_rad.to_degrees())
        .expect("samples")
}

#[test]
fn serialport_opens_the_slaves_with_the_drivers_settings() {
    let emulator = start(&[]);
    let mut port = open(emulator.stimulator_path());
    // The settings read back from the pty as they were set.
    assert_eq!(port.data_bits().unwrap(), DataBits::Eight);
    assert_eq!(port.parity().unwrap(), Parity::None);
    assert_eq!(port.stop_bits().unwrap(), StopBits::Two);
    assert_eq!(port.flow_control().unwrap(), FlowControl::Hardware);
    assert_eq!(port.baud_rate().unwrap(), 115_200);
    // A pty keeps CRTSCTS in its termios (above) but has no modem lines: setting RTS
    // (TIOCMBIS) and reading CTS (TIOCMGET) fail with ENOTTY, so the driver must not need them.
    let rts = port.write_request_to_send(true);
    let cts = port.read_clear_to_send();
    eprintln!("on a pty: write RTS -> {rts:?}, read CTS -> {cts:?}");
    for e in [rts.err(), cts.err()] {
        assert!(
            e.is_some_and(|e| e.to_string().contains("typewriter")),
            "ENOTTY"
        );
    }
    // Bytes pass both ways unchanged, 8 bits wide (raw mode): stop is acknowledged.
    assert_eq!(exchange(&mut port, &[0xC0]), Some(0x81));
    // A second client cannot take the port while the first has it (exclusive open), and can
    // once it is closed.
    assert!(
        serialport::new(emulator.stimulator_path().to_str().unwrap(), 115_200)
            .open_native()
            .is_err()
    );
    drop(port);
    let mut again = open(emulator.stimulator_path());
    assert_eq!(exchange(&mut again, &[0xC0]), Some(0x81), "reconnect works");
}

#[test]
fn official_test_vectors_get_the_right_acks() {
    let emulator = start(&[]);
    let mut port = open(emulator.stimulator_path());
    let odd = DecodeError::Range(RangeError::Current(55));
    // (bytes, expected ack, expected refusal) from sciencemode1.md.
    let vectors: [(&[u8], u8, Option<DecodeError>); 9] = [
        // single pulse ch3 200 us 120 mA
        (&[0xE2, 0x21, 0x48, 0x78], 0xC1, None),
        // single pulse ch6 221 us 55 mA: checksum right, but odd currents are undocumented.
        (&[0xF9, 0x51, 0x5D, 0x37], 0xC0, Some(odd)),
        // update before any init
        (&[0xBC, 0x01, 0x48, 0x14], 0x40, Some(DecodeError::NoInit)),
        // init M=98 G=7 N=1, channels 1,2,5, low-frequency 5
        (&[0x94, 0x44, 0x62, 0x00, 0x70, 0x62], 0x01, None),
        // init M=31 G=9 N=2, channels 2,3,6,8, low-frequency 2,3
        (&[0x99, 0x29, 0x40, 0x61, 0x10, 0x1F], 0x01, None),
        // its update: framing and checksum right, refused for ch3's 55 mA
        (
            &[
                0xBB, 0x00, 0x64, 0x34, 0x41, 0x48, 0x37, 0x22, 0x2C, 0x48, 0x23, 0x10, 0x5C,
            ],
            0x40,
            Some(odd),
        ),
        // init channel 1, then update channel 1 200 us / 20 mA, both computed by the rules
        (&[0x9C, 0x00, 0x20, 0x00, 0x00, 0x26], 0x01, None),
        (&[0xBC, 0x01, 0x48, 0x14], 0x41, None),
        // stop
        (&[0xC0], 0x81, None),
    ];
    for (bytes, ack, _) in &vectors {
        assert_eq!(exchange(&mut port, bytes), Some(*ack), "{bytes:02X?}");
    }
    // Garbage, then a command: the garbage is unanswered, the command acknowledged.
    send(&mut port, &[0x00, 0x7F, 0x11]);
    assert_eq!(exchange(&mut port, &[0xC0]), Some(0x81));
    let received = emulator.received();
    assert_eq!(received.len(), vectors.len() + 2);
    for ((bytes, ack, refusal), r) in vectors.iter().zip(&received) {
        assert_eq!(&r.raw, bytes, "raw bytes logged");
        assert_eq!(r.ack, Some(*ack));
        assert_eq!(r.decoded.as_ref().err(), refusal.as_ref(), "{bytes:02X?}");
        assert!(r.at_s > 0.0 && r.acked_at_s.unwrap() >= r.at_s);
    }
    assert_eq!(
        received[0].decoded,
        Ok(Command::SinglePulse {
            channel: Channel::new(3).unwrap(),
            pulse_width: PulseWidth::from_micros(200).unwrap(),
            current: Current::from_milliamps(120).unwrap(),
        })
    );
    assert_eq!(received[9].raw, [0x00, 0x7F, 0x11]);
    assert_eq!(received[9].ack, None);
    assert_eq!(emulator.received_since(9), received[9..]);
    let stats = emulator.stats();
    assert_eq!((stats.commands, stats.decode_errors), (7, 4), "{stats:?}");
    assert_eq!(
        (stats.acks_ok, stats.acks_error, stats.unanswered),
        (7, 3, 1)
    );
}

#[test]
fn updates_flex_the_elbow_and_stop_relaxes_it() {
    let emulator = start(&[]);
    let sensor = read_sensor(&emulator, 4.0);
    let mut port = open(emulator.stimulator_path());
    at(&emulator, 0.5);
    assert_eq!(exchange(&mut port, &init_35hz()), Some(0x01));
    // Level 18 of the demo profile (46 mA x 285 us) every 100 ms for 2 s.
    for k in 0..20 {
        at(&emulator, 0.5 + 0.1 * f64::from(k));
        assert_eq!(exchange(&mut port, &update(46, 285)), Some(0x41));
    }
    at(&emulator, 2.5);
    assert_eq!(exchange(&mut port, &[0xC0]), Some(0x81));
    let (samples, stats) = sensor.join().unwrap();
    let span = samples.last().unwrap().0 - samples.first().unwrap().0;
    let rate_hz = (samples.len() - 1) as f64 / span;
    assert!(rate_hz >= 50.0, "{rate_hz} Hz");
    assert_eq!(
        (stats.bad_checksums, stats.lost_packets),
        (0, 0),
        "{stats:?}"
    );
    assert!(samples.iter().all(|(_, s)| s.flags.calibrated()));
    let rest = angle_deg_near(&samples, 0.45);
    let flexed = angle_deg_near(&samples, 2.5);
    let relaxed = angle_deg_near(&samples, 3.9);
    eprintln!(
        "rest {rest:.1} deg, flexed {flexed:.1} deg, relaxed {relaxed:.1} deg, {rate_hz:.1} Hz"
    );
    assert!((rest - REST_DEG).abs() < 3.0, "stays at rest: {rest}");
    assert!(
        flexed - rest > 20.0,
        "stimulation flexes: {rest} -> {flexed}"
    );
    assert!(
        flexed - relaxed > 15.0,
        "stop relaxes: {flexed} -> {relaxed}"
    );
    assert!((emulator.elbow_deg() - relaxed).abs() < 3.0);
}

#[test]
fn stimulator_faults_show_at_their_times() {
    let emulator = start(&["nak@0.5:0.5", "no-answer@1.5:0.5", "slow-answer=80@2.5:0.5"]);
    let mut port = open(emulator.stimulator_path());
    let mut seen = Vec::new();
    let mut t = 0.1;
    while t < 3.4 {
        at(&emulator, t);
        let sent_s = emulator.started().elapsed().as_secs_f64();
        send(&mut port, &[0xC0]);
        let ack = ack_within(&mut port, Duration::from_millis(50));
        // A late ack still arrives: wait for it so it is not taken for the next command's.
        let late = match ack {
            None => ack_within(&mut port, Duration::from_millis(100)),
            Some(_) => None,
        };
        seen.push((sent_s, ack, late));
        t += 0.1;
    }
    let near_edge = |s: f64| {
        [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
            .iter()
            .any(|e| (s - e).abs() < 0.03)
    };
    for &(s, ack, late) in seen.iter().filter(|(s, ..)| !near_edge(*s)) {
        let expected = match s {
            s if (0.5..1.0).contains(&s) => (Some(0x80), None), // nak: stop refused
            s if (1.5..2.0).contains(&s) => (None, None),       // no answer at all
            s if (2.5..3.0).contains(&s) => (None, Some(0x81)), // ack after 80 ms
            _ => (Some(0x81), None),
        };
        assert_eq!((ack, late), expected, "stop sent at {s:.3} s");
    }
    // The deaf stimulator still logs what arrived, unapplied and unanswered.
    let deaf: Vec<_> = emulator
        .received()
        .into_iter()
        .filter(|r| (1.55..1.95).contains(&r.at_s))
        .collect();
    assert!(deaf.len() >= 2 && deaf.iter().all(|r| !r.applied && r.ack.is_none()));
    let slow = emulator
        .received()
        .into_iter()
        .find(|r| (2.55..2.95).contains(&r.at_s))
        .unwrap();
    let delay_ms = 1000.0 * (slow.acked_at_s.unwrap() - slow.at_s);
    assert!((79.0..130.0).contains(&delay_ms), "{delay_ms} ms");
}

#[test]
fn electrode_off_recruits_nothing_until_it_is_back() {
    let emulator = start(&["electrode-off@0:1.5"]);
    let sensor = read_sensor(&emulator, 3.0);
    let mut port = open(emulator.stimulator_path());
    assert_eq!(exchange(&mut port, &init_35hz()), Some(0x01));
    for k in 0..29 {
        at(&emulator, 0.1 * f64::from(k));
        assert_eq!(
            exchange(&mut port, &update(46, 285)),
            Some(0x41),
            "acked all along"
        );
    }
    let (samples, _) = sensor.join().unwrap();
    let start = angle_deg_near(&samples, 0.1);
    let off = angle_deg_near(&samples, 1.5);
    let back = angle_deg_near(&samples, 2.95);
    eprintln!("electrode off: {start:.1} -> {off:.1} deg; back on: {back:.1} deg");
    assert!(
        (off - start).abs() < 1.0,
        "no rise while off: {start} -> {off}"
    );
    assert!(back - off > 15.0, "rises once back: {off} -> {back}");
}

#[test]
fn sensor_faults_show_at_their_times() {
    let emulator = start(&["sensor-silent@0.5:0.5", "sensor-garbage@1.5:0.5"]);
    let (samples, stats) = read_sensor(&emulator, 2.5).join().unwrap();
    let count = |a: f64, b: f64| samples.iter().filter(|(t, _)| (a..b).contains(t)).count();
    assert!(count(0.1, 0.45) >= 17, "{}", count(0.1, 0.45));
    assert_eq!(count(0.55, 0.95), 0, "silent");
    assert!(count(1.05, 1.45) >= 20);
    assert_eq!(count(1.55, 1.95), 0, "garbage holds no valid sample");
    assert!(count(2.05, 2.45) >= 20);
    // Silence and garbage show as lost sequence numbers; the garbage as bad checksums and
    // skipped bytes.
    assert!((80..=120).contains(&stats.lost_packets), "{stats:?}");
    assert!(stats.bad_checksums >= 40, "{stats:?}");
    assert!(stats.skipped_bytes > 0, "{stats:?}");
    assert!(emulator.stats().sensor_garbage_bytes >= 600);
}

/// A failing test must not leave `stimloop emulate` running.
struct KillOnDrop(std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

#[test]
fn cli_prints_two_paths_that_work_and_a_summary() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("received.csv");
    let mut child = Process::new(env!("CARGO_BIN_EXE_stimloop"))
        .args([
            "emulate",
            "--profile",
            DEMO,
            "--seed",
            "3",
            "--fault",
            "nak@30",
        ])
        .arg("--log")
        .arg(&log)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut child = KillOnDrop(child);
    let mut line = |prefix: &str| {
        let mut l = String::new();
        stdout.read_line(&mut l).unwrap();
        l.trim()
            .strip_prefix(prefix)
            .map(str::to_owned)
            .unwrap_or_else(|| panic!("{l}"))
    };
    let stimulator = line("stimulator: ");
    let sensor = line("sensor: ");
    assert!(Path::new(&stimulator).exists() && Path::new(&sensor).exists());
    assert_ne!(stimulator, sensor);
    let mut port = open(Path::new(&stimulator));
    assert_eq!(exchange(&mut port, &[0xC0]), Some(0x81));
    drop(port);
    let (samples, _) = {
        let mut port = open(Path::new(&sensor));
        port.set_timeout(Duration::from_millis(500)).unwrap();
        let mut parser = ImuParser::new();
        let mut buf = [0u8; 64];
        let mut got = Vec::new();
        while got.len() < 5 {
            let n = port.read(&mut buf).unwrap();
            got.extend(parser.push(&buf[..n]));
        }
        (got, ())
    };
    assert!(samples.len() >= 5);
    // SAFETY: signalling the child this test started, by its id.
    assert_eq!(unsafe { libc::kill(child.0.id() as i32, libc::SIGTERM) }, 0);
    let mut rest = String::new();
    stdout.read_to_string(&mut rest).unwrap();
    assert!(child.0.wait().unwrap().success());
    assert!(
        rest.contains("received 1 commands (init 0, update 0, stop 1"),
        "{rest}"
    );
    assert!(rest.contains("outputs at exit: off"), "{rest}");
    let mut reader = csv::Reader::from_path(&log).unwrap();
    let rows: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 1);
    assert_eq!(
        (&rows[0][1], &rows[0][3], &rows[0][4]),
        ("C0", "true", "81")
    );
}

/// Runs `stimloop emulate` with `args`; returns the stimulator's path, the child and the rest of
/// its stdout.
fn cli(args: &[&str]) -> (String, KillOnDrop, BufReader<std::process::ChildStdout>) {
    let mut child = Process::new(env!("CARGO_BIN_EXE_stimloop"))
        .args(["emulate", "--profile", DEMO])
        .args(args)
        .stdout(Stdio::piped())
        .spawn()
        .expect("stimloop emulate starts");
    let mut stdout = BufReader::new(child.stdout.take().expect("stdout"));
    let child = KillOnDrop(child);
    let mut l = String::new();
    stdout.read_line(&mut l).expect("a line");
    let stimulator = l
        .trim()
        .strip_prefix("stimulator: ")
        .unwrap_or_else(|| panic!("{l}"))
        .to_owned();
    (stimulator, child, stdout)
}

#[test]
fn cli_says_the_outputs_were_left_on() {
    let (stimulator, mut child, mut stdout) =
        cli(&["--fault", "sensor-frozen@1", "--fault", "sensor-fault@2:1"]);
    let mut port = open(Path::new(&stimulator));
    assert_eq!(exchange(&mut port, &init_35hz()), Some(0x01));
    assert_eq!(exchange(&mut port, &update(20, 200)), Some(0x41));
    // SAFETY: signalling the child this test started, by its id.
    assert_eq!(unsafe { libc::kill(child.0.id() as i32, libc::SIGTERM) }, 0);
    let mut rest = String::new();
    stdout.read_to_string(&mut rest).unwrap();
    assert!(child.0.wait().unwrap().success());
    assert!(
        rest.contains("outputs at exit: ON (channel 1 at 20 mA / 200 us)"),
        "{rest}"
    );
}

#[test]
fn cli_refuses_bad_fault_specs() {
    let out = Process::new(env!("CARGO_BIN_EXE_stimloop"))
        .args(["emulate", "--profile", DEMO, "--fault", "slow-answer@3"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("slow-answer needs a delay"), "{stderr}");
    let out = Process::new(env!("CARGO_BIN_EXE_stimloop"))
        .args(["emulate", "--profile", DEMO, "--fault", "sensor-stuck@3"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("unknown kind `sensor-stuck`") && stderr.contains("sensor-frozen"),
        "{stderr}"
    );
}
