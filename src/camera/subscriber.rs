//! The controller's side of the frame service.

use std::time::{Duration, Instant};

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;

use super::frame::StereoFrame;
use super::{create_node, ipc_err, open_frames, open_requests, CameraError};

/// A received pair, borrowed from shared memory until dropped.
pub type FrameSample = Sample<ipc_threadsafe::Service, StereoFrame, ()>;

pub struct StereoSubscriber {
    service: String,
    subscriber: Subscriber<ipc_threadsafe::Service, StereoFrame, ()>,
    notifier: Notifier<ipc_threadsafe::Service>,
    _node: Node<ipc_threadsafe::Service>,
}

impl StereoSubscriber {
    pub fn new(service_name: &str) -> Result<Self, CameraError> {
        let node = create_node(service_name)?;
        let subscriber = open_frames(&node, service_name)?
            .subscriber_builder()
            .create()
            .map_err(|e| ipc_err(service_name, "creating the subscriber", e))?;
        let notifier = open_requests(&node, service_name)?
            .notifier_builder()
            .create()
            .map_err(|e| ipc_err(service_name, "creating the request notifier", e))?;
        Ok(StereoSubscriber {
            service: service_name.to_string(),
            subscriber,
            notifier,
            _node: node,
        })
    }

    /// Ask the source for a fresh pair.
    pub fn request(&self) -> Result<(), CameraError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| ipc_err(&self.service, "requesting a pair", e))
    }

    /// The newest pair received, if any.
    pub fn receive(&self) -> Result<Option<FrameSample>, CameraError> {
        let mut newest = None;
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| ipc_err(&self.service, "receiving", e))?
        {
            newest = Some(sample);
        }
        Ok(newest)
    }

    /// Wait up to `timeout` for a pair, polling every millisecond.
    pub fn wait(&self, timeout: Duration) -> Result<Option<FrameSample>, CameraError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(sample) = self.receive()? {
                return Ok(Some(sample));
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}
