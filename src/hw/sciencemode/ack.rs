//! The stimulator's reply to each command.

use super::encode::{Command, Ident};

/// The stimulator's one-byte answer to each command. Its bit 7 is the Ident's high bit, not a
/// start bit, and bits 5..1 are undefined, so every byte parses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Ack {
    pub ident: Ident,
    pub ok: bool,
}

impl Ack {
    pub fn parse(byte: u8) -> Self {
        Self {
            ident: Ident::from_bits(byte >> 6),
            ok: byte & 1 == 1,
        }
    }
    /// The ack a successful `cmd` earns; anything else is a refusal or a stray byte.
    pub fn expected_for(cmd: &Command) -> Self {
        Self {
            ident: cmd.ident(),
            ok: true,
        }
    }
    /// The byte an emulator sends, undefined bits 0.
    pub fn to_byte(self) -> u8 {
        (self.ident as u8) << 6 | u8::from(self.ok)
    }
}
