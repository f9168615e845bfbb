//! Headless Chromium as the viewer runs it (`flyloop view --frames`) and as its end-to-end test
//! runs it: one list of flags, so the product and the test cannot drift apart.
//!
//! The session is offline and throw-away: a fresh profile folder, no GPU (SwiftShader's
//! software WebGL), no first-run, sync, component-update or background-network traffic, and
//! every network path closed (the proxy is a closed local port; only loopback bypasses it).
//! The page is given virtual time to load and draw.

use std::path::Path;
use std::process::Command;

/// The flags of every headless session, before the profile folder.
pub const FLAGS: &[&str] = &[
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    "--proxy-server=127.0.0.1:9",
    "--proxy-bypass-list=<-loopback>",
    "--virtual-time-budget=10000",
];

/// [`FLAGS`] with the session's profile folder.
pub fn flags(user_data_dir: &Path) -> Vec<String> {
    FLAGS
        .iter()
        .map(|s| s.to_string())
        .chain([format!("--user-data-dir={}", user_data_dir.display())])
        .collect()
}

/// `exe` with the session's flags; the caller adds its own (window size, screenshot) and the
/// URL.
pub fn command(exe: &Path, user_data_dir: &Path) -> Command {
    let mut c = Command::new(exe);
    c.args(flags(user_data_dir));
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_session_is_headless_offline_and_uses_the_given_profile() {
        let f = flags(Path::new("/scratch/profile"));
        assert_eq!(f[0], "--headless");
        assert!(f.iter().any(|x| x == "--proxy-server=127.0.0.1:9"));
        assert!(f.iter().any(|x| x == "--disable-background-networking"));
        assert_eq!(f.last().unwrap(), "--user-data-dir=/scratch/profile");
        let c = command(Path::new("chromium"), Path::new("/p"));
        assert_eq!(c.get_program(), "chromium");
        assert_eq!(c.get_args().count(), FLAGS.len() + 1);
    }
}
