//! The value types of the codec, each refusing at construction what the device does not
//! document, and the errors that name what was refused.

use thiserror::Error;

/// A value the protocol does not document, refused before it can reach the wire.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum RangeError {
    #[error("channel {0} outside 1..=8")]
    Channel(u8),
    #[error("pulse width {0} us: must be 0 or 20..=500")]
    PulseWidth(u16),
    #[error("current {0} mA: must be even and at most 126")]
    Current(u8),
    #[error("main time M = {0} outside 0..=2047")]
    MainTime(u16),
    #[error("group time G = {0} outside 0..=31")]
    GroupTime(u8),
    #[error("low-frequency factor N = {0} outside 0..=7")]
    LowFreqFactor(u8),
    #[error("frequency {0} Hz outside 0.976..=1000 Hz (t1 = 1024.5 ms ..= 1 ms)")]
    Frequency(f64),
    #[error("no active channel")]
    NoChannels,
    #[error("low-frequency channels {low:#010b} are not all active ({active:#010b})")]
    LowFreqNotActive { low: u8, active: u8 },
}

/// An Update whose channels do not match the active set of the Init it belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum UpdateError {
    #[error("update names no channel")]
    Empty,
    #[error("channel {} is not active", .0.number())]
    NotActive(Channel),
    #[error("channel {} repeated or out of increasing order", .0.number())]
    OutOfOrder(Channel),
    #[error("active channel {} missing from the update", .0.number())]
    Missing(Channel),
}

/// Documented timing constraints of channel list mode that an Init violates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum TimingError {
    #[error(
        "group time t2 = {t2_us} us < {required_us} us (1.5 ms per channel on the busiest module)"
    )]
    GroupTime { t2_us: u32, required_us: u32 },
    #[error("main time t1 = {t1_us} us < {required_us} us (largest pulse group * t2 + 1.5 ms)")]
    MainTime { t1_us: u32, required_us: u32 },
}

/// A stimulation channel, 1..=8 as labelled on the device (the wire uses 0-based numbers).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Channel(pub(super) u8);

impl Channel {
    pub fn new(number: u8) -> Result<Self, RangeError> {
        if (1..=8).contains(&number) {
            Ok(Self(number))
        } else {
            Err(RangeError::Channel(number))
        }
    }
    /// 1-based number, as printed on the device.
    pub fn number(self) -> u8 {
        self.0
    }
    /// 0-based index: the bit in a [`ChannelSet`] and the `Ch` field of a single pulse.
    pub fn index(self) -> u8 {
        self.0 - 1
    }
}

/// A set of channels as the wire's bit mask (bit 0 = channel 1 .. bit 7 = channel 8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct ChannelSet(pub(super) u8);

impl ChannelSet {
    pub const EMPTY: Self = Self(0);
    pub const fn from_bits(bits: u8) -> Self {
        Self(bits)
    }
    pub const fn bits(self) -> u8 {
        self.0
    }
    pub fn contains(self, ch: Channel) -> bool {
        self.0 & (1 << ch.index()) != 0
    }
    pub fn with(self, ch: Channel) -> Self {
        Self(self.0 | 1 << ch.index())
    }
    pub fn len(self) -> usize {
        self.0.count_ones() as usize
    }
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }
    pub fn is_subset_of(self, other: Self) -> bool {
        self.0 & !other.0 == 0
    }
    /// Channels in increasing order, the order of an Update's blocks.
    pub fn iter(self) -> impl Iterator<Item = Channel> {
        (1..=8).map(Channel).filter(move |&ch| self.contains(ch))
    }
    /// Active channels on the busier module (A = channels 1-4, B = 5-8), for the t2 rule.
    pub fn max_per_module(self) -> u32 {
        (self.0 & 0x0F)
            .count_ones()
            .max((self.0 & 0xF0).count_ones())
    }
}

