//! ScienceMode (first version, RehaStim 1) wire codec: commands and acks <-> bytes, no I/O.
//!
//! Facts and test vectors: `shared/reference/sciencemode1.md`. Every value type refuses out-of-range
//! input at construction, so whatever can be encoded is something the device documents; decoding
//! applies the same checks, so an emulator flags any host frame the real device would not expect.

use thiserror::Error;

/// Bit 7 marks the first byte of a command; every later byte carries 7 payload bits.
const START: u8 = 0x80;
const PAYLOAD: u8 = 0x7F;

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

/// A stimulation channel, 1..=8 as labelled on the device (the wire uses 0-based numbers).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Channel(u8);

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
pub struct ChannelSet(u8);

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
pub struct PulseWidth(u16);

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
pub struct Current(u8);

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
    main_time_m: u16,
    group_time_g: u8,
    low_freq_factor_n: u8,
    channels: ChannelSet,
    low_freq: ChannelSet,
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
    entries: Vec<(Channel, ChannelUpdate)>,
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

/// Bits 6..5 of a command's first byte, bits 7..6 of its ack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Ident {
    Init = 0,
    Update = 1,
    Stop = 2,
    SinglePulse = 3,
}

impl Ident {
    fn from_bits(bits: u8) -> Self {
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
fn parse(bytes: &[u8], active: Option<ChannelSet>) -> Result<(Command, usize), DecodeError> {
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

/// C = (N + S + L + G + M) mod 8.
fn init_checksum(n: u8, s: u8, l: u8, g: u8, m: u16) -> u8 {
    ((u32::from(n) + u32::from(s) + u32::from(l) + u32::from(g) + u32::from(m)) % 8) as u8
}

/// C = sum over channels of (Md + P + I), mod 32.
fn update_checksum(blocks: impl Iterator<Item = ChannelUpdate>) -> u8 {
    let sum: u32 = blocks
        .map(|u| u.mode as u32 + u32::from(u.pulse_width.0) + u32::from(u.current.0))
        .sum();
    (sum % 32) as u8
}

/// C = (Ch + P + I) mod 32, with the 0-based channel.
fn single_checksum(ch: u8, p: u16, i: u8) -> u8 {
    ((u32::from(ch) + u32::from(p) + u32::from(i)) % 32) as u8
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

#[cfg(test)]
mod tests;
