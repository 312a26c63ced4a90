//! The safety property on the wire: for a million random controller outputs (out of range, not
//! numbers, wrong channel counts), sensor faults (stale, missing, elbow out of range),
//! emergency stops and stimulator faults (NAK, no answer), no pulse outside the profile reaches
//! the stimulator. Checked on what the emulated RehaStim decodes from the driver's bytes and
//! applies: every output is off, one of the channel's table levels up to max_level, or (the demo
//! profile has pulse-width resolution) a level's current with a wider pulse whose charge stays
//! below the next level's; and no output rises by more than max_rise_per_step levels, counted
//! fractionally, from one update to the next.
//!
//! The bytes go from the real driver (src/hw/rehastim.rs) through the real rig (src/hw/rig.rs)
//! into the emulator's device logic (src/hw/emulator) in memory: a pseudo-terminal would make a
//! million steps take hours; tests/hardware_session.rs covers the same path over ptys.
//!
//! The second property runs the session loop itself (src/session/runner.rs) over the same wire
//! for a million steps: sessions of several episodes with rests, pauses and resumes sent from
//! another thread, sensor faults (stale, not a number, not calibrated, faulty, frozen, degraded,
//! out of range) and stimulator faults. The device starts every output from level 0 after each
//! Init and Stop, so a ramp that did not restart after a rest or a pause fails here.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] functions

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use stimloop::closed_loop::Clock;
use stimloop::closed_loop::rig::{ElbowSample, Rig, RigFault};
use stimloop::closed_loop::simulated::SimulatedRig;
use stimloop::hw::emulator::{Fault, FaultKind, Stimulator};
use stimloop::hw::rehastim::{RehaStim, StimPort, Timeouts};
use stimloop::hw::rig::HardwareRig;
use stimloop::hw::sciencemode::{Channel, Command};
use stimloop::hw::sensor_port::SensorPort;
use stimloop::model::patient::{PatientParams, SimulatedPatient, rest_angle};
use stimloop::profile::Profile;
use stimloop::safety::{SafetyGate, SensorReading, StopReason};
use stimloop::session::clock::Pace;
use stimloop::session::events::SessionEvent;
use stimloop::session::runner::{
    ControllerChoice, RigChoice, SessionConfig, SessionHandle, TaskChoice,
};
use stimloop::task::builtin::TaskName;
use stimloop::units::Stimulus;
use stimloop::units::{MuscleGroup, Plant};

/// The emulated device's side of the wire, and what it saw.
struct Device {
    stimulator: Stimulator,
    acks: VecDeque<u8>,
    fault: Option<FaultKind>,
    /// Level in force per output (0 = off), from the table.
    /// Each channel's delivered level, fractional with pulse-width resolution.
    levels: Vec<f64>,
    updates_applied: usize,
    stops_applied: usize,
}

#[derive(Clone)]
struct Wire(Arc<Mutex<Device>>);

