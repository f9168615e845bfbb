//! A circuit's whole state survives snapshot -> JSON -> restore, bit for bit, and restoring
//! into another circuit maps by name and says what did not map.

use circuit::synth::random_sparse;
use circuit::{build, load, Circuit, Snapshot};
use protocol::rng::Xoshiro256;
use protocol::sensors_to_circuit::{Afferent, N_AFFERENTS};
use std::collections::BTreeMap;
use std::path::Path;

fn random_afferents(rng: &mut Xoshiro256) -> [f64; N_AFFERENTS] {
    let mut a = [0.0; N_AFFERENTS];
    a[Afferent::Pitch.slot()] = rng.next_f64() - 0.5;
    a[Afferent::PitchRate.slot()] = 20.0 * (rng.next_f64() - 0.5);
    a[Afferent::Roll.slot()] = rng.next_f64() - 0.5;
    a[Afferent::Yaw.slot()] = rng.next_f64() - 0.5;
    a
}

fn bits(c: &Circuit) -> Vec<u64> {
    c.values().iter().map(|v| v.to_bits()).collect()
}

fn continues_bit_identically(make: impl Fn() -> Circuit) {
    let mut original = make();
    let mut rng = Xoshiro256::seed(99);
    for _ in 0..137 {
        original.step(&random_afferents(&mut rng));
    }
    let snap = original.snapshot();
    let json = serde_json::to_string(&snap).unwrap();
    let back: Snapshot = serde_json::from_str(&json).unwrap();
    assert_eq!(back, snap, "JSON round trip is exact");

    let mut fresh = make();
    let report = fresh.restore(&back);
    assert!(report.is_exact(), "{report}");
    assert!(report.notes.is_empty(), "{report}");
    assert_eq!(fresh.updates(), original.updates());
    assert_eq!(fresh.snapshot(), snap);
    for n in 0..300 {
        let a = random_afferents(&mut rng);
        original.step(&a);
        fresh.step(&a);
        assert_eq!(
            bits(&original),
            bits(&fresh),
            "update {n} after the restore"
        );
    }
    assert_eq!(original.snapshot(), fresh.snapshot());
}

#[test]
fn snapshot_restore_continues_bit_identically_for_the_shipped_pids() {
    for name in ["pid-pitch", "pid-3axis"] {
        let overrides = BTreeMap::from([("DERIV_STEPS".to_string(), 3.0)]);
        continues_bit_identically(|| load(name, Path::new("."), &overrides).unwrap());
    }
}

#[test]
fn snapshot_restore_continues_bit_identically_for_a_random_recurrent_circuit() {
    let spec = random_sparse(400, 6, 4);
    continues_bit_identically(|| build(&spec, &BTreeMap::new()).unwrap());
}

#[test]
fn a_fresh_circuit_differs_without_the_restore() {
    // The state matters: without restoring, the continuation differs (so the test above
    // could fail).
    let make = || load("pid-pitch", Path::new("."), &BTreeMap::new()).unwrap();
    let mut a = make();
    let mut rng = Xoshiro256::seed(1);
    for _ in 0..20 {
        a.step(&random_afferents(&mut rng));
    }
    let mut b = make();
    let x = random_afferents(&mut rng);
    a.step(&x);
    b.step(&x);
    assert_ne!(bits(&a), bits(&b));
}

#[test]
fn restoring_into_another_circuit_reports_what_did_not_map() {
    let mut pitch = load("pid-pitch", Path::new("."), &BTreeMap::new()).unwrap();
    let mut rng = Xoshiro256::seed(2);
    for _ in 0..10 {
        pitch.step(&random_afferents(&mut rng));
    }
    let snap = pitch.snapshot();
    let mut three = load("pid-3axis", Path::new("."), &BTreeMap::new()).unwrap();
    let report = three.restore(&snap);
    assert!(!report.is_exact());
    // Shared names map ("pitch", "one"); the rest is listed both ways.
    assert_eq!(three.value("pitch"), pitch.value("pitch"));
    assert!(
        report
            .unmapped
            .contains(&"plastic weight integral".to_string()),
        "{report}"
    );
    assert!(
        report
            .unmapped
            .contains(&"delay line err_delayed".to_string()),
        "{report}"
    );
    assert!(
        report
            .missing
            .contains(&"plastic weight pitch_integral".to_string()),
        "{report}"
    );
    assert!(
        report
            .missing
            .contains(&"delay line yaw_err_delayed".to_string()),
        "{report}"
    );
    assert!(
        report.notes.iter().any(|n| n.contains("pid-pitch")),
        "{report}"
    );
    // What did not map kept its value.
    assert_eq!(three.weight("pitch_integral"), Some(0.0));
}

#[test]
fn a_longer_delay_line_keeps_the_newest_sums() {
    let mut short = load("pid-pitch", Path::new("."), &BTreeMap::new()).unwrap();
    let mut rng = Xoshiro256::seed(3);
    for _ in 0..10 {
        short.step(&random_afferents(&mut rng));
    }
    let last_err = short.value("err").unwrap();
    let overrides = BTreeMap::from([("DERIV_STEPS".to_string(), 3.0)]);
    let mut long = load("pid-pitch", Path::new("."), &overrides).unwrap();
    let report = long.restore(&short.snapshot());
    assert_eq!(
        report.resized,
        vec!["delay line err_delayed (1 -> 3)".to_string()]
    );
    let a = random_afferents(&mut rng);
    // The newest stored sum (the last error) comes out 3 updates after it was stored: two
    // updates of the zero fill, then it.
    long.step(&a);
    assert_eq!(long.value("err_delayed"), Some(0.0));
    long.step(&a);
    assert_eq!(long.value("err_delayed"), Some(0.0));
    long.step(&a);
    assert_eq!(long.value("err_delayed"), Some(last_err));
}

/// A replacement with retuned gains inherits the state: the pid's state (the delayed error and
/// the integral weight) does not depend on the gains, so after the restore the retuned
/// circuit continues exactly as if it had flown the whole history itself.
#[test]
fn a_retuned_replacement_continues_as_if_it_had_flown_all_along() {
    let old_gains = BTreeMap::from([("K_P".to_string(), -0.3), ("K_D".to_string(), -1.0)]);
    let new_gains = BTreeMap::from([("K_P".to_string(), -0.5), ("K_I".to_string(), -0.02)]);
    let mut old = load("pid-pitch", Path::new("."), &old_gains).unwrap();
    let mut all_along = load("pid-pitch", Path::new("."), &new_gains).unwrap();
    let mut rng = Xoshiro256::seed(8);
    for _ in 0..50 {
        let a = random_afferents(&mut rng);
        old.step(&a);
        all_along.step(&a);
    }
    let mut replacement = load("pid-pitch", Path::new("."), &new_gains).unwrap();
    let report = replacement.restore(&old.snapshot());
    assert!(report.is_exact(), "{report}");
    for n in 0..100 {
        let a = random_afferents(&mut rng);
        replacement.step(&a);
        all_along.step(&a);
        assert_eq!(bits(&replacement), bits(&all_along), "update {n}");
    }
}
