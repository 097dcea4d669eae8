//! The operator display (`docs/ARCHITECTURE.md`, operator display): a native window showing
//! the newest B-mode frame with the gaze heatmap, the attention map, the mask contours, the
//! gaze point and a status strip, and the layout of the image on the monitor, which the gaze
//! service maps the tracker's coordinates with.
//!
//! - [`layout`]: where the image and the strip go in the window.
//! - [`paint`]: one picture into a buffer (pure; the snapshot is that buffer).
//! - [`status`]: the strip's lines and the banner.
//! - [`text`]: bitmap text.
//! - [`window`]: the window (minifb on X11) and the monitor.
//! - [`snapshot`]: a picture as a PNG with what it shows in its text chunks.
//! - [`service`]: the service: channels in, picture out, geometry and requests.

pub mod layout;
pub mod paint;
pub mod service;
pub mod snapshot;
pub mod status;
pub mod text;
pub mod window;
