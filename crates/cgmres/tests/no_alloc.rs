//! `update` performs no heap allocation after construction (counting global allocator; this
//! file is its own test binary, and it holds a single test so no other thread allocates).
#![allow(clippy::needless_range_loop)]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use cgmres::{Cgmres, Shooting};
use common::cartpole::{settings, CartPole, CartPoleHand};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn count_updates<P: cgmres::OcpProblem>(s: &mut Cgmres<P>) -> usize {
    let mut x = [0.0, 0.1, 0.0, 0.0];
    let before = ALLOCS.load(Ordering::SeqCst);
    for k in 0..300 {
        let t = k as f64 * 1e-3;
        let r = s.update(t, &x);
        assert!(r.is_ok());
        x[1] += 1e-3;
        let _ = s.discrete_cost(t, &x);
    }
    ALLOCS.load(Ordering::SeqCst) - before
}

#[test]
fn update_does_not_allocate() {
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