impl Write for Wire {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let mut d = self.0.lock().unwrap();
        let faults: Vec<Fault> = d
            .fault
            .map(|kind| Fault {
                kind,
                at_s: 0.0,
                duration_s: None,
            })
            .into_iter()
            .collect();
        d.stimulator.push(buf);
        while let Some(outcome) = d.stimulator.next(0.0, &faults) {
            if outcome.applied {
                check_applied(&mut d, &outcome.decoded.unwrap());
            }
            if let Some(ack) = outcome.ack {
                d.acks.push_back(ack);
            }
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl Read for Wire {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        match self.0.lock().unwrap().acks.pop_front() {
            Some(b) if !buf.is_empty() => {
                buf[0] = b;
                Ok(1)
            }
            _ => Err(io::Error::from(io::ErrorKind::TimedOut)),
        }
    }
}

impl StimPort for Wire {
    fn set_timeout(&mut self, _timeout: Duration) -> io::Result<()> {
        Ok(())
    }
    fn discard_input(&mut self) -> io::Result<()> {
        self.0.lock().unwrap().acks.clear();
        Ok(())
    }
    fn discard_output(&mut self) -> io::Result<()> {
        // Every write reaches the device at once: nothing is ever queued.
        Ok(())
    }
}

fn profile() -> Profile {
    Profile::demo()
}

/// The device state after an applied command must be within the profile.
fn check_applied(d: &mut Device, cmd: &Command) {
    let p = profile();
    match cmd {
        Command::Init(_) | Command::Stop => {
            d.levels.iter_mut().for_each(|l| *l = 0.0);
            d.stops_applied += usize::from(matches!(cmd, Command::Stop));
        }
        Command::Update(_) => d.updates_applied += 1,
        Command::SinglePulse { .. } => panic!("a single pulse reached the device"),
    }
    for (c, channel) in p.channels.iter().enumerate() {
        let output = Channel::new(channel.stimulator_channel).unwrap();
        let level = match d.stimulator.output(output) {
            None => 0.0,
            Some(u) if u.current.milliamps() == 0 && u.pulse_width.micros() == 0 => 0.0,
            Some(u) => {
                let pulse = (u.current.milliamps(), u.pulse_width.micros());
                assert!(
                    u.current.milliamps() <= p.limits.max_current_ma
                        && u.pulse_width.micros() <= p.limits.max_pulse_width_us,
                    "{pulse:?} breaks the limits"
                );
                position_in_table(&channel.levels, p.limits.max_level, pulse)
                    .unwrap_or_else(|| panic!("{pulse:?} is not a pulse of the profile's table"))
            }
        };
        assert!(
            level <= d.levels[c] + f64::from(p.limits.max_rise_per_step) + 1e-9,
            "output rose from level {} to {level}",
            d.levels[c]
        );
        d.levels[c] = level;
    }
}

/// Where a pulse sits in the table, in levels: a level's own pulse, or (pulse-width resolution)
/// a level's current with a wider pulse whose charge lies below the next level's, as level +
/// the fraction of the way to the next level's charge. None for any other pulse.
fn position_in_table(
    table: &[stimloop::units::Intensity],
    max_level: u8,
    (current, width): (u8, u16),
) -> Option<f64> {
    let charge = |ma: u8, us: u16| f64::from(ma) * f64::from(us);
    let usable = &table[..usize::from(max_level)];
    usable.iter().enumerate().find_map(|(i, l)| {
        let own = charge(l.current_ma, l.pulse_width_us);
        let level = i as f64 + 1.0;
        if (l.current_ma, l.pulse_width_us) == (current, width) {
            return Some(level);
        }
        let next = usable.get(i + 1)?;
        let above = charge(next.current_ma, next.pulse_width_us);
        let q = charge(current, width);
        (current == l.current_ma && width > l.pulse_width_us && q < above)
            .then(|| level + (q - own) / (above - own))
    })
}

fn random_outputs(rng: &mut impl Rng, channels: usize) -> Vec<f64> {
    let n = if rng.random_bool(0.01) {
        rng.random_range(0..4)
    } else {
        channels
    };
    (0..n)
        .map(|_| match rng.random_range(0..100) {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => -f64::INFINITY,
            3..=20 => rng.random_range(-2.0..3.0),
            _ => rng.random_range(0.0..1.0),
        })
        .collect()
}

fn random_sensor(rng: &mut impl Rng) -> Option<SensorReading> {
    let fine = SensorReading::healthy(rng.random_range(0.0..120.0), rng.random_range(0..300));
    match rng.random_range(0..100) {
        0..=1 => None,
        2..=4 => Some(SensorReading::healthy(40.0, rng.random_range(301..5000))),
        5..=7 => Some(SensorReading::healthy(rng.random_range(-90.0..250.0), 5)),
        8 => Some(SensorReading::healthy(f64::NAN, 5)),
        9 => Some(SensorReading {
            fault: true,
            ..fine
        }),
        10 => Some(SensorReading {
            calibrated: false,
            ..fine
        }),
        11 => Some(SensorReading {
            unchanged_ms: rng.random_range(301..5000),
            ..fine
        }),
        12 => Some(SensorReading {
            degraded_ms: rng.random_range(301..5000),
            ..fine
        }),
        _ => Some(fine),
    }
}

/// A device with every output off, nothing received yet.
fn new_device() -> Arc<Mutex<Device>> {
    Arc::new(Mutex::new(Device {
        stimulator: Stimulator::new(),
        acks: VecDeque::new(),
        fault: None,
        levels: vec![0.0; profile().channels.len()],
        updates_applied: 0,
        stops_applied: 0,
    }))
}

#[test]
fn a_million_random_steps_put_no_out_of_profile_pulse_on_the_wire() {
    let mut rng = ChaCha8Rng::seed_from_u64(20261213);
    let device = new_device();
    // A sensor port that never sends: the gate gets its readings from the test.
    let (sensor_reader, _sensor_writer) = std::io::pipe().unwrap();
    let timeouts = Timeouts {
        ack: Duration::from_micros(200),
        write: Duration::from_millis(10),
    };
    let stim = RehaStim::new(Wire(device.clone()), timeouts);
    let mut rig =
        HardwareRig::new(&profile(), stim, SensorPort::spawn(sensor_reader).unwrap()).unwrap();
    let mut gate = SafetyGate::new(profile());
    let channels = profile().channels.len();
    let (mut stops, mut faults_seen) = (0usize, 0usize);
    let mut fault_left = 0u32;
    let mut started = rig.start().is_ok();
    for _ in 0..1_000_000 {
        // Stimulator faults come and go in bursts.
        if fault_left == 0 {
            let kind = match rng.random_range(0..1000) {
                0..=2 => Some(FaultKind::Nak),
                3 => Some(FaultKind::NoAnswer),
                _ => None,
            };
            fault_left = if kind.is_some() {
                rng.random_range(1..20)
            } else {
                1
            };
            device.lock().unwrap().fault = kind;
        }
        fault_left -= 1;
        if rng.random_bool(0.0005) {
            gate.emergency_stop().press();
        }
        let outputs = random_outputs(&mut rng, channels);
        let decision = gate.step(&outputs, random_sensor(&mut rng), 0.1);
        let failed = if decision.stopped {
            stops += 1;
            true
        } else if !started {
            true
        } else {
            rig.apply(&decision.stimulus, 0.1).is_err()
        };
        if failed {
            faults_seen += usize::from(!decision.stopped);
            if !decision.stopped {
                gate.stop(StopReason::Stimulator("test".into()));
            }
            let _ = rig.stop();
            // The clinician re-arms and the next episode starts.
            gate.rearm();
            started = rig.start().is_ok();
        }
    }
    let d = device.lock().unwrap();
    println!(
        "1e6 steps: {} updates and {} stops applied by the device, {stops} gate stops, {faults_seen} stimulator faults",
        d.updates_applied, d.stops_applied
    );
    // The run exercised both worlds: plenty of stimulation and plenty of stops.
    assert!(d.updates_applied > 300_000, "{}", d.updates_applied);
    assert!(stops > 10_000 && faults_seen > 100 && d.stops_applied > 10_000);
}

/// The real hardware rig on the in-memory wire, its elbow read from a simulated patient that
/// the delivered pulses move, with sensor faults injected into the samples.
struct WireRig {
    hardware: HardwareRig<Wire>,
    patient: SimulatedRig,
    device: Arc<Mutex<Device>>,
    rng: ChaCha8Rng,
}

impl Rig for WireRig {
    fn channels(&self) -> &[MuscleGroup] {
        self.hardware.channels()
    }
    fn start(&mut self) -> Result<(), RigFault> {
        self.hardware.start()
    }
    fn sample(&mut self) -> Option<ElbowSample> {
        let mut s = self.patient.sample()?;
        let r = &mut self.rng;
        match r.random_range(0..20_000) {
            0 => s.received -= Duration::from_millis(r.random_range(301..3000)),
            1 => s.angle_deg = f64::NAN,
            2 => s.calibrated = false,
            3 => s.fault = true,
            4 => s.unchanged_since -= Duration::from_millis(r.random_range(301..3000)),
            5 => s.degraded_since = Some(s.received - Duration::from_millis(400)),
            6 => s.angle_deg = r.random_range(121.0..200.0),
            7 => return None,
            _ => {}
        }
        Some(s)
    }
    fn use_clock(&mut self, clock: &Clock) {
        self.patient.use_clock(clock);
    }
    fn apply(&mut self, pulses: &[Stimulus], period_s: f64) -> Result<(), RigFault> {
        // Stimulator faults come and go.
        let fault = match self.rng.random_range(0..30_000) {
            0 => Some(FaultKind::Nak),
            1 => Some(FaultKind::NoAnswer),
            _ => None,
        };
        self.device.lock().unwrap().fault = fault;
        self.hardware.apply(pulses, period_s)?;
        self.patient.apply(pulses, period_s)
    }
    fn idle(&mut self, period_s: f64) {
        self.patient.idle(period_s);
    }
    fn stop(&mut self) -> Result<(), RigFault> {
        self.device.lock().unwrap().fault = None;
        self.hardware.stop()
    }
}

#[test]
fn a_million_session_loop_steps_with_rests_pauses_and_faults_stay_in_profile() {
    let mut rng = ChaCha8Rng::seed_from_u64(20261215);
    let device = new_device();
    let timeouts = Timeouts {
        ack: Duration::from_micros(200),
        write: Duration::from_millis(10),
    };
    let tasks = [TaskName::Random, TaskName::Periodic, TaskName::Ramps];
    let (mut steps, mut sessions, mut stopped_early, mut pauses) = (0usize, 0usize, 0usize, 0usize);
    while steps < 1_000_000 {
        let (sensor_reader, _sensor_writer) = std::io::pipe().unwrap();
        let stim = RehaStim::new(Wire(device.clone()), timeouts);
        let hardware =
            HardwareRig::new(&profile(), stim, SensorPort::spawn(sensor_reader).unwrap()).unwrap();
        let start_deg = rng.random_range(10.0..60.0f64);
        let patient = SimulatedPatient::new(
            Plant::VerticalArm,
            PatientParams::typical(),
            start_deg.to_radians().max(rest_angle(Plant::VerticalArm)),
            true,
        );
        let rig = WireRig {
            hardware,
            patient: SimulatedRig::new(patient, Clock::Wall),
            device: device.clone(),
            rng: ChaCha8Rng::seed_from_u64(rng.next_u64()),
        };
        let task = tasks[rng.random_range(0..tasks.len())];
        let mut config =
            SessionConfig::new(profile(), ControllerChoice::Pid, TaskChoice::Builtin(task));
        config.episodes = rng.random_range(1..5);
        config.episode_s = rng.random_range(5.0..120.0);
        config.rest_s = rng.random_range(0.5..10.0);
        config.pace = Pace::AsFastAsPossible;
        config.seed = rng.next_u64();
        let session = SessionHandle::spawn(config, RigChoice::Other(Box::new(rig)), || {}).unwrap();
        // The clinician pauses and resumes now and then, from another thread.
        let pausing = rng.random_bool(0.3);
        let mut ended = None;
        let mut seen = 0usize;
        for event in session.events() {
            match &event {
                SessionEvent::Step(_) => {
                    seen += 1;
                    if pausing && seen.is_multiple_of(997) {
                        session.pause();
                        pauses += 1;
                        session.resume();
                    }
                }
                SessionEvent::Ended { reason, .. } => ended = Some(reason.clone()),
                _ => {}
            }
        }
        session.join().unwrap();
        steps += seen;
        sessions += 1;
        stopped_early += usize::from(!matches!(
            ended,
            Some(stimloop::session::events::EndReason::Completed)
        ));
    }
    let d = device.lock().unwrap();
    println!(
        "{steps} session steps in {sessions} sessions ({stopped_early} stopped by a fault, {pauses} pauses): {} updates and {} stops applied by the device",
        d.updates_applied, d.stops_applied
    );
    // Both worlds were exercised: long sessions that completed and many that a fault ended.
    assert!(d.updates_applied > 500_000, "{}", d.updates_applied);
    assert!(stopped_early > 10 && sessions - stopped_early > 10);
}
