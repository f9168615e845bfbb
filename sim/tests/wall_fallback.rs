//! Wall clock, circuit lost from the start (issue 32, item 3): the fallback answers every
//! measurement, to the last, as the sim process drives its stage (the one-interval-late fill
//! before each interval, and the fill before every step). The late fill alone left the last
//! measurement without its row, in every such run.

use protocol::scenario::FallbackPolicy;
use protocol::sim_to_sensors::IntervalRecord;
use sim::process::{SimSettings, SimStage};

fn rows_of_a_wall_run_without_a_circuit(policy: FallbackPolicy, every_step: bool) -> Vec<u64> {
    let dir = std::env::temp_dir().join(format!(
        "flyloop-wall-fallback-{}-{policy:?}-{every_step}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // Sensing once a wingbeat, acting half a wingbeat later: 6 measurements, the last acting
    // at wingbeat 5.5.
    let table: toml::Table = toml::from_str(
        "[run]\nwingbeats = 6\n[fly]\nhover_start = \"held-body-mean\"\n\
         [schedule]\nsensing_interval_wingbeats = 1.0\ndelay_wingbeats = 0.5\n\
         [clock]\nmode = \"wall\"\nslowdown = 1.0\n",
    )
    .unwrap();
    let settings = SimSettings::from_table(&table, &dir).unwrap();
    let mut stage = SimStage::new(settings, &dir, 1, 1).unwrap();
    assert!(stage.is_wall_clock());
    let mut rec = IntervalRecord::boxed_zeroed();
    while !stage.finished() {
        stage.fill_from_fallback(policy).unwrap();
        stage
            .run_interval_with(&mut rec, &mut |st| {
                if every_step {
                    st.fill_from_fallback_by_now(policy)?;
                }
                Ok(())
            })
            .unwrap();
    }
    stage.finish().unwrap();
    let text = std::fs::read_to_string(dir.join("exchanges.csv")).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    text.lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect()
}

#[test]
fn a_lost_circuit_in_wall_mode_leaves_a_row_for_every_measurement() {
    for policy in [FallbackPolicy::Hold, FallbackPolicy::OpenLoop] {
        let rows = rows_of_a_wall_run_without_a_circuit(policy, true);
        assert_eq!(rows, (0..6).collect::<Vec<u64>>(), "{policy:?}");
    }
    // What the sim did before: the late fill alone loses the last measurement's row.
    let late_only = rows_of_a_wall_run_without_a_circuit(FallbackPolicy::Hold, false);
    assert_eq!(late_only, (0..5).collect::<Vec<u64>>());
}
