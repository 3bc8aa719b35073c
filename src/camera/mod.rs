//! Cameras: the stereo frame type shared over iceoryx2, the twin's frame
//! source, and the controller's side of the service.
//!
//! Services (names from the config, default `pickcell/stereo`):
//! - `<name>`: publish-subscribe of [`frame::StereoFrame`], one per pair;
//! - `<name>/request`: an event; a notification asks the source for a
//!   fresh pair (the twin renders one; a free-running camera may ignore it).
//!
//! Ports use iceoryx2's thread-safe IPC service, so that a subscriber can be
//! moved into the thread that does the perception.

pub mod capture;
pub mod convert;
pub mod frame;
pub mod pairing;
pub mod subscriber;
pub mod twin_source;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use frame::StereoFrame;

/// Why a frame could not be published or received.
#[derive(Debug, thiserror::Error)]
#[error("iceoryx2 service {service:?}: {what}: {message}")]
pub struct CameraError {
    pub service: String,
    pub what: &'static str,
    pub message: String,
}

pub(crate) fn ipc_err(service: &str, what: &'static str, e: impl std::fmt::Debug) -> CameraError {
    CameraError {
        service: service.to_string(),
        what,
        message: format!("{e:?}"),
    }
}

/// The name of the request event of a frame service.
pub fn request_service_name(service: &str) -> String {
    format!("{service}/request")
}

/// The stereo service as every publisher and subscriber opens it: frames
/// are 2.6 MB, so only the newest pair is kept per subscriber, and a slow
/// subscriber loses old pairs rather than holding up the camera.
pub(crate) fn open_frames(
    node: &Node<ipc_threadsafe::Service>,
    service: &str,
) -> Result<PubSubFactory<ipc_threadsafe::Service, StereoFrame, ()>, CameraError> {
    let name: ServiceName = service
        .try_into()
        .map_err(|e| ipc_err(service, "opening the frame service", e))?;
    node.service_builder(&name)
        .publish_subscribe::<StereoFrame>()
        .max_publishers(2)
        .max_subscribers(4)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| ipc_err(service, "opening the frame service", e))
}

pub(crate) fn open_requests(
    node: &Node<ipc_threadsafe::Service>,
    service: &str,
) -> Result<EventFactory<ipc_threadsafe::Service>, CameraError> {
    let request = request_service_name(service);
    let name: ServiceName = request
        .as_str()
        .try_into()
        .map_err(|e| ipc_err(service, "opening the request event", e))?;
    node.service_builder(&name)
        .event()
        .open_or_create()
        .map_err(|e| ipc_err(service, "opening the request event", e))
}

pub(crate) fn create_node(service: &str) -> Result<Node<ipc_threadsafe::Service>, CameraError> {
    NodeBuilder::new()
        .create::<ipc_threadsafe::Service>()
        .map_err(|e| ipc_err(service, "creating the node", e))
}

pub(crate) type FramePublisher = Publisher<ipc_threadsafe::Service, StereoFrame, ()>;

/// Capture time: ns since the UNIX epoch.
pub(crate) fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}
