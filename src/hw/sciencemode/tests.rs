//! Byte-level tests of the ScienceMode codec: the official vectors, limits, refusals, garbage.

use super::*;
use proptest::prelude::*;

fn ch(n: u8) -> Channel {
    Channel::new(n).unwrap()
}
fn set(chs: &[u8]) -> ChannelSet {
    chs.iter().map(|&n| ch(n)).collect()
}
fn cu(mode: PulseMode, us: u16, ma: u8) -> ChannelUpdate {
    let (pulse_width, current) = (
        PulseWidth::from_micros(us).unwrap(),
        Current::from_milliamps(ma).unwrap(),
    );
    ChannelUpdate {
        mode,
        pulse_width,
        current,
    }
}
/// Bypasses the even-current rule: the official examples use 55 mA, which we never send.
fn raw_cu(mode: PulseMode, us: u16, ma: u8) -> ChannelUpdate {
    let (pulse_width, current) = (PulseWidth(us), Current(ma));
    ChannelUpdate {
        mode,
        pulse_width,
        current,
    }
}
fn single(n: u8, us: u16, ma: u8) -> Command {
    let ChannelUpdate {
        pulse_width,
        current,
        ..
    } = cu(PulseMode::Single, us, ma);
    Command::SinglePulse {
        channel: ch(n),
        pulse_width,
        current,
    }
}
fn init(m: u16, g: u8, n: u8, chs: &[u8], low: &[u8]) -> ChannelListInit {
    ChannelListInit::new(m, g, n, set(chs), set(low)).unwrap()
}
fn update(entries: &[(u8, ChannelUpdate)]) -> Command {
    let entries: Vec<_> = entries.iter().map(|&(n, u)| (ch(n), u)).collect();
    let active = entries.iter().map(|&(c, _)| c).collect();
    Command::Update(Update::new(active, entries).unwrap())
}
/// Encodes to exactly `bytes`, and decodes them back using all of them.
fn vector(cmd: &Command, bytes: &[u8]) {
    assert_eq!(cmd.encode(), bytes, "encode {cmd:?}");
    assert_eq!(cmd.encoded_len(), bytes.len());
    let active = if let Command::Update(u) = cmd {
        Some(u.channels())
    } else {
        None
    };
    assert_eq!(
        Command::decode(bytes, active),
        Ok((cmd.clone(), bytes.len())),
        "decode {bytes:02X?}"
    );
}
fn init2() -> ChannelListInit {
    init(31, 9, 2, &[2, 3, 6, 8], &[2, 3])
}
/// An official example with an odd current: the bit layout parses exactly, and `decode`
/// then refuses the value, as an emulator should.
fn odd_vector(cmd: &Command, bytes: &[u8], active: Option<ChannelSet>) {
    assert_eq!(cmd.encode(), bytes, "encode {cmd:?}");
    assert_eq!(
        parse(bytes, active),
        Ok((cmd.clone(), bytes.len())),
        "parse {bytes:02X?}"
    );
    let odd = DecodeError::Range(RangeError::Current(55));
    assert_eq!(Command::decode(bytes, active), Err(odd));
}
fn update2() -> Command {
    use PulseMode::*;
    update(&[
        (2, cu(Single, 100, 52)),
        (3, raw_cu(Triplet, 200, 55)),
        (6, cu(Doublet, 300, 72)),
        (8, cu(Doublet, 400, 92)),
    ])
}
const UPDATE2: [u8; 13] = [
    0xBB, 0x00, 0x64, 0x34, 0x41, 0x48, 0x37, 0x22, 0x2C, 0x48, 0x23, 0x10, 0x5C,
];

#[test]
fn official_single_pulses() {
    vector(
        &single(3, 200, 120),
        &[
            0xE2, // 1 | 11 single pulse | C = (2 + 200 + 120) % 32 = 2
            0x21, // 0 | Ch = 2 (channel 3) | XX | P8 P7 = 01 (200 = 1_1001000)
            0x48, // P6..P0 = 1001000 = 72
            0x78, // I = 120
        ],
    );
    let (pulse_width, current) = (PulseWidth(221), Current(55));
    odd_vector(
        &Command::SinglePulse {
            channel: ch(6),
            pulse_width,
            current,
        },
        &[
            0xF9, // 1 | 11 | C = (5 + 221 + 55) % 32 = 25
            0x51, // 0 | Ch = 5 | XX | P8 P7 = 01 (221 = 1_1011101)
            0x5D, // P6..P0 = 93
            0x37, // I = 55
        ],
        None,
    );
}

