//! The twin's cameras on the frame service: every pair is rendered straight
//! into the loaned shared-memory sample, so a pair costs one render and no
//! copy.

use calib::StereoRig;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use twin::render::{ArmOccluder, Eye, RenderConfig, Renderer};
use twin::world::World;

use super::frame::{FrameHeader, PixelFormat, StereoFrame, MAX_HEIGHT, MAX_WIDTH};
use super::{
    create_node, ipc_err, now_ns, open_frames, open_requests, CameraError, FramePublisher,
};

/// The exposure the twin reports: its renderer's exposure 1.0 stands for the
/// reference cameras' usual 8 ms.
const EXPOSURE_US: f32 = 8000.0;

pub struct TwinPublisher {
    service: String,
    // Ports first: they must be dropped before the node that owns them.
    publisher: FramePublisher,
    requests: Listener<ipc_threadsafe::Service>,
    _node: Node<ipc_threadsafe::Service>,
    renderer: Renderer,
    sequence: u64,
}

impl TwinPublisher {
    /// Publish on `service_name` the view of `rig` under the default lighting.
    pub fn new(service_name: &str, rig: StereoRig) -> Result<Self, CameraError> {
        Self::with_config(service_name, rig, RenderConfig::default())
    }

    pub fn with_config(
        service_name: &str,
        rig: StereoRig,
        config: RenderConfig,
    ) -> Result<Self, CameraError> {
        let too_big = rig.left.width as usize > MAX_WIDTH
            || rig.left.height as usize > MAX_HEIGHT
            || (rig.left.width, rig.left.height) != (rig.right.width, rig.right.height);
        if too_big {
            return Err(CameraError {
                service: service_name.to_string(),
                what: "checking the rig",
                message: format!(
                    "both cameras must have one size of at most {MAX_WIDTH} x {MAX_HEIGHT}, got {} x {} and {} x {}",
                    rig.left.width, rig.left.height, rig.right.width, rig.right.height
                ),
            });
        }
        let node = create_node(service_name)?;
        let publisher = open_frames(&node, service_name)?
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| ipc_err(service_name, "creating the publisher", e))?;
        let requests = open_requests(&node, service_name)?
            .listener_builder()
            .create()
            .map_err(|e| ipc_err(service_name, "creating the request listener", e))?;
        Ok(TwinPublisher {
            service: service_name.to_string(),
            publisher,
            requests,
            _node: node,
            renderer: Renderer::new(rig, config),
            sequence: 0,
        })
    }

    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }

    /// Render the world as it is now (the arm in view where given) into a
    /// loaned sample and publish it; returns the pair's sequence number,
    /// which also seeds its sensor noise.
    pub fn publish(
        &mut self,
        world: &World,
        arm: Option<&ArmOccluder>,
    ) -> Result<u64, CameraError> {
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| ipc_err(&self.service, "loaning a sample", e))?;
        // All zero bytes are a valid StereoFrame (integers only), so zeroing
        // makes the whole sample initialised before it is written.
        let sample = unsafe {
            sample.payload_mut().as_mut_ptr().write_bytes(0, 1);
            sample.assume_init()
        };
        let mut sample = sample;
        self.sequence += 1;
        let cam = self.renderer.rig().left;
        let frame: &mut StereoFrame = sample.payload_mut();
        frame.header = FrameHeader {
            sequence: self.sequence,
            width: cam.width,
            height: cam.height,
            pixel_format: PixelFormat::Mono8 as u32,
            exposure_us: (self.renderer.config().exposure * EXPOSURE_US) as u32,
            ..FrameHeader::default()
        };
        let (left, right) = frame.images_mut();
        self.renderer
            .render(Eye::Left, world, arm, self.sequence, left, None);
        let left_done = now_ns();
        self.renderer
            .render(Eye::Right, world, arm, self.sequence, right, None);
        frame.header.left_timestamp_ns = left_done;
        frame.header.right_timestamp_ns = now_ns();
        sample
            .send()
            .map_err(|e| ipc_err(&self.service, "sending", e))?;
        Ok(self.sequence)
    }

    /// Whether a subscriber asked for a fresh pair since the last call.
    pub fn take_request(&self) -> Result<bool, CameraError> {
        let n = self
            .requests
            .try_wait(|_| ())
            .map_err(|e| ipc_err(&self.service, "reading requests", e))?;
        Ok(n > 0)
    }

    /// Wait up to `timeout` for a request; true if one came.
    pub fn wait_for_request(&self, timeout: std::time::Duration) -> Result<bool, CameraError> {
        let n = self
            .requests
            .timed_wait(|_| (), timeout)
            .map_err(|e| ipc_err(&self.service, "waiting for requests", e))?;
        Ok(n > 0)
    }
}
