//! `flyloop view`: the 3-D replay of a run (the `viewer` library).

pub use viewer::ViewArgs;

pub fn run(a: &ViewArgs) -> anyhow::Result<()> {
    viewer::run_view(a)
}
