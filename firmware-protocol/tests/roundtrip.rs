//! Property tests: every request and every reply survives emit → decoder
//! (in random chunks, after random garbage) → parse; and the decoder never
//! loses track of a byte on any input.
use firmware_protocol::params::{
    DeviceString, EndEffectorParams, EndEffectorState, HomeCmd, HomeParams, LeftSpace, Pose,
    PtpCmd, PtpCommonParams, PtpCoordinateParams, PtpJointParams, PtpJumpParams, PtpMode,
    StartDownload, Version, MAX_STRING_LEN,
};
use firmware_protocol::{Alarms, Command, CommandId, Decoder, Event, Reply, Request};
use proptest::prelude::*;

fn f() -> impl Strategy<Value = f32> {
    -1.0e4f32..1.0e4
}

fn f4() -> impl Strategy<Value = [f32; 4]> {
    [f(), f(), f(), f()]
}

fn text() -> impl Strategy<Value = DeviceString> {
    proptest::string::string_regex(&format!("[ -~]{{0,{MAX_STRING_LEN}}}"))
        .unwrap()
        .prop_map(|s| DeviceString::try_from(s.as_str()).unwrap())
}

fn state() -> impl Strategy<Value = EndEffectorState> {
    (any::<bool>(), any::<bool>())
        .prop_map(|(enable_ctrl, on)| EndEffectorState { enable_ctrl, on })
}

fn home_params() -> impl Strategy<Value = HomeParams> {
    f4().prop_map(|[x, y, z, r]| HomeParams { x, y, z, r })
}

fn end_effector() -> impl Strategy<Value = EndEffectorParams> {
    (f(), f(), f()).prop_map(|(x_bias, y_bias, z_bias)| EndEffectorParams {
        x_bias,
        y_bias,
        z_bias,
    })
}

fn joint_params() -> impl Strategy<Value = PtpJointParams> {
    (f4(), f4()).prop_map(|(velocity, acceleration)| PtpJointParams {
        velocity,
        acceleration,
    })
}

fn coordinate_params() -> impl Strategy<Value = PtpCoordinateParams> {
    f4().prop_map(|[a, b, c, d]| PtpCoordinateParams {
        xyz_velocity: a,
        r_velocity: b,
        xyz_acceleration: c,
        r_acceleration: d,
    })
}

fn jump_params() -> impl Strategy<Value = PtpJumpParams> {
    (f(), f()).prop_map(|(jump_height, z_limit)| PtpJumpParams {
        jump_height,
        z_limit,
    })
}

fn common_params() -> impl Strategy<Value = PtpCommonParams> {
    (f(), f()).prop_map(|(velocity_ratio, acceleration_ratio)| PtpCommonParams {
        velocity_ratio,
        acceleration_ratio,
    })
}

