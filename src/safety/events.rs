//! Why stimulation stopped, in one wording everywhere (the app, the CLI, the recording).

/// Why stimulation stopped.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub enum StopReason {
    EmergencyStop,
    AngleOutOfRange {
        angle_deg: f64,
    },
    /// Cycling: the crank turned faster (either way) than the profile's `max_cadence_rpm`.
    CadenceTooHigh {
        rpm: f64,
    },
    /// Cycling: the crank stayed stalled while stimulated for longer than `max_stall_s`.
    CrankStalled {
        seconds: f64,
    },
    SensorStale {
        age_ms: u64,
    },
    SensorMissing,
    /// The sensor reported an angle that is not a number.
    SensorInvalid,
    /// The sensor flagged a fault of its own (I2C failure, NaN in its filter).
    SensorFault,
    /// The sensor measures the other joint: the elbow where the profile pedals
    /// (`crank_needed`), or the crank where it moves an arm.
    SensorWrongMode {
        crank_needed: bool,
    },
    /// The sensor never reported CALIBRATED (zero not set on the Connect page).
    SensorUncalibrated,
    /// The angle stayed bit-identical while stimulating: a frozen sensor repeats its last value.
    SensorFrozen {
        ms: u64,
    },
    /// Every sample for this long was flagged degraded (gyro saturated, accelerometer disturbed).
    SensorDegraded {
        ms: u64,
    },
    ContinuousStimulation {
        channel: usize,
        seconds: f64,
    },
    /// A channel stayed at the profile's maximum level: the muscle does not respond.
    Saturated {
        channel: usize,
        seconds: f64,
    },
    /// The stimulator or its link failed, kind unknown (recordings before the kinds below).
    Stimulator(String),
    /// The link to the stimulator failed (no answer, a write failed or blocked, the port gone).
    StimulatorLink(String),
    /// The stimulator refused (NAK, an ack for another command) or the rig would not send a
    /// pulse outside the profile.
    StimulatorRefused(String),
    /// The elbow sensor's stream ended or failed.
    SensorLost(String),
    /// The controller produced something unusable (wrong channel count, not a number).
    BadOutput(String),
    /// The process was asked to end by a signal (SIGHUP, SIGTERM, ...).
    Signal(String),
    /// The session ended (normal end, quit, window closed).
    SessionEnded,
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StopReason::EmergencyStop => write!(f, "emergency stop"),
            StopReason::AngleOutOfRange { angle_deg } => write!(
                f,
                "elbow at {angle_deg:.1} deg, outside the profile's range"
            ),
            StopReason::CadenceTooHigh { rpm } => {
                write!(f, "cadence {rpm:.0} rpm, above the profile's maximum")
            }
            StopReason::CrankStalled { seconds } => write!(
                f,
                "crank stalled for {seconds:.1} s while stimulating: check the bike and the legs"
            ),
            StopReason::SensorStale { age_ms } => {
                write!(f, "no fresh sensor sample for {age_ms} ms")
            }
            StopReason::SensorMissing => write!(f, "no sensor sample yet"),
            StopReason::SensorInvalid => write!(f, "the sensor sent an angle that is not a number"),
            StopReason::SensorFault => write!(
                f,
                "the sensor reports a fault (no data from its IMU): check its cable and mounting"
            ),
            StopReason::SensorWrongMode { crank_needed: true } => write!(
                f,
                "the sensor sends elbow angles, a cycling profile needs the crank: put it in \
                 crank mode and calibrate it on the Connect page"
            ),
            StopReason::SensorWrongMode {
                crank_needed: false,
            } => write!(
                f,
                "the sensor sends crank angles, an arm profile needs the elbow: put it in elbow \
                 mode and calibrate it on the Connect page"
            ),
            StopReason::SensorUncalibrated => write!(
                f,
                "the sensor is not calibrated: set its zero on the Connect page"
            ),
            StopReason::SensorFrozen { ms } => write!(
                f,
                "the sensor's angle has not changed for {ms} ms while stimulating: frozen sensor"
            ),
            StopReason::SensorDegraded { ms } => write!(
                f,
                "the sensor has flagged every sample degraded for {ms} ms"
            ),
            StopReason::ContinuousStimulation { channel, seconds } => {
                write!(
                    f,
                    "channel {} stimulated for {seconds:.1} s without a pause",
                    channel + 1
                )
            }
            StopReason::Saturated { channel, seconds } => write!(
                f,
                "channel {} at or just under its maximum level for {seconds:.1} s: check the electrodes (off, dry) and the muscle (exhausted)",
                channel + 1
            ),
            StopReason::Stimulator(why) => write!(f, "stimulator: {why}"),
            StopReason::StimulatorLink(why) => write!(f, "stimulator link lost: {why}"),
            StopReason::StimulatorRefused(why) => write!(f, "stimulator refused: {why}"),
            StopReason::SensorLost(why) => write!(f, "elbow sensor lost: {why}"),
            StopReason::BadOutput(why) => write!(f, "controller output: {why}"),
            StopReason::Signal(name) => write!(f, "the program received {name}"),
            StopReason::SessionEnded => write!(f, "session ended"),
        }
    }
}

/// Something the gate did.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub enum SafetyEvent {
    /// A channel's level was lowered from what the controller asked. Only in recordings made
    /// before limits were counted per episode ([`LimitCounts`]); sessions no longer publish it.
    Limited {
        channel: usize,
        requested: u8,
        sent: u8,
        why: String,
    },
    /// Stimulation stopped; it stays off until re-armed.
    Stopped(StopReason),
}

/// The one wording of a safety event: the app, the CLI and the recording all use it.
impl std::fmt::Display for SafetyEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SafetyEvent::Limited {
                channel,
                requested,
                sent,
                why,
            } => write!(
                f,
                "channel {}: level {requested} lowered to {sent} ({why})",
                channel + 1
            ),
            SafetyEvent::Stopped(reason) => write!(f, "stimulation stopped: {reason}"),
        }
    }
}
