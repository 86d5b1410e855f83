//! A side-by-side UVC stereo camera read through V4L2 (cargo feature `v4l2`, 64-bit Linux).
//!
//! The camera is one video device that delivers a double-width frame: the left image in the
//! left half, the right image in the right half. [`V4l2Source`] talks to the kernel API
//! directly (`ioctl`s from `linux/videodev2.h`, memory-mapped streaming buffers):
//!
//! 1. [`V4l2Source::open`] checks the config, opens the device, asks for a
//!    `2 * width_px` x `height_px` YUYV progressive frame and the frame rate, and refuses
//!    whatever the driver changes ([`V4l2Error::FormatRejected`],
//!    [`V4l2Error::FrameRateRejected`]): a stereo matcher fed a silently rescaled image
//!    computes wrong depths. It then maps the driver's buffers, queues them and starts
//!    streaming.
//! 2. [`V4l2Source::next_into`] waits for a frame, converts YUYV to RGB8 (BT.601, limited
//!    range, integer arithmetic) straight into the caller's two buffers, gives the buffer back
//!    to the driver and returns the driver's timestamp. It allocates nothing.
//! 3. Dropping the source stops streaming, unmaps the buffers and closes the device.
//!
//! Timestamps are CLOCK_MONOTONIC nanoseconds (the clock of every stamp in Freespace); a
//! driver that stamps frames on another clock is refused at open.
//!
//! The conversion, [`yuyv_to_rgb_split`], is a pure function and needs no device.

use std::ffi::{c_int, c_long, c_ulong, c_void};
use std::fmt;
use std::mem::{offset_of, size_of, ManuallyDrop};
use std::num::NonZeroUsize;
use std::os::fd::{AsFd, AsRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::ptr::NonNull;

use nix::errno::Errno;
use nix::fcntl::OFlag;
use nix::poll::{PollFd, PollFlags, PollTimeout};
use nix::sys::mman::{MapFlags, ProtFlags};
use nix::sys::stat::Mode;
use serde::{Deserialize, Serialize};

#[cfg(not(all(target_os = "linux", target_pointer_width = "64")))]
compile_error!("the v4l2 capture source mirrors the 64-bit Linux layout of linux/videodev2.h");

/// Largest accepted width of ONE image, pixels (the device frame is twice as wide).
pub const MAX_WIDTH_PX: u32 = 4096;
/// Largest accepted image height, pixels.
pub const MAX_HEIGHT_PX: u32 = 4096;
/// Largest accepted frame rate, frames per second.
pub const MAX_FPS: u32 = 240;
/// Fewest streaming buffers: one with the driver while the other is being converted.
pub const MIN_BUFFERS: u32 = 2;
/// Most streaming buffers.
pub const MAX_BUFFERS: u32 = 32;
/// Relative difference between the requested and the granted frame rate that is accepted
/// (UVC expresses frame intervals in 100 ns units, so 30 fps comes back as 333 333 units).
const FPS_TOLERANCE: f64 = 0.01;

/// The pixel format asked of the camera.
///
/// Only packed YUYV 4:2:2 is supported: every UVC camera offers it uncompressed, and it
/// converts to RGB without a decoder. MJPEG would need a JPEG decoder on the frame path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum V4l2PixelFormat {
    /// `V4L2_PIX_FMT_YUYV`: Y0 U Y1 V, two pixels in four bytes.
    #[default]
    Yuyv,
}

impl V4l2PixelFormat {
    /// The format's V4L2 four-character code.
    pub fn fourcc(self) -> FourCc {
        match self {
            Self::Yuyv => FourCc::YUYV,
        }
    }
}

/// A V4L2 four-character code (`v4l2_fourcc(a, b, c, d)`), shown as its four characters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FourCc(pub u32);

impl FourCc {
    /// `V4L2_PIX_FMT_YUYV`.
    pub const YUYV: Self = Self::from_bytes(*b"YUYV");

    /// The code of four ASCII characters, first character in the lowest byte.
    pub const fn from_bytes(code: [u8; 4]) -> Self {
        Self(u32::from_le_bytes(code))
    }
}

impl fmt::Display for FourCc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for byte in self.0.to_le_bytes() {
            let c = if byte.is_ascii_graphic() || byte == b' ' {
                char::from(byte)
            } else {
                '?'
            };
            write!(f, "{c}")?;
        }
        write!(f, " (0x{:08x})", self.0)
    }
}

/// A frame format as the driver sees it: the whole double-width device frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceFormat {
    /// width of the device frame (both images), pixels
    pub width_px: u32,
    /// height, pixels
    pub height_px: u32,
    /// pixel format
    pub fourcc: FourCc,
    /// `enum v4l2_field`; 1 (`V4L2_FIELD_NONE`) is progressive
    pub field: u32,
}

impl fmt::Display for DeviceFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}x{} {} field {}",
            self.width_px, self.height_px, self.fourcc, self.field
        )
    }
}

/// Configuration of the side-by-side V4L2 camera.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct V4l2Config {
    /// The video device, e.g. `/dev/video0`.
    pub device: PathBuf,
    /// Width of ONE image, pixels; the device frame is `2 * width_px` wide.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Frame rate asked of the camera, frames per second.
    pub fps: u32,
    /// Pixel format asked of the camera (YUYV only).
    pub pixel_format: V4l2PixelFormat,
    /// Number of memory-mapped streaming buffers to request.
    pub buffers: u32,
}

impl Default for V4l2Config {
    fn default() -> Self {
        Self {
            device: PathBuf::from("/dev/video0"),
            width_px: 640,
            height_px: 480,
            fps: 30,
            pixel_format: V4l2PixelFormat::Yuyv,
            buffers: 4,
        }
    }
}

impl V4l2Config {
    /// Every problem with the config, each naming the field and the value. Empty when valid.
    pub fn validate(&self) -> Vec<String> {
        let mut problems = Vec::new();
        if !self.device.is_absolute() {
            problems.push(format!(
                "device = {:?} must be an absolute path such as /dev/video0",
                self.device
            ));
        }
        let mut range = |field: &str, value: u32, min: u32, max: u32| {
            if !(min..=max).contains(&value) {
                problems.push(format!("{field} = {value} must be in {min}..={max}"));
            }
        };
        range("width_px", self.width_px, 1, MAX_WIDTH_PX);
        range("height_px", self.height_px, 1, MAX_HEIGHT_PX);
        range("fps", self.fps, 1, MAX_FPS);
        range("buffers", self.buffers, MIN_BUFFERS, MAX_BUFFERS);
        problems
    }
}

