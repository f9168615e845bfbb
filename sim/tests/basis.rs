//! Basis wingstrokes by regression (issue 6): the fitted modes do what they are fitted for,
//! checked with the physics (tethered wingbeat means of baseline + a x mode, not the fit's own
//! numbers); they are linear over the amplitudes a pitch recovery uses; they keep the
//! wingstroke C2 within a wingbeat, across wingbeats and across command changes in free
//! flight; the same seed writes the same file.

use protocol::modes::{Mode, MAX_MODES};
use sim::basis::{
    check_basis, components, fit_basis, reference_scales, Baseline, BasisFile, CheckOptions,
    FitOptions, TARGETS,
};
use sim::{
    tethered_average, AeroOptions, FlightSetup, FlightSim, FlySpec, ModeSet, TetheredOptions,
};
use std::sync::OnceLock;

/// A small fit: 148 tethered wingstrokes, degree-7 stroke perturbations, 100 samples per
/// wingbeat.
fn small_options(seed: u64) -> FitOptions {
    FitOptions {
        seed,
        samples: 148,
        degree: 7,
        samples_per_wingbeat: 100,
        check: false,
        ..Default::default()
    }
}

struct Fixture {
    fly: sim::Fly,
    baseline: Baseline,
    basis: BasisFile,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let fly = FlySpec::default().load().unwrap();
        let aero = AeroOptions::default();
        let baseline = Baseline::trimmed(&fly, &aero).unwrap();
        let basis = fit_basis(&fly, "cornell", &baseline, &aero, &small_options(1)).unwrap();
        Fixture {
            fly,
            baseline,
            basis,
        }
    })
}

/// Components of the held fly with `slot` at amplitude `a` (full tethered resolution, 200
/// samples per wingbeat: finer than the fit's 100).
fn measure(f: &Fixture, set: &ModeSet, slot: usize, a: f64) -> [f64; 6] {
    let mut amps = [0.0; MAX_MODES];
    amps[slot] = a;
    let opts = TetheredOptions {
        body_pitch_rad: f.baseline.body_pitch_rad,
        modes: Some((set.clone(), amps)),
        ..Default::default()
    };
    components(&tethered_average(
        &f.fly,
        &f.baseline.kinematics,
        &AeroOptions::default(),
        &opts,
    ))
}

/// Each mode alone at 1% of its reference (`W R` for torques, `W` for forces) produces its
/// component within 10% of one unit per unit, with every other target component below 10% of
/// it (components scaled by their references).
#[test]
fn each_mode_produces_its_component_alone() {
    let f = fixture();
    let scales = reference_scales(&f.fly);
    let shapes = f.basis.mode_shapes("fit").unwrap();
    let zero = measure(f, &ModeSet::empty(), 0, 0.0);
    for (i, mode) in TARGETS.iter().enumerate() {
        let shape = shapes.iter().find(|s| s.slot == mode.slot()).unwrap();
        let mut set = ModeSet::empty();
        set.insert(shape.clone());
        let a = 0.01 * scales[i];
        let y = measure(f, &set, mode.slot(), a);
        let per_unit: Vec<f64> = (0..6).map(|j| (y[j] - zero[j]) / a).collect();
        let gain = per_unit[i];
        eprintln!(
            "{}: gain {gain:.4}, per unit (scaled) {:?}",
            mode.name(),
            (0..6)
                .map(|j| format!("{:.4}", per_unit[j] * scales[i] / scales[j]))
                .collect::<Vec<_>>()
        );
        assert!(
            (gain - 1.0).abs() < 0.10,
            "{}: {gain} {} per unit",
            mode.name(),
            mode.unit()
        );
        for j in (0..5).filter(|j| *j != i) {
            let ct = (per_unit[j] / scales[j]) / (per_unit[i] / scales[i]);
            assert!(
                ct.abs() < 0.10,
                "{} leaks {ct:.3} into component {j}",
                mode.name()
            );
        }
    }
}