#[test]
fn official_inits() {
    vector(
        &Command::Init(init(98, 7, 1, &[1, 2, 5], &[5])),
        &[
            0x94, // 1 | 00 init | C = (1 + 0x13 + 0x10 + 7 + 98) % 8 = 5 | N2 N1 = 00
            0x44, // 0 | N0 = 1 | S7..S2 = 000100
            0x62, // 0 | S1 S0 = 11 | L7..L3 = 00010
            0x00, // 0 | L2..L0 = 000 | XX | G4 G3 = 00
            0x70, // 0 | G2..G0 = 111 | M10..M7 = 0000
            0x62, // M6..M0 = 98
        ],
    );
    vector(
        &Command::Init(init2()),
        &[
            0x99, // 1 | 00 | C = (2 + 0xA6 + 0x06 + 9 + 31) % 8 = 6 | N2 N1 = 01
            0x29, // 0 | N0 = 0 | S7..S2 = 101001
            0x40, // 0 | S1 S0 = 10 | L7..L3 = 00000
            0x61, // 0 | L2..L0 = 110 | XX | G4 G3 = 01
            0x10, // 0 | G2..G0 = 001 | M10..M7 = 0000
            0x1F, // M6..M0 = 31
        ],
    );
}

#[test]
fn official_update() {
    #[rustfmt::skip]
    let expected = [
        0xBB, // 1 | 01 update | C = (152 + 257 + 373 + 493) % 32 = 27
        0x00, // ch2: 0 | Md = 0 single | XXX | P8 P7 = 00
        0x64, //      P = 100
        0x34, //      I = 52
        0x41, // ch3: 0 | Md = 2 triplet | XXX | P8 P7 = 01
        0x48, //      P6..P0 = 72 (200)
        0x37, //      I = 55
        0x22, // ch6: 0 | Md = 1 doublet | XXX | P8 P7 = 10
        0x2C, //      P6..P0 = 44 (300)
        0x48, //      I = 72
        0x23, // ch8: 0 | Md = 1 doublet | XXX | P8 P7 = 11
        0x10, //      P6..P0 = 16 (400)
        0x5C, //      I = 92
    ];
    assert_eq!(expected, UPDATE2);
    odd_vector(&update2(), &UPDATE2, Some(init2().channels()));
}

#[test]
fn computed_vectors() {
    vector(
        &single(1, 200, 20),
        &[
            0xFC, // 1 | 11 | C = (0 + 200 + 20) % 32 = 28
            0x01, // 0 | Ch = 0 | XX | P8 P7 = 01
            0x48, // P6..P0 = 72
            0x14, // I = 20
        ],
    );
    vector(
        &Command::Init(init(38, 0, 0, &[1], &[])),
        &[
            0x9C, // 1 | 00 | C = (0 + 1 + 0 + 0 + 38) % 8 = 7 | N2 N1 = 00
            0x00, // 0 | N0 = 0 | S7..S2 = 0
            0x20, // 0 | S1 S0 = 01 | L = 0
            0x00, // 0 | L = 0 | XX | G4 G3 = 0
            0x00, // 0 | G = 0 | M10..M7 = 0
            0x26, // M = 38
        ],
    );
    vector(
        &update(&[(1, cu(PulseMode::Single, 200, 20))]),
        &[
            0xBC, // 1 | 01 | C = 220 % 32 = 28
            0x01, // 0 | Md = 0 | XXX | P8 P7 = 01
            0x48, // P6..P0 = 72
            0x14, // I = 20
        ],
    );
    vector(
        &update(&[(1, cu(PulseMode::Single, 0, 0))]),
        &[
            0xA0, // 1 | 01 | C = 0
            0x00, // Md = 0, P8 P7 = 0
            0x00, // P = 0
            0x00, // I = 0
        ],
    );
    vector(
        &Command::Stop,
        &[
            0xC0, // 1 | 10 stop | 00000
        ],
    );
}

#[test]
fn checksums() {
    assert_eq!(init_checksum(1, 0x13, 0x10, 7, 98), 5);
    assert_eq!(init_checksum(2, 0xA6, 0x06, 9, 31), 6);
    assert_eq!(init_checksum(7, 0xFF, 0xFF, 31, 2047), 3); // 2595 % 8
    assert_eq!(single_checksum(2, 200, 120), 2);
    assert_eq!(single_checksum(5, 221, 55), 25);
    assert_eq!(single_checksum(7, 500, 126), 25); // 633 % 32
    let Command::Update(u) = update2() else {
        unreachable!()
    };
    assert_eq!(update_checksum(u.entries().iter().map(|(_, c)| *c)), 27); // 1275 % 32
}

