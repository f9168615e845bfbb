//! A flight whose haltere sensilla emit more spikes in one exchange than the measurement
//! message carries stops with an error naming the count, the limit and what to change, the
//! same error in-process and through the three processes (the circuit stage refuses the batch,
//! `circuit::stage::AnswerError::SpikeOverflow`). Before this check the flight flew on, its
//! spiking circuit reading a truncated spike train, the lost spikes counted in a field nobody
//! read (this test failed then: both flights succeeded).

use flyloop_tests::{run_err, run_ok, scratch, summary};
use protocol::sensors_to_circuit::MAX_SPIKES_PER_INTERVAL;
use std::path::Path;

/// Five fields (the shipped file's count, so `b1-reflex` finds its fields 2 and 3) of 256
/// sensilla with windows of a whole wingbeat and thresholds every wingbeat's strain passes, of
/// both signs: every sensillum fires once per wingbeat, 2560 spikes per wingbeat on the two
/// halteres.
fn crowded_sensilla() -> String {
    let mut t = String::from(
        "name = \"crowded\"\ncitation = \"test: more spikes than one message carries\"\n",
    );
    for (name, phase, polarity) in [
        ("a", 0.25, 1),
        ("b", 0.75, -1),
        ("c", 0.75, -1),
        ("d", 0.375, 1),
        ("e", 0.875, -1),
    ] {
        t.push_str(&format!(
            "[[field]]\nname = \"{name}\"\npreferred_phase = {phase}\nwindow = 1.0\npolarity = {polarity}\n\
             units = 256\nthreshold_min_nn = 0.1\nthreshold_max_nn = 0.2\n"
        ));
    }
    t.push_str("[sources]\n");
    for k in [
        "preferred_phase",
        "window",
        "polarity",
        "units",
        "threshold_nn",
    ] {
        t.push_str(&format!("{k} = \"assumption: a test file\"\n"));
    }
    t
}

/// The number after `word` in the error.
fn number_after(err: &str, word: &str) -> u64 {
    let at = err
        .find(word)
        .unwrap_or_else(|| panic!("no {word:?} in {err}"))
        + word.len();
    let digits: String = err[at..]
        .chars()
        .take_while(|c| c.is_ascii_digit())
        .collect();
    digits.parse().expect("a count")
}

#[test]
fn a_flight_whose_spikes_overflow_the_message_stops_with_the_count_and_the_limit() {
    let d = scratch("spike-overflow");
    let file = d.join("crowded.toml");
    std::fs::write(&file, crowded_sensilla()).unwrap();
    let sensilla = format!("sensors.sensilla_file={}", file.display());
    let args = |out: &Path, in_process: bool| {
        let mut a = vec![
            "run".to_string(),
            "--set".into(),
            "sensors.kind=halteres".into(),
            "--set".into(),
            "circuit.file=b1-reflex".into(),
            "--set".into(),
            "run.wingbeats=10".into(),
            "--set".into(),
            sensilla.clone(),
            "--out".into(),
            out.display().to_string(),
        ];
        if in_process {
            a.push("--in-process".into());
        }
        a
    };
    let mut counts = Vec::new();
    for in_process in [true, false] {
        let a = args(&d.join(format!("run-{in_process}")), in_process);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        let err = run_err(&a);
        let what = if in_process {
            "in-process"
        } else {
            "processes"
        };
        assert!(
            err.contains(&format!(
                "more than the {MAX_SPIKES_PER_INTERVAL} one measurement message carries"
            )) && err.contains("units")
                && err.contains("schedule.exchanges_per_wingbeat"),
            "{what}: {err}"
        );
        let n = number_after(&err, "emitted ");
        assert!(n > MAX_SPIKES_PER_INTERVAL as u64, "{what}: {n}");
        counts.push((n, number_after(&err, "exchange interval ")));
    }
    assert_eq!(
        counts[0], counts[1],
        "the two modes stop at different batches"
    );
    // A circuit that reads no spikes flies on the same sensilla: the decoded rates are whole.
    let out = d.join("pid");
    let mut a = args(&out, true);
    a[4] = "circuit.file=pid-3axis".into();
    a[6] = "run.wingbeats=2".into();
    let a: Vec<&str> = a.iter().map(String::as_str).collect();
    run_ok(&a);
    assert!(summary(&out).is_object());
    std::fs::remove_dir_all(&d).ok();
}
