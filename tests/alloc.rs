//! Issue 22: no heap allocation on the tick's path. A counting global
//! allocator (this binary's own) counts every allocation made on this thread
//! inside `Console::setpoint` and `Console::telemetry`, over thousands of
//! ticks while armed with a move under way and a sequence running.

mod common;
use common::Rig;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};
use tendon::console::action::Action;
use tendon::console::sequence::RunState;

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

fn count() {
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: every call is passed to the system allocator unchanged.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: the caller's layout, as GlobalAlloc::alloc requires.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: the caller's block, layout and size.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's block and layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Allocations made on this thread by `f`.
fn counted<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    let out = f();
    COUNTING.with(|c| c.set(false));
    (out, ALLOCATIONS.load(Ordering::Relaxed) - before)
}

/// `ticks` of the stream; the allocations in the console's two calls, and
/// the ticks they came in (the first few).
fn ticks(rig: &mut Rig, ticks: usize) -> (usize, Vec<usize>) {
    let (mut total, mut at) = (0, Vec::new());
    for i in 0..ticks {
        let here = Cell::new(0);
        rig.tick_with(
            |c| {
                let (s, n) = counted(|| c.setpoint(0.001));
                here.set(here.get() + n);
                s
            },
            |c, t| here.set(here.get() + counted(|| c.telemetry(t)).1),
        );
        let here = here.get();
        if here > 0 && at.len() < 10 {
            at.push(i);
        }
        total += here;
    }
    (total, at)
}

#[test]
fn the_tick_allocates_nothing_while_a_move_and_a_run_are_under_way() {
    let mut rig = Rig::armed();
    // Moves under way: the left arm stepped 5 mm down and back up, a move
    // at a time (the keys outside the count), for 2000 ticks or more.
    rig.act(Action::StepLarger);
    let (mut n, mut at, mut moving) = (0, Vec::new(), 0);
    for round in 0..40 {
        if moving >= 2000 {
            break;
        }
        rig.act(if round % 2 == 0 { Action::JogZMinus } else { Action::JogZPlus });
        while rig.console.busy() {
            let (here, _) = ticks(&mut rig, 1);
            if here > 0 && at.len() < 10 {
                at.push(moving);
            }
            n += here;
            moving += 1;
        }
    }
    assert!(moving >= 2000, "the move lasted only {moving} ticks");
    assert_eq!(n, 0, "{n} allocations in the tick while a move was under way, first in ticks {at:?}");

    // A sequence running (the short cut beside the left arm).
    for _ in 0..3000 {
        rig.tick_with(|c| c.setpoint(0.001), |c, t| c.telemetry(t));
    }
    rig.load_sequence(common::live::SHORT_CUT, "cut.toml");
    rig.act(Action::RunPause);
    let running = |rig: &Rig| rig.console.sequence.as_ref().is_some_and(|r| r.state == RunState::Running);
    assert!(running(&rig), "the run did not start: {:?}", rig.console.log.back());
    let (n, at) = ticks(&mut rig, 3000);
    assert!(running(&rig), "the run ended within the ticks measured: {:?}", rig.console.log.back());
    assert_eq!(n, 0, "{n} allocations in the tick while a run was under way, first in ticks {at:?}");
}
