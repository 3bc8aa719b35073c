//! The reference frames of dobot-protocol.md §7 (`firmware_protocol::
//! reference`), byte for byte, in the four smoltcp directions:
//! deconstruct, construct, parse, emit.
use firmware_protocol::params::{PtpCmd, PtpMode};
use firmware_protocol::reference::{Message, VECTORS};
use firmware_protocol::{Command, Ctrl, Decoder, Event, Frame, Reply, Request};

fn header(message: &Message) -> (u8, Ctrl) {
    match message {
        Message::Request(r) => (r.id().byte(), r.ctrl()),
        Message::Reply(r) => (r.id().byte(), r.ctrl()),
    }
}

#[test]
fn test_deconstruct() {
    for v in &VECTORS {
        let frame = Frame::new_checked(v.bytes).unwrap_or_else(|e| panic!("{}: {e}", v.name));
        let last = v.bytes.len() - 1;
        assert_eq!(usize::from(frame.length()), v.bytes.len() - 4, "{}", v.name);
        assert_eq!((frame.id(), frame.ctrl()), header(&v.message), "{}", v.name);
        assert_eq!(frame.params(), &v.bytes[5..last], "{}", v.name);
        assert_eq!(frame.checksum(), v.bytes[last], "{}", v.name);
        assert_eq!(frame.check_checksum(), Ok(()), "{}", v.name);
    }
}

#[test]
fn test_construct() {
    for v in &VECTORS {
        let mut buf = vec![0x55; v.bytes.len()];
        let mut frame = Frame::new_unchecked(&mut buf[..]);
        frame.set_header();
        frame.set_length(v.bytes[2]);
        frame.set_id(v.bytes[3]);
        frame.set_ctrl(Ctrl::from_bits(v.bytes[4]));
        frame
            .params_mut()
            .copy_from_slice(&v.bytes[5..v.bytes.len() - 1]);
        frame.fill_checksum();
        assert_eq!(buf, v.bytes, "{}", v.name);
    }
}

#[test]
fn test_parse() {
    for v in &VECTORS {
        let frame = Frame::new_checked(v.bytes).unwrap();
        let parsed = match v.message {
            Message::Request(_) => Message::Request(Request::parse(&frame).unwrap()),
            Message::Reply(_) => Message::Reply(Reply::parse(&frame).unwrap()),
        };
        assert_eq!(parsed, v.message, "{}", v.name);
    }
}

#[test]
fn test_emit() {
    for v in &VECTORS {
        let mut buf = vec![0x55; v.bytes.len()];
        let mut frame = Frame::new_unchecked(&mut buf[..]);
        let len = match &v.message {
            Message::Request(r) => r.emit(&mut frame).map(|()| r.buffer_len()),
            Message::Reply(r) => r.emit(&mut frame).map(|()| r.buffer_len()),
        };
        assert_eq!(len, Ok(v.bytes.len()), "{}", v.name);
        assert_eq!(buf, v.bytes, "{}", v.name);
    }
}

#[test]
fn test_issue_example_frame() {
    let request = Request::queued(Command::Ptp(PtpCmd {
        mode: PtpMode::MovjXyz,
        x: 200.0,
        y: 0.0,
        z: 50.0,
        r: 0.0,
    }));
    assert_eq!(&request.encode().unwrap()[..], VECTORS[0].bytes);
    assert_eq!(
        request.to_string(),
        "SetPTPCmd MOVJ_XYZ x=200 y=0 z=50 r=0 (queued)"
    );
}

#[test]
fn test_emit_into_short_buffer_is_an_error() {
    let Message::Request(request) = &VECTORS[0].message else {
        unreachable!()
    };
    let mut buf = [0u8; 22];
    assert!(request
        .emit(&mut Frame::new_unchecked(&mut buf[..]))
        .is_err());
}

#[test]
fn test_reply_matches_its_request() {
    let reply = Reply::parse(&Frame::new_checked(VECTORS[14].bytes).unwrap()).unwrap();
    let Message::Request(ptp) = &VECTORS[0].message else {
        unreachable!()
    };
    assert!(reply.answers(ptp));
    assert!(!reply.answers(&Request::immediate(ptp.command.clone())));
    assert!(!reply.answers(&Request::immediate(Command::GetPose)));
    assert_eq!(reply.to_string(), "reply to SetPTPCmd: queued as index 5");
}

#[test]
fn test_all_vectors_in_one_stream() {
    let stream: Vec<u8> = VECTORS
        .iter()
        .flat_map(|v| v.bytes.iter().copied())
        .collect();
    let mut decoder = Decoder::new();
    let mut frames = Vec::new();
    for chunk in stream.chunks(5) {
        for event in decoder.feed(chunk) {
            match event {
                Event::Frame { frame, .. } => frames.push(frame.as_bytes().to_vec()),
                Event::Skipped(skip) => panic!("unexpected {skip}"),
            }
        }
    }
    let expected: Vec<Vec<u8>> = VECTORS.iter().map(|v| v.bytes.to_vec()).collect();
    assert_eq!(frames, expected);
}
