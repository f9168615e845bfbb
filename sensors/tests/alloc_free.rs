//! `SensorStage::process` allocates nothing once the stage is built. The counting allocator
//! counts per thread: only the measured thread's allocations count, whatever other threads of
//! the test process do meanwhile.

mod common;

use common::{Clock, Motion};
use glam::DVec3;
use protocol::schedule::{Schedule, ScheduleConfig};
use protocol::sensors_to_circuit::MeasurementBatch;
use protocol::sim_to_sensors::IntervalRecord;
use protocol::Header;
use sensors::attitude::from_euler_angles;
use sensors::{SensorKind, SensorStage, SensorsConfig};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};

struct Counting;
// Counted per thread: the test harness's own threads (and any other test) allocate while the
// measured thread runs, and must not count.
thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count() {
    // `try_with`: a thread being torn down has no counter left, and that is not this thread.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

/// Allocations made by the calling thread so far.
fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn process_does_not_allocate() {
    // The counter counts.
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 64]);
    assert!(allocations() > before && v.len() == 64);
    // Another thread allocating all along (as the harness, or a loaded machine's other tests,
    // may) is not counted.
    let stop = AtomicBool::new(false);
    std::thread::scope(|scope| {
        scope.spawn(|| {
            while !stop.load(Ordering::Relaxed) {
                std::hint::black_box(vec![0u8; 32]);
                std::thread::yield_now();
            }
        });
        // Stops the other thread even when the measurement fails.
        struct Stop<'a>(&'a AtomicBool);
        impl Drop for Stop<'_> {
            fn drop(&mut self) {
                self.0.store(true, Ordering::Relaxed);
            }
        }
        let _stop = Stop(&stop);
        measure();
    });
}

fn measure() {
    let clock = Clock::new(250.0, 100);
    let spin = |t: f64| (3.0 * t + 40.0 * t * t, 3.0 + 80.0 * t, 80.0);
    let m = Motion {
        q0: from_euler_angles(0.8, 0.1, 0.0),
        axis: DVec3::new(0.2, -0.9, 0.4).normalize(),
        angle: &spin,
        com: &common::at_rest,
    };
    let sched = Schedule::new(&ScheduleConfig {
        sensing_interval_wingbeats: 0.25,
        ..ScheduleConfig::default()
    })
    .unwrap();
    for kind in [SensorKind::Halteres, SensorKind::Gyro, SensorKind::Attitude] {
        let cfg = SensorsConfig {
            kind,
            rate_noise_rad_s: 0.1,
            lowpass_hz: (kind != SensorKind::Attitude).then_some(500.0),
            ..SensorsConfig::default()
        };
        let mut stage = SensorStage::new(&cfg, std::path::Path::new(".")).unwrap();
        let mut rec = IntervalRecord::boxed_zeroed();
        let mut out = Box::new(MeasurementBatch::empty(Header::default()));
        let spi = clock.steps_per_interval();
        let requests: Vec<Vec<_>> = (0..40)
            .map(|k| sched.requests_in(&sched.exchange(k)).collect())
            .collect();
        let mut counted = 0;
        for (k, reqs) in requests.iter().enumerate() {
            let k = k as u64;
            rec.wingbeat_frequency_hz = clock.f_hz;
            rec.dt_s = clock.dt_s();
            rec.n_samples = (spi + 1) as u32;
            for i in 0..=spi {
                rec.samples[i as usize] = m.sample(&clock, k * spi + i);
            }
            out.n = 0;
            let before = allocations();
            stage.process(&rec, reqs, &mut out);
            counted += allocations() - before;
            assert_eq!(out.n as usize, reqs.len());
        }
        assert_eq!(counted, 0, "{kind:?} allocated in process");
    }
}
