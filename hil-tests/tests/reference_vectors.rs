//! The §7 reference frames of shared/reference/dobot-protocol.md, sent
//! from this process to `pickcell twin` over its pty, byte for byte.

use std::time::Duration;

use hil_tests::{named, unhex, Twin};

const REPLY_WAIT: Duration = Duration::from_millis(500);

/// Sends `request` and returns every byte that comes back.
fn exchange(port: &mut hil_tests::Port, request: &str) -> Vec<u8> {
    port.write(&unhex(request));
    port.read_for(REPLY_WAIT)
}

#[test]
fn reference_frames_get_exactly_one_well_formed_reply() {
    let twin = Twin::start(&[]);
    let mut port = twin.open();
    // Setters and getters: the reply echoes ID and ctrl; queued setters
    // carry an 8-byte index. The first four queued commands get 1..4, so
    // the MOVJ is index 5: the constructed reply of §7, exactly.
    let cases: [(&str, &str); 9] = [
        ("AA AA 02 F0 01 0F", "AA AA 02 F0 01 0F"),
        ("AA AA 02 F5 01 0A", "AA AA 02 F5 01 0A"),
        (
            "AA AA 0A 53 03 00 00 C8 42 00 00 C8 42 96",
            "AA AA 0A 53 03 01 00 00 00 00 00 00 00 A9",
        ),
        (
            "AA AA 0A 52 03 00 00 20 41 00 00 48 43 BF",
            "AA AA 0A 52 03 02 00 00 00 00 00 00 00 A9",
        ),
        (
            "AA AA 04 3E 03 01 01 BD",
            "AA AA 0A 3E 03 03 00 00 00 00 00 00 00 BC",
        ),
        (
            "AA AA 04 3E 03 01 00 BE",
            "AA AA 0A 3E 03 04 00 00 00 00 00 00 00 BB",
        ),
        (
            "AA AA 13 54 03 01 00 00 48 43 00 00 00 00 00 00 48 42 00 00 00 00 93",
            "AA AA 0A 54 03 05 00 00 00 00 00 00 00 A4",
        ),
        (
            "AA AA 02 14 00 EC",
            "AA AA 12 14 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 EC",
        ),
        ("AA AA 02 14 01 EB", "AA AA 02 14 01 EB"),
    ];
    for (request, reply) in cases {
        assert_eq!(
            exchange(&mut port, request),
            unhex(reply),
            "reply to {request}"
        );
    }
    // MOVL (`move_to()`), the forum's MOVJ x=250: queued, indices 6 and 7.
    let movl = exchange(
        &mut port,
        "AA AA 13 54 03 02 00 00 48 43 00 00 00 00 00 00 48 42 00 00 00 00 92",
    );
    assert_eq!(movl, unhex("AA AA 0A 54 03 06 00 00 00 00 00 00 00 A3"));
    let forum = exchange(
        &mut port,
        "AA AA 13 54 03 01 00 00 7A 43 00 00 00 00 00 00 00 00 00 00 00 00 EB",
    );
    assert_eq!(forum, unhex("AA AA 0A 54 03 07 00 00 00 00 00 00 00 A2"));
    // Getters: GetPose gives 32 bytes of data, the index 8.
    let pose = exchange(&mut port, "AA AA 02 0A 00 F6");
    assert_eq!(&pose[..5], &unhex("AA AA 22 0A 00")[..]);
    assert_eq!(pose.len(), 38);
    let index = exchange(&mut port, "AA AA 02 F6 00 0A");
    assert_eq!(&index[..5], &unhex("AA AA 0A F6 00")[..]);
    assert_eq!(index.len(), 14);
    let events = twin.stop();
    assert_eq!(named(&events, "frame_in").len(), 13);
    assert_eq!(named(&events, "frame_out").len(), 13);
}

