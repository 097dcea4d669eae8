//! Any text loads as the whole system config or gives an error that names the file, never a
//! panic.
//!
//! Run: `fuzz/README.md`; seeded with `config/*.toml`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use russ_system::SystemConfig;
use std::path::Path;

fuzz_target!(|bytes: &[u8]| {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return;
    };
    if let Err(e) = SystemConfig::parse(text, Path::new("fuzz.toml")) {
        assert!(e.to_string().starts_with("fuzz.toml"), "{e}");
    }
});
