//! `flyloop view`: the 3-D replay of a run (the `viewer` library): its arguments.

use clap::Args;
use std::path::PathBuf;
use viewer::ViewOptions;

/// Arguments of `flyloop view`.
#[derive(Debug, Clone, Args)]
pub struct ViewArgs {
    /// A run directory written by `flyloop run`.
    pub run_dir: PathBuf,
    /// The HTML file to write; default: RUN_DIR/view.html.
    #[arg(long, value_name = "FILE.html")]
    pub out: Option<PathBuf>,
    /// Most frames to embed: longer runs keep fewer samples per wingbeat (not under 8), then
    /// every k-th wingbeat.
    #[arg(long, default_value_t = 6000)]
    pub max_frames: usize,
    /// Also render a strip of key moments to DIR/strip.png with the same page in headless
    /// Chromium.
    #[arg(long, value_name = "DIR")]
    pub frames: Option<PathBuf>,
    /// Wingbeats shown in the strip, comma-separated; default: picked from the attitude error.
    #[arg(long, value_delimiter = ',', value_name = "WINGBEATS")]
    pub at: Vec<f64>,
    /// The Chromium executable for --frames.
    #[arg(long, default_value = "chromium")]
    pub chromium: PathBuf,
}

impl ViewArgs {
    /// The library's options (the same fields).
    pub fn options(&self) -> ViewOptions {
        ViewOptions {
            run_dir: self.run_dir.clone(),
            out: self.out.clone(),
            max_frames: self.max_frames,
            frames: self.frames.clone(),
            at: self.at.clone(),
            chromium: self.chromium.clone(),
        }
    }
}

pub fn run(a: &ViewArgs) -> anyhow::Result<()> {
    viewer::run_view(&a.options(), &mut std::io::stderr().lock())
}