/// The V4L2 source failed. Every variant names the device (or the buffer) and the offending
/// value.
#[derive(Debug, thiserror::Error)]
pub enum V4l2Error {
    /// The config failed [`V4l2Config::validate`]; every problem is listed.
    #[error("invalid V4L2 config for {device}: {}", problems.join("; "))]
    InvalidConfig {
        /// the configured device
        device: PathBuf,
        /// one line per problem, each naming the field and value
        problems: Vec<String>,
    },
    /// The device could not be opened (missing, no permission, busy).
    #[error("cannot open V4L2 device {device}")]
    Open {
        /// the device path
        device: PathBuf,
        /// why
        #[source]
        source: Errno,
    },
    /// The file opened but does not answer `VIDIOC_QUERYCAP`: it is no V4L2 device.
    #[error("{device} is not a V4L2 device (VIDIOC_QUERYCAP failed)")]
    NotV4l2 {
        /// the device path
        device: PathBuf,
        /// why (ENOTTY for a file that is not a V4L2 device)
        #[source]
        source: Errno,
    },
    /// The device cannot capture video or lacks streaming I/O.
    #[error(
        "V4L2 device {device} is not a streaming video capture device (capabilities 0x{capabilities:08x})"
    )]
    NotCapture {
        /// the device path
        device: PathBuf,
        /// the device's `V4L2_CAP_*` bits
        capabilities: u32,
    },
    /// The driver chose a different frame size, pixel format or field order.
    #[error("V4L2 device {device} rejected format {requested}: the driver chose {got}")]
    FormatRejected {
        /// the device path
        device: PathBuf,
        /// what was asked for
        requested: DeviceFormat,
        /// what the driver set
        got: DeviceFormat,
    },
    /// The driver chose a different frame rate.
    #[error(
        "V4L2 device {device} rejected {requested_fps} fps: the driver chose a frame interval of {got_numerator}/{got_denominator} s"
    )]
    FrameRateRejected {
        /// the device path
        device: PathBuf,
        /// what was asked for, frames per second
        requested_fps: u32,
        /// the granted frame interval's numerator, seconds
        got_numerator: u32,
        /// the granted frame interval's denominator
        got_denominator: u32,
    },
    /// The driver reports a frame layout too small for the agreed format.
    #[error("V4L2 device {device}: {what} = {value} is below the {needed} bytes the format needs")]
    Layout {
        /// the device path
        device: PathBuf,
        /// `bytesperline`, `sizeimage` or `buffer length`
        what: &'static str,
        /// the driver's value, bytes
        value: usize,
        /// the least that holds one frame, bytes
        needed: usize,
    },
    /// The driver granted fewer than [`MIN_BUFFERS`] streaming buffers.
    #[error("V4L2 device {device} granted {got} of {requested} requested buffers")]
    TooFewBuffers {
        /// the device path
        device: PathBuf,
        /// the number asked for
        requested: u32,
        /// the number granted
        got: u32,
    },
    /// The driver does not stamp frames with CLOCK_MONOTONIC.
    #[error(
        "V4L2 device {device} does not stamp frames with CLOCK_MONOTONIC (buffer flags 0x{flags:08x})"
    )]
    UnsupportedTimestamps {
        /// the device path
        device: PathBuf,
        /// the buffer's `V4L2_BUF_FLAG_*` bits
        flags: u32,
    },
    /// An ioctl failed.
    #[error("{request} failed on V4L2 device {device}")]
    Ioctl {
        /// the device path
        device: PathBuf,
        /// the request, e.g. `VIDIOC_DQBUF`
        request: &'static str,
        /// why (ENODEV once the camera is unplugged)
        #[source]
        source: Errno,
    },
    /// A streaming buffer could not be mapped.
    #[error("cannot map buffer {index} ({length} bytes) of V4L2 device {device}")]
    Mmap {
        /// the device path
        device: PathBuf,
        /// the buffer index
        index: u32,
        /// the buffer length, bytes
        length: usize,
        /// why
        #[source]
        source: Errno,
    },
    /// Waiting for a frame failed.
    #[error("poll failed on V4L2 device {device}")]
    Poll {
        /// the device path
        device: PathBuf,
        /// why
        #[source]
        source: Errno,
    },
    /// The driver reports an error on the stream (camera unplugged, queue error).
    #[error("V4L2 device {device} reports a stream error (poll revents 0x{revents:04x})")]
    StreamError {
        /// the device path
        device: PathBuf,
        /// the `POLL*` bits returned
        revents: i16,
    },
    /// The driver returned a buffer index that was never mapped.
    #[error("V4L2 device {device} returned buffer index {index}, but only {count} are mapped")]
    BadBufferIndex {
        /// the device path
        device: PathBuf,
        /// the index returned
        index: u32,
        /// the number of mapped buffers
        count: usize,
    },
    /// The driver flagged the frame as corrupt (`V4L2_BUF_FLAG_ERROR`). The frame is dropped;
    /// the source stays usable ([`V4l2Error::is_transient`]).
    #[error("V4L2 device {device} delivered corrupt frame {sequence} (buffer {index})")]
    CorruptFrame {
        /// the device path
        device: PathBuf,
        /// the buffer index
        index: u32,
        /// the driver's frame counter
        sequence: u32,
    },
    /// The driver delivered fewer bytes than a frame holds. The frame is dropped; the source
    /// stays usable ([`V4l2Error::is_transient`]).
    #[error(
        "V4L2 device {device} delivered frame {sequence} with {bytes_used} bytes, {needed} needed"
    )]
    ShortFrame {
        /// the device path
        device: PathBuf,
        /// the driver's frame counter
        sequence: u32,
        /// bytes delivered
        bytes_used: usize,
        /// bytes one frame needs
        needed: usize,
    },
    /// The driver's timestamp is negative or out of range. The frame is dropped; the source
    /// stays usable ([`V4l2Error::is_transient`]).
    #[error("V4L2 device {device} stamped a frame {sec} s {usec} us, which is no valid time")]
    BadTimestamp {
        /// the device path
        device: PathBuf,
        /// `timeval.tv_sec`
        sec: i64,
        /// `timeval.tv_usec`
        usec: i64,
    },
    /// A caller's buffer has the wrong length for the image size.
    #[error("{buffer} holds {got} bytes, {expected} expected")]
    BufferSize {
        /// `yuyv`, `left_rgb` or `right_rgb`
        buffer: &'static str,
        /// the length the image size needs, bytes
        expected: usize,
        /// the buffer's length, bytes
        got: usize,
    },
    /// The image size does not fit in memory arithmetic.
    #[error("image size {width_px}x{height_px} overflows")]
    Dimensions {
        /// width of one image, pixels
        width_px: u32,
        /// height, pixels
        height_px: u32,
    },
}

impl V4l2Error {
    /// Whether only this one frame was lost and the source can be read again.
    pub fn is_transient(&self) -> bool {
        matches!(
            self,
            Self::CorruptFrame { .. } | Self::ShortFrame { .. } | Self::BadTimestamp { .. }
        )
    }
}

/// One memory-mapped streaming buffer.
#[derive(Debug)]
struct Mapping {
    ptr: NonNull<c_void>,
    len: usize,
}

/// A streaming side-by-side stereo camera. See the module docs.
#[derive(Debug)]
pub struct V4l2Source {
    device: PathBuf,
    /// Closed by hand in `Drop`, after the buffers are unmapped, so a close error is logged.
    fd: ManuallyDrop<OwnedFd>,
    mmaps: Vec<Mapping>,
    streaming: bool,
    width_px: u32,
    height_px: u32,
    /// bytes from one device row to the next (at least `4 * width_px`)
    bytes_per_line: usize,
    /// bytes a frame must hold: `bytes_per_line * (height_px - 1) + 4 * width_px`
    frame_bytes: usize,
    last_sequence: Option<u32>,
}

// SAFETY: the mappings are private to this value and only touched through `&mut self` or in
// `Drop`; nothing else holds their addresses, so moving the source to another thread is sound.
unsafe impl Send for V4l2Source {}

impl V4l2Source {
    /// Opens the camera, sets the format and frame rate, maps the buffers and starts
    /// streaming. Any change the driver makes to the size, format or rate is an error.
    ///
    /// # Errors
    ///
    /// [`V4l2Error::InvalidConfig`] before touching the device; [`V4l2Error::Open`] when the
    /// device cannot be opened; [`V4l2Error::NotV4l2`] / [`V4l2Error::NotCapture`] when it is
    /// no streaming capture device; [`V4l2Error::FormatRejected`] /
    /// [`V4l2Error::FrameRateRejected`] when the driver changes the request; the other
    /// variants when the driver's buffers are unusable or an ioctl fails.
    pub fn open(cfg: &V4l2Config) -> Result<Self, V4l2Error> {
        let device = cfg.device.clone();
        let problems = cfg.validate();
        if !problems.is_empty() {
            return Err(V4l2Error::InvalidConfig { device, problems });
        }
        let fd = nix::fcntl::open(
            &cfg.device,
            OFlag::O_RDWR | OFlag::O_NONBLOCK | OFlag::O_CLOEXEC,
            Mode::empty(),
        )
        .map_err(|source| V4l2Error::Open {
            device: device.clone(),
            source,
        })?;
        // From here on, `Drop` releases whatever has been set up if a later step fails.
        let mut source = Self {
            device,
            fd: ManuallyDrop::new(fd),
            mmaps: Vec::new(),
            streaming: false,
            width_px: cfg.width_px,
            height_px: cfg.height_px,
            bytes_per_line: 0,
            frame_bytes: 0,
            last_sequence: None,
        };
        source.check_capabilities()?;
        source.set_format(cfg.pixel_format)?;
        source.set_frame_rate(cfg.fps)?;
        source.map_buffers(cfg.buffers)?;
        source.start()?;
        tracing::debug!(
            device = %source.device.display(),
            width_px = cfg.width_px,
            height_px = cfg.height_px,
            fps = cfg.fps,
            buffers = source.mmaps.len(),
            "V4L2 stereo camera streaming"
        );
        Ok(source)
    }

