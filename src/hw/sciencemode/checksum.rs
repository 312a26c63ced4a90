//! The three checksums of the protocol, shared by encoding and decoding.

use super::values::ChannelUpdate;

/// C = (N + S + L + G + M) mod 8.
pub(super) fn init_checksum(n: u8, s: u8, l: u8, g: u8, m: u16) -> u8 {
    ((u32::from(n) + u32::from(s) + u32::from(l) + u32::from(g) + u32::from(m)) % 8) as u8
}

/// C = sum over channels of (Md + P + I), mod 32.
pub(super) fn update_checksum(blocks: impl Iterator<Item = ChannelUpdate>) -> u8 {
    let sum: u32 = blocks
        .map(|u| u.mode as u32 + u32::from(u.pulse_width.0) + u32::from(u.current.0))
        .sum();
    (sum % 32) as u8
}

/// C = (Ch + P + I) mod 32, with the 0-based channel.
pub(super) fn single_checksum(ch: u8, p: u16, i: u8) -> u8 {
    ((u32::from(ch) + u32::from(p) + u32::from(i)) % 32) as u8
}
