//! A stereo pair round-trips over iceoryx2 from the twin's publisher to a
//! subscriber in another process, pixel for pixel.
//!
//! The test binary plays both parts: run normally it subscribes and spawns
//! itself with PUBLISHER_ENV set, which makes the child the publisher.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use calib::StereoRig;
use nalgebra::Point3;
use pickcell::camera::frame::PixelFormat;
use pickcell::camera::subscriber::StereoSubscriber;
use pickcell::camera::twin_source::TwinPublisher;
use twin::render::{Eye, RenderConfig, Renderer};
use twin::world::World;

const PUBLISHER_ENV: &str = "PICKCELL_TEST_FRAME_PUBLISHER";
const TEST_NAME: &str = "a_stereo_pair_round_trips_to_another_process";

fn world() -> World {
    twin::scene::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scenes/ref-10mm.toml"))
        .unwrap()
}

fn rig(world: &World) -> StereoRig {
    let [x, y] = world.bin.centre_mm;
    StereoRig::default_rig(Point3::new(x, y, world.stage_z_mm))
}

/// The child: publish a pair on every request, for at most two minutes.
fn serve(service: &str) {
    let world = world();
    let mut publisher = TwinPublisher::new(service, rig(&world)).unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while Instant::now() < deadline {
        if publisher
            .wait_for_request(Duration::from_millis(100))
            .unwrap()
        {
            publisher.publish(&world, None).unwrap();
        }
    }
}

#[test]
fn a_stereo_pair_round_trips_to_another_process() {
    if let Ok(service) = std::env::var(PUBLISHER_ENV) {
        return serve(&service);
    }
    let service = format!("pickcell/test/stereo-{}", std::process::id());
    let subscriber = StereoSubscriber::new(&service).unwrap();
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([TEST_NAME, "--exact", "--nocapture"])
        .env(PUBLISHER_ENV, &service)
        .spawn()
        .unwrap();
    // Ask until the publisher, still computing its pixel rays, answers.
    let deadline = Instant::now() + Duration::from_secs(120);
    let sample = loop {
        subscriber.request().unwrap();
        if let Some(sample) = subscriber.wait(Duration::from_millis(250)).unwrap() {
            break sample;
        }
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the publisher process ended first: {status}");
        }
        assert!(
            Instant::now() < deadline,
            "no stereo pair within two minutes"
        );
    };
    child.kill().unwrap();
    child.wait().unwrap();

    let frame = sample.payload();
    let h = frame.header;
    assert!(h.sequence >= 1);
    assert_eq!((h.width, h.height), (1280, 1024));
    assert_eq!(
        PixelFormat::from_u32(h.pixel_format),
        Some(PixelFormat::Mono8)
    );
    assert!(h.left_timestamp_ns > 0 && h.right_timestamp_ns >= h.left_timestamp_ns);

    // The pixels are exactly what the twin renders for that sequence number.
    let world = world();
    let renderer = Renderer::new(rig(&world), RenderConfig::default());
    let mut expected = vec![0u8; 1280 * 1024];
    for (eye, got) in [
        (Eye::Left, frame.left_image()),
        (Eye::Right, frame.right_image()),
    ] {
        renderer.render(eye, &world, None, h.sequence, &mut expected, None);
        let differing = expected.iter().zip(got).filter(|(a, b)| a != b).count();
        assert_eq!(differing, 0, "{eye:?} image differs in {differing} pixels");
    }
}
