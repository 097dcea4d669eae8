//! The `v4l2` source: a UVC frame grabber through the Video4Linux2 streaming (mmap) API.
//!
//! Plain `ioctl`s through `libc`, no system library: open the device, check it can capture
//! and stream, set the pixel format, map the driver's buffers and dequeue/requeue them. The
//! conversion to the configured frame ([`crate::convert`]) runs on the mapped buffer, so an
//! uncompressed frame is never copied before it lands in the loaned sample.
//!
//! Formats: `YUYV` and `GREY` (uncompressed, rows of `bytesperline` bytes) and `MJPG`
//! (Motion-JPEG: each buffer holds one JPEG of `bytesused` bytes, decoded to grey before the
//! conversion). MJPEG is what HDMI-to-USB grabbers (MS2109 and alike) send at 720p/1080p and
//! 30 fps; their YUYV modes manage only a few fps at those sizes.
//!
//! Struct layouts are those of `<linux/videodev2.h>` on 64-bit Linux (checked at compile time).

use crate::convert::{RawFrame, bytes_per_pixel};
use russ_config::{V4l2Format, V4l2Section};
use std::ffi::CString;
use std::os::unix::ffi::OsStrExt;
use std::path::PathBuf;
use std::time::Duration;
use thiserror::Error;

/// Why the capture device cannot be used.
#[derive(Debug, Error)]
pub enum V4l2Error {
    #[error("v4l2 device {device}: cannot open: {source}")]
    Open {
        device: PathBuf,
        source: std::io::Error,
    },
    #[error("v4l2 device {device}: {call} failed: {source}")]
    Ioctl {
        device: PathBuf,
        call: &'static str,
        source: std::io::Error,
    },
    #[error("v4l2 device {device} ({card}) cannot {what}")]
    Unsupported {
        device: PathBuf,
        card: String,
        what: &'static str,
    },
    #[error("v4l2 device {device} offers {got:?}, not the requested {wanted:?}")]
    Format {
        device: PathBuf,
        wanted: V4l2Format,
        got: String,
    },
}

const BUF_TYPE_VIDEO_CAPTURE: u32 = 1;
const MEMORY_MMAP: u32 = 1;
const FIELD_NONE: u32 = 1;
const CAP_VIDEO_CAPTURE: u32 = 0x0000_0001;
const CAP_STREAMING: u32 = 0x0400_0000;
const CAP_DEVICE_CAPS: u32 = 0x8000_0000;
const BUF_FLAG_TIMESTAMP_MASK: u32 = 0x0000_e000;
const BUF_FLAG_TIMESTAMP_MONOTONIC: u32 = 0x0000_2000;

const fn fourcc(code: &[u8; 4]) -> u32 {
    u32::from_le_bytes(*code)
}

const fn ioc(dir: u64, nr: u64, size: usize) -> u64 {
    (dir << 30) | ((size as u64) << 16) | ((b'V' as u64) << 8) | nr
}
const READ: u64 = 2;
const WRITE: u64 = 1;

#[repr(C)]
struct Capability {
    driver: [u8; 16],
    card: [u8; 32],
    bus_info: [u8; 32],
    version: u32,
    capabilities: u32,
    device_caps: u32,
    reserved: [u32; 3],
}

#[repr(C)]
#[derive(Clone, Copy)]
struct PixFormat {
    width: u32,
    height: u32,
    pixelformat: u32,
    field: u32,
    bytesperline: u32,
    sizeimage: u32,
    colorspace: u32,
    private: u32,
    flags: u32,
    ycbcr_enc: u32,
    quantization: u32,
    xfer_func: u32,
}

/// `struct v4l2_format`: the type, then a 200-byte union aligned to 8 (it holds pointers).
#[repr(C, align(8))]
struct Format {
    kind: u32,
    pix: PixFormat,
    rest: [u8; 156],
}

#[repr(C)]
struct RequestBuffers {
    count: u32,
    kind: u32,
    memory: u32,
    capabilities: u32,
    flags: u8,
    reserved: [u8; 3],
}

