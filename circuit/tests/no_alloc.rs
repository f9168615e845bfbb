//! A 5,000-neuron random sparse circuit updates without touching the heap. A counting global
//! allocator (per thread, so parallel tests do not disturb it) watches the update loop.

use circuit::synth::random_sparse;
use circuit::CircuitStage;
use protocol::circuit_to_sim::CommandBatch;
use protocol::rng::Xoshiro256;
use protocol::sensors_to_circuit::{Afferent, MeasurementBatch, MAX_MEASUREMENTS_PER_INTERVAL};
use protocol::Header;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(|c| c.get())
}

#[test]
fn the_counter_sees_allocations() {
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 100]);
    assert!(allocations() > before);
    drop(v);
}

#[test]
fn a_5000_neuron_circuit_updates_without_allocating() {
    let spec = random_sparse(5000, 10, 9);
    let c = circuit::build(&spec, &Default::default()).unwrap();
    assert!(c.nodes().len() > 5000);
    assert!(c.plastic_edges() > 0, "the random circuit learns");
    let mut stage = CircuitStage::from_circuit(c);
    let mut batch = MeasurementBatch::empty(Header::default());
    batch.n = MAX_MEASUREMENTS_PER_INTERVAL as u32;
    let mut rng = Xoshiro256::seed(1);
    let mut out = CommandBatch::empty(Header::default());
    let before_values = stage.snapshot();

    let before = allocations();
    for interval in 0..20u64 {
        for (k, m) in batch.items.iter_mut().enumerate() {
            m.index = interval * MAX_MEASUREMENTS_PER_INTERVAL as u64 + k as u64;
            m.afferents[Afferent::Pitch.slot()] = rng.next_f64() - 0.5;
            m.afferents[Afferent::PitchRate.slot()] = 10.0 * (rng.next_f64() - 0.5);
            m.afferents[Afferent::Roll.slot()] = rng.next_f64() - 0.5;
        }
        stage.process(&batch, &mut out);
    }
    let during = allocations() - before;
    assert_eq!(during, 0, "the update loop allocated {during} times");

    // It did compute something: outputs and plastic weights moved.
    assert_eq!(out.n, batch.n);
    assert!(out.items().iter().any(|c| c.amplitudes[0] != 0.0));
    let after_values = stage.snapshot();
    assert_ne!(before_values.weights, after_values.weights);
    assert_eq!(
        stage.circuit().updates(),
        20 * MAX_MEASUREMENTS_PER_INTERVAL as u64
    );
}