    /// The device path.
    pub fn device(&self) -> &Path {
        &self.device
    }

    /// Width of ONE image, pixels.
    pub fn width_px(&self) -> u32 {
        self.width_px
    }

    /// Image height, pixels.
    pub fn height_px(&self) -> u32 {
        self.height_px
    }

    /// Waits up to `timeout_ms` for the next frame, converts it from YUYV to RGB8 (BT.601,
    /// limited range) and splits it into `left_rgb` and `right_rgb` (each
    /// `width_px * height_px * 3` bytes, row-major), then gives the buffer back to the driver.
    ///
    /// Returns the driver's CLOCK_MONOTONIC timestamp of the frame in nanoseconds, or
    /// `Ok(None)` when no frame arrived in time (or a signal interrupted the wait). On a
    /// [transient](V4l2Error::is_transient) error only that frame is lost.
    ///
    /// # Errors
    ///
    /// [`V4l2Error::BufferSize`] (before any frame is taken) when a buffer has the wrong
    /// length; [`V4l2Error::CorruptFrame`], [`V4l2Error::ShortFrame`],
    /// [`V4l2Error::BadTimestamp`] for a lost frame; [`V4l2Error::StreamError`],
    /// [`V4l2Error::Poll`] or [`V4l2Error::Ioctl`] (ENODEV: unplugged) when the stream broke.
    pub fn next_into(
        &mut self,
        left_rgb: &mut [u8],
        right_rgb: &mut [u8],
        timeout_ms: u32,
    ) -> Result<Option<u64>, V4l2Error> {
        // Check the caller's buffers before taking a frame from the driver.
        let rgb_bytes = rgb_len(self.width_px, self.height_px)?;
        check_len("left_rgb", rgb_bytes, left_rgb.len())?;
        check_len("right_rgb", rgb_bytes, right_rgb.len())?;

        if !self.wait_readable(timeout_ms)? {
            return Ok(None);
        }
        let mut buf = new_buffer();
        // SAFETY: `fd` is an open V4L2 device and `buf` is a `v4l2_buffer` of the size the
        // request encodes.
        match retry_eintr(|| unsafe { sys::vidioc_dqbuf(self.fd.as_raw_fd(), &mut buf) }) {
            Ok(_) => {}
            // Readable but already taken: no frame after all.
            Err(Errno::EAGAIN) => return Ok(None),
            Err(source) => return Err(self.ioctl_error("VIDIOC_DQBUF", source)),
        }
        let Some(mapping) = usize::try_from(buf.index)
            .ok()
            .and_then(|i| self.mmaps.get(i))
        else {
            // Nothing to requeue: the index names no buffer of ours.
            return Err(V4l2Error::BadBufferIndex {
                device: self.device.clone(),
                index: buf.index,
                count: self.mmaps.len(),
            });
        };
        let outcome = self.convert_dequeued(&buf, mapping, left_rgb, right_rgb);
        self.note_sequence(buf.sequence);
        // Whatever the outcome, the buffer goes back to the driver. A failed requeue is the
        // graver error (the stream is a buffer short), so it wins over a lost frame.
        self.queue(buf.index)?;
        outcome.map(Some)
    }

    /// Logs frames the driver dropped between the previous frame and this one.
    fn note_sequence(&mut self, sequence: u32) {
        if let Some(last) = self.last_sequence {
            let dropped = sequence.wrapping_sub(last).wrapping_sub(1);
            // A counter that went backwards (driver restart) is no drop.
            if dropped != 0 && dropped < u32::MAX / 2 {
                tracing::warn!(
                    device = %self.device.display(),
                    dropped,
                    sequence,
                    "V4L2 driver dropped frames"
                );
            }
        }
        self.last_sequence = Some(sequence);
    }

    /// Gives buffer `index` to the driver to fill.
    fn queue(&self, index: u32) -> Result<(), V4l2Error> {
        let mut buf = new_buffer();
        buf.index = index;
        // SAFETY: `fd` is an open V4L2 device and `buf` is a `v4l2_buffer` of the size the
        // request encodes.
        retry_eintr(|| unsafe { sys::vidioc_qbuf(self.fd.as_raw_fd(), &mut buf) })
            .map(drop)
            .map_err(|source| self.ioctl_error("VIDIOC_QBUF", source))
    }

    /// Converts the frame in the dequeued buffer `buf`, mapped at `mapping`; the caller
    /// requeues it whatever the outcome.
    fn convert_dequeued(
        &self,
        buf: &V4l2Buffer,
        mapping: &Mapping,
        left_rgb: &mut [u8],
        right_rgb: &mut [u8],
    ) -> Result<u64, V4l2Error> {
        if buf.flags & V4L2_BUF_FLAG_ERROR != 0 {
            return Err(V4l2Error::CorruptFrame {
                device: self.device.clone(),
                index: buf.index,
                sequence: buf.sequence,
            });
        }
        let bytes_used = usize::try_from(buf.bytesused)
            .unwrap_or(usize::MAX)
            .min(mapping.len);
        if bytes_used < self.frame_bytes {
            return Err(V4l2Error::ShortFrame {
                device: self.device.clone(),
                sequence: buf.sequence,
                bytes_used,
                needed: self.frame_bytes,
            });
        }
        let stamp_ns = timeval_ns(&buf.timestamp).ok_or_else(|| V4l2Error::BadTimestamp {
            device: self.device.clone(),
            sec: buf.timestamp.tv_sec,
            usec: buf.timestamp.tv_usec,
        })?;
        // SAFETY: the mapping is `mapping.len` readable bytes (`bytes_used <= mapping.len`);
        // the buffer is dequeued, so the driver does not write it until it is queued again,
        // which happens only after this borrow ends.
        let frame =
            unsafe { std::slice::from_raw_parts(mapping.ptr.as_ptr().cast::<u8>(), bytes_used) };
        convert_split(
            frame,
            self.bytes_per_line,
            self.width_px,
            self.height_px,
            left_rgb,
            right_rgb,
        )?;
        tracing::trace!(
            device = %self.device.display(),
            index = buf.index,
            sequence = buf.sequence,
            stamp_ns,
            "V4L2 frame"
        );
        Ok(stamp_ns)
    }

    /// Polls for a frame; `false` on timeout or interruption.
    fn wait_readable(&self, timeout_ms: u32) -> Result<bool, V4l2Error> {
        let timeout = PollTimeout::try_from(timeout_ms).unwrap_or(PollTimeout::MAX);
        let mut fds = [PollFd::new(self.fd.as_fd(), PollFlags::POLLIN)];
        match nix::poll::poll(&mut fds, timeout) {
            Ok(0) | Err(Errno::EINTR) => return Ok(false),
            Ok(_) => {}
            Err(source) => {
                return Err(V4l2Error::Poll {
                    device: self.device.clone(),
                    source,
                })
            }
        }
        let revents = fds[0].revents().unwrap_or(PollFlags::empty());
        if revents.contains(PollFlags::POLLIN) {
            Ok(true)
        } else if revents.intersects(PollFlags::POLLERR | PollFlags::POLLHUP | PollFlags::POLLNVAL)
        {
            Err(V4l2Error::StreamError {
                device: self.device.clone(),
                revents: revents.bits(),
            })
        } else {
            Ok(false)
        }
    }

    fn check_capabilities(&self) -> Result<(), V4l2Error> {
        let mut cap: V4l2Capability = zeroed();
        // SAFETY: `fd` is open and `cap` is a `v4l2_capability` of the size the request encodes.
        retry_eintr(|| unsafe { sys::vidioc_querycap(self.fd.as_raw_fd(), &mut cap) }).map_err(
            |source| V4l2Error::NotV4l2 {
                device: self.device.clone(),
                source,
            },
        )?;
        let capabilities = if cap.capabilities & V4L2_CAP_DEVICE_CAPS != 0 {
            cap.device_caps
        } else {
            cap.capabilities
        };
        let needed = V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_STREAMING;
        if capabilities & needed != needed {
            return Err(V4l2Error::NotCapture {
                device: self.device.clone(),
                capabilities,
            });
        }
        Ok(())
    }

