//! The properties the fuzzer checks, shared with the corpus replay test
//! (firmware-protocol/tests/fuzz_corpus.rs): any panic or failed assertion
//! here is a bug.
use firmware_protocol::frame::FrameBytes;
use firmware_protocol::{Decoder, Event, Frame, Reply, Request, Skip, SkipReason};

/// Checks the decoder and the parsers on `data`. The first byte picks the
/// chunk size the rest is fed in.
pub fn check(data: &[u8]) {
    let Some((&chunk, stream)) = data.split_first() else {
        return;
    };
    let whole = decode(stream, stream.len().max(1));
    let chunked = decode(stream, usize::from(chunk).max(1));
    // Chunking may only split a garbage run in two.
    assert_eq!(merge_garbage(&whole), merge_garbage(&chunked));

    // Every byte is in exactly one event, in stream order.
    let mut next = 0u64;
    for event in &whole {
        let (offset, len) = match event {
            Event::Frame { offset, frame } => (*offset, frame.frame_len()),
            Event::Skipped(skip) => (skip.offset, skip.len),
        };
        assert_eq!(offset, next);
        assert!(len > 0);
        next += len as u64;
    }
    assert_eq!(next, stream.len() as u64);

    for event in &whole {
        if let Event::Frame { frame, .. } = event {
            parse_and_reemit(frame.as_bytes());
        }
    }
    // The fuzzer rarely hits a valid checksum by chance: also wrap the
    // input as the payload of a correct frame.
    if let Some(framed) = frame_around(stream) {
        parse_and_reemit(&framed);
    }
}

fn decode(stream: &[u8], chunk: usize) -> Vec<Event> {
    let mut decoder = Decoder::new();
    let mut events = Vec::new();
    for part in stream.chunks(chunk) {
        events.extend(decoder.feed(part));
    }
    events.extend(decoder.finish().map(Event::Skipped));
    events
}

fn merge_garbage(events: &[Event]) -> Vec<Event> {
    let mut out: Vec<Event> = Vec::new();
    for event in events {
        if let (
            Some(Event::Skipped(Skip {
                reason: SkipReason::Garbage,
                len,
                ..
            })),
            Event::Skipped(Skip {
                reason: SkipReason::Garbage,
                len: more,
                ..
            }),
        ) = (out.last_mut(), event)
        {
            *len += more;
            continue;
        }
        out.push(event.clone());
    }
    out
}

/// `payload` (ID, ctrl, params) inside a header and a correct checksum.
fn frame_around(payload: &[u8]) -> Option<FrameBytes> {
    if !(2..=0xA9).contains(&payload.len()) {
        return None;
    }
    let mut bytes = FrameBytes::new();
    bytes
        .extend_from_slice(&[0xAA, 0xAA, payload.len() as u8])
        .ok()?;
    bytes.extend_from_slice(payload).ok()?;
    bytes.push(0).ok()?;
    Frame::new_unchecked(&mut bytes[..]).fill_checksum();
    Some(bytes)
}

/// What parses must emit a frame that parses to the same message, and
/// emitting that again gives the same bytes.
fn parse_and_reemit(bytes: &[u8]) {
    let Ok(frame) = Frame::new_checked(bytes) else {
        return;
    };
    if let Ok(request) = Request::parse(&frame) {
        let once = request.encode().expect("a parsed request fits a frame");
        let again = Request::parse(&Frame::new_checked(&once[..]).unwrap()).unwrap();
        assert_eq!(again.encode().unwrap(), once);
    }
    if let Ok(reply) = Reply::parse(&frame) {
        let once = reply.encode().expect("a parsed reply fits a frame");
        let again = Reply::parse(&Frame::new_checked(&once[..]).unwrap()).unwrap();
        assert_eq!(again.encode().unwrap(), once);
    }
}
