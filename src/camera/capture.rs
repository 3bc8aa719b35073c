//! `pickcell camera`: the two USB3 cameras over V4L2 MMAP streaming, paired
//! into stereo frames and published on the frame service.
//!
//! One thread per camera dequeues frames, converts them to intensity into a
//! recycled buffer and hands them to the pairing loop, which copies a
//! matched pair into a loaned shared-memory sample. Buffers cycle through
//! bounded channels, so the steady state allocates nothing, and a slow
//! controller only makes old pairs drop (the service keeps one per
//! subscriber), never the cameras stall.
//!
//! This machine has no V4L2 device (no kernel support, no v4l2loopback), so
//! this file is compiled and its pure parts tested, but it has not run
//! against a camera here.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::time::Duration;

use v4l::buffer::Type;
use v4l::io::traits::CaptureStream;
use v4l::prelude::*;
use v4l::video::Capture;
use v4l::{Format, FourCC};

use super::convert::{frame_bytes, to_mono};
use super::frame::{FrameHeader, PixelFormat, StereoFrame, MAX_HEIGHT, MAX_WIDTH};
use super::pairing::{Pairer, Pairing, Side};
use super::{create_node, ipc_err, open_frames, CameraError};
use crate::config::{Cameras, PixelFormat as Fourcc};

/// Driver buffers per camera: enough to ride out a scheduling hiccup.
const DRIVER_BUFFERS: u32 = 4;
/// Converted frames in flight per camera (one pending, one being filled,
/// one spare).
const POOL: usize = 3;

/// Why the camera service stopped.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    #[error("camera {device}: {what}: {source}")]
    Device {
        device: PathBuf,
        what: &'static str,
        source: std::io::Error,
    },
    #[error("camera {device}: asked for {asked}, the driver set {got}")]
    Format {
        device: PathBuf,
        asked: String,
        got: String,
    },
    #[error("cameras: {width} x {height} is larger than a frame sample holds ({MAX_WIDTH} x {MAX_HEIGHT})")]
    TooLarge { width: u32, height: u32 },
    #[error(transparent)]
    Ipc(#[from] CameraError),
    #[error("camera {0}: the capture thread stopped")]
    ThreadStopped(&'static str),
}

struct Shot {
    side: Side,
    stamp_us: u64,
    pixels: Vec<u8>,
}

fn fourcc(format: Fourcc) -> FourCC {
    FourCC::new(match format {
        Fourcc::Rggb => b"RGGB",
        Fourcc::Grey => b"GREY",
        Fourcc::Yuyv => b"YUYV",
    })
}

/// Open a camera and fix its format; the driver's answer is checked, since
/// V4L2 silently substitutes what it cannot do.
/// One camera, open and in its format.
struct Opened {
    path: PathBuf,
    dev: Device,
    format: Format,
}

fn open(device: &Path, cfg: &Cameras) -> Result<Opened, CaptureError> {
    let err = |what| {
        move |source| CaptureError::Device {
            device: device.to_path_buf(),
            what,
            source,
        }
    };
    let dev = Device::with_path(device).map_err(err("opening"))?;
    let asked = Format::new(cfg.width, cfg.height, fourcc(cfg.pixel_format));
    let got = dev.set_format(&asked).map_err(err("setting the format"))?;
    if (got.width, got.height, got.fourcc) != (asked.width, asked.height, asked.fourcc) {
        return Err(CaptureError::Format {
            device: device.to_path_buf(),
            asked: format!("{} {}x{}", asked.fourcc, asked.width, asked.height),
            got: format!("{} {}x{}", got.fourcc, got.width, got.height),
        });
    }
    Ok(Opened {
        path: device.to_path_buf(),
        dev,
        format: got,
    })
}

/// One camera's loop: dequeue, convert into a pooled buffer, hand over.
fn stream(
    side: Side,
    camera: &Opened,
    cfg: &Cameras,
    pool: Receiver<Vec<u8>>,
    shots: &SyncSender<Shot>,
    stop: &AtomicBool,
) -> Result<(), CaptureError> {
    let Opened {
        path: device,
        dev,
        format,
    } = camera;
    let err = |what| {
        move |source| CaptureError::Device {
            device: device.clone(),
            what,
            source,
        }
    };
    let mut stream = MmapStream::with_buffers(dev, Type::VideoCapture, DRIVER_BUFFERS)
        .map_err(err("starting the stream"))?;
    let (w, h) = (cfg.width as usize, cfg.height as usize);
    let stride = (format.stride as usize).max(frame_bytes(cfg.pixel_format, w, 1));
    while !stop.load(Ordering::Relaxed) {
        let (raw, meta) = stream.next().map_err(err("capturing"))?;
        if raw.len() < stride * (h - 1) + frame_bytes(cfg.pixel_format, w, 1) {
            continue; // a short (corrupt) buffer: the driver flags it, we skip it
        }
        let Ok(mut pixels) = pool.recv() else {
            return Ok(());
        };
        to_mono(cfg.pixel_format, raw, stride, w, h, &mut pixels);
        let stamp_us = meta.timestamp.sec as u64 * 1_000_000 + meta.timestamp.usec as u64;
        if shots
            .send(Shot {
                side,
                stamp_us,
                pixels,
            })
            .is_err()
        {
            return Ok(());
        }
    }
    Ok(())
}

/// Both cameras opened and the publisher created: ready to stream.
pub struct CameraService<'c> {
    cfg: &'c Cameras,
    service: String,
    left: Opened,
    right: Opened,
    // The port before the node that owns it, so it is dropped first.
    publisher: super::FramePublisher,
    _node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc_threadsafe::Service>,
}