    fn set_format(&mut self, pixel_format: V4l2PixelFormat) -> Result<(), V4l2Error> {
        let device_width_px = self
            .width_px
            .checked_mul(2)
            .ok_or_else(|| dimensions(self.width_px, self.height_px))?;
        let requested = DeviceFormat {
            width_px: device_width_px,
            height_px: self.height_px,
            fourcc: pixel_format.fourcc(),
            field: V4L2_FIELD_NONE,
        };
        let mut fmt: V4l2Format = zeroed();
        fmt.type_ = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        fmt.fmt.pix = V4l2PixFormat {
            width: requested.width_px,
            height: requested.height_px,
            pixelformat: requested.fourcc.0,
            field: requested.field,
            ..zeroed()
        };
        // SAFETY: `fd` is open and `fmt` is a `v4l2_format` of the size the request encodes.
        retry_eintr(|| unsafe { sys::vidioc_s_fmt(self.fd.as_raw_fd(), &mut fmt) })
            .map_err(|source| self.ioctl_error("VIDIOC_S_FMT", source))?;
        // Read back what is in force rather than trusting the S_FMT reply alone.
        let mut fmt: V4l2Format = zeroed();
        fmt.type_ = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        // SAFETY: as above.
        retry_eintr(|| unsafe { sys::vidioc_g_fmt(self.fd.as_raw_fd(), &mut fmt) })
            .map_err(|source| self.ioctl_error("VIDIOC_G_FMT", source))?;
        // SAFETY: every bit pattern is a valid `V4l2PixFormat` (all `u32`), and for
        // `V4L2_BUF_TYPE_VIDEO_CAPTURE` the driver fills the `pix` member.
        let pix = unsafe { fmt.fmt.pix };
        let got = DeviceFormat {
            width_px: pix.width,
            height_px: pix.height,
            fourcc: FourCc(pix.pixelformat),
            field: pix.field,
        };
        if got != requested {
            return Err(V4l2Error::FormatRejected {
                device: self.device.clone(),
                requested,
                got,
            });
        }
        let overflow = || dimensions(self.width_px, self.height_px);
        let row_bytes = usize::try_from(device_width_px)
            .ok()
            .and_then(|w| w.checked_mul(2))
            .ok_or_else(overflow)?;
        // bytesperline 0 means "no padding" in older drivers.
        let bytes_per_line = match usize::try_from(pix.bytesperline) {
            Ok(0) => row_bytes,
            Ok(n) => n,
            Err(_) => return Err(overflow()),
        };
        if bytes_per_line < row_bytes {
            return Err(V4l2Error::Layout {
                device: self.device.clone(),
                what: "bytesperline",
                value: bytes_per_line,
                needed: row_bytes,
            });
        }
        let frame_bytes =
            frame_len(bytes_per_line, row_bytes, self.height_px).ok_or_else(overflow)?;
        let size_image = usize::try_from(pix.sizeimage).unwrap_or(usize::MAX);
        if size_image < frame_bytes {
            return Err(V4l2Error::Layout {
                device: self.device.clone(),
                what: "sizeimage",
                value: size_image,
                needed: frame_bytes,
            });
        }
        self.bytes_per_line = bytes_per_line;
        self.frame_bytes = frame_bytes;
        Ok(())
    }

    fn set_frame_rate(&self, fps: u32) -> Result<(), V4l2Error> {
        let mut parm: V4l2Streamparm = zeroed();
        parm.type_ = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        parm.parm.capture = V4l2Captureparm {
            timeperframe: V4l2Fract {
                numerator: 1,
                denominator: fps,
            },
            ..zeroed()
        };
        // SAFETY: `fd` is open and `parm` is a `v4l2_streamparm` of the size the request
        // encodes.
        retry_eintr(|| unsafe { sys::vidioc_s_parm(self.fd.as_raw_fd(), &mut parm) })
            .map_err(|source| self.ioctl_error("VIDIOC_S_PARM", source))?;
        // SAFETY: every bit pattern is a valid `V4l2Captureparm` (all `u32`), and for
        // `V4L2_BUF_TYPE_VIDEO_CAPTURE` the driver fills the `capture` member.
        let capture = unsafe { parm.parm.capture };
        if capture.capability & V4L2_CAP_TIMEPERFRAME == 0 {
            tracing::warn!(
                device = %self.device.display(),
                fps,
                "V4L2 driver cannot set the frame rate; the camera runs at its own rate"
            );
            return Ok(());
        }
        let got = capture.timeperframe;
        let accepted = got.numerator != 0 && {
            let got_fps = f64::from(got.denominator) / f64::from(got.numerator);
            let want = f64::from(fps);
            (got_fps - want).abs() <= want * FPS_TOLERANCE
        };
        if !accepted {
            return Err(V4l2Error::FrameRateRejected {
                device: self.device.clone(),
                requested_fps: fps,
                got_numerator: got.numerator,
                got_denominator: got.denominator,
            });
        }
        Ok(())
    }

    fn map_buffers(&mut self, requested: u32) -> Result<(), V4l2Error> {
        let mut req: V4l2RequestBuffers = zeroed();
        req.count = requested;
        req.type_ = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        req.memory = V4L2_MEMORY_MMAP;
        // SAFETY: `fd` is open and `req` is a `v4l2_requestbuffers` of the size the request
        // encodes.
        retry_eintr(|| unsafe { sys::vidioc_reqbufs(self.fd.as_raw_fd(), &mut req) })
            .map_err(|source| self.ioctl_error("VIDIOC_REQBUFS", source))?;
        if req.count < MIN_BUFFERS {
            return Err(V4l2Error::TooFewBuffers {
                device: self.device.clone(),
                requested,
                got: req.count,
            });
        }
        if req.count < requested {
            tracing::warn!(
                device = %self.device.display(),
                requested,
                granted = req.count,
                "V4L2 driver granted fewer buffers than requested"
            );
        }
        for index in 0..req.count {
            let mut buf = new_buffer();
            buf.index = index;
            // SAFETY: `fd` is open and `buf` is a `v4l2_buffer` of the size the request
            // encodes.
            retry_eintr(|| unsafe { sys::vidioc_querybuf(self.fd.as_raw_fd(), &mut buf) })
                .map_err(|source| self.ioctl_error("VIDIOC_QUERYBUF", source))?;
            if buf.flags & V4L2_BUF_FLAG_TIMESTAMP_MASK != V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC {
                return Err(V4l2Error::UnsupportedTimestamps {
                    device: self.device.clone(),
                    flags: buf.flags,
                });
            }
            let length = usize::try_from(buf.length).unwrap_or(usize::MAX);
            if length < self.frame_bytes {
                return Err(V4l2Error::Layout {
                    device: self.device.clone(),
                    what: "buffer length",
                    value: length,
                    needed: self.frame_bytes,
                });
            }
            // `frame_bytes >= 4` (the config has width and height >= 1), so `length > 0`.
            let Some(nonzero) = NonZeroUsize::new(length) else {
                return Err(V4l2Error::Layout {
                    device: self.device.clone(),
                    what: "buffer length",
                    value: length,
                    needed: self.frame_bytes.max(1),
                });
            };
            // SAFETY: `buf.m` is a union; for `V4L2_MEMORY_MMAP` the driver sets `offset`.
            let offset = unsafe { buf.m.offset };
            // SAFETY: a fresh shared mapping of the driver's buffer at the offset it gave; no
            // existing memory is replaced (`addr` is `None`). It is unmapped in `Drop`.
            let ptr = unsafe {
                nix::sys::mman::mmap(
                    None,
                    nonzero,
                    ProtFlags::PROT_READ | ProtFlags::PROT_WRITE,
                    MapFlags::MAP_SHARED,
                    self.fd.as_fd(),
                    i64::from(offset),
                )
            }
            .map_err(|source| V4l2Error::Mmap {
                device: self.device.clone(),
                index,
                length,
                source,
            })?;
            self.mmaps.push(Mapping { ptr, len: length });
        }
        Ok(())
    }

