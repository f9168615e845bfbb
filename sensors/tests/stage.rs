//! The sensor stage: causality, the afferent kinds, determinism and configuration errors.

mod common;

use common::{fly, requests_every, Clock, Motion};
use glam::DVec3;
use protocol::schedule::{Schedule, ScheduleConfig};
use protocol::sensors_to_circuit::{Afferent, Measurement};
use protocol::sim_to_sensors::BodySample;
use sensors::attitude::{euler_angles, from_euler_angles};
use sensors::{SensorError, SensorKind, SensorStage, SensorsConfig};
use std::path::Path;

fn stage(kind: SensorKind) -> SensorStage {
    stage_with(SensorsConfig {
        kind,
        ..SensorsConfig::default()
    })
}

fn stage_with(cfg: SensorsConfig) -> SensorStage {
    SensorStage::new(&cfg, Path::new(".")).unwrap()
}

/// A body that wobbles in pitch and roll about a skew axis, climbs and drifts.
fn wobble(t: f64) -> (f64, f64, f64) {
    let (a, w) = (0.3, std::f64::consts::TAU * 8.0);
    (
        a * (w * t).sin(),
        a * w * (w * t).cos(),
        -a * w * w * (w * t).sin(),
    )
}

fn climb(t: f64) -> (DVec3, DVec3, DVec3) {
    (
        DVec3::new(0.02 * t, -0.01 * t, 0.5 * t * t),
        DVec3::new(0.02, -0.01, t),
        DVec3::new(0.0, 0.0, 1.0),
    )
}

fn motion() -> Motion<'static> {
    Motion {
        q0: from_euler_angles(0.8, 0.1, 2.5),
        axis: DVec3::new(0.6, -0.7, 0.3).normalize(),
        angle: &wobble,
        com: &climb,
    }
}

fn bits(m: &Measurement) -> Vec<u64> {
    let mut v = vec![m.index, m.sample_step, m.t_s.to_bits()];
    v.extend(m.afferents.iter().map(|a| a.to_bits()));
    v
}

/// A measurement at `t_s` uses only samples up to `t_s`: two flights that agree up to a step
/// and differ wildly after it (inside the same interval) give bit-identical measurements up
/// to that step, for every kind, with noise and the low-pass on.
#[test]
fn no_look_ahead() {
    let clock = Clock::new(250.0, 100);
    let m = motion();
    let split = 437; // inside interval 8 (steps 400..450)
    let changed = |s: u64| {
        let mut b = m.sample(&clock, s);
        if s > split {
            b.omega_body_rad_s = [50.0, -80.0, 30.0];
            b.quaternion_wxyz = [0.0, 1.0, 0.0, 0.0];
            b.position_m[2] += 1.0;
            b.velocity_m_s = [3.0, 2.0, 1.0];
            b.accel_world_m_s2 = [100.0, 0.0, -50.0];
        }
        b
    };
    for kind in [SensorKind::Halteres, SensorKind::Gyro, SensorKind::Attitude] {
        let cfg = SensorsConfig {
            kind,
            rate_noise_rad_s: 0.1,
            angle_noise_rad: 0.01,
            seed: 9,
            lowpass_hz: (kind != SensorKind::Attitude).then_some(800.0),
            ..SensorsConfig::default()
        };
        let reqs = requests_every(1, &clock);
        let a = fly(
            &mut stage_with(cfg.clone()),
            &clock,
            10,
            &|s| m.sample(&clock, s),
            &reqs,
            0.7,
        );
        let b = fly(&mut stage_with(cfg), &clock, 10, &changed, &reqs, 0.7);
        assert_eq!(a.len(), b.len());
        let mut same = 0;
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.index, y.index);
            if x.sample_step <= split {
                assert_eq!(bits(x), bits(y), "{kind:?} step {}", x.sample_step);
                same += 1;
            } else if x.sample_step == split + 1 {
                assert_ne!(bits(x), bits(y), "{kind:?}: the change must show at once");
            }
        }
        assert_eq!(same, split as usize + 1);
    }
}