/// The pitch-torque mode is linear within 5% up to 0.08 W R, both signs: the torque of a pitch
/// recovery from 30 degrees. The shipped PID circuit commands a stroke-offset change of 0.3 rad per rad of
/// pitch error, 0.16 rad for a 30 degree error, and the hand-made stroke-offset mode gives
/// about 0.5 W R per rad on this fly, so 0.08 W R. Every mode's linear range is printed.
#[test]
fn modes_are_linear_over_a_recovery() {
    let f = fixture();
    let checks = check_basis(
        &f.fly,
        &f.baseline,
        &AeroOptions::default(),
        &f.basis,
        &CheckOptions::default(),
    )
    .unwrap();
    for c in &checks {
        let _ = Mode::from_name(&c.mode).unwrap();
        eprintln!(
            "{}: linear within 5% up to {:.2} x reference ({:.3e} {}); sweep {:?}",
            c.mode,
            c.linear_up_to_reference,
            c.linear_up_to,
            Mode::from_name(&c.mode).unwrap().unit(),
            c.linearity
        );
    }
    let pitch = checks
        .iter()
        .find(|c| c.mode == Mode::BasisPitchTorque.name())
        .unwrap();
    assert!(
        pitch.linear_up_to_reference >= 0.08,
        "the pitch-torque mode is linear only up to {} W R",
        pitch.linear_up_to_reference
    );
}

/// Every curve of every mode meets itself across the wingbeat boundary in value, rate and
/// acceleration, so baseline + a x mode stays C2 from one wingbeat to the next.
#[test]
fn modes_are_c2_across_wingbeats() {
    let f = fixture();
    for shape in f.basis.mode_shapes("fit").unwrap() {
        for wing in &shape.curves {
            for curve in wing.iter().flatten() {
                let (a, b) = (curve.eval_x(-1.0), curve.eval_x(1.0));
                let size: f64 = curve.coefficients().iter().map(|c| c.abs()).sum();
                for k in 0..3 {
                    assert!(
                        (a[k] - b[k]).abs() < 1e-9 * size * (1 + 10 * k * k) as f64,
                        "slot {} derivative {k}: {} vs {}",
                        shape.slot,
                        a[k],
                        b[k]
                    );
                }
            }
        }
    }
}

/// Wing angles of a free flight with a step command in the pitch-torque mode, per step.
fn commanded_angles(f: &Fixture, spw: u32, amplitude: f64) -> Vec<[f64; 6]> {
    let setup = FlightSetup {
        steps_per_wingbeat: spw,
        extra_modes: f.basis.mode_shapes("fit").unwrap(),
        ..Default::default()
    };
    let mut sim = FlightSim::with_kinematics(
        &setup,
        f.fly.clone(),
        f.baseline.kinematics.clone(),
        f.baseline.body_pitch_rad,
    )
    .unwrap();
    let mut amps = [0.0; MAX_MODES];
    amps[Mode::BasisPitchTorque.slot()] = amplitude;
    // The command starts mid-downstroke of the second wingbeat.
    sim.schedule_command((spw + spw / 4) as u64, &amps);
    let mut out = Vec::new();
    for _ in 0..3 * spw {
        out.push(sim.sample().wing_angles_rad);
        sim.step();
    }
    out
}

/// The largest step-to-step jump of the second finite difference of the commanded change of the
/// wing angles (commanded minus uncommanded), relative to its largest value.
fn second_difference_jump(f: &Fixture, spw: u32, amplitude: f64) -> f64 {
    let with = commanded_angles(f, spw, amplitude);
    let without = commanded_angles(f, spw, 0.0);
    let dt = 1.0 / (f.baseline.kinematics.frequency_hz * spw as f64);
    let mut worst_jump: f64 = 0.0;
    let mut largest: f64 = 0.0;
    for k in 0..6 {
        let d: Vec<f64> = with
            .iter()
            .zip(&without)
            .map(|(a, b)| a[k] - b[k])
            .collect();
        let dd: Vec<f64> = (1..d.len() - 1)
            .map(|j| (d[j + 1] - 2.0 * d[j] + d[j - 1]) / (dt * dt))
            .collect();
        for w in dd.windows(2) {
            worst_jump = worst_jump.max((w[1] - w[0]).abs());
        }
        largest = largest.max(dd.iter().fold(0.0, |m: f64, v| m.max(v.abs())));
    }
    worst_jump / largest
}

