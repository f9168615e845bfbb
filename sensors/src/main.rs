use anyhow::Context;
use clap::{Parser, Subcommand, ValueEnum};
use sensors::haltere::HaltereParams;
use sensors::probe::{self, ProbeConfig, RatesDegS};
use std::path::PathBuf;
use std::process::ExitCode;

/// flyloop's sensor process: halteres, gyro and attitude afferents.
#[derive(Debug, Parser)]
#[command(name = "flyloop-sensors", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Turn a body at a constant rate and report the haltere forces and the decoded rates.
    Probe(ProbeArgs),
    /// Run as the sensor process of a flight.
    Serve(ServeArgs),
    /// Run as the sensor worker of a trio: serve point after point (a sweep's long-lived
    /// process; the launcher starts it).
    Worker(WorkerArgs),
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Axis {
    Pitch,
    Roll,
    Yaw,
}

#[derive(Debug, clap::Args)]
struct ProbeArgs {
    /// Rotation axis (pitch nose up, roll right wing down, yaw nose left for positive rates).
    #[arg(long, value_enum)]
    axis: Axis,
    /// Rotation rate, deg/s.
    #[arg(long = "rate-deg-s", allow_negative_numbers = true)]
    rate_deg_s: f64,
    /// Wingbeats to run.
    #[arg(long, default_value_t = 4)]
    wingbeats: u32,
    /// Haltere parameter file (default: the embedded Dickinson-lab Drosophila set).
    #[arg(long)]
    haltere: Option<PathBuf>,
    /// Beat frequency, Hz (default: the wingbeat frequency of `--fly`: in a flight the
    /// halteres beat with the wings, at the sim's frequency).
    #[arg(long = "frequency-hz")]
    frequency_hz: Option<f64>,
    /// Fly preset (name or file) whose wingbeat frequency the halteres beat at.
    #[arg(long, default_value = "cornell")]
    fly: String,
    /// Integration steps per wingbeat.
    #[arg(long = "steps-per-wingbeat", default_value_t = 100)]
    steps_per_wingbeat: u32,
    /// Body pitch at time zero, deg (long axis above the horizontal).
    #[arg(
        long = "initial-pitch-deg",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    initial_pitch_deg: f64,
    /// Body roll at time zero, deg (right wing down positive).
    #[arg(
        long = "initial-roll-deg",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    initial_roll_deg: f64,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Write the force time series to this CSV file.
    #[arg(long)]
    series: Option<PathBuf>,
}

fn run_probe(a: &ProbeArgs) -> anyhow::Result<()> {
    let params = match &a.haltere {
        Some(p) => HaltereParams::from_file(p)?,
        None => HaltereParams::dickinson_drosophila(),
    };
    let mut rates = RatesDegS::default();
    match a.axis {
        Axis::Pitch => rates.pitch = a.rate_deg_s,
        Axis::Roll => rates.roll = a.rate_deg_s,
        Axis::Yaw => rates.yaw = a.rate_deg_s,
    }
    let (frequency_hz, source) = match a.frequency_hz {
        Some(f) => (f, "--frequency-hz".to_string()),
        None => {
            let spec = sim::FlySpec::parse(&a.fly);
            let fly = spec
                .load()
                .with_context(|| format!("--fly {}: cannot load the preset", a.fly))?;
            (
                fly.kinematics.frequency_hz,
                format!(
                    "the wingbeat frequency of fly {}: the halteres beat with the wings, as in a flight",
                    fly.name
                ),
            )
        }
    };
    let cfg = ProbeConfig {
        rates_deg_s: rates,
        wingbeats: a.wingbeats,
        steps_per_wingbeat: a.steps_per_wingbeat,
        frequency_hz: Some(frequency_hz),
        initial_pitch_deg: a.initial_pitch_deg,
        initial_roll_deg: a.initial_roll_deg,
        keep_series: a.series.is_some(),
    };
    let out = probe::run(&cfg, &params)?;
    if let Some(path) = &a.series {
        let file = std::fs::File::create(path)
            .with_context(|| format!("cannot create the series file {}", path.display()))?;
        let mut w = std::io::BufWriter::new(file);
        probe::write_series_csv(&out.series, &mut w)
            .and_then(|()| std::io::Write::flush(&mut w))
            .with_context(|| format!("cannot write the series file {}", path.display()))?;
    }
    let r = &out.report;
    if a.json {
        let mut v = serde_json::to_value(r)?;
        v["beat_frequency_source"] = serde_json::json!(source);
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!("haltere: {}", r.haltere);
        println!(
            "beat: {} Hz ({source}), {} wingbeats, {} steps per wingbeat",
            r.beat_frequency_hz, r.wingbeats, r.steps_per_wingbeat
        );
        let t = r.true_rate_deg_s;
        println!(
            "true rate (deg/s):    pitch {:10.3}  roll {:10.3}  yaw {:10.3}",
            t.pitch, t.roll, t.yaw
        );
        let d = r.decoded_rate_deg_s;
        println!(
            "decoded rate (deg/s): pitch {:10.3}  roll {:10.3}  yaw {:10.3}",
            d.pitch, d.roll, d.yaw
        );
        println!(
            "peak normal Coriolis force (N): left {:.4e}  right {:.4e}",
            r.peak_coriolis_normal_n.left, r.peak_coriolis_normal_n.right
        );
        println!("peak primary inertial force (N): {:.4e}", r.peak_primary_n);
        println!(
            "peak total normal force (N): left {:.4e}  right {:.4e}",
            r.peak_total_normal_n.left, r.peak_total_normal_n.right
        );
    }
    Ok(())
}

/// Arguments of `flyloop-sensors serve` (the launcher passes them).
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// The resolved scenario (the run directory's `scenario.toml`).
    #[arg(long)]
    pub scenario: PathBuf,
    /// The run id, hexadecimal (the run namespace of the iceoryx2 services).
    #[arg(long = "run-id", value_parser = parse_hex_u64)]
    pub run_id: u64,
    /// This process instance's id.
    #[arg(long, default_value_t = 2)]
    pub instance: u64,
}

impl ServeArgs {
    /// The library's options (the same fields).
    fn options(&self) -> sensors::process::ServeOptions {
        sensors::process::ServeOptions {
            scenario: self.scenario.clone(),
            run_id: self.run_id,
            instance: self.instance,
        }
    }
}

/// Arguments of `flyloop-sensors worker` (a trio's launcher passes them).
#[derive(Debug, Clone, clap::Args)]
pub struct WorkerArgs {
    /// The trio's id, hexadecimal (the namespace of its iceoryx2 services).
    #[arg(long, value_parser = parse_hex_u64)]
    pub trio: u64,
    /// This process instance's id.
    #[arg(long, default_value_t = 2)]
    pub instance: u64,
}

impl WorkerArgs {
    /// The library's options (the same fields).
    fn options(&self) -> sensors::process::WorkerOptions {
        sensors::process::WorkerOptions {
            trio: self.trio,
            instance: self.instance,
        }
    }
}

fn parse_hex_u64(s: &str) -> Result<u64, String> {
    protocol::RunId::parse(s).map_err(|e| e.to_string())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Probe(a) => run_probe(a),
        Command::Serve(a) => sensors::process::serve(&a.options()),
        Command::Worker(a) => sensors::process::worker(&a.options()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("flyloop-sensors: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