impl<'c> CameraService<'c> {
    pub fn open(cfg: &'c Cameras, service: &str) -> Result<Self, CaptureError> {
        if cfg.width as usize > MAX_WIDTH || cfg.height as usize > MAX_HEIGHT {
            return Err(CaptureError::TooLarge {
                width: cfg.width,
                height: cfg.height,
            });
        }
        let left = open(&cfg.left, cfg)?;
        let right = open(&cfg.right, cfg)?;
        let node = create_node(service)?;
        let publisher = open_frames(&node, service)?
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| ipc_err(service, "creating the publisher", e))?;
        Ok(CameraService {
            cfg,
            service: service.to_string(),
            left,
            right,
            publisher,
            _node: node,
        })
    }

    /// Stream until `should_stop` says so (asked at least every 200 ms) or a
    /// camera fails.
    pub fn run(&self, should_stop: impl Fn() -> bool) -> Result<(), CaptureError> {
        run(self, should_stop)
    }
}

fn run(svc: &CameraService<'_>, should_stop: impl Fn() -> bool) -> Result<(), CaptureError> {
    let (cfg, service, publisher) = (svc.cfg, svc.service.as_str(), &svc.publisher);
    // Tells the camera threads to finish; set on a stop request or an error.
    let halt = AtomicBool::new(false);
    let stop = &halt;
    let n = (cfg.width * cfg.height) as usize;
    let (shot_tx, shots) = sync_channel::<Shot>(2 * POOL);
    let (left_back, left_pool) = sync_channel::<Vec<u8>>(POOL);
    let (right_back, right_pool) = sync_channel::<Vec<u8>>(POOL);
    for _ in 0..POOL {
        left_back.send(vec![0; n]).expect("pool has room");
        right_back.send(vec![0; n]).expect("pool has room");
    }
    std::thread::scope(|s| {
        let left = {
            let tx = shot_tx.clone();
            let (camera, pool) = (&svc.left, left_pool);
            s.spawn(move || stream(Side::Left, camera, cfg, pool, &tx, stop))
        };
        let right = {
            let tx = shot_tx;
            let (camera, pool) = (&svc.right, right_pool);
            s.spawn(move || stream(Side::Right, camera, cfg, pool, &tx, stop))
        };
        let mut pairer = Pairer::new(u64::from(cfg.pairing_tolerance_us));
        let mut pending: [Option<Vec<u8>>; 2] = [None, None];
        let mut sequence = 0u64;
        let recycle = |side: Side, buf: Vec<u8>| {
            // The pool was sized for every buffer, so this never blocks.
            let _ = match side {
                Side::Left => left_back.try_send(buf),
                Side::Right => right_back.try_send(buf),
            };
        };
        let result = loop {
            if should_stop() {
                break Ok(());
            }
            let shot = match shots.recv_timeout(Duration::from_millis(200)) {
                Ok(shot) => shot,
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => continue,
                Err(_) => break Err(CaptureError::ThreadStopped("left or right")),
            };
            let slot = |side| if side == Side::Left { 0 } else { 1 };
            let other = if shot.side == Side::Left {
                Side::Right
            } else {
                Side::Left
            };
            match pairer.offer(shot.side, shot.stamp_us) {
                Pairing::Pending => {
                    if let Some(old) = pending[slot(shot.side)].replace(shot.pixels) {
                        recycle(shot.side, old);
                    }
                }
                Pairing::PendingDropped { dropped_us } => {
                    if dropped_us == shot.stamp_us {
                        recycle(shot.side, shot.pixels);
                    } else {
                        if let Some(old) = pending[slot(other)].take() {
                            recycle(other, old);
                        }
                        if let Some(old) = pending[slot(shot.side)].replace(shot.pixels) {
                            recycle(shot.side, old);
                        }
                    }
                }
                Pairing::Pair { left_us, right_us } => {
                    let Some(mate) = pending[slot(other)].take() else {
                        continue;
                    };
                    let (l, r) = if shot.side == Side::Left {
                        (shot.pixels, mate)
                    } else {
                        (mate, shot.pixels)
                    };
                    sequence += 1;
                    let sent =
                        publish(publisher, service, sequence, cfg, left_us, right_us, &l, &r);
                    recycle(Side::Left, l);
                    recycle(Side::Right, r);
                    if let Err(e) = sent {
                        break Err(e.into());
                    }
                }
            }
        };
        stop.store(true, Ordering::Relaxed);
        drop(shots); // unblocks a thread waiting to hand over a shot
        for (name, thread) in [("left", left), ("right", right)] {
            match thread.join() {
                Ok(Err(e)) => return Err(e),
                Err(_) => return Err(CaptureError::ThreadStopped(name)),
                Ok(Ok(())) => {}
            }
        }
        result
    })
}