    fn start(&mut self) -> Result<(), V4l2Error> {
        // `map_buffers` mapped indices `0..count` with `count: u32`.
        for index in (0..self.mmaps.len()).filter_map(|i| u32::try_from(i).ok()) {
            self.queue(index)?;
        }
        let buf_type: c_int = V4L2_BUF_TYPE_VIDEO_CAPTURE_INT;
        // SAFETY: `fd` is open and the argument is the `int` the request encodes.
        retry_eintr(|| unsafe { sys::vidioc_streamon(self.fd.as_raw_fd(), &buf_type) })
            .map_err(|source| self.ioctl_error("VIDIOC_STREAMON", source))?;
        self.streaming = true;
        Ok(())
    }

    fn ioctl_error(&self, request: &'static str, source: Errno) -> V4l2Error {
        V4l2Error::Ioctl {
            device: self.device.clone(),
            request,
            source,
        }
    }
}

impl Drop for V4l2Source {
    fn drop(&mut self) {
        let device = self.device.display().to_string();
        if self.streaming {
            let buf_type: c_int = V4L2_BUF_TYPE_VIDEO_CAPTURE_INT;
            // SAFETY: `fd` is still open and the argument is the `int` the request encodes.
            if let Err(e) =
                retry_eintr(|| unsafe { sys::vidioc_streamoff(self.fd.as_raw_fd(), &buf_type) })
            {
                tracing::warn!(device, error = %e, "VIDIOC_STREAMOFF failed");
            }
            self.streaming = false;
        }
        for (index, mapping) in self.mmaps.drain(..).enumerate() {
            // SAFETY: `mapping` came from `mmap` with this length, is unmapped only here, and
            // no slice of it outlives `next_into`.
            if let Err(e) = unsafe { nix::sys::mman::munmap(mapping.ptr, mapping.len) } {
                tracing::warn!(device, index, error = %e, "munmap of a V4L2 buffer failed");
            }
        }
        // SAFETY: `fd` is taken exactly once, here, and not used afterwards.
        let fd = unsafe { ManuallyDrop::take(&mut self.fd) };
        if let Err(e) = nix::unistd::close(fd) {
            tracing::warn!(device, error = %e, "close of the V4L2 device failed");
        }
    }
}

/// Converts a packed side-by-side YUYV frame (`2 * width_px` x `height_px`, rows of
/// `4 * width_px` bytes, `src.len() == 4 * width_px * height_px`) to RGB8 (BT.601, limited
/// range, integer arithmetic) and splits it: the left half into `left_rgb`, the right half
/// into `right_rgb`, each `width_px * height_px * 3` bytes, row-major.
///
/// Any width works; with an odd `width_px` the middle YUYV pair straddles the two images and
/// its chroma is shared by both.
///
/// # Errors
///
/// [`V4l2Error::BufferSize`] when a buffer has the wrong length, [`V4l2Error::Dimensions`]
/// when the byte counts overflow; never a panic.
pub fn yuyv_to_rgb_split(
    src: &[u8],
    width_px: u32,
    height_px: u32,
    left_rgb: &mut [u8],
    right_rgb: &mut [u8],
) -> Result<(), V4l2Error> {
    let overflow = || dimensions(width_px, height_px);
    let row_bytes = usize::try_from(width_px)
        .ok()
        .and_then(|w| w.checked_mul(4))
        .ok_or_else(overflow)?;
    let src_bytes = usize::try_from(height_px)
        .ok()
        .and_then(|h| h.checked_mul(row_bytes))
        .ok_or_else(overflow)?;
    check_len("yuyv", src_bytes, src.len())?;
    convert_split(src, row_bytes, width_px, height_px, left_rgb, right_rgb)
}

/// [`yuyv_to_rgb_split`] for rows `stride` bytes apart (`stride >= 4 * width_px`); `src` must
/// hold at least `stride * (height_px - 1) + 4 * width_px` bytes.
fn convert_split(
    src: &[u8],
    stride: usize,
    width_px: u32,
    height_px: u32,
    left_rgb: &mut [u8],
    right_rgb: &mut [u8],
) -> Result<(), V4l2Error> {
    let overflow = || dimensions(width_px, height_px);
    let rgb_bytes = rgb_len(width_px, height_px)?;
    check_len("left_rgb", rgb_bytes, left_rgb.len())?;
    check_len("right_rgb", rgb_bytes, right_rgb.len())?;
    let width = usize::try_from(width_px).map_err(|_| overflow())?;
    let row_bytes = width.checked_mul(4).ok_or_else(overflow)?;
    let needed = frame_len(stride, row_bytes, height_px).ok_or_else(overflow)?;
    if src.len() < needed {
        return Err(V4l2Error::BufferSize {
            buffer: "yuyv",
            expected: needed,
            got: src.len(),
        });
    }
    if rgb_bytes == 0 {
        return Ok(());
    }
    let rgb_row = width * 3; // fits: rgb_bytes did
    let rows = src
        .chunks(stride.max(row_bytes))
        .zip(left_rgb.chunks_exact_mut(rgb_row))
        .zip(right_rgb.chunks_exact_mut(rgb_row));
    for ((src_row, left_row), right_row) in rows {
        // Every row holds `row_bytes`: checked against `needed` above.
        if let Some(src_row) = src_row.get(..row_bytes) {
            convert_row(src_row, width, left_row, right_row);
        }
    }
    Ok(())
}

/// Converts one device row (`4 * width` bytes, `2 * width` pixels) into a left and a right
/// RGB row (`3 * width` bytes each).
fn convert_row(src: &[u8], width: usize, left: &mut [u8], right: &mut [u8]) {
    let (pairs, _) = src.as_chunks::<4>();
    // Pairs wholly inside the left image.
    let (left_pairs, rest) = pairs.split_at(width / 2);
    let (left_pixels, _) = left.as_chunks_mut::<6>();
    convert_pairs(left_pairs, left_pixels);
    let (rest, right_start) = if width % 2 == 1 {
        // The middle pair: its first pixel ends the left image, its second starts the right.
        let Some((&[y0, u, y1, v], rest)) = rest.split_first() else {
            return;
        };
        let chroma = Chroma::new(u, v);
        if let Some(last) = left.last_chunk_mut::<3>() {
            *last = chroma.rgb(y0);
        }
        if let Some(first) = right.first_chunk_mut::<3>() {
            *first = chroma.rgb(y1);
        }
        (rest, 3)
    } else {
        (rest, 0)
    };
    if let Some(right) = right.get_mut(right_start..) {
        let (right_pixels, _) = right.as_chunks_mut::<6>();
        convert_pairs(rest, right_pixels);
    }
}

/// Converts YUYV pairs into pairs of RGB pixels.
fn convert_pairs(src: &[[u8; 4]], dst: &mut [[u8; 6]]) {
    for (&[y0, u, y1, v], out) in src.iter().zip(dst.iter_mut()) {
        let chroma = Chroma::new(u, v);
        let [r0, g0, b0] = chroma.rgb(y0);
        let [r1, g1, b1] = chroma.rgb(y1);
        *out = [r0, g0, b0, r1, g1, b1];
    }
}

/// The chroma terms of BT.601 limited range YCbCr -> RGB, in 1/256 units, shared by the two
/// pixels of a YUYV pair.
#[derive(Debug, Clone, Copy)]
struct Chroma {
    r: i32,
    g: i32,
    b: i32,
}

impl Chroma {
    fn new(u: u8, v: u8) -> Self {
        let d = i32::from(u) - 128;
        let e = i32::from(v) - 128;
        Self {
            r: 409 * e + 128,
            g: -100 * d - 208 * e + 128,
            b: 516 * d + 128,
        }
    }

    /// R = 1.164 (Y - 16) + 1.596 (V - 128), G = 1.164 (Y - 16) - 0.391 (U - 128)
    /// - 0.813 (V - 128), B = 1.164 (Y - 16) + 2.018 (U - 128), clamped to 0..=255.
    fn rgb(self, y: u8) -> [u8; 3] {
        let c = 298 * (i32::from(y) - 16);
        [
            clamp_u8((c + self.r) >> 8),
            clamp_u8((c + self.g) >> 8),
            clamp_u8((c + self.b) >> 8),
        ]
    }
}

fn clamp_u8(x: i32) -> u8 {
    // The clamp makes the cast exact.
    x.clamp(0, 255) as u8
}

