//! ScienceMode (first version, RehaStim 1) wire codec: commands and acks <-> bytes, no I/O.
//!
//! Facts and test vectors: `shared/reference/sciencemode1.md`. Every value type refuses out-of-range
//! input at construction, so whatever can be encoded is something the device documents; decoding
//! applies the same checks, so an emulator flags any host frame the real device would not expect.
//!
//! `values` holds the range-checked value types, `encode` the commands and their frames,
//! `decode` frames back into commands, `ack` the stimulator's replies, `checksum` the sums both
//! directions share.

mod ack;
mod checksum;
mod decode;
mod encode;
mod values;

pub use ack::Ack;
pub use decode::{DecodeError, Decoder, resync};
pub use encode::{Command, Ident};
pub use values::{
    Channel, ChannelListInit, ChannelSet, ChannelUpdate, Current, PulseMode, PulseWidth,
    RangeError, TimingError, Update, UpdateError,
};

/// Bit 7 marks the first byte of a command; every later byte carries 7 payload bits.
const START: u8 = 0x80;
const PAYLOAD: u8 = 0x7F;

#[cfg(test)]
use checksum::{init_checksum, single_checksum, update_checksum};
#[cfg(test)]
use decode::parse;

#[cfg(test)]
mod tests;
