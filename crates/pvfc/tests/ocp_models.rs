//! The one fast OCP model ([`VisualServoModel`]) against the reference model written from the
//! equations and differentiated by forward-mode AD ([`ReferenceOcp`]), for the planar arm, the
//! PUMA 560, the UR5, a 3-joint and a 7-joint (redundant) chain: the same step, dynamics and
//! costs, and hand-written gradients equal to AD of the reference. Also the fixed-size chain
//! kernels against the run-time-sized chain algorithms.

use cgmres::{check_derivatives, DerivativePoint, OcpProblem};
use nalgebra::{DVector, Matrix6xX, Vector3, Vector6};
use pvfc::error_system::CostWeights;
use pvfc::lie::Pose;
use pvfc::ocp::{ReferenceOcp, VisualServoModel};
use pvfc::robot::chain::{shipped, FixedChain, SerialChain};
use pvfc::robot::{Arm, FixedArm, Manipulator, Planar2, Planar2Params};
use pvfc::scalar::Real;
use rand::{Rng, SeedableRng};

/// A problem whose values and AD derivatives are the reference model's and whose hand-written
/// gradients are the fast model's: `check_derivatives` then compares the two models.
struct FastAgainstReference<P> {
    fast: P,
    reference: ReferenceOcp,
}

impl<P: OcpProblem> OcpProblem for FastAgainstReference<P> {
    const AD_MIN_VARIABLES: usize = P::AD_MIN_VARIABLES;
    /// The fast model's record, so that `check_derivatives` also compares its recorded path.
    type StageRecord = P::StageRecord;
    fn state_dim(&self) -> usize {
        self.reference.state_dim()
    }
    fn input_dim(&self) -> usize {
        self.reference.input_dim()
    }
    fn dynamics<S: Real>(&self, t: S, x: &[S], u: &[S], dx: &mut [S]) {
        self.reference.dynamics(t, x, u, dx)
    }
    fn stage_cost<S: Real>(&self, t: S, x: &[S], u: &[S]) -> S {
        self.reference.stage_cost(t, x, u)
    }
    fn terminal_cost<S: Real>(&self, t: S, x: &[S]) -> S {
        self.reference.terminal_cost(t, x)
    }
    fn step<S: Real>(&self, t: S, x: &[S], u: &[S], dt: S, xn: &mut [S]) {
        self.reference.step(t, x, u, dt, xn)
    }
    fn stage_gradient(
        &self,
        t: f64,
        x: &[f64],
        u: &[f64],
        dt: f64,
        lam: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
    ) -> bool {
        self.fast.stage_gradient(t, x, u, dt, lam, gx, gu)
    }
    fn terminal_gradient(&self, t: f64, x: &[f64], g: &mut [f64]) -> bool {
        self.fast.terminal_gradient(t, x, g)
    }
    /// The reference's step, the fast model's record of the same stage.
    fn step_recorded(
        &self,
        t: f64,
        x: &[f64],
        u: &[f64],
        dt: f64,
        xn: &mut [f64],
        record: &mut P::StageRecord,
    ) {
        self.fast.step_recorded(t, x, u, dt, xn, record);
        self.reference.step(t, x, u, dt, xn)
    }
    fn stage_gradient_recorded(
        &self,
        t: f64,
        x: &[f64],
        u: &[f64],
        dt: f64,
        lam: &[f64],
        gx: &mut [f64],
        gu: &mut [f64],
        record: &P::StageRecord,
    ) -> bool {
        self.fast
            .stage_gradient_recorded(t, x, u, dt, lam, gx, gu, record)
    }
}

/// Weights for n joints: `puma-3d`'s pose weights, R growing over the joints so that every entry
/// differs.
fn weights(n: usize) -> CostWeights {
    CostWeights {
        q_xi: 0.01,
        q_pc: 3.0,
        q_rc: 1.0,
        q_pe: 10.0,
        q_re: 3.0,
        r: (0..n + 12).map(|i| 0.05 + 0.01 * i as f64).collect(),
        rho: 1.3,
    }
}

fn reference_pose() -> Pose<f64> {
    Pose::from_rotvec(Vector3::new(0.02, -0.01, 0.1), Vector3::new(0.1, -0.2, 0.3))
}

fn moving() -> Vector6<f64> {
    Vector6::new(0.1, -0.2, 0.05, 0.3, -0.1, 0.4)
}