#[test]
fn fields_at_limits() {
    vector(
        &Command::Init(init(0, 0, 0, &[1], &[])),
        &[
            0x84, // 1 | 00 | C = 1 | N2 N1 = 00
            0x00, // N0 = 0, S7..S2 = 0
            0x20, // S1 S0 = 01, L = 0
            0x00, // L = 0, G4 G3 = 0
            0x00, // G = 0, M high = 0
            0x00, // M = 0
        ],
    );
    vector(
        &Command::Init(init(
            2047,
            31,
            7,
            &[1, 2, 3, 4, 5, 6, 7, 8],
            &[1, 2, 3, 4, 5, 6, 7, 8],
        )),
        &[
            0x8F, // 1 | 00 | C = 2595 % 8 = 3 | N2 N1 = 11
            0x7F, // N0 = 1 | S7..S2 all set
            0x7F, // S1 S0 | L7..L3 all set
            0x73, // L2..L0 set | XX stay 0 | G4 G3 = 11
            0x7F, // G2..G0 set | M10..M7 set
            0x7F, // M6..M0 set
        ],
    );
    vector(
        &update(&[(8, cu(PulseMode::Triplet, 500, 126))]),
        &[
            0xB4, // 1 | 01 | C = (2 + 500 + 126) % 32 = 20
            0x43, // 0 | Md = 2 | XXX | P8 P7 = 11 (500 = 11_1110100)
            0x74, // P6..P0 = 116
            0x7E, // I = 126
        ],
    );
    vector(
        &single(8, 500, 126),
        &[
            0xF9, // 1 | 11 | C = (7 + 500 + 126) % 32 = 25
            0x73, // 0 | Ch = 7 | XX | P8 P7 = 11
            0x74, // P6..P0 = 116
            0x7E, // I = 126
        ],
    );
    vector(
        &single(1, 20, 0),
        &[
            0xF4, // 1 | 11 | C = 20
            0x00, // Ch = 0, P8 P7 = 0
            0x14, // P = 20, the smallest non-zero width
            0x00, // I = 0
        ],
    );
    vector(&single(1, 0, 0), &[0xE0, 0x00, 0x00, 0x00]); // all-zero pulse, C = 0
}

#[test]
fn refuses_out_of_range_values() {
    assert_eq!(Current::from_milliamps(1), Err(RangeError::Current(1)));
    assert_eq!(Current::from_milliamps(125), Err(RangeError::Current(125)));
    assert_eq!(Current::from_milliamps(127), Err(RangeError::Current(127)));
    assert_eq!(Current::from_milliamps(128), Err(RangeError::Current(128)));
    assert_eq!(Current::from_milliamps(126), Ok(Current::MAX));
    assert_eq!(PulseWidth::from_micros(10), Err(RangeError::PulseWidth(10)));
    assert_eq!(PulseWidth::from_micros(19), Err(RangeError::PulseWidth(19)));
    assert_eq!(
        PulseWidth::from_micros(501),
        Err(RangeError::PulseWidth(501))
    );
    assert_eq!(PulseWidth::from_micros(500), Ok(PulseWidth::MAX));
    assert_eq!(Channel::new(0), Err(RangeError::Channel(0)));
    assert_eq!(Channel::new(9), Err(RangeError::Channel(9)));
    let (one, none) = (set(&[1]), ChannelSet::EMPTY);
    assert_eq!(
        ChannelListInit::new(2048, 0, 0, one, none),
        Err(RangeError::MainTime(2048))
    );
    assert_eq!(
        ChannelListInit::new(0, 32, 0, one, none),
        Err(RangeError::GroupTime(32))
    );
    assert_eq!(
        ChannelListInit::new(0, 0, 8, one, none),
        Err(RangeError::LowFreqFactor(8))
    );
    assert_eq!(
        ChannelListInit::new(0, 0, 0, none, none),
        Err(RangeError::NoChannels)
    );
    let err = ChannelListInit::new(0, 0, 0, one, set(&[2]));
    assert_eq!(
        err,
        Err(RangeError::LowFreqNotActive {
            low: 0b10,
            active: 0b01
        })
    );
}

