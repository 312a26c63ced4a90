//! Closed loop on the simulated patient: the PID tracks, fatigue shows, runs are deterministic.

use rand::SeedableRng;
use stimloop::closed_loop::episode::simulated_episode;
use stimloop::closed_loop::{Controller, Target};
use stimloop::control::pid::Pid;
use stimloop::model::patient::{PatientParams, SimulatedPatient, rest_angle};
use stimloop::task::builtin::TaskName;
use stimloop::task::episode::EpisodeLog;
use stimloop::units::Observation;
use stimloop::units::PidGains;
use stimloop::units::Plant;

/// Stimulates nothing: the floor any controller must beat.
struct Off(usize);

impl Controller for Off {
    fn name(&self) -> &str {
        "off"
    }
    fn reset(&mut self) {}
    fn act(&mut self, _: &Observation, _: &Target) -> Vec<f64> {
        vec![0.0; self.0]
    }
}

fn run(plant: Plant, task: TaskName, seed: u64, controller: &mut dyn Controller) -> EpisodeLog {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let params = PatientParams::sample(&mut rng);
    let trajectory = task.trajectory(plant, &mut rng);
    let q0 = if plant == Plant::VerticalArm {
        0.0
    } else {
        1.0
    };
    let patient = SimulatedPatient::new(plant, params, q0, true);
    simulated_episode(patient, None, controller, &trajectory).expect("simulated limb never faults")
}

#[test]
fn pid_tracks_far_better_than_no_stimulation() {
    for (plant, task) in [
        (Plant::VerticalArm, TaskName::Periodic),
        (Plant::VerticalArm, TaskName::Ramps),
        (Plant::HorizontalArm, TaskName::Random),
    ] {
        let channels = plant.channels().len();
        let mut pid = Pid::new(PidGains::tuned(plant), channels);
        let pid_rmse = run(plant, task, 11, &mut pid).metrics().rmse_deg;
        let off_rmse = run(plant, task, 11, &mut Off(channels)).metrics().rmse_deg;
        println!("{plant} {task:?}: pid {pid_rmse:.2} deg, off {off_rmse:.2} deg");
        assert!(
            pid_rmse < 0.35 * off_rmse,
            "{plant} {task:?}: pid {pid_rmse} vs off {off_rmse}"
        );
        assert!(pid_rmse < 12.0, "{plant} {task:?}: {pid_rmse}");
    }
}

#[test]
fn fatigue_lowers_capacity_and_the_pid_stimulates_harder() {
    let mut pid = Pid::new(PidGains::tuned(Plant::VerticalArm), 1);
    let log = run(Plant::VerticalArm, TaskName::Periodic, 5, &mut pid);
    let capacity: Vec<f64> = log
        .records
        .iter()
        .map(|r| 1.0 - r.true_fatigue.as_ref().expect("sim")[0])
        .collect();
    assert!(
        capacity[capacity.len() - 1] < capacity[0] - 0.05,
        "{} -> {}",
        capacity[0],
        capacity[capacity.len() - 1]
    );
    // Mean stimulation while holding 70 deg: the first hold against the last.
    let mean_stim = |from: f64, to: f64| {
        let v: Vec<f64> = log
            .records
            .iter()
            .filter(|r| r.time_s() > from && r.time_s() <= to)
            .map(|r| r.stimulus[0].fraction())
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    assert!(mean_stim(163.0, 170.0) > 1.05 * mean_stim(3.0, 10.0));
}

#[test]
fn a_seed_fixes_the_whole_run() {
    let mut a = Pid::new(PidGains::tuned(Plant::HorizontalArm), 2);
    let mut b = Pid::new(PidGains::tuned(Plant::HorizontalArm), 2);
    assert_eq!(
        run(Plant::HorizontalArm, TaskName::Random, 9, &mut a),
        run(Plant::HorizontalArm, TaskName::Random, 9, &mut b)
    );
}

/// The oracle plans on a copy of the simulated patient behind a copy of the gate: its copy never
/// drifts from the patient, the gate never stops it, and its plan (its PID's own among the
/// candidates) tracks better than its PID, continuously and through the demo profile, and on the
/// horizontal arm's pair never drives both muscles at once.
#[test]
fn the_oracles_copy_stays_the_patient_and_its_plans_beat_its_pid() {
    use stimloop::control::oracle::{Oracle, Planning};
    use stimloop::profile::Profile;
    use stimloop::session::controller::pid_gains;
    let demo = Profile::demo();
    let cases = [
        (Plant::VerticalArm, None, TaskName::Periodic),
        (Plant::VerticalArm, Some(&demo), TaskName::Periodic),
        (Plant::HorizontalArm, None, TaskName::Horizontal6Min),
    ];
    for (plant, delivery, task) in cases {
        let gains = delivery.map_or(PidGains::tuned(plant), pid_gains);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let params = PatientParams::sample(&mut rng);
        let trajectory = task.trajectory(plant, &mut rng).first(40.0);
        let patient = || SimulatedPatient::new(plant, params, rest_angle(plant), true);
        let episode = |controller: &mut dyn Controller| {
            simulated_episode(patient(), delivery, controller, &trajectory).expect("simulated")
        };
        let channels = plant.channels().len();
        let pid = episode(&mut Pid::new(gains, channels)).metrics();
        let mut oracle = Oracle::for_episode(
            &patient(),
            delivery,
            &trajectory,
            gains,
            Planning::default(),
        );
        let log = episode(&mut oracle);
        assert!(log.stopped.is_none(), "{:?}", log.stopped);
        assert!(
            log.records
                .iter()
                .all(|r| r.action.iter().filter(|u| **u > 0.0).count() <= 1),
            "one muscle at a time"
        );
        assert_eq!(log.records.len(), 400);
        assert!(
            oracle.divergence_deg() < 1e-9,
            "{}",
            oracle.divergence_deg()
        );
        let planned = log.metrics();
        println!(
            "{plant}, {}: oracle {:.2} deg, pid {:.2} deg",
            delivery.map_or("continuous", |p| p.id.as_str()),
            planned.rmse_deg,
            pid.rmse_deg
        );
        assert!(
            planned.rmse_deg < 0.95 * pid.rmse_deg,
            "oracle {} pid {}",
            planned.rmse_deg,
            pid.rmse_deg
        );
    }
}
