//! Per-command details: the length variants, ID 20's two directions, and
//! the errors that name what is wrong.
use firmware_protocol::params::{HomeCmd, LeftSpace, Version};
use firmware_protocol::{
    Command, CommandId, Ctrl, Error, ExpectedLen, Frame, FrameBytes, Reply, Request,
};

/// A frame with a correct checksum around any ID, ctrl and params.
fn frame(id: u8, ctrl: u8, params: &[u8]) -> FrameBytes {
    let mut bytes = FrameBytes::new();
    bytes
        .extend_from_slice(&[0xAA, 0xAA, params.len() as u8 + 2, id, ctrl])
        .unwrap();
    bytes.extend_from_slice(params).unwrap();
    bytes.push(0).unwrap();
    let mut f = Frame::new_unchecked(&mut bytes[..]);
    f.fill_checksum();
    bytes
}

fn request(id: u8, ctrl: u8, params: &[u8]) -> Result<Request, Error> {
    Request::parse(&Frame::new_unchecked(frame(id, ctrl, params)))
}

fn reply(id: u8, ctrl: u8, params: &[u8]) -> Result<Reply, Error> {
    Reply::parse(&Frame::new_unchecked(frame(id, ctrl, params)))
}

#[test]
fn alarms_get_and_clear_share_id_20() {
    assert_eq!(request(20, 0x00, &[]).unwrap().command, Command::GetAlarms);
    assert_eq!(
        request(20, 0x01, &[]).unwrap().command,
        Command::ClearAlarms
    );
    assert_eq!(reply(20, 0x01, &[]), Ok(Reply::Ack(CommandId::Alarms)));
    let mut bits = [0u8; 16];
    bits[2] = 0x02;
    let Reply::Alarms(alarms) = reply(20, 0x00, &bits).unwrap() else {
        panic!("not alarms");
    };
    assert!(alarms.contains(firmware_protocol::AlarmCode::PLAN_INVERSE_CALC));
    // There is no ID 21 (pydobot's enum is wrong).
    assert_eq!(request(21, 0x01, &[]), Err(Error::UnknownId { id: 21 }));
}

#[test]
fn home_command_takes_zero_or_four_bytes() {
    assert_eq!(
        request(31, 0x03, &[]).unwrap().command,
        Command::Home(HomeCmd { reserved: None })
    );
    assert_eq!(
        request(31, 0x03, &[7, 0, 0, 0]).unwrap().command,
        Command::Home(HomeCmd { reserved: Some(7) })
    );
    assert_eq!(
        request(31, 0x03, &[0, 0]),
        Err(Error::BadParamsLength {
            id: 31,
            expected: ExpectedLen::OneOf(0, 4),
            found: 2
        })
    );
    for reserved in [None, Some(0)] {
        let req = Request::queued(Command::Home(HomeCmd { reserved }));
        assert_eq!(req.buffer_len(), 6 + if reserved.is_some() { 4 } else { 0 });
    }
}

#[test]
fn version_has_three_or_more_bytes() {
    let Reply::DeviceVersion(v) = reply(2, 0x00, &[3, 7, 1]).unwrap() else {
        panic!()
    };
    assert_eq!((v.major, v.minor, v.revision, v.extra.len()), (3, 7, 1, 0));
    let Reply::DeviceVersion(v) = reply(2, 0x00, &[3, 7, 1, 2]).unwrap() else {
        panic!()
    };
    assert_eq!(v.extra.as_slice(), &[2]);
    assert_eq!(v.to_string(), "3.7.1 (extra bytes: 02)");
    assert_eq!(
        reply(2, 0x00, &[3, 7]),
        Err(Error::BadParamsLength {
            id: 2,
            expected: ExpectedLen::AtLeast(3),
            found: 2
        })
    );
    let _: Version = v;
}

#[test]
fn left_space_is_u32_or_u64() {
    assert_eq!(
        reply(247, 0x00, &[32, 0, 0, 0]),
        Ok(Reply::QueueLeftSpace(LeftSpace::U32(32)))
    );
    let Reply::QueueLeftSpace(space) = reply(247, 0x00, &[1, 2, 0, 0, 0, 0, 0, 0]).unwrap() else {
        panic!()
    };
    assert_eq!(space.slots(), 0x201);
    assert!(reply(247, 0x00, &[1, 2]).is_err());
}

#[test]
fn setter_replies_are_empty_or_an_index() {
    assert_eq!(reply(62, 0x01, &[]), Ok(Reply::Ack(CommandId::SuctionCup)));
    assert_eq!(
        reply(62, 0x03, &[9, 0, 0, 0, 0, 0, 0, 0]),
        Ok(Reply::Queued {
            id: CommandId::SuctionCup,
            index: 9
        })
    );
    // A queued index is a u64: pydobot's Windows 'L' (4 bytes) is refused.
    assert_eq!(
        reply(84, 0x03, &[9, 0, 0, 0]),
        Err(Error::BadParamsLength {
            id: 84,
            expected: ExpectedLen::Exactly(8),
            found: 4
        })
    );
    assert!(reply(62, 0x01, &[1, 1]).is_err());
    // Getter data: suction cup state.
    let Reply::SuctionCup(state) = reply(62, 0x00, &[1, 1]).unwrap() else {
        panic!()
    };
    assert!(state.enable_ctrl && state.on);
}

#[test]
fn strings_are_nul_terminated() {
    let Reply::DeviceSn(sn) = reply(0, 0x00, b"DM-123\0").unwrap() else {
        panic!()
    };
    assert_eq!(sn.as_str(), "DM-123");
    let req = Request::immediate(Command::SetDeviceName("cell-1".try_into().unwrap()));
    assert_eq!(&req.encode().unwrap()[5..12], b"cell-1\0");
    assert_eq!(
        reply(0, 0x00, &[0xFF, 0xFE, 0]),
        Err(Error::BadString { id: 0 })
    );
}

#[test]
fn ctrl_must_fit_the_command() {
    // GetPose has no setter; a getter cannot be queued; target/slave bits
    // are not a Magician's.
    assert_eq!(
        request(10, 0x01, &[]),
        Err(Error::UnsupportedCtrl {
            id: 10,
            ctrl: Ctrl::SET
        })
    );
    assert!(request(10, 0x02, &[]).is_err());
    assert!(request(10, 0x10, &[]).is_err());
    assert!(request(84, 0x00, &[]).is_err());
    // Getters carry no params.
    assert!(request(10, 0x00, &[0]).is_err());
}

#[test]
fn checksum_is_checked_by_parse() {
    let mut bytes = frame(10, 0x00, &[]);
    bytes[5] ^= 1;
    assert_eq!(
        Request::parse(&Frame::new_unchecked(&bytes[..])),
        Err(Error::BadChecksum {
            expected: 0xF6,
            found: 0xF7
        })
    );
}

#[test]
fn errors_explain_themselves() {
    let err = Error::BadChecksum {
        expected: 0x93,
        found: 0x94,
    };
    assert_eq!(err.to_string(), "bad checksum: expected 0x93, found 0x94");
    assert_eq!(
        Error::BadParamsLength {
            id: 31,
            expected: ExpectedLen::OneOf(0, 4),
            found: 2
        }
        .to_string(),
        "ID 31: 2 param bytes, the command has 0 or 4"
    );
}
