//! The RehaStim 1 as the emulator plays it, without I/O: bytes in, one decision per frame out
//! (apply it or not, which ack byte, how late), and the stimulation in force per output.
//!
//! Like the device it answers every command frame with one ack byte (error ack for a frame it
//! cannot accept, with the Ident of the frame's start byte), answers nothing to bytes that do
//! not start a frame, and after a bad frame resynchronises on the next start byte. An Update
//! before any Init is refused; Stop ends channel list mode and turns every output off.

use crate::hw::sciencemode::{
    Ack, Channel, ChannelListInit, ChannelUpdate, Command, DecodeError, Decoder, resync,
};

use super::faults::{Fault, FaultKind, active};

/// Everything the emulator received, frame by frame: concatenating every `raw` gives the bytes
/// received so far (except an incomplete frame still waiting for its end).
#[derive(Debug, Clone, PartialEq)]
pub struct ReceivedCommand {
    /// When the frame's last byte was read, s since the emulator started.
    pub at_s: f64,
    pub raw: Vec<u8>,
    /// The command, or why the device refused the bytes (for bytes that start no frame,
    /// [`DecodeError::NoStartByte`]).
    pub decoded: Result<Command, DecodeError>,
    /// Whether it changed the device's state (false when refused, or under `nak`/`no-answer`).
    pub applied: bool,
    /// The ack byte sent, if any.
    pub ack: Option<u8>,
    /// When the ack was written, s since the emulator started.
    pub acked_at_s: Option<f64>,
}

/// What to do with one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub raw: Vec<u8>,
    pub decoded: Result<Command, DecodeError>,
    pub applied: bool,
    pub ack: Option<u8>,
    /// Wait this long before sending the ack (`slow-answer`).
    pub ack_delay_ms: u32,
}

/// The device's state: the channel list in force and each output's pulse settings.
#[derive(Debug, Clone, Default)]
pub struct Stimulator {
    decoder: Decoder,
    pending: Vec<u8>,
    init: Option<ChannelListInit>,
    /// Pulse settings per output (index = channel - 1) while channel list mode runs.
    outputs: [Option<ChannelUpdate>; 8],
    /// Single pulses received and not yet taken by the physics.
    single_pulses: Vec<(Channel, u32)>,
    /// Channel List Mode Inits accepted so far.
    inits: u64,
}

/// The error ack for a frame whose start byte is `first`: same Ident, bit 0 clear.
fn error_ack(first: u8) -> u8 {
    Ack::parse(((first >> 5) & 0b11) << 6).to_byte()
}

impl Stimulator {
    pub fn new() -> Self {
        Self::default()
    }

    /// Bytes as they arrive from the client.
    pub fn push(&mut self, bytes: &[u8]) {
        self.pending.extend_from_slice(bytes);
    }

    /// The next complete frame and what the device does with it under the faults in force at
    /// `now_s`; None until more bytes arrive.
    pub fn next(&mut self, now_s: f64, faults: &[Fault]) -> Option<Outcome> {
        let mut trial = self.decoder.clone();
        let (raw, decoded) = match trial.decode(&self.pending) {
            Ok((cmd, used)) => (self.pending.drain(..used).collect::<Vec<u8>>(), Ok(cmd)),
            Err(DecodeError::Truncated { .. }) => return None,
            Err(e) => {
                let skip = resync(&self.pending);
                (self.pending.drain(..skip).collect(), Err(e))
            }
        };
        let first = raw.first().copied().unwrap_or(0);
        let deaf = active(faults, now_s, |k| (k == FaultKind::NoAnswer).then_some(()));
        let nak = active(faults, now_s, |k| (k == FaultKind::Nak).then_some(()));
        let ack_delay_ms = active(faults, now_s, |k| match k {
            FaultKind::SlowAnswer { delay_ms } => Some(delay_ms),
            _ => None,
        })
        .unwrap_or(0);
        let (applied, ack) = match (&decoded, deaf, nak) {
            // Bytes that start no frame: the device waits for a start byte, silently.
            (Err(DecodeError::NoStartByte(_)), _, _) => (false, None),
            (_, Some(()), _) => (false, None),
            (Err(_), None, _) | (Ok(_), None, Some(())) => (false, Some(error_ack(first))),
            (Ok(cmd), None, None) => {
                self.decoder = trial;
                self.apply(cmd);
                (true, Some(Ack::expected_for(cmd).to_byte()))
            }
        };
        Some(Outcome {
            raw,
            decoded,
            applied,
            ack,
            ack_delay_ms,
        })
    }

    fn apply(&mut self, cmd: &Command) {
        match cmd {
            Command::Init(init) => {
                self.init = Some(*init);
                self.outputs = [None; 8];
                self.inits += 1;
            }
            Command::Update(update) => {
                for (ch, settings) in update.entries() {
                    if let Some(slot) = self.outputs.get_mut(usize::from(ch.index())) {
                        *slot = Some(*settings);
                    }
                }
            }
            Command::Stop => {
                self.init = None;
                self.outputs = [None; 8];
            }
            Command::SinglePulse {
                channel,
                pulse_width,
                current,
            } => {
                let charge = u32::from(current.milliamps()) * u32::from(pulse_width.micros());
                self.single_pulses.push((*channel, charge));
            }
        }
    }