impl FromIterator<Channel> for ChannelSet {
    fn from_iter<I: IntoIterator<Item = Channel>>(iter: I) -> Self {
        iter.into_iter().fold(Self::EMPTY, Self::with)
    }
}

/// Pulse width in microseconds: 0 (no pulse) or 20..=500 (device spec; the tables' 10 is not used).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct PulseWidth(pub(super) u16);

impl PulseWidth {
    pub const ZERO: Self = Self(0);
    pub const MAX: Self = Self(500);
    pub fn from_micros(us: u16) -> Result<Self, RangeError> {
        if crate::units::device_pulse_width_ok(us) {
            Ok(Self(us))
        } else {
            Err(RangeError::PulseWidth(us))
        }
    }
    pub fn micros(self) -> u16 {
        self.0
    }
}

/// Current in milliamperes: even, 0..=126 (2 mA resolution; odd values are undocumented).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Current(pub(super) u8);

impl Current {
    pub const ZERO: Self = Self(0);
    pub const MAX: Self = Self(126);
    pub fn from_milliamps(ma: u8) -> Result<Self, RangeError> {
        if crate::units::device_current_ok(ma) {
            Ok(Self(ma))
        } else {
            Err(RangeError::Current(ma))
        }
    }
    pub fn milliamps(self) -> u8 {
        self.0
    }
}

/// Pulses per channel per period; doublet and triplet pulses are t2 apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum PulseMode {
    Single = 0,
    Doublet = 1,
    Triplet = 2,
}

impl PulseMode {
    /// Pulses in one group: the `npg` of the t1 rule.
    pub fn pulses(self) -> u32 {
        self as u32 + 1
    }
}

/// Channel List Mode Initialisation: which channels fire, and how often.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ChannelListInit {
    pub(super) main_time_m: u16,
    pub(super) group_time_g: u8,
    pub(super) low_freq_factor_n: u8,
    pub(super) channels: ChannelSet,
    pub(super) low_freq: ChannelSet,
}

impl ChannelListInit {
    /// Refuses fields beyond their bit widths, an empty channel set, and low-frequency channels
    /// that are not active (the device would ignore them, so they betray a host bug).
    pub fn new(
        main_time_m: u16,
        group_time_g: u8,
        low_freq_factor_n: u8,
        channels: ChannelSet,
        low_freq: ChannelSet,
    ) -> Result<Self, RangeError> {
        if main_time_m > 2047 {
            return Err(RangeError::MainTime(main_time_m));
        }
        if group_time_g > 31 {
            return Err(RangeError::GroupTime(group_time_g));
        }
        if low_freq_factor_n > 7 {
            return Err(RangeError::LowFreqFactor(low_freq_factor_n));
        }
        if channels.is_empty() {
            return Err(RangeError::NoChannels);
        }
        if !low_freq.is_subset_of(channels) {
            let (low, active) = (low_freq.bits(), channels.bits());
            return Err(RangeError::LowFreqNotActive { low, active });
        }
        Ok(Self {
            main_time_m,
            group_time_g,
            low_freq_factor_n,
            channels,
            low_freq,
        })
    }

    /// `channels` at the period nearest to `hz`, with the shortest group time the t2 rule allows
    /// and no low-frequency channels. Check [`Self::check_timing`] for the pulse mode you use.
    pub fn at_frequency(hz: f64, channels: ChannelSet) -> Result<Self, RangeError> {
        let m = Self::main_time_for_hz(hz)?;
        // t2 = 1.5 ms + 0.5 ms * G >= 1.5 ms * k  <=>  G >= 3 (k - 1).
        let g = 3 * channels.max_per_module().saturating_sub(1) as u8;
        Self::new(m, g, 0, channels, ChannelSet::EMPTY)
    }

    /// M whose period t1 = 1 ms + 0.5 ms * M is nearest to 1 / `hz` (35 Hz -> 55, i.e. 28.5 ms).
    pub fn main_time_for_hz(hz: f64) -> Result<u16, RangeError> {
        let m = 2000.0 / hz - 2.0;
        if hz.is_finite() && hz > 0.0 && (0.0..=2047.0).contains(&m) {
            Ok(m.round() as u16)
        } else {
            Err(RangeError::Frequency(hz))
        }
    }