/// `width * height * 3`, the length of one RGB image.
fn rgb_len(width_px: u32, height_px: u32) -> Result<usize, V4l2Error> {
    usize::try_from(width_px)
        .ok()
        .zip(usize::try_from(height_px).ok())
        .and_then(|(w, h)| w.checked_mul(h))
        .and_then(|n| n.checked_mul(3))
        .ok_or_else(|| dimensions(width_px, height_px))
}

/// Bytes a frame of `height_px` rows `stride` apart needs, the last row `row_bytes` long.
fn frame_len(stride: usize, row_bytes: usize, height_px: u32) -> Option<usize> {
    match usize::try_from(height_px).ok()? {
        0 => Some(0),
        h => stride.checked_mul(h - 1)?.checked_add(row_bytes),
    }
}

fn check_len(buffer: &'static str, expected: usize, got: usize) -> Result<(), V4l2Error> {
    if expected == got {
        Ok(())
    } else {
        Err(V4l2Error::BufferSize {
            buffer,
            expected,
            got,
        })
    }
}

/// The error for an image size whose byte counts overflow.
fn dimensions(width_px: u32, height_px: u32) -> V4l2Error {
    V4l2Error::Dimensions {
        width_px,
        height_px,
    }
}

/// `timeval` to nanoseconds; `None` when negative or out of range.
fn timeval_ns(tv: &Timeval) -> Option<u64> {
    let sec = u64::try_from(tv.tv_sec).ok()?;
    let usec = u64::try_from(tv.tv_usec)
        .ok()
        .filter(|&us| us < 1_000_000)?;
    sec.checked_mul(1_000_000_000)?.checked_add(usec * 1_000)
}

/// Runs an ioctl again while a signal interrupts it.
fn retry_eintr(mut f: impl FnMut() -> nix::Result<c_int>) -> nix::Result<c_int> {
    loop {
        match f() {
            Err(Errno::EINTR) => continue,
            other => return other,
        }
    }
}

/// A `v4l2_buffer` for the capture queue with memory-mapped buffers.
fn new_buffer() -> V4l2Buffer {
    let mut buf: V4l2Buffer = zeroed();
    buf.type_ = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    buf.memory = V4L2_MEMORY_MMAP;
    buf
}

// ---------------------------------------------------------------------------------------
// The kernel ABI: linux/videodev2.h on 64-bit Linux (x86_64, aarch64).
// ---------------------------------------------------------------------------------------

const V4L2_CAP_VIDEO_CAPTURE: u32 = 0x0000_0001;
const V4L2_CAP_STREAMING: u32 = 0x0400_0000;
const V4L2_CAP_DEVICE_CAPS: u32 = 0x8000_0000;
/// `v4l2_captureparm.capability`: the driver honours `timeperframe`.
const V4L2_CAP_TIMEPERFRAME: u32 = 0x1000;
const V4L2_BUF_TYPE_VIDEO_CAPTURE: u32 = 1;
/// The same, as the `int` that `VIDIOC_STREAMON` / `VIDIOC_STREAMOFF` take.
const V4L2_BUF_TYPE_VIDEO_CAPTURE_INT: c_int = 1;
const V4L2_MEMORY_MMAP: u32 = 1;
const V4L2_FIELD_NONE: u32 = 1;
const V4L2_BUF_FLAG_ERROR: u32 = 0x0000_0040;
const V4L2_BUF_FLAG_TIMESTAMP_MASK: u32 = 0x0000_e000;
const V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC: u32 = 0x0000_2000;

/// Types for which the all-zero bit pattern is a valid value.
///
/// # Safety
///
/// Implement only for `#[repr(C)]` types made of integers, arrays of them, raw pointers and
/// unions of such.
unsafe trait Zeroable: Sized {}

fn zeroed<T: Zeroable>() -> T {
    // SAFETY: `T: Zeroable` promises that all-zero bytes are a valid `T`.
    unsafe { std::mem::zeroed() }
}

/// `struct v4l2_capability`
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct V4l2Capability {
    driver: [u8; 16],
    card: [u8; 32],
    bus_info: [u8; 32],
    version: u32,
    capabilities: u32,
    device_caps: u32,
    reserved: [u32; 3],
}

/// `struct v4l2_pix_format` (the anonymous `ycbcr_enc` / `hsv_enc` union is one `u32`)
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct V4l2PixFormat {
    width: u32,
    height: u32,
    pixelformat: u32,
    field: u32,
    bytesperline: u32,
    sizeimage: u32,
    colorspace: u32,
    priv_: u32,
    flags: u32,
    ycbcr_enc: u32,
    quantization: u32,
    xfer_func: u32,
}

/// The `fmt` union of `struct v4l2_format`. The kernel's union also holds `v4l2_window`,
/// which contains pointers, so it is pointer-aligned: 8 bytes on 64-bit.
#[repr(C)]
#[derive(Clone, Copy)]
union V4l2FormatUnion {
    pix: V4l2PixFormat,
    raw_data: [u8; 200],
    _align: [usize; 0],
}

/// `struct v4l2_format`
#[repr(C)]
#[derive(Clone, Copy)]
struct V4l2Format {
    type_: u32,
    fmt: V4l2FormatUnion,
}

/// `struct v4l2_requestbuffers`
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct V4l2RequestBuffers {
    count: u32,
    type_: u32,
    memory: u32,
    capabilities: u32,
    flags: u8,
    reserved: [u8; 3],
}

/// `struct timeval` on 64-bit Linux
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct Timeval {
    tv_sec: c_long,
    tv_usec: c_long,
}

/// `struct v4l2_timecode`
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct V4l2Timecode {
    type_: u32,
    flags: u32,
    frames: u8,
    seconds: u8,
    minutes: u8,
    hours: u8,
    userbits: [u8; 4],
}

/// The `m` union of `struct v4l2_buffer`
#[repr(C)]
#[derive(Clone, Copy)]
union V4l2BufferM {
    offset: u32,
    userptr: c_ulong,
    planes: *mut c_void,
    fd: i32,
}

/// `struct v4l2_buffer` (the trailing `request_fd` / `reserved` union is one `i32`)
#[repr(C)]
#[derive(Clone, Copy)]
struct V4l2Buffer {
    index: u32,
    type_: u32,
    bytesused: u32,
    flags: u32,
    field: u32,
    timestamp: Timeval,
    timecode: V4l2Timecode,
    sequence: u32,
    memory: u32,
    m: V4l2BufferM,
    length: u32,
    reserved2: u32,
    request_fd: i32,
}

/// `struct v4l2_fract`
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct V4l2Fract {
    numerator: u32,
    denominator: u32,
}

/// `struct v4l2_captureparm`
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct V4l2Captureparm {
    capability: u32,
    capturemode: u32,
    timeperframe: V4l2Fract,
    extendedmode: u32,
    readbuffers: u32,
    reserved: [u32; 4],
}

/// The `parm` union of `struct v4l2_streamparm` (`v4l2_outputparm` has the same layout as
/// `v4l2_captureparm`; neither holds a pointer, so the union is 4-byte aligned).
#[repr(C)]
#[derive(Clone, Copy)]
union V4l2StreamparmUnion {
    capture: V4l2Captureparm,
    raw_data: [u8; 200],
}

/// `struct v4l2_streamparm`
#[repr(C)]
#[derive(Clone, Copy)]
struct V4l2Streamparm {
    type_: u32,
    parm: V4l2StreamparmUnion,
}

// SAFETY: all of these are `#[repr(C)]` integers, integer arrays, raw pointers and unions of
// them; zero is a valid value for every field.
unsafe impl Zeroable for V4l2Capability {}
unsafe impl Zeroable for V4l2PixFormat {}
unsafe impl Zeroable for V4l2Format {}
unsafe impl Zeroable for V4l2RequestBuffers {}
unsafe impl Zeroable for V4l2Buffer {}
unsafe impl Zeroable for V4l2Captureparm {}
unsafe impl Zeroable for V4l2Streamparm {}