/// The stage under the real schedule: measurements land in their intervals with the right
/// index, sample step and time; sample 0 of each record (a repeat) is not counted twice.
#[test]
fn measurements_follow_the_schedule() {
    let clock = Clock::new(250.0, 100);
    let sched = Schedule::new(&ScheduleConfig {
        sensing_interval_wingbeats: 0.37,
        sensing_offset_wingbeats: 0.05,
        ..ScheduleConfig::default()
    })
    .unwrap();
    let m = motion();
    let mut st = stage(SensorKind::Gyro);
    let reqs = |k: u64| sched.requests_in(&sched.exchange(k)).collect::<Vec<_>>();
    let ms = fly(&mut st, &clock, 20, &|s| m.sample(&clock, s), &reqs, 0.0);
    assert!(ms.len() > 20);
    for (i, x) in ms.iter().enumerate() {
        let r = sched.request(i as u64);
        assert_eq!(x.index, i as u64);
        assert_eq!(x.sample_step, r.sample_step);
        assert_eq!(x.t_s, r.t_wb / clock.f_hz);
        // The gyro reads the true rate of its own sample.
        let truth = m.sample(&clock, r.sample_step);
        assert_eq!(
            x.afferents[Afferent::RollRate.slot()],
            truth.omega_body_rad_s[0]
        );
        assert_eq!(
            x.afferents[Afferent::PitchRate.slot()],
            -truth.omega_body_rad_s[1]
        );
        assert_eq!(
            x.afferents[Afferent::YawRate.slot()],
            truth.omega_body_rad_s[2]
        );
    }
}

/// Every kind fills every slot: true attitude (pitch relative to the reference) for
/// `attitude`; for `gyro` and `halteres` the attitude integrated from their own rates, equal
/// to the truth at the start; true altitude and velocities for all.
#[test]
fn every_kind_fills_every_slot() {
    let clock = Clock::new(250.0, 100);
    let m = motion();
    let reference = 0.75;
    let mut worst = [0.0f64; 3];
    for (ki, kind) in [SensorKind::Attitude, SensorKind::Gyro, SensorKind::Halteres]
        .into_iter()
        .enumerate()
    {
        // The halteres' own rates integrated as they are (the adaptation, leak and lead of
        // the default pipeline are tested in `halteres.rs`).
        let cfg = match kind {
            SensorKind::Halteres => SensorsConfig::raw_halteres(),
            _ => SensorsConfig {
                kind,
                ..SensorsConfig::default()
            },
        };
        let ms = fly(
            &mut stage_with(cfg),
            &clock,
            40,
            &|s| m.sample(&clock, s),
            &requests_every(10, &clock),
            reference,
        );
        assert_eq!(ms.len(), 200);
        for x in &ms {
            let s = m.sample(&clock, x.sample_step);
            let q = glam::DQuat::from_xyzw(
                s.quaternion_wxyz[1],
                s.quaternion_wxyz[2],
                s.quaternion_wxyz[3],
                s.quaternion_wxyz[0],
            );
            let (p, r, y) = euler_angles(q);
            let a = &x.afferents;
            assert_eq!(a[Afferent::Altitude.slot()], s.position_m[2]);
            assert_eq!(a[Afferent::VerticalVelocity.slot()], s.velocity_m_s[2]);
            let (sy, cy) = y.sin_cos();
            let fwd = cy * s.velocity_m_s[0] + sy * s.velocity_m_s[1];
            let lat = -sy * s.velocity_m_s[0] + cy * s.velocity_m_s[1];
            assert!((a[Afferent::ForwardVelocity.slot()] - fwd).abs() < 1e-15);
            assert!((a[Afferent::LateralVelocity.slot()] - lat).abs() < 1e-15);
            let err = [
                (a[Afferent::Pitch.slot()] - (p - reference)).abs(),
                (a[Afferent::Roll.slot()] - r).abs(),
                (a[Afferent::Yaw.slot()] - y).abs(),
            ];
            if x.index == 0 {
                // The fly knows its attitude when the run starts.
                assert!(err.iter().all(|e| *e < 1e-12), "{kind:?} {err:?}");
            }
            for e in err {
                worst[ki] = worst[ki].max(e);
            }
            assert!(a[10] == 0.0 && a[11] == 0.0, "unused slots are zeros");
        }
    }
    println!(
        "worst attitude error over 20 wingbeats of a 0.3 rad, 8 Hz wobble (rad): attitude {:.1e}, gyro {:.1e}, halteres {:.1e}",
        worst[0], worst[1], worst[2]
    );
    assert!(worst[0] < 1e-12);
    // Trapezoid integration of the true rates at 100 steps per wingbeat.
    assert!(worst[1] < 1e-4);
    // The halteres' half-wingbeat lag at 8 Hz and 0.3 rad (about 0.3 x 2 pi x 8 Hz x 2 ms =
    // 0.03 rad), plus the first wingbeat, in which they have no whole cycle to read yet and
    // report no rate while the body turns at up to 15 rad/s. A sign error would give ~0.6 rad.
    assert!(worst[2] < 0.08);
}

