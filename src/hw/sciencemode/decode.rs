//! Decoding frames back into commands: the wire checks (framing, reserved bits, checksums) and
//! then the value types' range checks, so an emulator flags any frame the device would not expect.

use thiserror::Error;

use super::START;
use super::checksum::{init_checksum, single_checksum, update_checksum};
use super::encode::{Command, Ident};
use super::values::{
    Channel, ChannelListInit, ChannelSet, ChannelUpdate, Current, PulseMode, PulseWidth,
    RangeError, Update,
};

/// Why bytes are not a valid command. `Truncated` alone means "wait for more bytes"; after any
/// other error skip to [`resync`].
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum DecodeError {
    #[error("need {needed} bytes, have {have}")]
    Truncated { needed: usize, have: usize },
    #[error("byte {0:#04x} is not a command start (bit 7 clear)")]
    NoStartByte(u8),
    #[error(
        "start byte at offset {at} inside a {expected}-byte frame (an Update's channel count may differ from the Init's)"
    )]
    FrameTooShort { expected: usize, at: usize },
    #[error("checksum {found} but contents give {expected}")]
    BadChecksum { expected: u8, found: u8 },
    #[error("reserved bits set in byte {at}")]
    ReservedBits { at: usize },
    #[error("pulse mode 3 is undefined")]
    BadPulseMode,
    #[error("update without a preceding Init")]
    NoInit,
    #[error(transparent)]
    Range(#[from] RangeError),
}

impl Command {
    /// Decodes one command from the start of `bytes`, returning it and the bytes it used.
    /// `active` is the channel set of the last Init, which fixes an Update's length; use
    /// [`Decoder`] to track it across a stream. Values the constructors refuse are refused here.
    pub fn decode(bytes: &[u8], active: Option<ChannelSet>) -> Result<(Self, usize), DecodeError> {
        let (cmd, used) = parse(bytes, active)?;
        cmd.validate()?;
        Ok((cmd, used))
    }

    /// The constructors' checks, for a command built from raw wire fields.
    fn validate(&self) -> Result<(), RangeError> {
        let pulse = |p: PulseWidth, i: Current| {
            PulseWidth::from_micros(p.0)
                .and(Current::from_milliamps(i.0))
                .map(drop)
        };
        match self {
            Self::Init(i) => {
                let (m, g, n) = (i.main_time_m, i.group_time_g, i.low_freq_factor_n);
                ChannelListInit::new(m, g, n, i.channels, i.low_freq).map(drop)
            }
            Self::Update(u) => u
                .entries
                .iter()
                .try_for_each(|(_, c)| pulse(c.pulse_width, c.current)),
            Self::Stop => Ok(()),
            Self::SinglePulse {
                pulse_width,
                current,
                ..
            } => pulse(*pulse_width, *current),
        }
    }
}

/// Wire level only: framing, length, reserved bits, checksum, pulse mode. Field values are taken
/// as the bits give them (each fits its bit width); [`Command::validate`] judges them after.
pub(super) fn parse(
    bytes: &[u8],
    active: Option<ChannelSet>,
) -> Result<(Command, usize), DecodeError> {
    let first = *bytes
        .first()
        .ok_or(DecodeError::Truncated { needed: 1, have: 0 })?;
    if first & START == 0 {
        return Err(DecodeError::NoStartByte(first));
    }
    let ident = Ident::from_bits(first >> 5);
    let len = match ident {
        Ident::Init => 6,
        Ident::Update => match active {
            Some(set) if !set.is_empty() => 1 + 3 * set.len(),
            _ => return Err(DecodeError::NoInit),
        },
        Ident::Stop => 1,
        Ident::SinglePulse => 4,
    };
    // A start byte inside the frame means the frame ended early: report it before truncation.
    if let Some(at) = bytes.iter().take(len).skip(1).position(|b| b & START != 0) {
        return Err(DecodeError::FrameTooShort {
            expected: len,
            at: at + 1,
        });
    }
    let have = bytes.len();
    let frame = bytes
        .get(..len)
        .ok_or(DecodeError::Truncated { needed: len, have })?;
    let cmd = match ident {
        Ident::Init => parse_init(array(frame)?)?,
        Ident::Update => parse_update(frame, active.unwrap_or_default())?,
        Ident::Stop if first & 0x1F != 0 => return Err(DecodeError::ReservedBits { at: 0 }),
        Ident::Stop => Command::Stop,
        Ident::SinglePulse => parse_single(array(frame)?)?,
    };
    Ok((cmd, len))
}