// Sizes, alignments and offsets from linux/videodev2.h on x86_64 / aarch64 (checked against
// `sizeof` / `offsetof` of the system header with gcc).
const _: () = assert!(size_of::<V4l2Capability>() == 104);
const _: () = assert!(size_of::<V4l2PixFormat>() == 48);
const _: () = assert!(size_of::<V4l2FormatUnion>() == 200);
const _: () = assert!(align_of::<V4l2FormatUnion>() == 8);
const _: () = assert!(size_of::<V4l2Format>() == 208);
const _: () = assert!(offset_of!(V4l2Format, fmt) == 8);
const _: () = assert!(size_of::<V4l2RequestBuffers>() == 20);
const _: () = assert!(size_of::<Timeval>() == 16);
const _: () = assert!(size_of::<V4l2Timecode>() == 16);
const _: () = assert!(size_of::<V4l2Buffer>() == 88);
const _: () = assert!(align_of::<V4l2Buffer>() == 8);
const _: () = assert!(offset_of!(V4l2Buffer, timestamp) == 24);
const _: () = assert!(offset_of!(V4l2Buffer, timecode) == 40);
const _: () = assert!(offset_of!(V4l2Buffer, sequence) == 56);
const _: () = assert!(offset_of!(V4l2Buffer, memory) == 60);
const _: () = assert!(offset_of!(V4l2Buffer, m) == 64);
const _: () = assert!(offset_of!(V4l2Buffer, length) == 72);
const _: () = assert!(offset_of!(V4l2Buffer, request_fd) == 80);
const _: () = assert!(size_of::<V4l2Captureparm>() == 40);
const _: () = assert!(size_of::<V4l2Streamparm>() == 204);
const _: () = assert!(offset_of!(V4l2Streamparm, parm) == 4);

/// The ioctl wrappers (`unsafe fn(fd, *mut T) -> nix::Result<c_int>`).
mod sys {
    use super::{V4l2Buffer, V4l2Capability, V4l2Format, V4l2RequestBuffers, V4l2Streamparm};
    use std::ffi::c_int;

    nix::ioctl_read!(vidioc_querycap, b'V', 0, V4l2Capability);
    nix::ioctl_readwrite!(vidioc_g_fmt, b'V', 4, V4l2Format);
    nix::ioctl_readwrite!(vidioc_s_fmt, b'V', 5, V4l2Format);
    nix::ioctl_readwrite!(vidioc_reqbufs, b'V', 8, V4l2RequestBuffers);
    nix::ioctl_readwrite!(vidioc_querybuf, b'V', 9, V4l2Buffer);
    nix::ioctl_readwrite!(vidioc_qbuf, b'V', 15, V4l2Buffer);
    nix::ioctl_readwrite!(vidioc_dqbuf, b'V', 17, V4l2Buffer);
    nix::ioctl_write_ptr!(vidioc_streamon, b'V', 18, c_int);
    nix::ioctl_write_ptr!(vidioc_streamoff, b'V', 19, c_int);
    nix::ioctl_readwrite!(vidioc_s_parm, b'V', 22, V4l2Streamparm);
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    /// Floating-point BT.601 limited range, the oracle for the integer path.
    fn reference_rgb(y: u8, u: u8, v: u8) -> [f64; 3] {
        let c = 1.164_383 * (f64::from(y) - 16.0);
        let d = f64::from(u) - 128.0;
        let e = f64::from(v) - 128.0;
        [
            (c + 1.596_027 * e).clamp(0.0, 255.0),
            (c - 0.391_762 * d - 0.812_968 * e).clamp(0.0, 255.0),
            (c + 2.017_232 * d).clamp(0.0, 255.0),
        ]
    }

    fn assert_close(got: &[u8], want: [f64; 3], what: &str) {
        for (g, w) in got.iter().zip(want) {
            assert!(
                (f64::from(*g) - w).abs() <= 1.0,
                "{what}: got {got:?}, want {want:?}"
            );
        }
    }

    #[test]
    fn abi_sizes_match_videodev2_h() {
        assert_eq!(size_of::<V4l2Capability>(), 104);
        assert_eq!(size_of::<V4l2Format>(), 208);
        assert_eq!(align_of::<V4l2Format>(), 8);
        assert_eq!(size_of::<V4l2RequestBuffers>(), 20);
        assert_eq!(size_of::<V4l2Buffer>(), 88);
        assert_eq!(size_of::<V4l2Streamparm>(), 204);
    }

    #[test]
    fn ioctl_request_codes_match_videodev2_h() {
        // Values printed by a C program including the system's linux/videodev2.h (x86_64).
        let codes: [(&str, u32, u32); 10] = [
            (
                "QUERYCAP",
                nix::request_code_read!(b'V', 0, size_of::<V4l2Capability>()) as u32,
                0x8068_5600,
            ),
            (
                "G_FMT",
                nix::request_code_readwrite!(b'V', 4, size_of::<V4l2Format>()) as u32,
                0xc0d0_5604,
            ),
            (
                "S_FMT",
                nix::request_code_readwrite!(b'V', 5, size_of::<V4l2Format>()) as u32,
                0xc0d0_5605,
            ),
            (
                "REQBUFS",
                nix::request_code_readwrite!(b'V', 8, size_of::<V4l2RequestBuffers>()) as u32,
                0xc014_5608,
            ),
            (
                "QUERYBUF",
                nix::request_code_readwrite!(b'V', 9, size_of::<V4l2Buffer>()) as u32,
                0xc058_5609,
            ),
            (
                "QBUF",
                nix::request_code_readwrite!(b'V', 15, size_of::<V4l2Buffer>()) as u32,
                0xc058_560f,
            ),
            (
                "DQBUF",
                nix::request_code_readwrite!(b'V', 17, size_of::<V4l2Buffer>()) as u32,
                0xc058_5611,
            ),
            (
                "STREAMON",
                nix::request_code_write!(b'V', 18, size_of::<c_int>()) as u32,
                0x4004_5612,
            ),
            (
                "STREAMOFF",
                nix::request_code_write!(b'V', 19, size_of::<c_int>()) as u32,
                0x4004_5613,
            ),
            (
                "S_PARM",
                nix::request_code_readwrite!(b'V', 22, size_of::<V4l2Streamparm>()) as u32,
                0xc0cc_5616,
            ),
        ];
        for (name, got, want) in codes {
            assert_eq!(got, want, "VIDIOC_{name}");
        }
        assert_eq!(FourCc::YUYV.0, 0x5659_5559);
        assert_eq!(FourCc::YUYV.to_string(), "YUYV (0x56595559)");
    }

    #[test]
    fn integer_conversion_is_within_one_of_bt601_everywhere() {
        for u in 0..=255u8 {
            for v in 0..=255u8 {
                let chroma = Chroma::new(u, v);
                for y in (0..=255u8).step_by(3) {
                    let got = chroma.rgb(y);
                    assert_close(&got, reference_rgb(y, u, v), &format!("y={y} u={u} v={v}"));
                }
            }
        }
        assert_eq!(Chroma::new(128, 128).rgb(16), [0, 0, 0]);
        assert_eq!(Chroma::new(128, 128).rgb(235), [255, 255, 255]);
    }

    /// A side-by-side frame whose left half is one colour and right half another, with a
    /// luma ramp so pixel order is checked too.
    fn synthetic_frame(width: usize, height: usize) -> (Vec<u8>, Vec<[u8; 3]>) {
        let mut frame = Vec::with_capacity(width * height * 4);
        let mut yuv = Vec::with_capacity(width * height * 2);
        for row in 0..height {
            for pair in 0..width {
                // Pairs left of the middle are reddish, right of it greenish; the middle
                // pair of an odd width is neutral.
                let (u, v) = if 2 * pair + 1 < width {
                    (90, 240)
                } else if 2 * pair >= width {
                    (54, 34)
                } else {
                    (128, 128)
                };
                let y0 = (40 + 9 * (2 * pair) + 23 * row) as u8;
                let y1 = (40 + 9 * (2 * pair + 1) + 23 * row) as u8;
                frame.extend_from_slice(&[y0, u, y1, v]);
                yuv.push([y0, u, v]);
                yuv.push([y1, u, v]);
            }
        }
        (frame, yuv)
    }