/// Same inputs, same bits (noise included); another seed, other noise.
#[test]
fn same_inputs_same_bits() {
    let clock = Clock::new(250.0, 100);
    let m = motion();
    let run = |seed: u64, kind: SensorKind| {
        let cfg = SensorsConfig {
            kind,
            rate_noise_rad_s: 0.2,
            angle_noise_rad: 0.02,
            seed,
            ..SensorsConfig::default()
        };
        fly(
            &mut stage_with(cfg),
            &clock,
            12,
            &|s| m.sample(&clock, s),
            &requests_every(7, &clock),
            0.0,
        )
        .iter()
        .flat_map(bits)
        .collect::<Vec<_>>()
    };
    for kind in [SensorKind::Halteres, SensorKind::Gyro, SensorKind::Attitude] {
        assert_eq!(run(3, kind), run(3, kind));
        assert_ne!(run(3, kind), run(4, kind));
    }
}

/// The measurement noise has the configured standard deviation and zero mean.
#[test]
fn measurement_noise_has_the_configured_size() {
    let clock = Clock::new(250.0, 100);
    let still = |s: u64| BodySample {
        step: s,
        t_s: s as f64 * clock.dt_s(),
        quaternion_wxyz: [1.0, 0.0, 0.0, 0.0],
        wingbeat_phase: s as f64 / 100.0,
        ..BodySample::default()
    };
    let cfg = SensorsConfig {
        kind: SensorKind::Attitude,
        rate_noise_rad_s: 0.5,
        angle_noise_rad: 0.01,
        seed: 1,
        ..SensorsConfig::default()
    };
    let ms = fly(
        &mut stage_with(cfg),
        &clock,
        100,
        &still,
        &requests_every(1, &clock),
        0.0,
    );
    for (slot, sigma) in [
        (Afferent::PitchRate, 0.5),
        (Afferent::RollRate, 0.5),
        (Afferent::YawRate, 0.5),
        (Afferent::Pitch, 0.01),
        (Afferent::Yaw, 0.01),
    ] {
        let x: Vec<f64> = ms.iter().map(|m| m.afferents[slot.slot()]).collect();
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let sd = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        println!(
            "{}: mean {mean:.2e} sd {sd:.4} (configured {sigma})",
            slot.name()
        );
        assert!((sd / sigma - 1.0).abs() < 0.05);
        assert!(mean.abs() < 4.0 * sigma / n.sqrt());
    }
    assert!(ms
        .iter()
        .all(|m| m.afferents[Afferent::Altitude.slot()] == 0.0));
}

