//! `update` performs no heap allocation after construction (counting global allocator, counting
//! only on the test's own thread; this file is its own test binary).
#![allow(clippy::needless_range_loop)]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use cgmres::{Cgmres, Shooting};
use common::cartpole::{settings, CartPole, CartPoleHand};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Only this test's thread is counted (libtest's main thread may allocate concurrently).
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if COUNTING.try_with(|c| c.get()).unwrap_or(false) {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn count_updates<P: cgmres::OcpProblem>(s: &mut Cgmres<P>) -> usize {
    let mut x = [0.0, 0.1, 0.0, 0.0];
    let before = ALLOCS.load(Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    for k in 0..300 {
        let t = k as f64 * 1e-3;
        let ok = s.update(t, &x).is_ok();
        if !ok {
            COUNTING.with(|c| c.set(false));
            panic!("update failed at t = {t}");
        }
        x[1] += 1e-3;
        let _ = s.discrete_cost(t, &x);
    }
    COUNTING.with(|c| c.set(false));
    ALLOCS.load(Ordering::SeqCst) - before
}

#[test]
fn update_does_not_allocate() {
    // The counter works: an allocation on this thread is seen.
    let before = ALLOCS.load(Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    let v = std::hint::black_box(vec![1u8; 16]);
    COUNTING.with(|c| c.set(false));
    assert!(
        ALLOCS.load(Ordering::SeqCst) > before,
        "counting allocator saw no allocation"
    );
    drop(v);
    for shooting in [Shooting::Single, Shooting::Multiple] {
        let mut st = settings(shooting, 5, 50);
        st.time_budget = Some(std::time::Duration::from_millis(5));
        let mut a = Cgmres::new(CartPole, st.clone()).unwrap();
        a.initialise(0.0, &[0.0; 4], None).unwrap();
        let n = count_updates(&mut a);
        assert_eq!(
            n, 0,
            "{shooting:?}/AD: expected 0 allocations in 300 updates, got {n}"
        );
        let mut h = Cgmres::new(CartPoleHand, st).unwrap();
        h.initialise(0.0, &[0.0; 4], None).unwrap();
        let n = count_updates(&mut h);
        assert_eq!(
            n, 0,
            "{shooting:?}/hand: expected 0 allocations in 300 updates, got {n}"
        );
    }
}