fn array<const N: usize>(frame: &[u8]) -> Result<[u8; N], DecodeError> {
    let have = frame.len();
    frame
        .try_into()
        .map_err(|_| DecodeError::Truncated { needed: N, have })
}

fn check(expected: u8, found: u8) -> Result<(), DecodeError> {
    if expected == found {
        Ok(())
    } else {
        Err(DecodeError::BadChecksum { expected, found })
    }
}

fn parse_init([b1, b2, b3, b4, b5, b6]: [u8; 6]) -> Result<Command, DecodeError> {
    if b4 & 0b1100 != 0 {
        return Err(DecodeError::ReservedBits { at: 3 });
    }
    let n = (b1 & 0b11) << 1 | b2 >> 6;
    let s = (b2 & 0x3F) << 2 | b3 >> 5;
    let l = (b3 & 0x1F) << 3 | b4 >> 4;
    let g = (b4 & 0b11) << 3 | b5 >> 4;
    let m = u16::from(b5 & 0x0F) << 7 | u16::from(b6);
    check(init_checksum(n, s, l, g, m), (b1 >> 2) & 0b111)?;
    Ok(Command::Init(ChannelListInit {
        main_time_m: m,
        group_time_g: g,
        low_freq_factor_n: n,
        channels: ChannelSet(s),
        low_freq: ChannelSet(l),
    }))
}

/// `active` is non-empty and sized the frame, so there is one block per active channel.
fn parse_update(frame: &[u8], active: ChannelSet) -> Result<Command, DecodeError> {
    let (head, blocks) = frame
        .split_first()
        .ok_or(DecodeError::Truncated { needed: 1, have: 0 })?;
    let mut entries = Vec::with_capacity(active.len());
    for (k, (ch, block)) in active.iter().zip(blocks.chunks_exact(3)).enumerate() {
        let [b1, b2, b3] = array(block)?;
        if b1 & 0b1_1100 != 0 {
            return Err(DecodeError::ReservedBits { at: 1 + 3 * k });
        }
        let mode = match b1 >> 5 {
            0 => PulseMode::Single,
            1 => PulseMode::Doublet,
            2 => PulseMode::Triplet,
            _ => return Err(DecodeError::BadPulseMode),
        };
        let pulse_width = PulseWidth(u16::from(b1 & 0b11) << 7 | u16::from(b2));
        entries.push((
            ch,
            ChannelUpdate {
                mode,
                pulse_width,
                current: Current(b3),
            },
        ));
    }
    check(
        update_checksum(entries.iter().map(|(_, u)| *u)),
        head & 0x1F,
    )?;
    Ok(Command::Update(Update { entries }))
}

fn parse_single([b1, b2, b3, b4]: [u8; 4]) -> Result<Command, DecodeError> {
    if b2 & 0b1100 != 0 {
        return Err(DecodeError::ReservedBits { at: 1 });
    }
    let ch = b2 >> 4; // 3 bits: 0..=7
    let p = u16::from(b2 & 0b11) << 7 | u16::from(b3);
    check(single_checksum(ch, p, b4), b1 & 0x1F)?;
    Ok(Command::SinglePulse {
        channel: Channel(ch + 1),
        pulse_width: PulseWidth(p),
        current: Current(b4),
    })
}

/// Decodes a stream, remembering the last Init's channels to size Updates. A Stop forgets them:
/// channel list mode is over and an Update needs a new Init.
#[derive(Debug, Clone, Default)]
pub struct Decoder {
    active: Option<ChannelSet>,
}

impl Decoder {
    pub fn new() -> Self {
        Self::default()
    }
    /// Channels of the Init in force, if any.
    pub fn active(&self) -> Option<ChannelSet> {
        self.active
    }
    pub fn decode(&mut self, bytes: &[u8]) -> Result<(Command, usize), DecodeError> {
        let (cmd, used) = Command::decode(bytes, self.active)?;
        match &cmd {
            Command::Init(init) => self.active = Some(init.channels()),
            Command::Stop => self.active = None,
            Command::Update(_) | Command::SinglePulse { .. } => {}
        }
        Ok((cmd, used))
    }
}

/// Bytes to drop after a decode error: up to the next start byte after the first (or all).
pub fn resync(bytes: &[u8]) -> usize {
    bytes
        .iter()
        .skip(1)
        .position(|b| b & START != 0)
        .map_or(bytes.len(), |p| p + 1)
}
