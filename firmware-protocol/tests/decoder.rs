//! The streaming decoder on hand-made streams: garbage, resync, chunking.
use firmware_protocol::{Decoder, Event, Skip, SkipReason};

const GET_POSE: [u8; 6] = [0xAA, 0xAA, 0x02, 0x0A, 0x00, 0xF6];
const CLEAR: [u8; 6] = [0xAA, 0xAA, 0x02, 0xF5, 0x01, 0x0A];

/// Feeds `stream` in chunks of `chunk` bytes and then finishes it.
fn decode(stream: &[u8], chunk: usize) -> Vec<Event> {
    let mut decoder = Decoder::new();
    let mut events: Vec<Event> = Vec::new();
    for part in stream.chunks(chunk) {
        events.extend(decoder.feed(part));
    }
    events.extend(decoder.finish().map(Event::Skipped));
    events
}

fn frame_at(offset: u64, bytes: &[u8]) -> Event {
    let mut decoder = Decoder::new();
    let Some(Event::Frame { frame, .. }) = decoder.feed(bytes).next() else {
        panic!("not a frame: {bytes:02X?}");
    };
    Event::Frame { offset, frame }
}

fn skip(offset: u64, len: usize, reason: SkipReason) -> Event {
    Event::Skipped(Skip {
        offset,
        len,
        reason,
    })
}

#[test]
fn test_connect_probe_text_is_skipped_as_one_run() {
    // What the DLL writes at connect, and what 3D-printer firmware answers.
    let mut stream = b"\nM10\nM10\nGRBL: V1.1\n".to_vec();
    let garbage = stream.len();
    stream.extend(GET_POSE);
    assert_eq!(
        decode(&stream, stream.len()),
        vec![
            skip(0, garbage, SkipReason::Garbage),
            frame_at(garbage as u64, &GET_POSE)
        ]
    );
}

#[test]
fn test_bad_checksum_then_resync() {
    let mut bad = GET_POSE;
    bad[5] = 0xF7;
    let stream = [&bad[..], &CLEAR[..]].concat();
    assert_eq!(
        decode(&stream, 64),
        vec![
            skip(
                0,
                6,
                SkipReason::BadChecksum {
                    expected: 0xF6,
                    found: 0xF7
                }
            ),
            frame_at(6, &CLEAR),
        ]
    );
}

#[test]
fn test_bad_checksum_with_inner_header_keeps_the_rest() {
    // A corrupted frame with an AA among its params: the skip stops there,
    // in case a real frame starts at it.
    let bad = [0xAA, 0xAA, 0x03, 0x0A, 0xAA, 0x00, 0x00];
    let stream = [&bad[..], &GET_POSE[..]].concat();
    let events = decode(&stream, 3);
    assert_eq!(events.len(), 3, "{events:?}");
    assert!(matches!(
        events[0],
        Event::Skipped(Skip {
            offset: 0,
            len: 4,
            reason: SkipReason::BadChecksum { .. }
        })
    ));
    assert_eq!(events[1], skip(4, 3, SkipReason::Garbage));
    assert_eq!(events[2], frame_at(7, &GET_POSE));
}

#[test]
fn test_oversized_length_resyncs_on_next_header() {
    // len 0xAA is rejected (the DLL's limit); AA AA AA then starts over at
    // the second AA, which begins a real frame.
    let stream = [&[0xAA][..], &GET_POSE[..]].concat();
    assert_eq!(
        decode(&stream, 1),
        vec![
            skip(0, 1, SkipReason::BadLength { len: 0xAA }),
            frame_at(1, &GET_POSE)
        ]
    );
    let stream = [&[0xAA, 0xAA, 0xFF, 0x01][..], &GET_POSE[..]].concat();
    assert_eq!(
        decode(&stream, 2),
        vec![
            skip(0, 3, SkipReason::BadLength { len: 0xFF }),
            skip(3, 1, SkipReason::Garbage),
            frame_at(4, &GET_POSE)
        ]
    );
}

#[test]
fn test_length_below_two_is_bad() {
    let stream = [&[0xAA, 0xAA, 0x01][..], &GET_POSE[..]].concat();
    assert_eq!(
        decode(&stream, 64)[0],
        skip(0, 3, SkipReason::BadLength { len: 0x01 })
    );
}

#[test]
fn test_false_header_hiding_a_frame() {
    // "AA AA 05" claims 9 bytes and swallows the real frame; after its bad
    // checksum the decoder rescans and still finds GetPose.
    let stream = [&[0xAA, 0xAA, 0x05][..], &GET_POSE[..]].concat();
    let events = decode(&stream, 64);
    assert_eq!(events.last(), Some(&frame_at(3, &GET_POSE)), "{events:?}");
}

#[test]
fn test_any_chunking_gives_the_same_frames() {
    let stream = [
        &b"xx"[..],
        &GET_POSE[..],
        &[0xAA][..],
        &CLEAR[..],
        &GET_POSE[..],
    ]
    .concat();
    let frames = |events: Vec<Event>| -> Vec<Event> {
        events
            .into_iter()
            .filter(|e| matches!(e, Event::Frame { .. }))
            .collect()
    };
    let whole = frames(decode(&stream, stream.len()));
    assert_eq!(whole.len(), 3);
    for chunk in 1..stream.len() {
        assert_eq!(frames(decode(&stream, chunk)), whole, "chunk {chunk}");
    }
}

#[test]
fn test_truncated_tail_is_reported_by_finish() {
    let mut decoder = Decoder::new();
    assert_eq!(decoder.feed(&GET_POSE[..4]).count(), 0);
    assert_eq!(decoder.pending(), &GET_POSE[..4]);
    assert_eq!(
        decoder.finish(),
        Some(Skip {
            offset: 0,
            len: 4,
            reason: SkipReason::Truncated { frame_len: Some(6) }
        })
    );
    assert_eq!(decoder.finish(), None);
    assert_eq!(decoder.offset(), 4);
}

#[test]
fn test_largest_frame_passes() {
    let mut frame = vec![0xAA, 0xAA, 0xA9, 0x01, 0x01];
    frame.extend([b'A'; 166]);
    frame.push(0);
    let sum = frame[3..].iter().fold(0u8, |s, &b| s.wrapping_add(b));
    frame.push(sum.wrapping_neg());
    assert_eq!(frame.len(), 173);
    assert_eq!(decode(&frame, 7), vec![frame_at(0, &frame)]);
}