/// Noise at the sensilla reaches the decoded rates through the decoder: unbiased, reproducible.
#[test]
fn sensilla_noise_goes_through_the_decoder() {
    let dir = std::env::temp_dir().join(format!("flyloop-sensors-noise-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = sensors::haltere::DEFAULT_HALTERE_TOML.replace(
        "sensilla_force_noise_n = 0.0",
        "sensilla_force_noise_n = 1e-9",
    );
    std::fs::write(dir.join("noisy.toml"), text).unwrap();
    // The decoder alone: a rotation held from time zero is what adaptation adapts to.
    let cfg = SensorsConfig {
        haltere_file: Some("noisy.toml".into()),
        seed: 5,
        ..SensorsConfig::raw_halteres()
    };
    let clock = Clock::new(250.0, 100);
    let rate = 200f64.to_radians();
    let spin = move |t: f64| (rate * t, rate, 0.0);
    let m = Motion {
        q0: from_euler_angles(0.8, 0.0, 0.0),
        axis: DVec3::Z,
        angle: &spin,
        com: &common::at_rest,
    };
    let go = || {
        let mut st = SensorStage::new(&cfg, &dir).unwrap();
        fly(
            &mut st,
            &clock,
            100,
            &|s| m.sample(&clock, s),
            &requests_every(100, &clock),
            0.0,
        )
    };
    let (a, b) = (go(), go());
    assert_eq!(
        a.iter().flat_map(bits).collect::<Vec<_>>(),
        b.iter().flat_map(bits).collect::<Vec<_>>()
    );
    let yaw: Vec<f64> = a[2..]
        .iter()
        .map(|m| m.afferents[Afferent::YawRate.slot()])
        .collect();
    let n = yaw.len() as f64;
    let mean = yaw.iter().sum::<f64>() / n;
    let sd = (yaw.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    println!(
        "sensilla noise 1 nN: yaw {:.2} +- {:.2} deg/s (true 200)",
        mean.to_degrees(),
        sd.to_degrees()
    );
    assert!(sd > 0.0);
    assert!((mean - rate).abs() < 4.0 * sd / n.sqrt() + 1e-3 * rate);
    std::fs::remove_dir_all(&dir).ok();
}

/// Configuration errors name the field and the allowed range.
#[test]
fn bad_configs_name_the_field() {
    let check = |cfg: SensorsConfig, field: &str, range: &str| {
        let e = SensorStage::new(&cfg, Path::new(".")).unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with(&format!("sensors.{field}")), "{msg}");
        assert!(msg.contains(range), "{msg}");
    };
    check(
        SensorsConfig {
            lowpass_hz: Some(-3.0),
            ..Default::default()
        },
        "lowpass_hz",
        "more than 0",
    );
    check(
        SensorsConfig {
            kind: SensorKind::Attitude,
            lowpass_hz: Some(300.0),
            ..Default::default()
        },
        "lowpass_hz",
        "only kind",
    );
    check(
        SensorsConfig {
            rate_noise_rad_s: f64::NAN,
            ..Default::default()
        },
        "rate_noise_rad_s",
        "0 to 100 rad/s",
    );
    check(
        SensorsConfig {
            angle_noise_rad: -1.0,
            ..Default::default()
        },
        "angle_noise_rad",
        "0 to pi",
    );
    check(
        SensorsConfig {
            kind: SensorKind::Gyro,
            haltere_file: Some("h.toml".into()),
            ..Default::default()
        },
        "haltere_file",
        "only kind = \"halteres\"",
    );
    let e = SensorStage::new(
        &SensorsConfig {
            kind: SensorKind::Halteres,
            haltere_file: Some("missing/h.toml".into()),
            ..Default::default()
        },
        Path::new("/some/scenario/dir"),
    )
    .unwrap_err();
    assert!(matches!(e, SensorError::HaltereFile(_)));
    // One line, no repeated cause.
    assert!(std::error::Error::source(&e).is_none());
    assert!(
        e.to_string().contains("/some/scenario/dir/missing/h.toml"),
        "{e}"
    );

    // The TOML section: lowercase kinds, unknown fields refused, defaults filled in.
    let cfg: SensorsConfig = toml::from_str("kind = \"halteres\"\nseed = 3").unwrap();
    assert_eq!(cfg.kind, SensorKind::Halteres);
    assert_eq!(cfg.seed, 3);
    assert_eq!(SensorsConfig::default().kind, SensorKind::Gyro);
    let e = toml::from_str::<SensorsConfig>("kind = \"magnetometer\"").unwrap_err();
    assert!(e.to_string().contains("halteres"), "{e}");
    assert!(toml::from_str::<SensorsConfig>("rate_noise = 1.0").is_err());

    // The resolved section written back (as a run directory does) reads the same.
    let full = SensorsConfig {
        kind: SensorKind::Halteres,
        haltere_file: Some("h.toml".into()),
        rate_noise_rad_s: 0.25,
        angle_noise_rad: 0.01,
        seed: 42,
        lowpass_hz: Some(700.0),
        cancel_reafference: Some(true),
        adaptation_wingbeats: Some(300.0),
        attitude_leak_wingbeats: Some(0.0),
        decoder_lead_wingbeats: Some(0.25),
        sensilla_file: Some("s.toml".into()),
        efference_copy: Some(false),
        lateral_lead_wingbeats: Some(0.5),
        roll_leak_wingbeats: Some(20.0),
        efference_switching: Some(true),
    };
    for c in [full, SensorsConfig::default()] {
        let text = toml::to_string(&c).unwrap();
        assert_eq!(toml::from_str::<SensorsConfig>(&text).unwrap(), c, "{text}");
    }
}