fn min_singular_value(jb: &Matrix6xX<f64>) -> f64 {
    jb.clone().svd(false, false).singular_values.min()
}

/// A random state, input and costate of an n-joint arm, with `σ_min(J_b) ≥ 0.1` (away from
/// singularities), quaternions unit or not.
fn random_point(rng: &mut impl Rng, arm: &Arm, unit: bool) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = arm.dof();
    let q = loop {
        let q = DVector::from_fn(n, |_, _| rng.random_range(-3.0..3.0));
        if min_singular_value(&arm.body_jacobian(&q)) >= 0.1 {
            break q;
        }
    };
    let nx = 2 * n + 14;
    let mut x: Vec<f64> = q.iter().copied().collect();
    x.extend((0..nx - n).map(|_| rng.random_range(-1.0..1.0)));
    for o in [2 * n + 3, 2 * n + 10] {
        x[o] = rng.random_range(0.3..1.0);
        if unit {
            let norm = x[o..o + 4].iter().map(|v| v * v).sum::<f64>().sqrt();
            x[o..o + 4].iter_mut().for_each(|v| *v /= norm);
        }
    }
    let u = (0..n + 12).map(|_| rng.random_range(-2.0..2.0)).collect();
    let lam = (0..nx).map(|_| rng.random_range(-3.0..3.0)).collect();
    (x, u, lam)
}

fn max_rel_diff(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).abs())
        .fold(0.0, f64::max)
        / scale
}

/// The fast model of `arm` (with `N` joints) against the reference: step and dynamics at three
/// Δτ, both costs, and the hand-written gradients against AD of the reference, at 60 random
/// points, with the target still and moving.
fn fast_model_matches_reference<A: FixedArm<N> + 'static, const N: usize>(
    name: &str,
    fixed: A,
    arm: Arm,
) {
    let w = weights(N);
    for v_wo in [Vector6::zeros(), moving()] {
        let mut fast = VisualServoModel::new(fixed.clone(), reference_pose(), w.clone());
        fast.set_target_velocity(v_wo);
        let mut reference = ReferenceOcp::new(arm.clone(), reference_pose(), w.clone());
        reference.set_target_velocity(v_wo);
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let data: Vec<_> = (0..60)
            .map(|i| random_point(&mut rng, &arm, i % 2 == 0))
            .collect();
        let nx = 2 * N + 14;
        let (mut a, mut b) = (vec![0.0; nx], vec![0.0; nx]);
        let mut worst = 0.0f64;
        for (x, u, _) in &data {
            for dt in [1e-3, 0.0025, 0.05] {
                fast.step(0.0, x, u, dt, &mut a);
                reference.step(0.0, x, u, dt, &mut b);
                worst = worst.max(max_rel_diff(&a, &b));
            }
            fast.dynamics(0.0, x, u, &mut a);
            reference.dynamics(0.0, x, u, &mut b);
            worst = worst.max(max_rel_diff(&a, &b));
            let (lf, lr) = (fast.stage_cost(0.0, x, u), reference.stage_cost(0.0, x, u));
            worst = worst.max((lf - lr).abs() / lr.abs().max(1.0));
            let (tf, tr) = (fast.terminal_cost(0.0, x), reference.terminal_cost(0.0, x));
            worst = worst.max((tf - tr).abs() / tr.abs().max(1.0));
        }
        assert!(
            worst < 1e-9,
            "{name}, v_wo = {v_wo:?}: the fast model's step, dynamics or costs differ from the reference by {worst:e}"
        );
        let dts = [1e-3, 0.0025, 0.05];
        let points: Vec<DerivativePoint> = data
            .iter()
            .enumerate()
            .map(|(i, (x, u, lam))| DerivativePoint {
                t: 0.0,
                x,
                u,
                dt: dts[i % 3],
                lambda_next: lam,
            })
            .collect();
        let check = check_derivatives(&FastAgainstReference { fast, reference }, &points)
            .expect("the check runs");
        let stage = check.stage_max_error.expect("hand-written stage gradient");
        let terminal = check
            .terminal_max_error
            .expect("hand-written terminal gradient");
        eprintln!("{name}, v_wo = {v_wo:?}: values {worst:.1e}, stage {stage:.1e}, terminal {terminal:.1e}");
        assert!(
            stage < 1e-9,
            "{name}: stage gradient differs from AD of the reference by {stage:e}"
        );
        assert!(
            terminal < 1e-9,
            "{name}: terminal gradient differs from AD of the reference by {terminal:e}"
        );
    }
}