#[repr(C)]
#[derive(Clone, Copy)]
struct Buffer {
    index: u32,
    kind: u32,
    bytesused: u32,
    flags: u32,
    field: u32,
    timestamp_s: i64,
    timestamp_us: i64,
    timecode: [u32; 4],
    sequence: u32,
    memory: u32,
    /// First member of the `m` union (the mmap offset); the union is 8 bytes.
    offset: u32,
    m_rest: u32,
    length: u32,
    reserved2: u32,
    request_fd: u32,
}

const _: () = {
    assert!(size_of::<Capability>() == 104);
    assert!(size_of::<Format>() == 208);
    assert!(size_of::<RequestBuffers>() == 20);
    assert!(size_of::<Buffer>() == 88);
};

const VIDIOC_QUERYCAP: u64 = ioc(READ, 0, size_of::<Capability>());
const VIDIOC_S_FMT: u64 = ioc(READ | WRITE, 5, size_of::<Format>());
const VIDIOC_REQBUFS: u64 = ioc(READ | WRITE, 8, size_of::<RequestBuffers>());
const VIDIOC_QUERYBUF: u64 = ioc(READ | WRITE, 9, size_of::<Buffer>());
const VIDIOC_QBUF: u64 = ioc(READ | WRITE, 15, size_of::<Buffer>());
const VIDIOC_DQBUF: u64 = ioc(READ | WRITE, 17, size_of::<Buffer>());
const VIDIOC_STREAMON: u64 = ioc(WRITE, 18, size_of::<i32>());
const VIDIOC_STREAMOFF: u64 = ioc(WRITE, 19, size_of::<i32>());

/// Zeroed plain-old-data (every type here is integers only, for which all-zero is valid).
fn zeroed<T>() -> T {
    // SAFETY: only used with the `repr(C)` integer structs above.
    unsafe { std::mem::zeroed() }
}

/// A streaming capture device with its buffers mapped.
pub struct V4l2Capture {
    device: PathBuf,
    fd: libc::c_int,
    maps: Vec<(*mut libc::c_void, usize)>,
    format: V4l2Format,
    width: usize,
    height: usize,
    stride: usize,
    streaming: bool,
}

/// One dequeued frame: its pixels (valid until the closure returns) and capture time.
pub struct Captured<'a> {
    pub raw: RawFrame<'a>,
    /// Driver timestamp on `CLOCK_MONOTONIC`, ns, when the driver says it is monotonic.
    pub monotonic_ns: Option<u64>,
    /// The driver's frame counter (gaps are dropped frames).
    pub sequence: u32,
}

impl V4l2Capture {
    /// Opens `params.device`, sets the format and starts streaming.
    pub fn open(params: &V4l2Section) -> Result<V4l2Capture, V4l2Error> {
        let device = params.device.clone();
        let path = CString::new(device.as_os_str().as_bytes()).map_err(|_| V4l2Error::Open {
            device: device.clone(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, "NUL in path"),
        })?;
        // SAFETY: a valid C string; the descriptor is owned by the returned value.
        let fd = unsafe { libc::open(path.as_ptr(), libc::O_RDWR | libc::O_NONBLOCK) };
        if fd < 0 {
            return Err(V4l2Error::Open {
                device,
                source: std::io::Error::last_os_error(),
            });
        }
        let mut capture = V4l2Capture {
            device,
            fd,
            maps: Vec::new(),
            format: params.format,
            width: 0,
            height: 0,
            stride: 0,
            streaming: false,
        };
        capture.configure(params)?;
        Ok(capture)
    }

    fn ioctl<T>(&self, call: &'static str, request: u64, arg: &mut T) -> Result<(), V4l2Error> {
        loop {
            // SAFETY: `arg` is the `repr(C)` struct whose size `request` encodes.
            let r = unsafe { libc::ioctl(self.fd, request as _, arg as *mut T) };
            if r >= 0 {
                return Ok(());
            }
            let source = std::io::Error::last_os_error();
            if source.kind() != std::io::ErrorKind::Interrupted {
                return Err(V4l2Error::Ioctl {
                    device: self.device.clone(),
                    call,
                    source,
                });
            }
        }
    }