/// V4L2 stamps frames on CLOCK_MONOTONIC; the frame header carries time
/// since the UNIX epoch, like the twin's, so both clocks are read now and
/// their difference applied.
fn epoch_ns(monotonic_us: u64) -> u64 {
    let mono = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    let mono_now_ns = mono.tv_sec as u64 * 1_000_000_000 + mono.tv_nsec as u64;
    (super::now_ns() + monotonic_us * 1000).saturating_sub(mono_now_ns)
}

#[allow(clippy::too_many_arguments)]
fn publish(
    publisher: &super::FramePublisher,
    service: &str,
    sequence: u64,
    cfg: &Cameras,
    left_us: u64,
    right_us: u64,
    left: &[u8],
    right: &[u8],
) -> Result<(), CameraError> {
    let sample = publisher
        .loan_uninit()
        .map_err(|e| ipc_err(service, "loaning a sample", e))?;
    // All-zero bytes are a valid StereoFrame (integers only).
    let mut sample = unsafe {
        let mut sample = sample;
        sample.payload_mut().as_mut_ptr().write_bytes(0, 1);
        sample.assume_init()
    };
    let frame: &mut StereoFrame = sample.payload_mut();
    frame.header = FrameHeader {
        sequence,
        left_timestamp_ns: epoch_ns(left_us),
        right_timestamp_ns: epoch_ns(right_us),
        width: cfg.width,
        height: cfg.height,
        pixel_format: PixelFormat::Mono8 as u32,
        // The exposure is the camera's own setting; V4L2 does not report it per frame.
        exposure_us: 0,
    };
    let (l, r) = frame.images_mut();
    l.copy_from_slice(left);
    r.copy_from_slice(right);
    sample.send().map_err(|e| ipc_err(service, "sending", e))?;
    Ok(())
}
