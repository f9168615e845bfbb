//! The set-up work kept per process (the hover trim and the flight's unperturbed start,
//! `sim::memo`) gives the bits a fresh computation gives, for several flies, kinematics,
//! resolutions and hover starts, whichever order the set-ups come in.

use sim::*;

/// Every number a flight exposes, in its exact bits (`Debug` writes each `f64` exactly).
fn fingerprint(mut sim: FlightSim) -> String {
    let mut out = format!(
        "{:?} {:?} {:?} {:?}\n",
        sim.hover_start(),
        sim.reference_pitch_rad().to_bits(),
        sim.kinematics(),
        sim.modes()
    );
    for _ in 0..3 {
        out.push_str(&format!("{:?}\n", sim.sample()));
        sim.run_wingbeats(1);
    }
    out.push_str(&format!("{:?}\n", sim.sample()));
    out
}

fn setups(kinematics_file: &std::path::Path) -> Vec<FlightSetup> {
    let base = FlightSetup {
        initial_pitch_offset_deg: 10.0,
        ..Default::default()
    };
    vec![
        base.clone(),
        // The same start under another perturbation (not part of the kept start's key).
        FlightSetup {
            initial_pitch_offset_deg: -5.0,
            initial_roll_deg: 3.0,
            ..base.clone()
        },
        FlightSetup {
            steps_per_wingbeat: 60,
            ..base.clone()
        },
        FlightSetup {
            blades_per_wing: 6,
            ..base.clone()
        },
        FlightSetup {
            hover_start: HoverStart::HeldBodyMean,
            ..base.clone()
        },
        FlightSetup {
            aero: AeroOptions {
                coefficients: CoefficientSet::Plate,
                ..AeroOptions::default()
            },
            ..base.clone()
        },
        // No periodic orbit near its hover start: the held-body mean with the reason.
        FlightSetup {
            fly: FlySpec::Name("flybody".into()),
            ..base.clone()
        },
        FlightSetup {
            fly: FlySpec::Name("beatus-flysim".into()),
            ..base.clone()
        },
        FlightSetup {
            kinematics: Some(kinematics_file.to_path_buf()),
            ..base.clone()
        },
        FlightSetup {
            gravity: false,
            ..base
        },
    ]
}

#[test]
fn kept_trims_and_starts_have_the_bits_of_fresh_ones() {
    // A kinematics file without a hover pitch: the cornell trim, its pitch dropped.
    let fly = FlySpec::default().load().unwrap();
    let trim = trim_kinematics_fresh(
        &fly,
        &fly.kinematics,
        &AeroOptions::default(),
        &TrimOptions::default(),
    )
    .unwrap();
    let mut k = trim.kinematics.to_file();
    k.hover_body_pitch_deg = None;
    let dir = std::env::temp_dir().join(format!("flyloop-kept-setup-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let kfile = dir.join("kinematics.toml");
    std::fs::write(&kfile, k.to_toml_string()).unwrap();

    let setups = setups(&kfile);
    let fresh: Vec<String> = setups
        .iter()
        .map(|s| fingerprint(FlightSim::new_fresh(s).unwrap()))
        .collect();
    // First pass fills the tables, the second reads them (in reverse order, so a start kept
    // for one set-up is never simply the last one computed).
    let first: Vec<String> = setups
        .iter()
        .map(|s| fingerprint(FlightSim::new(s).unwrap()))
        .collect();
    let mut second: Vec<String> = setups
        .iter()
        .rev()
        .map(|s| fingerprint(FlightSim::new(s).unwrap()))
        .collect();
    second.reverse();
    for (i, f) in fresh.iter().enumerate() {
        assert_eq!(&first[i], f, "set-up {i}, first (computed and kept)");
        assert_eq!(&second[i], f, "set-up {i}, second (read from the table)");
    }
    // The set-ups differ where they should: distinct starts, not one start for all.
    assert_ne!(fresh[0], fresh[1]);
    assert_ne!(fresh[0], fresh[2]);
    assert_ne!(fresh[0], fresh[3]);
    assert_ne!(fresh[0], fresh[4]);
    assert!(fresh[6].contains("HeldBodyMean"), "{}", &fresh[6][..200]);
    assert!(fresh[0].contains("PeriodicOrbit"), "{}", &fresh[0][..200]);

    // The trims themselves, kept and fresh, for every preset and two resolutions.
    for name in ["cornell", "flybody", "beatus-flysim"] {
        let fly = FlySpec::Name(name.into()).load().unwrap();
        for opts in [
            TrimOptions::default(),
            TrimOptions {
                samples_per_wingbeat: 120,
                blades_per_wing: 7,
                ..TrimOptions::default()
            },
        ] {
            let aero = AeroOptions::default();
            let fresh = format!(
                "{:?}",
                trim_kinematics_fresh(&fly, &fly.kinematics, &aero, &opts)
            );
            for pass in 0..2 {
                let kept = format!("{:?}", trim_hover(&fly, &aero, &opts));
                assert_eq!(kept, fresh, "{name} {opts:?} pass {pass}");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Set-ups on several threads at once (an in-process sweep with several jobs) get the bits of
/// a fresh set-up.
#[test]
fn kept_starts_are_shared_between_threads() {
    let setup = FlightSetup {
        steps_per_wingbeat: 80,
        initial_pitch_offset_deg: 20.0,
        ..Default::default()
    };
    let fresh = fingerprint(FlightSim::new_fresh(&setup).unwrap());
    let got: Vec<String> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..4)
            .map(|_| s.spawn(|| fingerprint(FlightSim::new(&setup).unwrap())))
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for g in got {
        assert_eq!(g, fresh);
    }
}

/// The flight's tables are kept beside its start and shared: a torque pulse is added to a copy
/// of them, so a pulsed flight and the unpulsed ones before and after it (the same start) each
/// get the bits of a fresh set-up, and the pulse leaks into no other flight.
#[test]
fn a_pulse_on_kept_tables_leaks_into_no_other_flight() {
    let plain = FlightSetup {
        initial_pitch_offset_deg: 10.0,
        ..Default::default()
    };
    let pulsed = FlightSetup {
        torque_pulse: Some(TorquePulse {
            start_wingbeats: 1.0,
            duration_wingbeats: 0.5,
            torque_body_nm: [0.0, 2e-9, 0.0],
        }),
        ..plain.clone()
    };
    let fresh_plain = fingerprint(FlightSim::new_fresh(&plain).unwrap());
    let fresh_pulsed = fingerprint(FlightSim::new_fresh(&pulsed).unwrap());
    assert_ne!(fresh_plain, fresh_pulsed, "the pulse moves the flight");
    for pass in 0..2 {
        assert_eq!(
            fingerprint(FlightSim::new(&plain).unwrap()),
            fresh_plain,
            "{pass}"
        );
        assert_eq!(
            fingerprint(FlightSim::new(&pulsed).unwrap()),
            fresh_pulsed,
            "{pass}"
        );
        assert_eq!(
            fingerprint(FlightSim::new(&plain).unwrap()),
            fresh_plain,
            "{pass}"
        );
    }
}