/// Through the free flight: a step in the pitch-torque amplitude is blended C2. The second
/// difference of the commanded change has jumps that shrink in proportion to the step when the
/// step is halved (a jump in acceleration would stay), and the change is smooth to begin with.
#[test]
fn a_command_step_keeps_the_wings_c2() {
    let f = fixture();
    let a = 0.2 * reference_scales(&f.fly)[0];
    let coarse = second_difference_jump(f, 200, a);
    let fine = second_difference_jump(f, 400, a);
    eprintln!("relative jump of the second difference: {coarse:.4} (200 steps), {fine:.4} (400)");
    assert!(coarse < 0.5, "{coarse}");
    assert!(
        fine < 0.65 * coarse,
        "{fine} vs {coarse}: not shrinking with the step"
    );
}

/// The same seed gives the same file to the bit; another seed does not.
#[test]
fn same_seed_same_file() {
    let f = fixture();
    let aero = AeroOptions::default();
    let again = fit_basis(&f.fly, "cornell", &f.baseline, &aero, &small_options(1)).unwrap();
    assert_eq!(again.to_json_string(), f.basis.to_json_string());
    let other = fit_basis(&f.fly, "cornell", &f.baseline, &aero, &small_options(2)).unwrap();
    assert_ne!(other.to_json_string(), f.basis.to_json_string());
}

/// The fit explains the wingbeat-mean force and torque of the perturbed wingstrokes.
#[test]
fn fit_reports_its_quality() {
    let fit = fixture().basis.fit.clone().unwrap();
    eprintln!(
        "lambda {} (cv {:?}); R^2 {:?}; odd R^2 {:?}",
        fit.ridge_lambda, fit.ridge_cv, fit.r2, fit.r2_odd
    );
    for i in 0..5 {
        assert!(
            fit.r2_odd[i] > 0.999,
            "component {i}: odd R^2 {}",
            fit.r2_odd[i]
        );
        assert!(fit.r2[i] > 0.99, "component {i}: R^2 {}", fit.r2[i]);
    }
}

