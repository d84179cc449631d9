//! The stepping thread must not allocate: after warm-up, an engine step plus the load cells
//! allocate nothing of ours. Counted with a global allocator that tallies this thread's
//! allocations.
//!
//! rapier 0.36 itself allocates in every step: `take_modified()` hands the modified-bodies list to
//! the pipeline, so the next `bodies[h]` access (applying the bushing forces) grows a new one, and
//! the staged island solver builds a `StageSync` per solve (not avoidable from outside); in
//! builds with debug assertions the narrow phase's `debug_validate_body_qualify_info` adds one more.
//! The rapier test pins those down, so that any allocation of ours shows.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use mountsim::config::{builtin, ForceTorque, LoadCell};
use mountsim::engine::{build, EngineKind, Sample};
use mountsim::sensor::LoadCells;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the counter is thread-local and never allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(|a| a.get())
}

const SUBSTEPS: u32 = 8;
const TICKS: u64 = 1000;

fn allocations_in_steps(engine: EngineKind) -> u64 {
    let mut config = builtin("b0").unwrap().unwrap();
    config.mounts[0].sensor = Some(LoadCell {
        bandwidth_hz: Some(800.0),
        noise_std: ForceTorque {
            force: 0.1,
            torque: 0.0,
        },
        bias: ForceTorque::default(),
    });
    let mut engine = build(engine, &config, Some(SUBSTEPS)).unwrap();
    let mut cells = LoadCells::new(&config);
    let mut sample = Sample::new(engine.mounts());
    let input = [0.0, 0.0, 0.0, 10.0, 0.0, 0.0];
    for _ in 0..100 {
        engine.step(&input, &mut sample).unwrap();
        cells.measure(&mut sample);
    }
    let before = allocations();
    for _ in 0..TICKS {
        engine.step(&input, &mut sample).unwrap();
        cells.measure(&mut sample);
    }
    allocations() - before
}

#[test]
fn the_linear_engine_and_load_cells_step_without_allocating() {
    assert_eq!(allocations_in_steps(EngineKind::Linear), 0);
}

#[test]
fn the_rapier_engine_allocates_only_what_rapier_itself_does() {
    let per_substep = if cfg!(debug_assertions) { 3 } else { 2 };
    assert_eq!(
        allocations_in_steps(EngineKind::Rapier),
        per_substep * u64::from(SUBSTEPS) * TICKS
    );
}
