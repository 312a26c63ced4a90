//! Commands from the PC to the stimulator and their encoding into frames.

use super::checksum::{init_checksum, single_checksum, update_checksum};
use super::values::{Channel, ChannelListInit, Current, PulseWidth, Update};
use super::{PAYLOAD, START};

/// Bits 6..5 of a command's first byte, bits 7..6 of its ack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Ident {
    Init = 0,
    Update = 1,
    Stop = 2,
    SinglePulse = 3,
}

impl Ident {
    pub(super) fn from_bits(bits: u8) -> Self {
        match bits & 0b11 {
            0 => Self::Init,
            1 => Self::Update,
            2 => Self::Stop,
            _ => Self::SinglePulse,
        }
    }
}

/// A command from the PC to the stimulator.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Command {
    Init(ChannelListInit),
    Update(Update),
    Stop,
    SinglePulse {
        channel: Channel,
        pulse_width: PulseWidth,
        current: Current,
    },
}

impl Command {
    pub fn ident(&self) -> Ident {
        match self {
            Self::Init(_) => Ident::Init,
            Self::Update(_) => Ident::Update,
            Self::Stop => Ident::Stop,
            Self::SinglePulse { .. } => Ident::SinglePulse,
        }
    }

    pub fn encoded_len(&self) -> usize {
        match self {
            Self::Init(_) => 6,
            Self::Update(u) => 1 + 3 * u.entries.len(),
            Self::Stop => 1,
            Self::SinglePulse { .. } => 4,
        }
    }

    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.encoded_len());
        self.encode_into(&mut out);
        out
    }

    /// Appends the frame to `out`. Infallible: every field was range-checked at construction.
    pub fn encode_into(&self, out: &mut Vec<u8>) {
        let head = START | (self.ident() as u8) << 5;
        match self {
            Self::Init(i) => {
                let (n, s, l, g) = (
                    i.low_freq_factor_n,
                    i.channels.0,
                    i.low_freq.0,
                    i.group_time_g,
                );
                let m = i.main_time_m;
                let c = init_checksum(n, s, l, g, m);
                out.extend([
                    head | c << 2 | n >> 1,
                    (n & 1) << 6 | s >> 2,
                    (s & 0b11) << 5 | l >> 3,
                    (l & 0b111) << 4 | g >> 3,
                    (g & 0b111) << 4 | (m >> 7) as u8,
                    m as u8 & PAYLOAD,
                ]);
            }
            Self::Update(u) => {
                out.push(head | update_checksum(u.entries.iter().map(|(_, cu)| *cu)));
                for (_, cu) in &u.entries {
                    let p = cu.pulse_width.0;
                    out.extend([
                        (cu.mode as u8) << 5 | (p >> 7) as u8,
                        p as u8 & PAYLOAD,
                        cu.current.0,
                    ]);
                }
            }
            Self::Stop => out.push(head),
            Self::SinglePulse {
                channel,
                pulse_width,
                current,
            } => {
                let (ch, p, i) = (channel.index(), pulse_width.0, current.0);
                out.extend([
                    head | single_checksum(ch, p, i),
                    ch << 4 | (p >> 7) as u8,
                    p as u8 & PAYLOAD,
                    i,
                ]);
            }
        }
    }
}