fn command() -> impl Strategy<Value = Command> {
    use Command::*;
    prop_oneof![
        Just(GetDeviceSn),
        Just(GetDeviceName),
        text().prop_map(SetDeviceName),
        Just(GetDeviceVersion),
        Just(GetPose),
        (any::<bool>(), f(), f()).prop_map(|(manual, rear_arm_angle, front_arm_angle)| {
            ResetPose(firmware_protocol::params::ResetPose {
                manual,
                rear_arm_angle,
                front_arm_angle,
            })
        }),
        Just(GetAlarms),
        Just(ClearAlarms),
        Just(GetHomeParams),
        home_params().prop_map(SetHomeParams),
        proptest::option::of(any::<u32>()).prop_map(|reserved| Home(HomeCmd { reserved })),
        Just(GetHomeStatus),
        Just(GetEndEffectorParams),
        end_effector().prop_map(SetEndEffectorParams),
        Just(GetSuctionCup),
        state().prop_map(SetSuctionCup),
        Just(GetGripper),
        state().prop_map(SetGripper),
        Just(GetPtpJointParams),
        joint_params().prop_map(SetPtpJointParams),
        Just(GetPtpCoordinateParams),
        coordinate_params().prop_map(SetPtpCoordinateParams),
        Just(GetPtpJumpParams),
        jump_params().prop_map(SetPtpJumpParams),
        Just(GetPtpCommonParams),
        common_params().prop_map(SetPtpCommonParams),
        (proptest::sample::select(PtpMode::ALL.to_vec()), f4())
            .prop_map(|(mode, [x, y, z, r])| Ptp(PtpCmd { mode, x, y, z, r })),
        any::<u32>().prop_map(|ms| Wait { ms }),
        Just(QueueStart),
        Just(QueueStop),
        Just(QueueForceStop),
        prop_oneof![
            (any::<u32>(), any::<u32>()).prop_map(|(total_loop, line_per_loop)| {
                StartDownload::U32 {
                    total_loop,
                    line_per_loop,
                }
            }),
            (any::<u8>(), any::<u8>()).prop_map(|(total_loop, line_per_loop)| {
                StartDownload::U8 {
                    total_loop,
                    line_per_loop,
                }
            }),
        ]
        .prop_map(QueueStartDownload),
        Just(QueueStopDownload),
        Just(QueueClear),
        Just(GetQueueCurrentIndex),
        Just(GetQueueLeftSpace),
        Just(GetQueueMotionFinish),
    ]
}

fn request() -> impl Strategy<Value = Request> {
    (command(), any::<bool>()).prop_map(|(command, queued)| {
        if queued {
            Request::queued(command)
        } else {
            Request::immediate(command)
        }
    })
}

fn setter_id() -> impl Strategy<Value = CommandId> {
    proptest::sample::select(
        CommandId::ALL
            .into_iter()
            .filter(|id| id.has_set())
            .collect::<Vec<_>>(),
    )
}

fn reply() -> impl Strategy<Value = Reply> {
    use Reply as R;
    prop_oneof![
        setter_id().prop_map(R::Ack),
        (setter_id(), any::<u64>()).prop_map(|(id, index)| R::Queued { id, index }),
        text().prop_map(R::DeviceSn),
        text().prop_map(R::DeviceName),
        (
            any::<[u8; 3]>(),
            proptest::collection::vec(any::<u8>(), 0..4)
        )
            .prop_map(
                |([major, minor, revision], extra)| R::DeviceVersion(Version {
                    major,
                    minor,
                    revision,
                    extra: heapless::Vec::from_slice(&extra).unwrap(),
                })
            ),
        (f4(), f4()).prop_map(|([x, y, z, r], joints)| R::Pose(Pose { x, y, z, r, joints })),
        any::<[u8; 16]>().prop_map(|bytes| R::Alarms(Alarms::from_bytes(bytes))),
        home_params().prop_map(R::HomeParams),
        any::<bool>().prop_map(R::HomeStatus),
        end_effector().prop_map(R::EndEffectorParams),
        state().prop_map(R::SuctionCup),
        state().prop_map(R::Gripper),
        joint_params().prop_map(R::PtpJointParams),
        coordinate_params().prop_map(R::PtpCoordinateParams),
        jump_params().prop_map(R::PtpJumpParams),
        common_params().prop_map(R::PtpCommonParams),
        any::<u64>().prop_map(R::QueueCurrentIndex),
        prop_oneof![
            any::<u32>().prop_map(LeftSpace::U32),
            any::<u64>().prop_map(LeftSpace::U64)
        ]
        .prop_map(R::QueueLeftSpace),
        any::<bool>().prop_map(R::QueueMotionFinish),
    ]
}

/// Garbage that holds no AA, so it cannot start a frame.
fn garbage() -> impl Strategy<Value = Vec<u8>> {
    proptest::collection::vec(any::<u8>().prop_filter("not AA", |&b| b != 0xAA), 0..20)
}