    fn check_split(width: usize, height: usize) {
        let (frame, yuv) = synthetic_frame(width, height);
        let mut left = vec![0u8; width * height * 3];
        let mut right = vec![0u8; width * height * 3];
        yuyv_to_rgb_split(&frame, width as u32, height as u32, &mut left, &mut right)
            .expect("valid sizes");
        for row in 0..height {
            for x in 0..2 * width {
                let [y, u, v] = yuv[row * 2 * width + x];
                let (image, col, name) = if x < width {
                    (&left, x, "left")
                } else {
                    (&right, x - width, "right")
                };
                let at = (row * width + col) * 3;
                assert_close(
                    &image[at..at + 3],
                    reference_rgb(y, u, v),
                    &format!("{width}x{height} {name} row {row} col {col}"),
                );
            }
        }
    }

    #[test]
    fn split_puts_each_half_in_its_buffer() {
        check_split(4, 3);
        check_split(6, 1);
        check_split(3, 2); // the middle pair straddles the halves
        check_split(1, 2);
    }

    #[test]
    fn split_known_colours() {
        // Left: BT.601 red (Y 81, U 90, V 240); right: BT.601 green (Y 145, U 54, V 34).
        let frame = [81, 90, 81, 240, 145, 54, 145, 34];
        let mut left = [0u8; 6];
        let mut right = [0u8; 6];
        yuyv_to_rgb_split(&frame, 2, 1, &mut left, &mut right).expect("valid sizes");
        for px in left.chunks_exact(3) {
            assert_close(px, [255.0, 0.0, 0.0], "left red");
        }
        for px in right.chunks_exact(3) {
            assert_close(px, [0.0, 255.0, 0.0], "right green");
        }
    }

    #[test]
    fn split_honours_row_stride() {
        let (frame, _) = synthetic_frame(4, 3);
        let mut padded = Vec::new();
        for row in frame.chunks_exact(16) {
            padded.extend_from_slice(row);
            padded.extend_from_slice(&[0xAA; 8]);
        }
        padded.truncate(padded.len() - 8); // the last row needs no padding
        let (mut l0, mut r0) = (vec![0u8; 36], vec![0u8; 36]);
        let (mut l1, mut r1) = (vec![0u8; 36], vec![0u8; 36]);
        yuyv_to_rgb_split(&frame, 4, 3, &mut l0, &mut r0).expect("packed");
        convert_split(&padded, 24, 4, 3, &mut l1, &mut r1).expect("padded");
        assert_eq!((l0, r0), (l1, r1));
    }

    #[test]
    fn split_rejects_wrong_sizes_without_panicking() {
        let frame = vec![128u8; 4 * 4 * 2];
        let mut ok = vec![0u8; 4 * 2 * 3];
        let mut short = vec![0u8; 4 * 2 * 3 - 1];
        let err = yuyv_to_rgb_split(&frame, 4, 2, &mut short, &mut ok.clone()).unwrap_err();
        assert!(
            matches!(
                err,
                V4l2Error::BufferSize {
                    buffer: "left_rgb",
                    expected: 24,
                    got: 23
                }
            ),
            "{err:?}"
        );
        let err = yuyv_to_rgb_split(&frame, 4, 2, &mut ok, &mut short).unwrap_err();
        assert!(
            matches!(
                err,
                V4l2Error::BufferSize {
                    buffer: "right_rgb",
                    expected: 24,
                    got: 23
                }
            ),
            "{err:?}"
        );
        let err = yuyv_to_rgb_split(&frame[1..], 4, 2, &mut ok.clone(), &mut ok).unwrap_err();
        assert!(
            matches!(
                err,
                V4l2Error::BufferSize {
                    buffer: "yuyv",
                    expected: 32,
                    got: 31
                }
            ),
            "{err:?}"
        );
        assert!(err.to_string().contains("31"), "{err}");
        let err =
            yuyv_to_rgb_split(&frame, u32::MAX, u32::MAX, &mut ok.clone(), &mut ok).unwrap_err();
        assert!(matches!(err, V4l2Error::Dimensions { .. }), "{err:?}");
        let err = convert_split(&frame, 16, 4, 3, &mut [0; 36], &mut [0; 36]).unwrap_err();
        assert!(
            matches!(err, V4l2Error::BufferSize { buffer: "yuyv", .. }),
            "{err:?}"
        );
        // Empty images are no error and touch nothing.
        yuyv_to_rgb_split(&[], 0, 5, &mut [], &mut []).expect("empty");
        yuyv_to_rgb_split(&[], 7, 0, &mut [], &mut []).expect("empty");
    }

    #[test]
    fn config_reports_every_problem() {
        assert!(V4l2Config::default().validate().is_empty());
        let cfg = V4l2Config {
            device: PathBuf::from("video0"),
            width_px: 0,
            height_px: 5000,
            fps: 0,
            pixel_format: V4l2PixelFormat::Yuyv,
            buffers: 1,
        };
        let problems = cfg.validate();
        assert_eq!(problems.len(), 5, "{problems:?}");
        for needle in [
            "device = \"video0\"",
            "width_px = 0",
            "height_px = 5000",
            "fps = 0",
            "buffers = 1",
        ] {
            assert!(
                problems.iter().any(|p| p.contains(needle)),
                "{needle}: {problems:?}"
            );
        }
        let err = V4l2Source::open(&cfg).unwrap_err();
        assert!(matches!(&err, V4l2Error::InvalidConfig { problems, .. } if problems.len() == 5));
    }

    #[test]
    fn missing_device_is_an_open_error_naming_the_path() {
        let cfg = V4l2Config {
            device: PathBuf::from("/nonexistent/freespace-video99"),
            ..V4l2Config::default()
        };
        let err = V4l2Source::open(&cfg).unwrap_err();
        assert!(!err.is_transient());
        match &err {
            V4l2Error::Open { device, source } => {
                assert_eq!(device, &cfg.device);
                assert_eq!(*source, Errno::ENOENT);
            }
            other => panic!("expected Open, got {other:?}"),
        }
        assert!(
            err.to_string().contains("/nonexistent/freespace-video99"),
            "{err}"
        );
        // A directory opens for reading only: also an open error, naming the path.
        let cfg = V4l2Config {
            device: PathBuf::from("/"),
            ..V4l2Config::default()
        };
        let err = V4l2Source::open(&cfg).unwrap_err();
        assert!(
            matches!(&err, V4l2Error::Open { device, source: Errno::EISDIR } if device == &cfg.device),
            "{err:?}"
        );
    }

    #[test]
    fn non_v4l2_file_is_an_error_not_a_panic() {
        let cfg = V4l2Config {
            device: PathBuf::from("/dev/null"),
            ..V4l2Config::default()
        };
        let err = V4l2Source::open(&cfg).unwrap_err();
        assert!(
            matches!(&err, V4l2Error::NotV4l2 { device, .. } if device == &cfg.device),
            "{err:?}"
        );
        assert!(err.to_string().contains("/dev/null"), "{err}");
        assert!(!err.is_transient());
    }

    #[test]
    fn timestamps_convert_or_are_refused() {
        let tv = |tv_sec, tv_usec| Timeval { tv_sec, tv_usec };
        assert_eq!(timeval_ns(&tv(12, 345_678)), Some(12_345_678_000));
        assert_eq!(timeval_ns(&tv(-1, 0)), None);
        assert_eq!(timeval_ns(&tv(1, 1_000_000)), None);
        assert_eq!(timeval_ns(&tv(i64::MAX, 0)), None);
    }

    #[test]
    fn config_reads_from_toml_with_defaults_and_denies_unknown_fields() {
        let cfg: V4l2Config =
            toml::from_str("device = \"/dev/video2\"\nwidth_px = 320\npixel_format = \"yuyv\"\n")
                .expect("valid toml");
        assert_eq!(cfg.device, PathBuf::from("/dev/video2"));
        assert_eq!(cfg.width_px, 320);
        assert_eq!(cfg.height_px, V4l2Config::default().height_px);
        let err = toml::from_str::<V4l2Config>("widht_px = 320\n").unwrap_err();
        assert!(err.to_string().contains("widht_px"), "{err}");
        let err = toml::from_str::<V4l2Config>("pixel_format = \"mjpeg\"\n").unwrap_err();
        assert!(err.to_string().contains("mjpeg"), "{err}");
    }
}