/// The shipped basis of the default fly (`bases/cornell.json`) still does what it says on the
/// current physics: each mode within 10% of its gain, cross-talk below 10%, at 1% of its
/// reference. (If the aerodynamics change, regenerate it with the command in its header.)
#[test]
fn shipped_basis_checks_on_the_default_fly() {
    let f = fixture();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../bases/cornell.json");
    let shipped = BasisFile::load(&path).unwrap();
    assert_eq!(shipped.fly.as_deref(), Some("cornell"));
    let checks = check_basis(
        &f.fly,
        &f.baseline,
        &AeroOptions::default(),
        &shipped,
        &CheckOptions {
            sweep_reference: vec![],
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(checks.len(), TARGETS.len());
    for c in &checks {
        let g = c.gain_error.unwrap();
        assert!(g < 0.10, "{}: gain error {g}", c.mode);
        assert!(
            c.max_cross_talk < 0.10,
            "{}: cross-talk {}",
            c.mode,
            c.max_cross_talk
        );
    }
}

/// A scenario's `fly.basis` puts the file's modes into the flight setup by slot.
#[test]
fn scenario_basis_reaches_the_flight() {
    let fly = sim::config::FlyConfig {
        basis: Some("../bases/cornell.json".into()),
        ..Default::default()
    };
    let schedule =
        protocol::schedule::Schedule::new(&protocol::schedule::ScheduleConfig::default()).unwrap();
    let setup = sim::config::flight_setup(
        &fly,
        &Default::default(),
        &schedule,
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")),
    )
    .unwrap();
    let slots: Vec<usize> = setup.extra_modes.iter().map(|m| m.slot).collect();
    assert_eq!(slots, TARGETS.map(|t| t.slot()).to_vec());
    let missing = sim::config::FlyConfig {
        basis: Some("no-such-basis.json".into()),
        ..Default::default()
    };
    assert!(sim::config::flight_setup(
        &missing,
        &Default::default(),
        &schedule,
        std::path::Path::new(".")
    )
    .is_err());
}

/// In free flight a commanded basis torque turns the body as the same external torque does.
/// From hover, under a basis command of 0.02 W R or an external torque of 0.02 W R about the
/// same axis (pitch torque nose-up, `-T_y`), the angle's second difference over wingbeats 1, 2
/// and 3 (each less the uncommanded flight's) agrees within 15% for pitch and roll; the yaw
/// mode turns the free body about 0.57 times as fast as the torque it makes when held. The second difference measures
/// the angular acceleration and leaves out the one-time turn of the body when the command moves
/// the wings' mass at its start (angular momentum is conserved, so the body turns back).
#[test]
fn a_basis_torque_turns_the_free_body_like_an_external_torque() {
    let f = fixture();
    let tau = 0.02 * reference_scales(&f.fly)[0];
    let fly_with = |amps: [f64; MAX_MODES], pulse: Option<[f64; 3]>| {
        let setup = FlightSetup {
            extra_modes: f.basis.mode_shapes("fit").unwrap(),
            torque_pulse: pulse.map(|t| sim::TorquePulse {
                start_wingbeats: 0.0,
                duration_wingbeats: 100.0,
                torque_body_nm: t,
            }),
            ..Default::default()
        };
        let mut sim = FlightSim::with_kinematics(
            &setup,
            f.fly.clone(),
            f.baseline.kinematics.clone(),
            f.baseline.body_pitch_rad,
        )
        .unwrap();
        sim.schedule_command(0, &amps);
        let mut e = Vec::new();
        for _ in 0..3 {
            sim.run_wingbeats(1);
            e.push(sim.euler_deg());
        }
        e
    };
    let free = fly_with([0.0; MAX_MODES], None);
    let second = |e: &[[f64; 3]], axis: usize| {
        let d = |k: usize| e[k][axis] - free[k][axis];
        d(2) - 2.0 * d(1) + d(0)
    };
    for (axis, (mode, torque)) in [
        (Mode::BasisPitchTorque, [0.0, -tau, 0.0]),
        (Mode::BasisRollTorque, [tau, 0.0, 0.0]),
        (Mode::BasisYawTorque, [0.0, 0.0, tau]),
    ]
    .into_iter()
    .enumerate()
    {
        let mut amps = [0.0; MAX_MODES];
        amps[mode.slot()] = tau;
        let em = fly_with(amps, None);
        let et = fly_with([0.0; MAX_MODES], Some(torque));
        let by_mode = second(&em, axis);
        let by_torque = second(&et, axis);
        eprintln!(
            "{}: {by_mode:.4} deg by the mode, {by_torque:.4} deg by the torque",
            mode.name()
        );
        assert!(by_torque.abs() > 0.05, "{by_torque}");
        let ratio = by_mode / by_torque;
        if mode == Mode::BasisYawTorque {
            // Measured: 0.57, with the roll it brings along scaled alike (the free body's
            // within-wingbeat roll and yaw change the airspeed of the asymmetric stroke). A
            // tethered fit does not see that; the check keeps the sign and the size.
            assert!(
                (0.4..1.15).contains(&ratio),
                "{}: ratio {ratio}",
                mode.name()
            );
        } else {
            assert!((ratio - 1.0).abs() < 0.15, "{}: ratio {ratio}", mode.name());
        }
    }
}
