//! `update` performs no heap allocation after construction (counting global allocator, counting
//! only on the test's own thread; this file is its own test binary).
#![allow(clippy::needless_range_loop)]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use cgmres::{Barrier, Cgmres, InputBound, OcpProblem, Real, Shooting};
use common::cartpole::{settings, CartPole, CartPoleHand};

/// The cart-pole (AD, or hand-written stage derivatives) with stage constraints `|y| ≤ 0.5`,
/// `u ≤ 10` and `θ̇ u ≤ 40` by the barrier; AD or hand-written vector–Jacobian product.
#[derive(Clone, Copy)]
struct Constrained<P> {
    p: P,
    hand_vjp: bool,
}

impl<P: OcpProblem> OcpProblem for Constrained<P> {
    type StageRecord = ();
    fn state_dim(&self) -> usize {
        4
    }
    fn input_dim(&self) -> usize {
        1
    }
    fn dynamics<S: Real>(&self, t: S, x: &[S], u: &[S], dx: &mut [S]) {
        self.p.dynamics(t, x, u, dx)
    }
    fn stage_cost<S: Real>(&self, t: S, x: &[S], u: &[S]) -> S {
        self.p.stage_cost(t, x, u)
    }
    fn terminal_cost<S: Real>(&self, t: S, x: &[S]) -> S {
        self.p.terminal_cost(t, x)
    }
    fn input_bounds(&self) -> Vec<InputBound> {
        self.p.input_bounds()
    }
    fn stage_gradient(
        &self,
        t: f64,
        x: &[f64],
        u: &[f64],
        dt: f64,
        l: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
    ) -> bool {
        self.p.stage_gradient(t, x, u, dt, l, gx, gu)
    }
    fn terminal_gradient(&self, t: f64, x: &[f64], g: &mut [f64]) -> bool {
        self.p.terminal_gradient(t, x, g)
    }
    fn constraint_dim(&self) -> usize {
        4
    }
    fn constraints<S: Real>(&self, _t: S, x: &[S], u: &[S], c: &mut [S]) {
        c[0] = x[0] - 0.5;
        c[1] = -x[0] - 0.5;
        c[2] = u[0] - 10.0;
        c[3] = x[3] * u[0] - 40.0;
    }
    fn barrier(&self) -> Barrier {
        Barrier {
            weight: 1e-2,
            relaxation: 1e-2,
            activation: 0.5,
        }
    }
    fn constraint_vjp(
        &self,
        _t: f64,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
    ) -> bool {
        if self.hand_vjp {
            gx[0] += w[0] - w[1];
            gx[3] += w[3] * u[0];
            gu[0] += w[2] + w[3] * x[3];
        }
        self.hand_vjp
    }
}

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
        let mut h = Cgmres::new(CartPoleHand, st.clone()).unwrap();
        h.initialise(0.0, &[0.0; 4], None).unwrap();
        let n = count_updates(&mut h);
        assert_eq!(
            n, 0,
            "{shooting:?}/hand: expected 0 allocations in 300 updates, got {n}"
        );
        // With stage constraints (barrier terms, AD and hand-written vjp).
        let mut ca = Cgmres::new(
            Constrained {
                p: CartPole,
                hand_vjp: false,
            },
            st.clone(),
        )
        .unwrap();
        ca.initialise(0.0, &[0.0; 4], None).unwrap();
        let n = count_updates(&mut ca);
        assert_eq!(
            n, 0,
            "{shooting:?}/constrained AD: expected 0 allocations in 300 updates, got {n}"
        );
        let mut ch = Cgmres::new(
            Constrained {
                p: CartPoleHand,
                hand_vjp: true,
            },
            st,
        )
        .unwrap();
        ch.initialise(0.0, &[0.0; 4], None).unwrap();
        let n = count_updates(&mut ch);
        assert_eq!(
            n, 0,
            "{shooting:?}/constrained hand: expected 0 allocations in 300 updates, got {n}"
        );
        // constraint_values allocates only to grow its output.
        let mut out = Vec::with_capacity(ca.constraint_dim() * ca.settings().n_steps);
        let before = ALLOCS.load(Ordering::SeqCst);
        COUNTING.with(|c| c.set(true));
        let ok = ca
            .constraint_values(0.3, &[0.0, 0.4, 0.0, 0.0], &mut out)
            .is_ok();
        COUNTING.with(|c| c.set(false));
        assert!(ok && out.len() == 4 * ca.settings().n_steps);
        assert_eq!(
            ALLOCS.load(Ordering::SeqCst) - before,
            0,
            "constraint_values"
        );
    }
}