#[test]
fn update_must_match_the_init() {
    let (u, active) = (cu(PulseMode::Single, 200, 20), set(&[2, 5]));
    assert_eq!(Update::new(active, vec![]), Err(UpdateError::Empty));
    assert_eq!(
        Update::new(active, vec![(ch(2), u), (ch(3), u)]),
        Err(UpdateError::NotActive(ch(3)))
    );
    assert_eq!(
        Update::new(active, vec![(ch(5), u), (ch(2), u)]),
        Err(UpdateError::OutOfOrder(ch(2)))
    );
    assert_eq!(
        Update::new(active, vec![(ch(2), u), (ch(2), u)]),
        Err(UpdateError::OutOfOrder(ch(2)))
    );
    assert_eq!(
        Update::new(active, vec![(ch(2), u)]),
        Err(UpdateError::Missing(ch(5)))
    );
    assert!(Update::new(active, vec![(ch(2), u), (ch(5), u)]).is_ok());
}

#[test]
fn frequency_and_timing() {
    assert_eq!(ChannelListInit::main_time_for_hz(35.0), Ok(55)); // 28.57 ms -> 28.5 ms
    assert_eq!(ChannelListInit::main_time_for_hz(50.0), Ok(38)); // 20 ms
    assert_eq!(ChannelListInit::main_time_for_hz(20.0), Ok(98)); // 50 ms
    assert_eq!(ChannelListInit::main_time_for_hz(1000.0), Ok(0)); // 1 ms
    for hz in [0.0, -35.0, f64::NAN, f64::INFINITY, 1001.0, 0.97] {
        assert!(ChannelListInit::main_time_for_hz(hz).is_err(), "{hz} Hz");
    }
    let paper = ChannelListInit::at_frequency(35.0, set(&[1])).unwrap();
    assert_eq!(
        (paper.main_time_m(), paper.group_time_g(), paper.period_us()),
        (55, 0, 28_500)
    );
    assert!((paper.frequency_hz() - 35.088).abs() < 1e-3);
    assert_eq!(paper.check_timing(PulseMode::Triplet), Ok(()));
    // Four channels on module A need t2 >= 6 ms: G = 9.
    let busy = ChannelListInit::at_frequency(35.0, set(&[1, 2, 3, 4, 5])).unwrap();
    assert_eq!((busy.group_time_g(), busy.group_time_us()), (9, 6000));
    assert_eq!(busy.check_timing(PulseMode::Triplet), Ok(()));
    let tight = init(98, 2, 0, &[1, 2, 3], &[]); // t2 = 2.5 ms < 3 * 1.5 ms
    assert_eq!(
        tight.check_timing(PulseMode::Single),
        Err(TimingError::GroupTime {
            t2_us: 2500,
            required_us: 4500
        })
    );
    // The official second Init allows doublets, but not the triplet its own update uses.
    assert_eq!(init2().check_timing(PulseMode::Doublet), Ok(()));
    let Command::Update(u) = update2() else {
        unreachable!()
    };
    assert_eq!(u.largest_group(), PulseMode::Triplet);
    assert_eq!(
        init2().check_timing(u.largest_group()),
        Err(TimingError::MainTime {
            t1_us: 16_500,
            required_us: 19_500
        })
    );
}