fn chain(name: &str) -> SerialChain {
    shipped(name).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn chain_matches<const N: usize>(name: &str) {
    let c = chain(name);
    assert_eq!(c.dof(), N, "{name}");
    let fixed = FixedChain::<N>::new(&c).expect("N joints");
    fast_model_matches_reference(name, fixed, Arm::Chain(Box::new(c)));
}

#[test]
fn planar_arm_fast_model_matches_the_reference() {
    let arm = Planar2::new(&Planar2Params::default()).expect("valid");
    fast_model_matches_reference("planar2", arm.clone(), Arm::Planar2(arm));
}

#[test]
fn planar_arm_as_a_chain_fast_model_matches_the_reference() {
    chain_matches::<2>("planar2");
}

#[test]
fn three_joint_chain_fast_model_matches_the_reference() {
    chain_matches::<3>("elbow3");
}

#[test]
fn puma560_fast_model_matches_the_reference() {
    chain_matches::<6>("puma560");
}

#[test]
fn ur5_fast_model_matches_the_reference() {
    chain_matches::<6>("ur5");
}

#[test]
fn seven_joint_panda_fast_model_matches_the_reference() {
    // Redundant: J_b† is the minimum-norm right inverse J_bᵀ(J_bJ_bᵀ)⁻¹ in both models.
    chain_matches::<7>("panda");
}

#[test]
fn one_joint_chain_fast_model_matches_the_reference() {
    // The first link of the elbow arm alone (a 1-joint chain: J_b is 6 × 1).
    let mut table = pvfc::robot::chain::shipped_table("elbow3").expect("shipped");
    table.links.truncate(1);
    let c = table.to_chain().expect("valid");
    let fixed = FixedChain::<1>::new(&c).expect("1 joint");
    fast_model_matches_reference("elbow3[0]", fixed, Arm::Chain(Box::new(c)));
}

/// The fixed-size chain's `J_b`, `M` and `C(q, v) w` against the run-time-sized algorithms
/// (gravity off: the OCP's arm is gravity-free).
fn fixed_chain_equals_the_chain<const N: usize>(name: &str) {
    let c = chain(name);
    let free = c.clone().with_gravity(Vector3::zeros());
    let f = FixedChain::<N>::new(&c).expect("N joints");
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    for _ in 0..20 {
        let r = |rng: &mut rand::rngs::StdRng| {
            nalgebra::SVector::<f64, N>::from_fn(|_, _| rng.random_range(-2.0..2.0))
        };
        let (q, v, w) = (r(&mut rng), r(&mut rng), r(&mut rng));
        let dv = |s: &nalgebra::SVector<f64, N>| DVector::from_column_slice(s.as_slice());
        let k = f.kinematics(&q);
        let (cw, _) = f.coriolis_pass(&k, &v, &w);
        let want = free.coriolis_times(&dv(&q), &dv(&v), &dv(&w));
        assert!(
            max_rel_diff(cw.as_slice(), want.as_slice()) < 1e-12,
            "{name}: C(q, v) w"
        );
        let m = f.inertia(&k);
        assert!(
            max_rel_diff(m.as_slice(), c.mass_matrix(&dv(&q)).as_slice()) < 1e-12,
            "{name}: M(q)"
        );
        let jb = f.hand_jacobian(&k);
        assert!(
            max_rel_diff(jb.as_slice(), c.body_jacobian(&dv(&q)).as_slice()) < 1e-12,
            "{name}: J_b(q)"
        );
        let ke = f.kinetic(&k, &w);
        assert!((ke - c.kinetic_energy(&dv(&q), &dv(&w))).abs() < 1e-12 * ke.abs().max(1.0));
    }
}

#[test]
fn fixed_size_chain_kernels_equal_the_chain_algorithms() {
    fixed_chain_equals_the_chain::<3>("elbow3");
    fixed_chain_equals_the_chain::<6>("puma560");
    fixed_chain_equals_the_chain::<6>("ur5");
    fixed_chain_equals_the_chain::<7>("panda");
}

/// `dynamics_vjp` (the RNEA's reverse sweep) and `jacobian_vjp` against a dual number through
/// the forward functions, for a chain and the planar arm.
fn arm_vjps_match_ad<A: FixedArm<N>, const N: usize>(name: &str, arm: &A) {
    type D = num_dual::Dual64;
    let mut rng = rand::rngs::StdRng::seed_from_u64(12);
    for _ in 0..20 {
        let r = |rng: &mut rand::rngs::StdRng| {
            nalgebra::SVector::<f64, N>::from_fn(|_, _| rng.random_range(-2.0..2.0))
        };
        let (q, v, w, a, b) = (
            r(&mut rng),
            r(&mut rng),
            r(&mut rng),
            r(&mut rng),
            r(&mut rng),
        );
        let bj = nalgebra::SMatrix::<f64, 6, N>::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let k = arm.kinematics(&q);
        let (_, tape) = arm.coriolis_pass(&k, &v, &w);
        let (gq, gv, gw) = arm.dynamics_vjp(&k, &tape, &v, &w, &a, &b);
        let jq = arm.jacobian_vjp(&k, &arm.hand_jacobian(&k), &bj);
        // Directional derivatives along random directions (dq, dv, dw), by one dual number.
        let (dq, dv, dw) = (r(&mut rng), r(&mut rng), r(&mut rng));
        let s = D::from(0.0).derivative();
        let lift = |x: &nalgebra::SVector<f64, N>, d: &nalgebra::SVector<f64, N>| {
            nalgebra::SVector::<D, N>::from_fn(|i, _| D::from(x[i]) + s * d[i])
        };
        let kd = arm.kinematics(&lift(&q, &dq));
        let (cw, _) = arm.coriolis_pass(&kd, &lift(&v, &dv), &lift(&w, &dw));
        let m = arm.inertia(&kd);
        let sigma = (m * a.map(D::from) + cw).dot(&b.map(D::from));
        let want = sigma.eps;
        let got = gq.dot(&dq) + gv.dot(&dv) + gw.dot(&dw);
        assert!(
            (got - want).abs() < 1e-10 * want.abs().max(1.0),
            "{name}: dynamics_vjp · d = {got}, AD {want}"
        );
        let jd = arm.hand_jacobian(&arm.kinematics(&lift(&q, &dq)));
        let want = jd
            .iter()
            .zip(bj.iter())
            .map(|(j, b)| j.eps * b)
            .sum::<f64>();
        let got = jq.dot(&dq);
        assert!(
            (got - want).abs() < 1e-10 * want.abs().max(1.0),
            "{name}: jacobian_vjp · dq = {got}, AD {want}"
        );
        let (mxi, gk) = arm.kinetic_gradient(&q, &w, 2.0);
        let ke = arm.kinetic(&kd, &w.map(D::from));
        assert!((gk.dot(&dq) - 2.0 * ke.eps).abs() < 1e-10 * ke.eps.abs().max(1.0));
        let mw = arm.inertia(&k) * w;
        assert!(max_rel_diff((mxi / 2.0).as_slice(), mw.as_slice()) < 1e-12);
    }
}

#[test]
fn arm_reverse_sweeps_match_automatic_differentiation() {
    arm_vjps_match_ad(
        "planar2",
        &Planar2::new(&Planar2Params::default()).expect("valid"),
    );
    arm_vjps_match_ad(
        "puma560",
        &FixedChain::<6>::new(&chain("puma560")).expect("6"),
    );
    arm_vjps_match_ad("panda", &FixedChain::<7>::new(&chain("panda")).expect("7"));
}

#[test]
fn singular_and_non_finite_points_follow_the_nan_false_convention() {
    let c = chain("puma560");
    let fast = VisualServoModel::new(
        FixedChain::<6>::new(&c).expect("6"),
        reference_pose(),
        weights(6),
    );
    let arm = Arm::Chain(Box::new(c));
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let (mut x, u, lam) = random_point(&mut rng, &arm, true);
    let (mut gx, mut gu) = (vec![0.0; 26], vec![0.0; 18]);
    assert!(!fast.stage_gradient(0.0, &x, &u, 0.0, &lam, &mut gx, &mut gu));
    x[3] = f64::NAN;
    let mut xn = vec![0.0; 26];
    fast.step(0.0, &x, &u, 0.01, &mut xn);
    assert!(xn.iter().all(|v| v.is_nan()), "step at NaN q: {xn:?}");
    let ok = fast.stage_gradient(0.0, &x, &u, 0.01, &lam, &mut gx, &mut gu);
    assert!(!ok || gx.iter().chain(&gu).any(|v| v.is_nan()));
}
