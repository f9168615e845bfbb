//! The sensor process answers into a reused shared-memory slot that is not zeroed whole
//! (`Outbox::send_reused`): what a reader sees must be the same as from a zeroed slot.
mod common;
use common::{Clock, Motion};
use glam::DVec3;
use protocol::header::Reusable;
use protocol::sensors_to_circuit::MeasurementBatch;
use protocol::sim_to_sensors::IntervalRecord;
use protocol::stage::Answer;
use protocol::Header;
use sensors::attitude::from_euler_angles;
use sensors::ScheduledSensors;

/// A batch on the heap whose every byte is `byte` (an earlier message's leftovers).
fn filled_with(byte: u8) -> Box<MeasurementBatch> {
    let mut b = Box::new(MeasurementBatch::empty(Header::default()));
    // SAFETY: every field is an integer or a float: any bit pattern is a valid value.
    unsafe { std::ptr::write_bytes(&mut *b as *mut MeasurementBatch, byte, 1) };
    b
}

fn sensors(kind: &str) -> ScheduledSensors {
    let text = format!(
        "[sensors]\nkind = \"{kind}\"\nrate_noise_rad_s = 0.1\n[schedule]\nsensing_interval_wingbeats = 0.25\n"
    );
    let table: toml::Table = text.parse().unwrap();
    ScheduledSensors::from_table(&table, std::path::Path::new("."), 7, 2).unwrap()
}

#[test]
fn a_reused_slot_reads_the_same_as_a_zeroed_one_for_every_sensor_kind() {
    let clock = Clock::new(250.0, 100);
    let spin = |t: f64| (3.0 * t + 40.0 * t * t, 3.0 + 80.0 * t, 80.0);
    let m = Motion {
        q0: from_euler_angles(0.8, 0.1, 0.0),
        axis: DVec3::new(0.2, -0.9, 0.4).normalize(),
        angle: &spin,
        com: &common::at_rest,
    };
    for kind in ["halteres", "gyro", "attitude"] {
        let (mut fresh, mut reused) = (sensors(kind), sensors(kind));
        let mut rec = IntervalRecord::boxed_zeroed();
        let spi = clock.steps_per_interval();
        for k in 0..12u64 {
            rec.header = Header::new(7, 1, k, 0, k);
            rec.wingbeat_frequency_hz = clock.f_hz;
            rec.dt_s = clock.dt_s();
            rec.n_samples = (spi + 1) as u32;
            for i in 0..=spi {
                rec.samples[i as usize] = m.sample(&clock, k * spi + i);
            }
            let mut zeroed = Box::new(MeasurementBatch::empty(Header::default()));
            fresh.answer(&rec, &mut zeroed).unwrap();
            let mut slot = filled_with(0xA5 ^ k as u8);
            slot.reset();
            reused.answer(&rec, &mut slot).unwrap();
            let what = format!("{kind}, interval {k}");
            assert_eq!(slot.header, zeroed.header, "{what}");
            assert_eq!(
                (slot.n, slot.reserved, slot.reserved2),
                (zeroed.n, zeroed.reserved, zeroed.reserved2),
                "{what}"
            );
            assert_eq!(slot.items(), zeroed.items(), "{what}");
            assert_eq!(
                (slot.first_step, slot.n_steps, slot.dt_s.to_bits()),
                (zeroed.first_step, zeroed.n_steps, zeroed.dt_s.to_bits()),
                "{what}"
            );
            let bits = |b: &MeasurementBatch| b.phases().iter().map(|p| p.to_bits()).collect();
            let (a, b): (Vec<u64>, Vec<u64>) = (bits(&slot), bits(&zeroed));
            assert_eq!(a, b, "{what}");
            assert_eq!(slot.spikes(), zeroed.spikes(), "{what}");
            assert_eq!(slot.dropped_spikes, zeroed.dropped_spikes, "{what}");
            assert!(!zeroed.items().is_empty(), "{what}");
        }
    }
}