    /// How many Channel List Mode Inits were accepted (a session sends one per episode).
    pub fn inits(&self) -> u64 {
        self.inits
    }

    /// The channel list in force, if channel list mode runs.
    pub fn channel_list(&self) -> Option<ChannelListInit> {
        self.init
    }

    /// Settings of one output while channel list mode runs (None: not stimulating).
    pub fn output(&self, channel: Channel) -> Option<ChannelUpdate> {
        self.outputs
            .get(usize::from(channel.index()))
            .copied()
            .flatten()
    }

    /// Charge per pulse on an output in channel list mode, nC (mA x us; 0 when off).
    pub fn charge_nc(&self, channel: Channel) -> u32 {
        self.output(channel).map_or(0, |u| {
            u32::from(u.current.milliamps()) * u32::from(u.pulse_width.micros())
        })
    }

    /// Single pulses received since the last call: (output, charge nC).
    pub fn take_single_pulses(&mut self) -> Vec<(Channel, u32)> {
        std::mem::take(&mut self.single_pulses)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(s: &mut Stimulator, bytes: &[u8], faults: &[Fault]) -> Vec<Outcome> {
        s.push(bytes);
        std::iter::from_fn(|| s.next(1.0, faults)).collect()
    }

    fn acks(outcomes: &[Outcome]) -> Vec<Option<u8>> {
        outcomes.iter().map(|o| o.ack).collect()
    }

    fn ch(n: u8) -> Channel {
        Channel::new(n).unwrap()
    }

    // init channel 1 only, M=38; update channel 1 200 us / 20 mA (sciencemode1.md).
    const INIT_CH1: [u8; 6] = [0x9C, 0x00, 0x20, 0x00, 0x00, 0x26];
    const UPDATE_CH1: [u8; 4] = [0xBC, 0x01, 0x48, 0x14];

    #[test]
    fn update_before_init_is_refused_then_accepted_after_it() {
        let mut s = Stimulator::new();
        let out = run(&mut s, &UPDATE_CH1, &[]);
        assert_eq!(acks(&out), [Some(0x40)], "update error ack");
        assert_eq!(out[0].decoded, Err(DecodeError::NoInit));
        let mut both = INIT_CH1.to_vec();
        both.extend(UPDATE_CH1);
        let out = run(&mut s, &both, &[]);
        assert_eq!(acks(&out), [Some(0x01), Some(0x41)]);
        assert_eq!(s.charge_nc(ch(1)), 4000, "20 mA x 200 us");
        assert_eq!(run(&mut s, &[0xC0], &[])[0].ack, Some(0x81), "stop ok");
        assert_eq!(s.charge_nc(ch(1)), 0, "stop turns everything off");
        assert!(s.channel_list().is_none());
        assert_eq!(
            acks(&run(&mut s, &UPDATE_CH1, &[])),
            [Some(0x40)],
            "stop ended the list"
        );
    }

    #[test]
    fn garbage_is_skipped_silently_and_bad_frames_get_error_acks() {
        let mut s = Stimulator::new();
        let mut bytes = vec![0x12, 0x34]; // no start bit: skipped, unanswered
        bytes.extend([0xFC, 0x01, 0x48, 0x15]); // single pulse, checksum off by one
        bytes.extend([0xFC, 0x01, 0x48, 0x14]); // single pulse ch1 200 us 20 mA
        let out = run(&mut s, &bytes, &[]);
        assert_eq!(acks(&out), [None, Some(0xC0), Some(0xC1)]);
        assert_eq!(out[0].raw, [0x12, 0x34]);
        assert!(matches!(
            out[1].decoded,
            Err(DecodeError::BadChecksum { .. })
        ));
        assert_eq!(s.take_single_pulses(), [(ch(1), 4000)]);
        let all: Vec<u8> = out.iter().flat_map(|o| o.raw.clone()).collect();
        assert_eq!(all, bytes, "every byte is accounted for");
    }

    #[test]
    fn partial_frames_wait_for_their_end() {
        let mut s = Stimulator::new();
        assert!(run(&mut s, &INIT_CH1[..4], &[]).is_empty());
        assert_eq!(acks(&run(&mut s, &INIT_CH1[4..], &[])), [Some(0x01)]);
    }

    #[test]
    fn nak_and_no_answer_apply_nothing() {
        let nak: Fault = "nak@0".parse().unwrap();
        let deaf: Fault = "no-answer@0".parse().unwrap();
        let mut s = Stimulator::new();
        let out = run(&mut s, &INIT_CH1, &[nak]);
        assert_eq!((out[0].ack, out[0].applied), (Some(0x00), false));
        assert!(s.channel_list().is_none(), "a refused init is not in force");
        run(&mut s, &INIT_CH1, &[]);
        run(&mut s, &UPDATE_CH1, &[]);
        let out = run(&mut s, &[0xC0], &[deaf]);
        assert_eq!((out[0].ack, out[0].applied), (None, false));
        assert_eq!(s.charge_nc(ch(1)), 4000, "deaf: keeps stimulating");
        let slow: Fault = "slow-answer=30@0".parse().unwrap();
        let out = run(&mut s, &[0xC0], &[slow]);
        assert_eq!((out[0].ack, out[0].ack_delay_ms), (Some(0x81), 30));
        assert_eq!(s.charge_nc(ch(1)), 0, "slow: applied at once");
    }
}
