//! The bike on the hardware path: a cycling session drives the RehaStim 1 driver and reads the
//! sensor in crank mode over real pseudo-terminals, against the emulator pedalling a simulated
//! cyclist. A sensor in the other mode is refused before any pulse, and every end is a Stop on
//! the wire.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] functions

use std::path::Path;

use stimloop::hw::emulator::{Emulator, EmulatorConfig, ReceivedCommand};
use stimloop::hw::sciencemode::Command;
use stimloop::model::patient::PatientSpec;
use stimloop::profile::Profile;
use stimloop::session::clock::Pace;
use stimloop::session::events::{EndReason, SessionEvent};
use stimloop::session::hardware::open_rig;
use stimloop::session::runner::{
    ControllerChoice, RigChoice, SessionConfig, SessionHandle, TaskChoice,
};
use stimloop::task::builtin::TaskName;

fn demo_cyclist() -> Profile {
    Profile::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/demo-cycling.toml"))
        .unwrap()
}

struct Run {
    events: Vec<SessionEvent>,
    received: Vec<ReceivedCommand>,
    reason: EndReason,
    stimulating_after: bool,
}

/// A real-time session of `profile` for `episode_s` against an emulator of `emulated`.
fn ride(profile: Profile, emulated: Profile, episode_s: f64) -> Run {
    ride_with_faults(profile, emulated, episode_s, &[])
}

/// As [`ride`], with the emulator's `faults` (`KIND@AT[:DURATION]`).
fn ride_with_faults(profile: Profile, emulated: Profile, episode_s: f64, faults: &[&str]) -> Run {
    let patient = PatientSpec::typical(emulated.plant);
    let mut config = EmulatorConfig::new(emulated, patient);
    config.faults = faults.iter().map(|f| f.parse().unwrap()).collect();
    let emulator = Emulator::start(config).unwrap();
    let rig = open_rig(&profile, emulator.stimulator_path(), emulator.sensor_path()).unwrap();
    let task = TaskChoice::Builtin(TaskName::default_for(profile.plant));
    let mut config = SessionConfig::new(profile, ControllerChoice::Pid, task);
    (config.episodes, config.episode_s) = (1, episode_s);
    config.pace = Pace::RealTime;
    let session = SessionHandle::spawn(config, RigChoice::Other(rig), || {}).unwrap();
    let events: Vec<SessionEvent> = session.events().iter().collect();
    let reason = session.join().unwrap().reason;
    // Let a last frame reach the emulator's log.
    std::thread::sleep(std::time::Duration::from_millis(100));
    Run {
        events,
        received: emulator.received(),
        reason,
        stimulating_after: emulator.stimulating(),
    }
}

fn commands(run: &Run) -> Vec<&Command> {
    run.received
        .iter()
        .filter_map(|r| r.decoded.as_ref().ok())
        .collect()
}

/// Every pulse on the wire is off or an allowed pulse of its channel's table, and the last
/// command is a Stop.
fn assert_in_profile_and_stopped(run: &Run, profile: &Profile) {
    let cmds = commands(run);
    for c in &cmds {
        let Command::Update(u) = c else { continue };
        for (output, p) in u.entries() {
            let pulse = (p.current.milliamps(), p.pulse_width.micros());
            if pulse == (0, 0) {
                continue;
            }
            let channel = profile
                .channels
                .iter()
                .position(|c| c.stimulator_channel == output.number())
                .unwrap();
            let allowed = profile.allowed_pulses(channel);
            assert!(
                allowed
                    .iter()
                    .any(|a| a.current_ma == pulse.0 && a.pulse_width_us.contains(&pulse.1)),
                "{pulse:?} on output {} is not a pulse of the profile",
                output.number()
            );
        }
    }
    assert!(matches!(cmds.last(), Some(Command::Stop)), "{cmds:?}");
    assert!(!run.stimulating_after);
}

#[test]
fn an_emulated_ride_pedals_through_the_crank_sensor_and_ends_with_stop() {
    let profile = demo_cyclist();
    let run = ride(profile.clone(), profile.clone(), 8.0);
    assert_eq!(run.reason, EndReason::Completed);
    assert_in_profile_and_stopped(&run, &profile);
    let steps: Vec<(f64, f64)> = run
        .events
        .iter()
        .filter_map(|e| match e {
            SessionEvent::Step(s) => Some((s.angle_deg, s.velocity_deg_s / 6.0)),
            _ => None,
        })
        .collect();
    assert_eq!(steps.len(), 80);
    // The crank sensor's angle: 0..360 deg, and the crank went round.
    assert!(steps.iter().all(|(deg, _)| (0.0..360.0).contains(deg)));
    let late_rpm = steps[60..].iter().map(|s| s.1).sum::<f64>() / 20.0;
    assert!(late_rpm > 12.0, "the crank turned at {late_rpm:.1} rpm");
    // Several muscles took turns: de Sousa's pattern on the wire.
    let outputs: std::collections::BTreeSet<u8> = commands(&run)
        .iter()
        .filter_map(|c| match c {
            Command::Update(u) => Some(u.entries()),
            _ => None,
        })
        .flatten()
        .filter(|(_, p)| p.current.milliamps() > 0)
        .map(|(ch, _)| ch.number())
        .collect();
    assert!(outputs.len() >= 4, "stimulated outputs {outputs:?}");
}

#[test]
fn a_sensor_in_the_other_mode_is_refused_before_any_pulse() {
    for (profile, emulated, needed) in [
        (demo_cyclist(), Profile::demo(), "crank mode"),
        (Profile::demo(), demo_cyclist(), "elbow mode"),
    ] {
        let run = ride(profile.clone(), emulated, 2.0);
        let EndReason::Safety(why) = &run.reason else {
            panic!("{:?}", run.reason)
        };
        assert!(why.contains(needed), "{why}");
        let cmds = commands(&run);
        assert!(
            !cmds
                .iter()
                .any(|c| matches!(c, Command::Update(_) | Command::Init(_))),
            "{cmds:?}"
        );
        // The session still ends with a Stop on the wire.
        assert!(matches!(cmds.last(), Some(Command::Stop)), "{cmds:?}");
        assert!(!run.stimulating_after);
    }
}

/// The gate's stop reason of a run that ended on it.
fn safety_reason(run: &Run) -> &str {
    match &run.reason {
        EndReason::Safety(why) => why,
        other => panic!("{other:?}"),
    }
}

/// A sensor fault mid-ride and a crank turning faster than the profile allows both stop
/// stimulation, with a Stop on the wire.
#[test]
fn a_sensor_fault_and_a_crank_too_fast_stop_the_ride() {
    let profile = demo_cyclist();
    let run = ride_with_faults(profile.clone(), profile.clone(), 6.0, &["sensor-fault@2"]);
    assert!(
        safety_reason(&run).contains("the sensor reports a fault"),
        "{:?}",
        run.reason
    );
    assert_in_profile_and_stopped(&run, &profile);

    // The cadence task asks 20 rpm and more: a 15 rpm limit is crossed.
    let mut slow = profile.clone();
    slow.limits.max_cadence_rpm = 15.0;
    let run = ride(slow.clone(), profile, 10.0);
    assert!(
        safety_reason(&run).contains("above the profile's maximum"),
        "{:?}",
        run.reason
    );
    assert_in_profile_and_stopped(&run, &slow);
}
