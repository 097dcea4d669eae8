//! The native window (minifb, on X11) and what the X server says about the monitor.
//!
//! The window's position and the monitor's size come from Xlib through `x11-dl` (which minifb
//! itself loads), on a connection of our own: minifb has no monitor query, and its
//! `get_position` adds the window's offset from its parent twice (exact only under a
//! reparenting window manager). The drawable area's origin on the monitor is the window's
//! `(0, 0)` translated to the root window, with or without a window manager.

use russ_config::DisplaySection;
use std::ffi::c_ulong;
use x11_dl::xlib;

/// Why the window could not be opened or shown.
#[derive(Debug, thiserror::Error)]
pub enum WindowError {
    #[error("cannot load Xlib (libX11.so.6): {0}")]
    Xlib(#[from] x11_dl::error::OpenError),
    #[error("cannot connect to the X server (DISPLAY={0:?})")]
    Connect(String),
    #[error("cannot open the window: {0}")]
    Create(minifb::Error),
    #[error("cannot show the picture: {0}")]
    Present(minifb::Error),
}

/// Our own connection to the X server, for the monitor and the window's position.
struct Screen {
    xlib: xlib::Xlib,
    display: *mut xlib::Display,
    root: c_ulong,
    size_px: [u32; 2],
    size_mm: [f32; 2],
}

impl Screen {
    fn open() -> Result<Screen, WindowError> {
        let xlib = xlib::Xlib::open()?;
        // SAFETY: a null name makes Xlib use $DISPLAY; the result is checked before use.
        let display = unsafe { (xlib.XOpenDisplay)(std::ptr::null()) };
        if display.is_null() {
            return Err(WindowError::Connect(
                std::env::var("DISPLAY").unwrap_or_default(),
            ));
        }
        // SAFETY: `display` is a live connection; these only read its setup block.
        let (root, size_px, size_mm) = unsafe {
            let screen = (xlib.XDefaultScreen)(display);
            (
                (xlib.XDefaultRootWindow)(display),
                [
                    (xlib.XDisplayWidth)(display, screen).max(0) as u32,
                    (xlib.XDisplayHeight)(display, screen).max(0) as u32,
                ],
                [
                    (xlib.XDisplayWidthMM)(display, screen).max(0) as f32,
                    (xlib.XDisplayHeightMM)(display, screen).max(0) as f32,
                ],
            )
        };
        Ok(Screen {
            xlib,
            display,
            root,
            size_px,
            size_mm,
        })
    }

    /// Where `window`'s drawable area begins on the screen.
    fn origin_of(&self, window: c_ulong) -> Option<[i32; 2]> {
        let (mut x, mut y, mut child) = (0, 0, 0);
        // SAFETY: a live connection and valid out-pointers; a stale window id makes the call
        // return 0 (and Xlib report the error), not crash.
        let ok = unsafe {
            (self.xlib.XTranslateCoordinates)(
                self.display,
                window,
                self.root,
                0,
                0,
                &mut x,
                &mut y,
                &mut child,
            )
        };
        (ok != 0).then_some([x, y])
    }
}

impl Drop for Screen {
    fn drop(&mut self) {
        // SAFETY: the connection was opened by `Screen::open` and is closed once.
        unsafe { (self.xlib.XCloseDisplay)(self.display) };
    }
}

/// The operator display's window.
pub struct DisplayWindow {
    window: minifb::Window,
    handle: c_ulong,
    screen: Screen,
    monitor_mm: [f32; 2],
}

impl DisplayWindow {
    /// Opens the window as `section` says, titled `title`.
    pub fn open(section: &DisplaySection, title: &str) -> Result<DisplayWindow, WindowError> {
        let screen = Screen::open()?;
        let (size, position, options) = if section.fullscreen {
            let options = minifb::WindowOptions {
                borderless: true,
                title: false,
                resize: false,
                topmost: true,
                ..minifb::WindowOptions::default()
            };
            (screen.size_px, [0, 0], options)
        } else {
            let options = minifb::WindowOptions {
                resize: true,
                ..minifb::WindowOptions::default()
            };
            (section.window_px, section.position_px, options)
        };
        let mut window = minifb::Window::new(title, size[0] as usize, size[1] as usize, options)
            .map_err(WindowError::Create)?;
        // Presenting must not sleep: the display paces itself on the frames.
        window.set_target_fps(0);
        window.set_position(position[0] as isize, position[1] as isize);
        let handle = window.get_window_handle() as c_ulong;
        let monitor_mm = if section.monitor_mm.iter().all(|&v| v > 0.0) {
            section.monitor_mm.map(|v| v as f32)
        } else {
            screen.size_mm
        };
        Ok(DisplayWindow {
            window,
            handle,
            screen,
            monitor_mm,
        })
    }

    /// The drawable area's size, px.
    pub fn size(&self) -> [u32; 2] {
        let (w, h) = self.window.get_size();
        [w as u32, h as u32]
    }

    /// The drawable area's top-left corner on the monitor, px.
    pub fn position(&self) -> Option<[i32; 2]> {
        self.screen.origin_of(self.handle)
    }

    /// The monitor's size: pixels and millimetres.
    pub fn monitor(&self) -> ([u32; 2], [f32; 2]) {
        (self.screen.size_px, self.monitor_mm)
    }

    /// Shows `buffer` (`size` px, 0RGB) and handles the window's events.
    pub fn present(&mut self, buffer: &[u32], size: [u32; 2]) -> Result<(), WindowError> {
        self.window
            .update_with_buffer(buffer, size[0] as usize, size[1] as usize)
            .map_err(WindowError::Present)
    }

    /// Handles the window's events without a new picture.
    pub fn pump(&mut self) {
        self.window.update();
    }

    /// False once the operator closed the window.
    pub fn is_open(&self) -> bool {
        self.window.is_open()
    }

    /// Keys pressed since the last events were handled.
    pub fn keys_pressed(&self) -> Vec<minifb::Key> {
        self.window.get_keys_pressed(minifb::KeyRepeat::No)
    }
}