#[test]
fn decode_refuses_bad_frames() {
    use DecodeError::*;
    let (one, two) = (Some(set(&[1])), Some(set(&[1, 2])));
    let low = Range(RangeError::LowFreqNotActive {
        low: 0b10,
        active: 0b01,
    });
    #[rustfmt::skip]
    let cases: &[(&[u8], Option<ChannelSet>, DecodeError)] = &[
        (&[], None, Truncated { needed: 1, have: 0 }),
        (&[0x21, 0x48, 0x78], None, NoStartByte(0x21)), // joined mid-frame
        (&[0xE2, 0xA1, 0x48, 0x78], None, FrameTooShort { expected: 4, at: 1 }), // bit 7 in B2
        (&[0xE2, 0x21, 0x48, 0xC0], None, FrameTooShort { expected: 4, at: 3 }),
        (&[0xE3, 0x21, 0x48, 0x78], None, BadChecksum { expected: 2, found: 3 }),
        (&[0xE2, 0x21, 0x48], None, Truncated { needed: 4, have: 3 }),
        (&[0x94, 0x44, 0x62, 0x00, 0x70], None, Truncated { needed: 6, have: 5 }),
        (&[0x94, 0x44, 0x62, 0x00, 0x70, 0x63], None, BadChecksum { expected: 6, found: 5 }), // M = 99
        (&[0x94, 0x44, 0x62, 0x0C, 0x70, 0x62], None, ReservedBits { at: 3 }), // X bits of B4
        (&[0xE2, 0x2D, 0x48, 0x78], None, ReservedBits { at: 1 }), // X bits of B2
        (&[0xC1], None, ReservedBits { at: 0 }), // stop with low bits set
        (&[0xBC, 0x01, 0x48, 0x14], None, NoInit),
        (&[0xBC, 0x01, 0x48, 0x14], Some(ChannelSet::EMPTY), NoInit),
        (&[0xA3, 0x60, 0x00, 0x00], one, BadPulseMode), // Md = 3, C = 3
        (&[0xA0, 0x04, 0x00, 0x00], one, ReservedBits { at: 1 }), // X bits of a block
        // A one-channel update while two are active: the next start byte arrives early...
        (&[0xBC, 0x01, 0x48, 0x14, 0xC0], two, FrameTooShort { expected: 7, at: 4 }),
        (&[0xBC, 0x01, 0x48, 0x14], two, Truncated { needed: 7, have: 4 }),
        // ...and a two-channel one (C = 440 % 32 = 24) while one is: the checksum covers both.
        (&[0xB8, 0x01, 0x48, 0x14, 0x01, 0x48, 0x14], one, BadChecksum { expected: 28, found: 24 }),
        // Well-formed frames carrying undocumented values.
        (&[0xE1, 0x00, 0x00, 0x01], None, Range(RangeError::Current(1))),
        (&[0xFF, 0x00, 0x00, 0x7F], None, Range(RangeError::Current(127))),
        (&[0xEA, 0x00, 0x0A, 0x00], None, Range(RangeError::PulseWidth(10))),
        (&[0xF5, 0x03, 0x75, 0x00], None, Range(RangeError::PulseWidth(501))),
        (&[0x80, 0x00, 0x00, 0x00, 0x00, 0x00], None, Range(RangeError::NoChannels)),
        (&[0x8C, 0x00, 0x20, 0x20, 0x00, 0x00], None, low), // L = ch 2, S = ch 1, C = 3
    ];
    for &(bytes, active, err) in cases {
        assert_eq!(Command::decode(bytes, active), Err(err), "{bytes:02X?}");
    }
    let for_two = [0xB8, 0x01, 0x48, 0x14, 0x01, 0x48, 0x14];
    assert_eq!(
        Command::decode(&for_two, two).map(|(c, _)| c.encode()),
        Ok(for_two.to_vec())
    );
}

#[test]
fn decoder_tracks_the_init() {
    use PulseMode::*;
    #[rustfmt::skip]
    let even = [
        0xBA, // 1 | 01 | C = (1275 - 1) % 32 = 26
        0x00, 0x64, 0x34, // ch2 single 100 us 52 mA
        0x41, 0x48, 0x36, // ch3 triplet 200 us 54 mA
        0x22, 0x2C, 0x48, // ch6 doublet 300 us 72 mA
        0x23, 0x10, 0x5C, // ch8 doublet 400 us 92 mA
    ];
    let even_update = update(&[
        (2, cu(Single, 100, 52)),
        (3, cu(Triplet, 200, 54)),
        (6, cu(Doublet, 300, 72)),
        (8, cu(Doublet, 400, 92)),
    ]);
    let mut stream = Command::Init(init2()).encode(); // 0..6
    stream.extend(UPDATE2); // 6..19, 55 mA
    stream.extend(even); // 19..32
    stream.extend([0xC0]); // 32: stop
    stream.extend(even); // 33..
    let mut dec = Decoder::new();
    let (cmd, used) = dec.decode(&stream).unwrap();
    let active = Some(init2().channels());
    assert_eq!(
        (cmd, used, dec.active()),
        (Command::Init(init2()), 6, active)
    );
    let odd = DecodeError::Range(RangeError::Current(55));
    assert_eq!(dec.decode(&stream[6..]), Err(odd));
    assert_eq!(resync(&stream[6..]), 13); // skip the refused frame
    assert_eq!(dec.decode(&stream[19..]), Ok((even_update, 13)));
    assert_eq!(dec.active(), active);
    let (cmd, used) = dec.decode(&stream[32..]).unwrap();
    assert_eq!((cmd, used, dec.active()), (Command::Stop, 1, None));
    assert_eq!(dec.decode(&stream[33..]), Err(DecodeError::NoInit));
    assert_eq!(resync(&[0x01, 0x02, 0xC0, 0x00]), 2); // garbage before a start byte
    assert_eq!(resync(&[0x01, 0x02]), 2);
}