#[test]
fn probes_bad_checksums_and_unknown_ids_get_no_reply() {
    let twin = Twin::start(&[]);
    let mut port = twin.open();
    // The DLL's connect probe, a GetPose with a bad checksum, pydobot's
    // enum's alarm-clear ID 21 (which does not exist), and line noise.
    for silent in [
        "0A 4D 31 30 0A 4D 31 30 0A",
        "AA AA 02 0A 00 F5",
        "AA AA 02 15 01 EA",
        "00 FF AA 13",
    ] {
        assert_eq!(
            exchange(&mut port, silent),
            Vec::<u8>::new(),
            "{silent} must get no reply"
        );
    }
    // The stream resynchronises: a good frame right after is answered.
    let reply = exchange(&mut port, "AA AA 02 14 00 EC");
    assert_eq!(&reply[..5], &unhex("AA AA 12 14 00")[..]);
    let events = twin.stop();
    assert!(
        !named(&events, "ignored").is_empty(),
        "the unknown ID is logged"
    );
    assert!(
        !named(&events, "skipped").is_empty(),
        "the probe bytes are logged"
    );
    assert_eq!(named(&events, "frame_out").len(), 1);
}

#[test]
fn replies_stay_correct_at_ten_times_real_time() {
    let twin = Twin::start(&["--speed", "10"]);
    let mut port = twin.open();
    assert_eq!(
        exchange(&mut port, "AA AA 02 F0 01 0F"),
        unhex("AA AA 02 F0 01 0F")
    );
    // MOVJ from home to (200, 0, 50): about 0.6 s of simulated time.
    let movj = exchange(
        &mut port,
        "AA AA 13 54 03 01 00 00 48 43 00 00 00 00 00 00 48 42 00 00 00 00 93",
    );
    assert_eq!(movj, unhex("AA AA 0A 54 03 01 00 00 00 00 00 00 00 A8"));
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(
        exchange(&mut port, "AA AA 02 F6 00 0A"),
        unhex("AA AA 0A F6 00 01 00 00 00 00 00 00 00 09")
    );
    let pose = exchange(&mut port, "AA AA 02 0A 00 F6");
    let x = f32::from_le_bytes(pose[5..9].try_into().unwrap());
    let z = f32::from_le_bytes(pose[13..17].try_into().unwrap());
    assert!(
        (x - 200.0).abs() < 1e-3 && (z - 50.0).abs() < 1e-3,
        "pose x={x} z={z}"
    );
    twin.stop();
}

/// Not a test but the benchmark behind the figures in hil-tests/README.md:
/// `cargo test --workspace --release --test reference_vectors -- --ignored --nocapture`.
#[test]
#[ignore]
fn bench_reply_latency() {
    for speed in ["1", "10", "100"] {
        let twin = Twin::start(&["--speed", speed]);
        let mut port = twin.open();
        port.get(firmware_protocol::Command::QueueStart);
        let mut micros = Vec::new();
        for k in 0..2000 {
            if k % 100 == 0 {
                // Keep the arm moving, so that the physics runs too.
                let y = if k % 200 == 0 { 60.0 } else { -60.0 };
                port.queue(firmware_protocol::Command::Ptp(
                    firmware_protocol::params::PtpCmd {
                        mode: firmware_protocol::params::PtpMode::MovlXyz,
                        x: 200.0,
                        y,
                        z: 0.0,
                        r: 0.0,
                    },
                ));
            }
            let sent = std::time::Instant::now();
            port.call(&firmware_protocol::Request::immediate(
                firmware_protocol::Command::GetPose,
            ));
            micros.push(sent.elapsed().as_micros() as u64);
        }
        micros.sort_unstable();
        let at = |q: f64| micros[((micros.len() - 1) as f64 * q) as usize];
        println!(
            "speed {speed:>3}: GetPose round trip over the pty, {} calls: median {} us, p99 {} us, max {} us",
            micros.len(),
            at(0.5),
            at(0.99),
            micros[micros.len() - 1]
        );
        twin.stop();
    }
}