    fn configure(&mut self, params: &V4l2Section) -> Result<(), V4l2Error> {
        let mut cap: Capability = zeroed();
        self.ioctl("VIDIOC_QUERYCAP", VIDIOC_QUERYCAP, &mut cap)?;
        let caps = if cap.capabilities & CAP_DEVICE_CAPS != 0 {
            cap.device_caps
        } else {
            cap.capabilities
        };
        let card = String::from_utf8_lossy(&cap.card)
            .trim_end_matches('\0')
            .to_string();
        for (flag, what) in [
            (CAP_VIDEO_CAPTURE, "capture video"),
            (CAP_STREAMING, "stream (mmap I/O)"),
        ] {
            if caps & flag == 0 {
                return Err(V4l2Error::Unsupported {
                    device: self.device.clone(),
                    card,
                    what,
                });
            }
        }
        let wanted = match params.format {
            V4l2Format::Yuyv => fourcc(b"YUYV"),
            V4l2Format::Grey => fourcc(b"GREY"),
            V4l2Format::Mjpeg => fourcc(b"MJPG"),
        };
        let mut format: Format = zeroed();
        format.kind = BUF_TYPE_VIDEO_CAPTURE;
        format.pix.width = params.capture_width;
        format.pix.height = params.capture_height;
        format.pix.pixelformat = wanted;
        format.pix.field = FIELD_NONE;
        self.ioctl("VIDIOC_S_FMT", VIDIOC_S_FMT, &mut format)?;
        if format.pix.pixelformat != wanted {
            return Err(V4l2Error::Format {
                device: self.device.clone(),
                wanted: params.format,
                got: String::from_utf8_lossy(&format.pix.pixelformat.to_le_bytes()).into(),
            });
        }
        self.width = format.pix.width as usize;
        self.height = format.pix.height as usize;
        // A compressed frame has no rows; its length is the buffer's `bytesused`.
        self.stride = bytes_per_pixel(params.format).map_or(0, |bpp| {
            (format.pix.bytesperline as usize).max(self.width * bpp)
        });

        let mut request = RequestBuffers {
            count: params.buffers,
            kind: BUF_TYPE_VIDEO_CAPTURE,
            memory: MEMORY_MMAP,
            ..zeroed()
        };
        self.ioctl("VIDIOC_REQBUFS", VIDIOC_REQBUFS, &mut request)?;
        for index in 0..request.count {
            let mut buf = self.buffer(index);
            self.ioctl("VIDIOC_QUERYBUF", VIDIOC_QUERYBUF, &mut buf)?;
            // SAFETY: maps the driver buffer at the offset and length it reported.
            let ptr = unsafe {
                libc::mmap(
                    std::ptr::null_mut(),
                    buf.length as usize,
                    libc::PROT_READ,
                    libc::MAP_SHARED,
                    self.fd,
                    buf.offset as libc::off_t,
                )
            };
            if ptr == libc::MAP_FAILED {
                return Err(V4l2Error::Ioctl {
                    device: self.device.clone(),
                    call: "mmap",
                    source: std::io::Error::last_os_error(),
                });
            }
            self.maps.push((ptr, buf.length as usize));
            self.ioctl("VIDIOC_QBUF", VIDIOC_QBUF, &mut buf)?;
        }
        let mut kind = BUF_TYPE_VIDEO_CAPTURE as i32;
        self.ioctl("VIDIOC_STREAMON", VIDIOC_STREAMON, &mut kind)?;
        self.streaming = true;
        Ok(())
    }

    fn buffer(&self, index: u32) -> Buffer {
        Buffer {
            index,
            kind: BUF_TYPE_VIDEO_CAPTURE,
            memory: MEMORY_MMAP,
            ..zeroed()
        }
    }