#[test]
fn acks() {
    let ack = |ident, ok| Ack { ident, ok };
    assert_eq!(Ack::parse(0xC1), ack(Ident::SinglePulse, true));
    assert_eq!(Ack::parse(0xC0), ack(Ident::SinglePulse, false));
    assert_eq!(Ack::parse(0x01), ack(Ident::Init, true));
    assert_eq!(Ack::parse(0x00), ack(Ident::Init, false));
    assert_eq!(Ack::parse(0x41), ack(Ident::Update, true));
    assert_eq!(Ack::parse(0x40), ack(Ident::Update, false));
    assert_eq!(Ack::parse(0x81), ack(Ident::Stop, true));
    assert_eq!(Ack::parse(0x80), ack(Ident::Stop, false));
    assert_eq!(Ack::parse(0xFF), ack(Ident::SinglePulse, true)); // bits 5..1 undefined
    assert_eq!(Ack::parse(0x3E), ack(Ident::Init, false));
    assert_eq!(Ack::expected_for(&single(1, 0, 0)).to_byte(), 0xC1);
    assert_eq!(Ack::expected_for(&Command::Init(init2())).to_byte(), 0x01);
    assert_eq!(Ack::expected_for(&update2()).to_byte(), 0x41);
    assert_eq!(Ack::expected_for(&Command::Stop).to_byte(), 0x81);
    assert_ne!(Ack::parse(0xC0), Ack::expected_for(&single(1, 0, 0)));
    assert_ne!(Ack::parse(0x41), Ack::expected_for(&Command::Stop));
}

fn arb_set() -> impl Strategy<Value = ChannelSet> {
    (1u8..=255).prop_map(ChannelSet::from_bits)
}
fn arb_channel_update() -> impl Strategy<Value = ChannelUpdate> {
    let mode = prop_oneof![
        Just(PulseMode::Single),
        Just(PulseMode::Doublet),
        Just(PulseMode::Triplet)
    ];
    let us = prop_oneof![Just(0u16), 20u16..=500];
    (mode, us, 0u8..=63).prop_map(|(mode, us, half)| cu(mode, us, 2 * half))
}
fn arb_command() -> impl Strategy<Value = Command> {
    let init =
        (0u16..=2047, 0u8..=31, 0u8..=7, arb_set(), any::<u8>()).prop_map(|(m, g, n, s, l)| {
            let low = ChannelSet::from_bits(l & s.bits());
            Command::Init(ChannelListInit::new(m, g, n, s, low).unwrap())
        });
    let update = arb_set().prop_flat_map(|s| {
        proptest::collection::vec(arb_channel_update(), s.len()).prop_map(move |us| {
            Command::Update(Update::new(s, s.iter().zip(us).collect()).unwrap())
        })
    });
    let single = (1u8..=8, arb_channel_update()).prop_map(|(n, u)| Command::SinglePulse {
        channel: ch(n),
        pulse_width: u.pulse_width,
        current: u.current,
    });
    prop_oneof![init, update, Just(Command::Stop), single]
}

proptest! {
    #[test]
    fn round_trip(cmd in arb_command(), next in arb_command()) {
        let mut bytes = cmd.encode();
        let len = bytes.len();
        bytes.extend(next.encode()); // decoding stops at the frame's end
        let active = if let Command::Update(u) = &cmd { Some(u.channels()) } else { None };
        prop_assert_eq!(Command::decode(&bytes, active), Ok((cmd, len)));
    }

    #[test]
    fn framing_bits(cmd in arb_command()) {
        let bytes = cmd.encode();
        prop_assert_eq!(bytes.len(), cmd.encoded_len());
        prop_assert!(bytes[0] & 0x80 != 0);
        prop_assert!(bytes[1..].iter().all(|b| b & 0x80 == 0));
    }

    #[test]
    fn decode_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..32), s in any::<u8>()) {
        let _ = Command::decode(&bytes, Some(ChannelSet::from_bits(s)));
        let _ = Command::decode(&bytes, None);
    }
}