/// Decodes `stream` in chunks of `chunk` bytes; returns the frames' bytes.
fn frames(stream: &[u8], chunk: usize) -> Vec<Vec<u8>> {
    let mut decoder = Decoder::new();
    let mut out = Vec::new();
    for part in stream.chunks(chunk) {
        for event in decoder.feed(part) {
            if let Event::Frame { frame, .. } = event {
                out.push(frame.as_bytes().to_vec());
            }
        }
    }
    assert!(decoder.finish().is_none());
    out
}

proptest! {
    #[test]
    fn request_round_trip(req in request(), junk in garbage(), chunk in 1usize..40) {
        let bytes = req.encode().unwrap();
        prop_assert_eq!(bytes.len(), req.buffer_len());
        let stream = [&junk[..], &bytes[..]].concat();
        let got = frames(&stream, chunk);
        prop_assert_eq!(got.len(), 1);
        let frame = firmware_protocol::Frame::new_checked(&got[0][..]).unwrap();
        prop_assert_eq!(Request::parse(&frame).unwrap(), req);
    }

    #[test]
    fn reply_round_trip(rep in reply(), junk in garbage(), chunk in 1usize..40) {
        let bytes = rep.encode().unwrap();
        prop_assert_eq!(bytes.len(), rep.buffer_len());
        let stream = [&junk[..], &bytes[..]].concat();
        let got = frames(&stream, chunk);
        prop_assert_eq!(got.len(), 1);
        let frame = firmware_protocol::Frame::new_checked(&got[0][..]).unwrap();
        prop_assert_eq!(Reply::parse(&frame).unwrap(), rep);
    }

    #[test]
    fn reply_answers_its_request(req in request(), index in any::<u64>()) {
        if let Some(rep) = Reply::to_setter(&req, index) {
            prop_assert!(rep.answers(&req));
            let frame = rep.encode().unwrap();
            let req_frame = req.encode().unwrap();
            // Same ID and ctrl bytes on the wire.
            prop_assert_eq!(&frame[3..5], &req_frame[3..5]);
        }
    }

    #[test]
    fn decoder_accounts_for_every_byte(data in proptest::collection::vec(
        prop_oneof![Just(0xAAu8), any::<u8>()], 0..600), chunk in 1usize..64)
    {
        let mut decoder = Decoder::new();
        let mut next = 0u64;
        for part in data.chunks(chunk) {
            for event in decoder.feed(part) {
                let (offset, len) = match &event {
                    Event::Frame { offset, frame } => (*offset, frame.frame_len()),
                    Event::Skipped(skip) => (skip.offset, skip.len),
                };
                prop_assert_eq!(offset, next);
                prop_assert!(len > 0);
                next += len as u64;
            }
        }
        if let Some(skip) = decoder.finish() {
            prop_assert_eq!(skip.offset, next);
            next += skip.len as u64;
        }
        prop_assert_eq!(next, data.len() as u64);
    }
}

#[test]
fn all_ten_ptp_modes_round_trip() {
    for (i, mode) in PtpMode::ALL.into_iter().enumerate() {
        assert_eq!(mode as usize, i);
        let req = Request::queued(Command::Ptp(PtpCmd {
            mode,
            x: 1.0,
            y: 2.0,
            z: 3.0,
            r: 4.0,
        }));
        let bytes = req.encode().unwrap();
        assert_eq!(bytes[5], i as u8);
        let frame = firmware_protocol::Frame::new_checked(&bytes[..]).unwrap();
        assert_eq!(Request::parse(&frame).unwrap(), req);
    }
    let mut bad = Request::queued(Command::Ptp(PtpCmd {
        mode: PtpMode::JumpXyz,
        x: 0.0,
        y: 0.0,
        z: 0.0,
        r: 0.0,
    }))
    .encode()
    .unwrap();
    bad[5] = 10;
    let mut frame = firmware_protocol::Frame::new_unchecked(&mut bad[..]);
    frame.fill_checksum();
    assert_eq!(
        Request::parse(&frame),
        Err(firmware_protocol::Error::BadPtpMode { mode: 10 })
    );
}