    /// Captured frame size `(width, height)`, pixels, as the driver set it.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Waits up to `timeout` for a frame and hands it to `use_frame`, then gives the buffer
    /// back to the driver. `Ok(None)` when no frame came in time.
    pub fn next<R>(
        &mut self,
        timeout: Duration,
        use_frame: impl FnOnce(Captured) -> R,
    ) -> Result<Option<R>, V4l2Error> {
        let mut poll = libc::pollfd {
            fd: self.fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        let ready = unsafe { libc::poll(&mut poll, 1, timeout.as_millis() as libc::c_int) };
        if ready <= 0 {
            return Ok(None);
        }
        let mut buf = self.buffer(0);
        if let Err(e) = self.ioctl("VIDIOC_DQBUF", VIDIOC_DQBUF, &mut buf) {
            return match e {
                V4l2Error::Ioctl { ref source, .. }
                    if source.kind() == std::io::ErrorKind::WouldBlock =>
                {
                    Ok(None)
                }
                e => Err(e),
            };
        }
        let (ptr, len) = self.maps[buf.index as usize];
        // SAFETY: the mapping is live and the driver does not write a dequeued buffer.
        let data = unsafe { std::slice::from_raw_parts(ptr as *const u8, len) };
        let used = (buf.bytesused as usize).min(len);
        let monotonic = buf.flags & BUF_FLAG_TIMESTAMP_MASK == BUF_FLAG_TIMESTAMP_MONOTONIC;
        let result = use_frame(Captured {
            raw: RawFrame {
                format: self.format,
                width: self.width,
                height: self.height,
                stride: self.stride,
                data: &data[..if used == 0 { len } else { used }],
            },
            monotonic_ns: monotonic
                .then(|| buf.timestamp_s as u64 * 1_000_000_000 + buf.timestamp_us as u64 * 1_000),
            sequence: buf.sequence,
        });
        self.ioctl("VIDIOC_QBUF", VIDIOC_QBUF, &mut buf)?;
        Ok(Some(result))
    }
}

impl Drop for V4l2Capture {
    fn drop(&mut self) {
        if self.streaming {
            let mut kind = BUF_TYPE_VIDEO_CAPTURE as i32;
            let _ = self.ioctl("VIDIOC_STREAMOFF", VIDIOC_STREAMOFF, &mut kind);
        }
        for &(ptr, len) in &self.maps {
            // SAFETY: unmaps what `configure` mapped.
            unsafe { libc::munmap(ptr, len) };
        }
        // SAFETY: the descriptor is ours.
        unsafe { libc::close(self.fd) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_codes_match_the_kernel_headers() {
        // Values from <linux/videodev2.h> on x86_64.
        assert_eq!(VIDIOC_QUERYCAP, 0x8068_5600);
        assert_eq!(VIDIOC_S_FMT, 0xc0d0_5605);
        assert_eq!(VIDIOC_QBUF, 0xc058_560f);
        assert_eq!(VIDIOC_STREAMON, 0x4004_5612);
        assert_eq!(fourcc(b"YUYV"), 0x5659_5559);
        assert_eq!(fourcc(b"MJPG"), 0x4750_4A4D);
    }

    #[test]
    fn missing_device_is_named() {
        let params = V4l2Section {
            device: "/dev/video-russ-missing".into(),
            ..V4l2Section::default()
        };
        let err = V4l2Capture::open(&params).err().unwrap().to_string();
        assert!(err.contains("/dev/video-russ-missing"), "{err}");
        assert!(err.contains("cannot open"), "{err}");
    }

    #[test]
    fn a_file_that_is_not_a_device_is_refused() {
        let file = tempfile::NamedTempFile::new().unwrap();
        let params = V4l2Section {
            device: file.path().into(),
            ..V4l2Section::default()
        };
        let err = V4l2Capture::open(&params).err().unwrap().to_string();
        assert!(err.contains("VIDIOC_QUERYCAP"), "{err}");
    }
}