    pub fn main_time_m(&self) -> u16 {
        self.main_time_m
    }
    pub fn group_time_g(&self) -> u8 {
        self.group_time_g
    }
    pub fn low_freq_factor_n(&self) -> u8 {
        self.low_freq_factor_n
    }
    pub fn channels(&self) -> ChannelSet {
        self.channels
    }
    pub fn low_freq(&self) -> ChannelSet {
        self.low_freq
    }
    /// Stimulation period t1 in microseconds.
    pub fn period_us(&self) -> u32 {
        1000 + 500 * u32::from(self.main_time_m)
    }
    /// Spacing t2 of doublet/triplet pulses in microseconds.
    pub fn group_time_us(&self) -> u32 {
        1500 + 500 * u32::from(self.group_time_g)
    }
    pub fn frequency_hz(&self) -> f64 {
        1e6 / f64::from(self.period_us())
    }

    /// The documented constraints for pulse groups up to `largest` (see [`Update::largest_group`]).
    pub fn check_timing(&self, largest: PulseMode) -> Result<(), TimingError> {
        let t2_us = self.group_time_us();
        let required_us = 1500 * self.channels.max_per_module();
        if t2_us < required_us {
            return Err(TimingError::GroupTime { t2_us, required_us });
        }
        let t1_us = self.period_us();
        let required_us = largest.pulses() * t2_us + 1500;
        if t1_us < required_us {
            return Err(TimingError::MainTime { t1_us, required_us });
        }
        Ok(())
    }
}

/// New pulse parameters for one active channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ChannelUpdate {
    pub mode: PulseMode,
    pub pulse_width: PulseWidth,
    pub current: Current,
}

/// Channel List Mode Update: one block per active channel of the current Init, in channel order.
/// The wire carries no channel numbers, so the set is fixed at construction.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Update {
    pub(super) entries: Vec<(Channel, ChannelUpdate)>,
}

impl Update {
    /// `active` is the Init's [`ChannelListInit::channels`]; every one of them must appear exactly
    /// once, in increasing order.
    pub fn new(
        active: ChannelSet,
        entries: Vec<(Channel, ChannelUpdate)>,
    ) -> Result<Self, UpdateError> {
        if entries.is_empty() {
            return Err(UpdateError::Empty);
        }
        let mut prev: Option<Channel> = None;
        for &(ch, _) in &entries {
            if !active.contains(ch) {
                return Err(UpdateError::NotActive(ch));
            }
            if prev.is_some_and(|p| p >= ch) {
                return Err(UpdateError::OutOfOrder(ch));
            }
            prev = Some(ch);
        }
        let seen: ChannelSet = entries.iter().map(|&(ch, _)| ch).collect();
        match active.iter().find(|&ch| !seen.contains(ch)) {
            Some(missing) => Err(UpdateError::Missing(missing)),
            None => Ok(Self { entries }),
        }
    }
    pub fn entries(&self) -> &[(Channel, ChannelUpdate)] {
        &self.entries
    }
    /// The active set this update was built for; compare it with the Init that was sent.
    pub fn channels(&self) -> ChannelSet {
        self.entries.iter().map(|&(ch, _)| ch).collect()
    }
    /// Whether any output gets a pulse (nonzero current and pulse width).
    pub fn stimulates(&self) -> bool {
        self.entries
            .iter()
            .any(|(_, u)| u.current.milliamps() > 0 && u.pulse_width.micros() > 0)
    }
    /// Largest pulse group in the update, for [`ChannelListInit::check_timing`].
    pub fn largest_group(&self) -> PulseMode {
        self.entries
            .iter()
            .map(|(_, u)| u.mode)
            .max()
            .unwrap_or(PulseMode::Single)
    }
}
