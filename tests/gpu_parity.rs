//! GPU (WGSL, f32) against the CPU f64 reference: kernel by kernel and end to end.
//! On a machine without any adapter these tests print a skip line; under CI=true a missing
//! adapter is a failure (the software Vulkan driver must be installed).

mod common;
use chemoswim::batch::{Backend, BatchConfig, BatchState, CpuBackend, SolveChoice};
use chemoswim::gpu::layout::{FLAG_NULL, FLAGS_LEN};
use chemoswim::gpu::{DebugBuffer, GpuBackend, GpuSolve};
use chemoswim::sim::stokes::krylov::GmresConfig;
use chemoswim::sim::stokes::{DiscretizationConfig, Medium, Solver};
use chemoswim::sim::swimmer::Swimmer;
use common::*;

fn random_batch(sw: &Swimmer, b: usize, seed: u64) -> BatchState {
    let mut r = rng(seed);
    let mut state = BatchState::rest(sw, b);
    for i in 0..b {
        let th = random_shape(sw, &mut r, 0.7);
        state.theta[i * sw.shape_len()..(i + 1) * sw.shape_len()].copy_from_slice(&th);
        let p = random_pose(&mut r);
        state.pose[3 * i..3 * i + 3].copy_from_slice(&[p.x, p.y, p.heading]);
    }
    state
}

/// Placement, kernel sums (the assembled matrix), the iterative solve (matrix-vector products
/// inside GMRES) and the vertex pressures of the first solve of a step, swimmer by swimmer.
fn kernel_parity(sw: Swimmer, matrix_free: bool) {
    kernel_parity_with(sw, matrix_free, DiscretizationConfig::default());
}

fn kernel_parity_with(sw: Swimmer, matrix_free: bool, disc: DiscretizationConfig) {
    kernel_parity_in(sw, matrix_free, disc, Medium::Newtonian);
}

fn kernel_parity_in(sw: Swimmer, matrix_free: bool, disc: DiscretizationConfig, medium: Medium) {
    let solve = GpuSolve { tolerance: 1e-6, restart: 30, cycles: 4, matrix_free, ..GpuSolve::default() };
    kernel_parity_of(sw, solve, disc, medium);
}

fn kernel_parity_of(sw: Swimmer, solve: GpuSolve, disc: DiscretizationConfig, medium: Medium) {
    let Some(ctx) = gpu() else { return };
    let b = 8;
    let state = random_batch(&sw, b, 11);
    let cfg = BatchConfig { discretization: disc, medium, ..BatchConfig::new(sw) };
    let mut g = GpuBackend::new(ctx, cfg, solve, &state).unwrap();
    let mut r = rng(12);
    let actions = random_actions(&mut r, b * sw.shape_len());
    g.first_solve(&actions).unwrap();
    let l = g.layout();
    let mat = g.read_buffer(DebugBuffer::Matrix).unwrap();
    let vecs = g.read_buffer(DebugBuffer::Vectors).unwrap();
    let swb = g.read_buffer(DebugBuffer::Swimmers).unwrap();
    let n = l.n;
    let flags = g.flags().unwrap();
    let mut cpu = Solver::new(sw, &disc, 1.0).unwrap().with_medium(medium).unwrap();
    let mut stepper = null_check_stepper(Solver::new(sw, &disc, 1.0).unwrap().with_medium(medium).unwrap(), &cfg);
    let mut nulls = 0;
    for i in 0..b {
        // The shape kernel's null-action decision against the CPU's.
        let (pose, theta, rates, null) = cpu_step_of(&sw, &mut stepper, &state, &actions, i, 0.2);
        assert_eq!(flags[FLAGS_LEN as usize * i + FLAG_NULL as usize] == 1, null, "swimmer {i}: null decision");
        nulls += usize::from(null);
        let input = input(pose, &theta, &rates);
        let (k, rhs) = cpu.assembled_system(&input);
        let (k, rhs) = (k.to_vec(), rhs.to_vec());
        let grhs = &vecs[i * l.vec_stride()..i * l.vec_stride() + n];
        let rmax = rhs.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let rerr = rhs.iter().zip(grhs).map(|(a, &b)| (a - f64::from(b)).abs()).fold(0.0, f64::max);
        // The rhs carries the f32 rates (the ring projection) summed along the body, where
        // they cancel (the ring's rates sum to zero): 5e-5 of the largest entry.
        assert!(rerr < 5e-5 * rmax.max(1e-3), "swimmer {i}: rhs differs by {rerr:e} (largest entry {rmax:e})");
        if solve.matrix_free {
            // Only the balance rows and the diagonal are stored.
            let gm = &mat[i * 4 * n..(i + 1) * 4 * n];
            for r in 0..3 {
                for c in 0..n {
                    let (a, g) = (k[(n - 3 + r) * n + c], f64::from(gm[r * n + c]));
                    assert!((a - g).abs() < 1e-6 * a.abs().max(1e-2), "balance row {r} column {c}: {g} vs {a}");
                }
            }
            for d in 0..n {
                let (a, g) = (k[d * n + d], f64::from(gm[3 * n + d]));
                assert!((a - g).abs() < 1e-5 * a.abs().max(1e-2), "diagonal {d}: {g} vs {a}");
            }
        } else {
            let gk = &mat[i * n * n..(i + 1) * n * n];
            let kmax = k.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let kerr = k.iter().zip(gk).map(|(a, &b)| (a - f64::from(b)).abs()).fold(0.0, f64::max) / kmax;
            // f32 kernel sums: relative to the largest entry.
            assert!(kerr < 2e-6, "swimmer {i}: matrix differs by {kerr:e} (relative)");
            // Point placement: the rigid-rotation column holds (y_i, -x_i) of every force point.
            let m = (n - 3) / 2;
            for p in 0..m {
                let (cy, cx) = (k[2 * p * n + n - 1], -k[(2 * p + 1) * n + n - 1]);
                let (gy, gx) = (gk[2 * p * n + n - 1], -gk[(2 * p + 1) * n + n - 1]);
                assert!((cx - f64::from(gx)).abs() < 1e-6 && (cy - f64::from(gy)).abs() < 1e-6, "point {p}");
            }
        }
        // The solve: GMRES in f32 against the CPU's f64 direct solution.
        let sol = cpu.solve(&input).unwrap();
        let gx = &vecs[i * l.vec_stride() + l.x()..i * l.vec_stride() + l.x() + n];
        let (cu, cw) = (sol.motion.velocity, sol.motion.rotation_rate);
        // Body-frame rigid motion from the GPU solution.
        let (c, s) = (pose.heading.cos(), pose.heading.sin());
        let (bu, bv) = (f64::from(gx[n - 3]), f64::from(gx[n - 2]));
        let lab = [c * bu - s * bv, s * bu + c * bv];
        let scale = cu[0].hypot(cu[1]).max(cw.abs()).max(1e-3);
        let merr = (lab[0] - cu[0]).abs().max((lab[1] - cu[1]).abs()).max((f64::from(gx[n - 1]) - cw).abs());
        assert!(merr < 1e-4 * scale, "swimmer {i}: rigid motion differs by {merr:e} (scale {scale:e})");
        // Pressure: stage 0 of the first substep accumulates p / substeps.
        let substeps = 0.2 / cfg.time.substep_for(sw.topology());
        let pmax = sol.pressure.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (vtx, p) in sol.pressure.iter().enumerate() {
            let gp = f64::from(swb[i * l.sw_stride() + l.pressure() + vtx]) * substeps;
            assert!((gp - p).abs() < 1e-3 * pmax.max(1e-3), "swimmer {i} vertex {vtx}: pressure {gp} vs {p}");
        }
    }
    assert!(nulls < b, "every step was null: the test would compare nothing");
}

#[test]
fn kernels_match_the_cpu_chain() {
    kernel_parity(Swimmer::chain(9).unwrap(), false);
}

/// The quadrature weights reach the GPU through the same owner table as the trapezoid ones.
#[test]
fn kernels_match_the_cpu_chain_with_uniform_weights() {
    use chemoswim::sim::stokes::QuadratureWeights;
    let disc =
        DiscretizationConfig { quadrature_weights: QuadratureWeights::Uniform, ..DiscretizationConfig::default() };
    kernel_parity_with(Swimmer::chain(9).unwrap(), false, disc);
}

#[test]
fn kernels_match_the_cpu_ring() {
    kernel_parity(Swimmer::ring(20).unwrap(), false);
}

/// The star's arms branch at the hub in the link placement, the vertices, the crossing rule
/// and the wall's vertex list; the same tolerances as the chain's (stored and matrix-free).
#[test]
fn kernels_match_the_cpu_star() {
    for (k, m) in [(3, 3), (4, 2)] {
        let sw = Swimmer::star(k, m, 1.0).unwrap();
        kernel_parity(sw, false);
        kernel_parity(sw, true);
    }
}

/// 50 steps of three-armed stars under random actions (null decisions at the bounds and at
/// crossing arms included), within the chain's bounds.
#[test]
fn steps_agree_star() {
    end_to_end(Swimmer::star(3, 3, 1.0).unwrap(), 200, 50, false);
}

/// The Brinkman medium's kernel (its series below alpha R = 2 and closed form above: alpha = 3
/// on the chain of length 1 and alpha = 10 on the ring reach both) in the assembled matrix,
/// the solve and the pressures, with the same tolerances as the Stokeslet's.
#[test]
fn brinkman_kernels_match_the_cpu() {
    kernel_parity_in(
        Swimmer::chain(9).unwrap(),
        false,
        DiscretizationConfig::default(),
        Medium::Brinkman { alpha: 3.0 },
    );
    kernel_parity_in(
        Swimmer::ring(20).unwrap(),
        false,
        DiscretizationConfig::default(),
        Medium::Brinkman { alpha: 10.0 },
    );
    kernel_parity_in(
        Swimmer::chain(9).unwrap(),
        true,
        DiscretizationConfig::default(),
        Medium::Brinkman { alpha: 3.0 },
    );
}

#[test]
fn matrix_free_kernels_match_the_cpu() {
    kernel_parity(Swimmer::chain(9).unwrap(), true);
    kernel_parity(Swimmer::ring(20).unwrap(), true);
}

/// Set to run the long end-to-end parity tests at full length (200 steps of 64 swimmers; the
/// device script does): on a 2-core machine under lavapipe they take ~3 min (chain) and
/// ~10 min (ring) alone, so CI runs them with 16 swimmers, the ring for 50 steps.
const FULL_PARITY: &str = "CHEMOSWIM_FULL_PARITY";

/// `steps` RL steps of 64 random swimmers under random actions on both backends, or with fewer
/// swimmers and `ci_steps` steps unless [`FULL_PARITY`] is set.
fn end_to_end(sw: Swimmer, steps: usize, ci_steps: usize, matrix_free: bool) {
    let (steps, b) = if std::env::var_os(FULL_PARITY).is_some() { (steps, 64) } else { (ci_steps, 16) };
    eprintln!("{steps} steps of {b} swimmers ({FULL_PARITY} {})", if b == 64 { "set" } else { "unset: shortened" });
    end_to_end_in(sw, steps, b, matrix_free, Medium::Newtonian);
}

fn end_to_end_in(sw: Swimmer, steps: usize, b: usize, matrix_free: bool, medium: Medium) {
    end_to_end_of(sw, steps, b, GpuSolve { matrix_free, ..GpuSolve::default() }, medium);
}

fn end_to_end_of(sw: Swimmer, steps: usize, b: usize, solve: GpuSolve, medium: Medium) {
    let Some(ctx) = gpu() else { return };
    let state = random_batch(&sw, b, 21);
    let mut cfg = BatchConfig::new(sw);
    cfg.solve = SolveChoice::Direct;
    cfg.medium = medium;
    let mut cpu = CpuBackend::new(cfg, 2, &state).unwrap();
    let mut g = GpuBackend::new(ctx, cfg, solve, &state).unwrap();
    let mut r = rng(22);
    let nh = sw.shape_len();
    let mut flipped = vec![false; b];
    let mut iterations = 0u64;
    for step in 0..steps {
        let actions = random_actions(&mut r, b * nh);
        let oc = cpu.step(&actions).unwrap();
        let og = g.step(&actions).unwrap();
        assert!(og.failures.is_empty(), "step {step}: GPU failures {:?}", og.failures);
        iterations += og.iterations.iter().map(|&i| u64::from(i)).sum::<u64>();
        for ((f, c), g) in flipped.iter_mut().zip(&oc.null).zip(&og.null) {
            *f |= c != g;
        }
    }
    let (sc, sg) = (cpu.state().unwrap(), g.state().unwrap());
    let mut worst_pos: f64 = 0.0;
    let mut worst_theta: f64 = 0.0;
    for i in (0..b).filter(|&i| !flipped[i]) {
        for k in 0..2 {
            worst_pos = worst_pos.max((sc.pose[3 * i + k] - sg.pose[3 * i + k]).abs());
        }
        worst_pos = worst_pos.max((sc.pose[3 * i + 2] - sg.pose[3 * i + 2]).abs());
        for j in 0..nh {
            worst_theta = worst_theta.max((sc.theta[i * nh + j] - sg.theta[i * nh + j]).abs());
        }
    }
    let flips = flipped.iter().filter(|&&f| f).count();
    eprintln!(
        "{:?} N={}: {steps} steps x {b} swimmers, worst |d pose| {worst_pos:.2e}, worst |d theta| {worst_theta:.2e}, \
         null-decision flips {flips}, mean GMRES iterations per swimmer-step {:.1}",
        sw.topology(),
        nh,
        iterations as f64 / (steps * b) as f64
    );
    // A null decision taken within f32 round-off of a bound may differ; at most 2 of 64 (or 16).
    assert!(flips <= 2, "{flips} swimmers took different null decisions");
    // f32 GMRES to a relative residual of 1e-6 against f64 LU: after 200 steps the measured
    // gap is 1.2e-5 (chain) and 2.8e-5 (ring) in pose, 2.5e-6 / 6.4e-6 rad in angles.
    assert!(worst_pos < 5e-4, "trajectories differ by {worst_pos:e} L / rad");
    assert!(worst_theta < 1e-4, "angles differ by {worst_theta:e} rad");
}

#[test]
fn two_hundred_steps_agree_chain() {
    end_to_end(Swimmer::chain(9).unwrap(), 200, 200, false);
}

/// 100 steps of 16 chains in the gel (the same bounds on the gap as in Stokes flow).
#[test]
fn steps_in_the_brinkman_medium_agree() {
    end_to_end_in(Swimmer::chain(9).unwrap(), 100, 16, false, Medium::Brinkman { alpha: 3.0 });
}

#[test]
fn two_hundred_steps_agree_ring() {
    end_to_end(Swimmer::ring(20).unwrap(), 200, 50, false);
}

#[test]
fn matrix_free_steps_agree() {
    end_to_end(Swimmer::chain(9).unwrap(), 20, 20, true);
}

/// The GMRES variant with classical Gram-Schmidt twice: the kernel parity of the first solve
/// (chain and ring, stored and matrix-free) and 20 steps of 16 chains end to end, within the
/// bounds of the default modified Gram-Schmidt.
#[test]
fn cgs2_kernels_match_the_cpu() {
    use chemoswim::gpu::Orthogonalization;
    for (sw, matrix_free) in
        [(Swimmer::chain(9).unwrap(), false), (Swimmer::ring(20).unwrap(), false), (Swimmer::chain(9).unwrap(), true)]
    {
        let solve = GpuSolve {
            tolerance: 1e-6,
            restart: 30,
            cycles: 4,
            matrix_free,
            orthogonalization: Orthogonalization::Cgs2,
            ..GpuSolve::default()
        };
        kernel_parity_of(sw, solve, DiscretizationConfig::default(), Medium::Newtonian);
    }
    let cgs2 = GpuSolve { orthogonalization: Orthogonalization::Cgs2, ..GpuSolve::default() };
    end_to_end_of(Swimmer::chain(9).unwrap(), 20, 16, cgs2, Medium::Newtonian);
}

/// GMRES's workgroup sums by subgroup additions (where the device has subgroups; refused by
/// name where not): the kernel parity of the first solve (chain and ring) and 20 steps of 16
/// chains end to end, within the bounds of the tree's sums.
#[test]
fn subgroup_reductions_match_the_cpu() {
    let Some(ctx) = gpu() else { return };
    let subgroups = GpuSolve { subgroup_reductions: true, ..GpuSolve::default() };
    if !ctx.has_subgroups() {
        let sw = Swimmer::chain(9).unwrap();
        let err = GpuBackend::new(ctx, BatchConfig::new(sw), subgroups, &BatchState::rest(&sw, 2)).err().unwrap();
        assert!(err.to_string().contains("gpu.subgroup_reductions"), "{err}");
        eprintln!(
            "skip: {} offers no subgroups (refused by name)",
            chemoswim::gpu::GpuContext::new().unwrap().unwrap().adapter
        );
        return;
    }
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()] {
        let solve = GpuSolve { tolerance: 1e-6, restart: 30, cycles: 4, ..subgroups };
        kernel_parity_of(sw, solve, DiscretizationConfig::default(), Medium::Newtonian);
    }
    end_to_end_of(Swimmer::chain(9).unwrap(), 20, 16, subgroups, Medium::Newtonian);
}

#[test]
fn cpu_gmres_counts_compare() {
    // The CPU fallback's iterative path: same algorithm in f64, close to the direct solve.
    let sw = Swimmer::chain(9).unwrap();
    let state = random_batch(&sw, 4, 31);
    let mut cfg = BatchConfig::new(sw);
    let mut direct = CpuBackend::new(cfg, 1, &state).unwrap();
    cfg.solve = SolveChoice::Gmres(GmresConfig { restart: 30, max_iterations: 300, tolerance: 1e-11 });
    let mut iterative = CpuBackend::new(cfg, 1, &state).unwrap();
    let mut r = rng(32);
    for _ in 0..5 {
        let a = random_actions(&mut r, 4 * 9);
        let od = direct.step(&a).unwrap();
        let oi = iterative.step(&a).unwrap();
        assert_eq!(od.null, oi.null);
        // A null step without flow has a zero right-hand side and needs no iteration.
        assert!(oi.iterations.iter().zip(&oi.null).all(|(&i, &null)| null || i > 0), "{:?}", oi.iterations);
        assert!(oi.max_residual.iter().all(|&res| res < 1e-11));
    }
    let (a, b) = (direct.state().unwrap(), iterative.state().unwrap());
    let d = a.pose.iter().zip(&b.pose).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    assert!(d < 1e-9, "{d}");
}

#[test]
fn unconverged_gpu_solves_are_flagged_and_leave_the_state() {
    let Some(ctx) = gpu() else { return };
    let sw = Swimmer::chain(9).unwrap();
    let state = random_batch(&sw, 4, 41);
    // f32 cannot reach 1e-12 in one short cycle: every swimmer must be flagged, not moved.
    let solve = GpuSolve { tolerance: 1e-12, restart: 4, cycles: 1, ..GpuSolve::default() };
    let mut g = GpuBackend::new(ctx, BatchConfig::new(sw), solve, &state).unwrap();
    let actions = vec![0.3; 4 * 9];
    let out = g.step(&actions).unwrap();
    let flagged: Vec<usize> = out.failures.iter().map(|f| f.index).collect();
    assert_eq!(flagged, vec![0, 1, 2, 3], "{:?}", out.failures);
    assert!(out.failures.iter().all(|f| f.residual > 1e-12 && f.reason.contains("residual")));
    let after = g.state().unwrap();
    for (a, b) in after.pose.iter().zip(&state.pose) {
        assert!((a - b).abs() < 1e-6, "a failed swimmer moved: {a} vs {b}");
    }
}

#[test]
fn step_output_carries_the_new_state() {
    let sw = Swimmer::ring(8).unwrap();
    let state = random_batch(&sw, 2, 51);
    let actions = vec![0.4; 16];
    let mut cpu = CpuBackend::new(BatchConfig::new(sw), 1, &state).unwrap();
    let out = cpu.step(&actions).unwrap();
    let now = cpu.state().unwrap();
    assert_eq!((out.pose, out.theta), (now.pose, now.theta));
    let Some(ctx) = gpu() else { return };
    let mut g = GpuBackend::new(ctx, BatchConfig::new(sw), GpuSolve::default(), &state).unwrap();
    let out = g.step(&actions).unwrap();
    let now = g.state().unwrap();
    assert_eq!((out.pose, out.theta), (now.pose, now.theta));
}

/// The environment on both backends: the shipped vortex (chain) and moving-source (ring, under
/// the `stop` rule) scenarios with jittered starts, 20 steps of random actions; observations (angles and
/// hinge concentrations), rewards and centroids agree within the f32 tolerances above.
#[test]
fn environment_steps_agree_on_both_backends() {
    use chemoswim::env::{EnvBackend, Scenario};
    let Some(ctx) = gpu() else { return };
    for name in ["vortex-chain", "moving-source-ring"] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("configs/scenarios/{name}.toml"));
        let mut s = Scenario::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap();
        s.batch = 6;
        s.jitter.position = 0.5;
        s.jitter.heading = 3.0;
        let mut cpu = s.build(&EnvBackend::Cpu { threads: 2 }).unwrap();
        let mut gpu = s.build(&EnvBackend::Gpu(ctx.clone(), GpuSolve::default())).unwrap();
        let n = s.swimmer.hinges;
        let mut r = rng(21);
        let (mut worst_obs, mut worst_c, mut worst_r) = (0.0f32, 0.0f64, 0.0f32);
        for _ in 0..20 {
            // Small actions keep the chain inside its bound, so that null decisions match.
            let a: Vec<f64> = random_actions(&mut r, 6 * n).iter().map(|x| 0.3 * x).collect();
            let (oc, og) = (cpu.step(&a).unwrap(), gpu.step(&a).unwrap());
            assert_eq!(og.frozen_count, 0, "{name}");
            for (x, y) in oc.observations.iter().zip(&og.observations) {
                worst_obs = worst_obs.max((x - y).abs() / x.abs().max(1.0));
            }
            for (x, y) in oc.rewards.iter().zip(&og.rewards) {
                worst_r = worst_r.max((x - y).abs() / x.abs().max(1.0));
            }
            for (x, y) in oc.info.iter().zip(&og.info) {
                worst_c = worst_c.max((x.centroid[0] - y.centroid[0]).abs().max((x.centroid[1] - y.centroid[1]).abs()));
            }
        }
        eprintln!("{name}: worst observation {worst_obs:.2e}, reward {worst_r:.2e}, centroid {worst_c:.2e}");
        assert!(worst_obs < 1e-4 && worst_c < 1e-4, "{name}: {worst_obs} {worst_c}");
        // The reward is a pressure difference of f32 pressures (measured 7.6e-5 worst).
        assert!(worst_r < 1e-3, "{name}: reward {worst_r}");
    }
}

/// The `stop` bound rule on the GPU (the host plans the held strokes in f64, the kernels swim
/// them): `b` swimmers under persistent actions that drive their angles into the bounds (and a
/// ring's vertices together) for `steps` steps on both backends, the GPU loaded with the CPU's
/// state before each step, so that each step is compared from the same start. Asserts that
/// the rule held strokes the paper's rule would have refused in at least a tenth of the
/// swimmer-steps, at most 2 % different null decisions, one-step differences within 1e-5 rad
/// in angles and 5e-5 in pose for at least 98 % of the swimmer-steps, not counting those where
/// the CPU's own step from the f32-rounded start parts as far from its f64 one, and within
/// 1e-3 for all: the planner starts from the f32 state, and where two constraints of a ring are
/// met within a round-off of each other it may hold the other one first (measured: at the 7 of
/// 640 ring swimmer-steps beyond, the CPU's own plan from the f32-rounded start has rates 2e-3
/// to 2e-2 away from its plan from the f64 start; the chain has none).
fn stop_rule_agrees(sw: Swimmer, steps: usize, b: usize) {
    use chemoswim::sim::dynamics::{AtBound, RateLaw, State, StepPlan, Stepper};
    let Some(ctx) = gpu() else { return };
    let state = random_batch(&sw, b, 41);
    let mut cfg = BatchConfig::new(sw);
    cfg.solve = SolveChoice::Direct;
    cfg.null_rule.at_bound = AtBound::Stop;
    cfg.null_rule.min_vertex_distance = Some(0.0095);
    let mut cpu = CpuBackend::new(cfg, 2, &state).unwrap();
    let mut g = GpuBackend::new(ctx, cfg, GpuSolve::default(), &state).unwrap();
    // The paper's rule, to count the strokes it would have refused.
    let paper = chemoswim::sim::dynamics::NullRule { at_bound: AtBound::Null, ..cfg.null_rule };
    let stepper = |rule| {
        let solver = Solver::new(sw, &cfg.discretization, 1.0).unwrap();
        Stepper::new(solver, cfg.time, cfg.bounds().unwrap(), cfg.omega_hat).unwrap().with_null_rule(rule).unwrap()
    };
    let mut judge = stepper(paper);
    // The GPU's own planner: the same rule from the same (f32) start.
    let mut planner = stepper(cfg.null_rule);
    let mut r = rng(42);
    let nh = sw.shape_len();
    let (mut flips, mut held) = (0usize, 0usize);
    // Hinges the GPU's plan held, and how many of them its step moved at all.
    let (mut held_hinges, mut held_moved) = (0usize, 0usize);
    let state_at = |s: &BatchState, i: usize| {
        let p = &s.pose[3 * i..3 * i + 3];
        State {
            pose: chemoswim::sim::swimmer::Pose { x: p[0], y: p[1], heading: p[2] },
            theta: s.theta[i * nh..(i + 1) * nh].to_vec(),
            time: 0.0,
        }
    };
    let (mut worst_pos, mut worst_theta, mut parted, mut sensitive) = (0f64, 0f64, 0usize, 0usize);
    let mut twin = CpuBackend::new(cfg, 2, &state).unwrap();
    let mut actions = random_actions(&mut r, b * nh);
    for step in 0..steps {
        // A new direction every 8 steps, held meanwhile: the angles run into their bounds.
        if step % 8 == 0 {
            actions = random_actions(&mut r, b * nh).iter().map(|a| a.signum() * 0.9).collect();
        }
        let before = cpu.state().unwrap();
        g.load(&before).unwrap();
        // The start the GPU's planner sees (f32), and the hinges its plan holds per swimmer.
        let start32 = g.state().unwrap();
        let held_by_plan: Vec<Vec<usize>> = (0..b)
            .map(|i| match planner.plan_rl_step(&state_at(&start32, i), &actions[i * nh..(i + 1) * nh]).unwrap() {
                StepPlan::Advance(law) => law.held().to_vec(),
                StepPlan::Rest => Vec::new(),
            })
            .collect();
        // The CPU from the start the GPU sees (rounded to f32): whether the plan is sensitive
        // to that round-off.
        let mut rounded = before.clone();
        rounded.pose.iter_mut().chain(rounded.theta.iter_mut()).for_each(|v| *v = f64::from(*v as f32));
        // (A ring closed again, by ~1e-8: the CPU takes closed rings only.)
        rounded.theta.chunks_mut(nh).for_each(|th| {
            sw.project_closed(th);
        });
        twin.load(&rounded).unwrap();
        let oc = cpu.step(&actions).unwrap();
        let og = g.step(&actions).unwrap();
        let ot = twin.step(&actions).unwrap();
        assert!(og.failures.is_empty() && oc.failures.is_empty(), "step {step}: {:?} {:?}", og.failures, oc.failures);
        for i in 0..b {
            let refused = matches!(
                judge.plan_rl_step(&state_at(&before, i), &actions[i * nh..(i + 1) * nh]).unwrap(),
                StepPlan::Rest
            );
            held += usize::from(refused && !oc.null[i]);
            if !og.null[i] {
                for &j in &held_by_plan[i] {
                    held_hinges += 1;
                    held_moved += usize::from(og.theta[i * nh + j] != start32.theta[i * nh + j]);
                }
            }
            if oc.null[i] != og.null[i] {
                flips += 1;
                continue;
            }
            let largest = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0f64, f64::max);
            let apart = |o: &chemoswim::batch::StepOutput| {
                let d_pose = largest(&oc.pose[3 * i..3 * i + 3], &o.pose[3 * i..3 * i + 3]);
                let d_theta = largest(&oc.theta[i * nh..(i + 1) * nh], &o.theta[i * nh..(i + 1) * nh]);
                (d_pose, d_theta, d_pose > 5e-5 || d_theta > 1e-5)
            };
            let (d_pose, d_theta, far) = apart(&og);
            if far {
                // Explained when the CPU itself parts as far from the rounded start.
                if oc.null[i] == ot.null[i] && !apart(&ot).2 {
                    parted += 1;
                } else {
                    sensitive += 1;
                }
            }
            (worst_pos, worst_theta) = (worst_pos.max(d_pose), worst_theta.max(d_theta));
        }
    }
    eprintln!(
        "stop rule, {:?} N={nh}: {steps} steps x {b} swimmers, held {held}, largest one-step |d pose| \
         {worst_pos:.2e}, |d theta| {worst_theta:.2e}, beyond 5e-5 / 1e-5: {parted} (and {sensitive} where the \
         CPU's plan from the f32-rounded start parts as far), null-decision flips {flips}; held hinges moved \
         {held_moved} of {held_hinges}",
        sw.topology()
    );
    // The held hinges stay exactly still (f32), the ring's closure correction included.
    assert!(held_hinges >= steps * b / 10, "only {held_hinges} held hinges in {} swimmer-steps", steps * b);
    assert!(held_moved * 50 <= held_hinges, "{held_moved} of {held_hinges} held hinges moved");
    assert!(held * 10 >= steps * b, "only {held} of {} swimmer-steps were held by the rule", steps * b);
    assert!(flips * 50 <= steps * b, "{flips} of {} swimmer-steps took different null decisions", steps * b);
    assert!(parted * 50 <= steps * b, "{parted} of {} swimmer-steps differ by more than 5e-5 / 1e-5", steps * b);
    assert!(worst_pos < 1e-3, "one step differs by {worst_pos:e} L / rad");
    assert!(worst_theta < 1e-3, "one step's angles differ by {worst_theta:e} rad");
}

#[test]
fn stop_rule_agrees_chain() {
    stop_rule_agrees(Swimmer::chain(9).unwrap(), 40, 16);
}

#[test]
fn stop_rule_agrees_ring() {
    stop_rule_agrees(Swimmer::ring(20).unwrap(), 40, 16);
}

/// Strokes the `stop` rule holds are refused by the kernel parity tests' first solve only by
/// what the rule refuses: the integrator the kernels lack is refused by name.
#[test]
fn the_gpu_refuses_the_integrator_it_does_not_implement() {
    let Some(ctx) = gpu() else { return };
    let sw = Swimmer::chain(5).unwrap();
    let mut cfg = BatchConfig::new(sw);
    cfg.time.integrator = chemoswim::sim::dynamics::Integrator::Rk4;
    let err = GpuBackend::new(ctx, cfg, GpuSolve::default(), &BatchState::rest(&sw, 2)).err().unwrap().to_string();
    assert!(err.contains("time.integrator") && err.contains("rk4") && err.contains("CPU"), "{err}");
}

/// A stroke through the straight shape: a chain bent evenly by 0.05 at every hinge
/// straightening at half the full rate passes through collinear links within the step. The
/// GPU's crossing test once took their round-off orientations for a crossing and refused the
/// stroke; now both backends admit it (and a folding stroke that crosses is refused on both).
#[test]
fn a_stroke_through_the_straight_shape_is_admitted_on_both_backends() {
    let Some(ctx) = gpu() else { return };
    let sw = Swimmer::chain(9).unwrap();
    let mut state = BatchState::rest(&sw, 2);
    state.theta[..9].copy_from_slice(&[0.05; 9]);
    state.theta[9..].copy_from_slice(&[0.6; 9]);
    let cfg = BatchConfig::new(sw);
    let mut cpu = CpuBackend::new(cfg, 1, &state).unwrap();
    let mut g = GpuBackend::new(ctx, cfg, GpuSolve::default(), &state).unwrap();
    // Swimmer 1 curls on from 0.6 towards its bound: its links meet (a refused stroke).
    let actions: Vec<f64> = [[-0.5; 9], [1.0; 9]].concat();
    let (oc, og) = (cpu.step(&actions).unwrap(), g.step(&actions).unwrap());
    eprintln!("null decisions: CPU {:?}, GPU {:?}", oc.null, og.null);
    assert_eq!(oc.null, vec![false, true], "CPU");
    assert_eq!(og.null, oc.null, "GPU");
    let (sc, sg) = (cpu.state().unwrap(), g.state().unwrap());
    let gap = sc.theta.iter().zip(&sg.theta).map(|(a, b)| (a - b).abs()).fold(0.0f64, f64::max);
    assert!(sc.theta[0] < 0.0 && gap < 1e-5, "angle {} (CPU), backends apart by {gap:e}", sc.theta[0]);
}

/// Links that stretch (a strain per link after the angles, strain rates bounded at half the
/// hinges'): the stretched placement, the quadrature weights that stretch with their links,
/// the sliding deformation velocity, the ring's closure in angles and strains together and the
/// strain bound in the shape check, with the rigid bodies' tolerances; chain, ring and star,
/// stored and matrix-free.
#[test]
fn kernels_match_the_cpu_extensible() {
    let extension = chemoswim::sim::swimmer::Extension { strain: 0.3, rate: 0.5 };
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap(), Swimmer::star(3, 3, 1.0).unwrap()] {
        let sw = sw.with_extension(extension).unwrap();
        kernel_parity(sw, false);
        kernel_parity(sw, true);
    }
}

/// Steps of extensible chains and rings under random actions on both backends (the strains'
/// null decisions at their bound included), within the rigid bodies' tolerances.
#[test]
fn steps_agree_extensible() {
    let extension = chemoswim::sim::swimmer::Extension { strain: 0.3, rate: 0.5 };
    // As many steps at full length (64 swimmers): the device check's parity budget is tight.
    end_to_end(Swimmer::chain(9).unwrap().with_extension(extension).unwrap(), 50, 50, false);
    end_to_end(Swimmer::ring(20).unwrap().with_extension(extension).unwrap(), 30, 30, false);
}

/// A shape the kernels' per-invocation arrays cannot hold (a ring of 40 links with a strain
/// each: 80 shape variables, 64 at most) is refused by name, not truncated.
#[test]
fn the_gpu_refuses_a_shape_it_cannot_hold() {
    let Some(ctx) = gpu() else { return };
    let extension = chemoswim::sim::swimmer::Extension { strain: 0.3, rate: 1.0 };
    let sw = Swimmer::ring(40).unwrap().with_extension(extension).unwrap();
    let err = GpuBackend::new(ctx, BatchConfig::new(sw), GpuSolve::default(), &BatchState::rest(&sw, 2))
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("swimmer.extension") && err.contains("64 shape variables"), "{err}");
}

/// The `stop` rule holds strains at their bound as it holds angles (the host plans the held
/// stroke; the extensible ring's skill scenarios run under it).
#[test]
fn stop_rule_agrees_extensible_ring() {
    let extension = chemoswim::sim::swimmer::Extension { strain: 0.3, rate: 1.0 };
    stop_rule_agrees(Swimmer::ring(20).unwrap().with_extension(extension).unwrap(), 30, 16);
}

/// A chemotaxis evaluation of the shipped chain primitives on the GPU follows the CPU's:
/// 2 chains, 6 high-level steps (30 low-level steps) of the coarse baseline.
#[test]
fn chemotaxis_evaluation_agrees_on_both_backends() {
    use chemoswim::env::Scenario;
    use chemoswim::hierarchy::primitives::{default_primitives, load_primitives};
    use chemoswim::tools::evaluate::{Controller, EvalOptions, run};
    let Some(ctx) = gpu() else { return };
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut s =
        Scenario::from_toml(&std::fs::read_to_string(root.join("configs/scenarios/vortex-chain.toml")).unwrap())
            .unwrap();
    s.success.time_limit = 6.0;
    let prims =
        || load_primitives(chemoswim::Topology::Chain, &default_primitives(chemoswim::Topology::Chain)).unwrap();
    let base = Controller::Baseline { reselect_every: 20 };
    let cpu = EvalOptions { samples: 2, seed: 4, threads: 2, gpu: None, progress: false, squeeze_reach: None };
    let on_gpu = EvalOptions { gpu: Some(ctx), ..cpu.clone() };
    let (_, tc) = run(&s, prims(), &cpu, &base).unwrap();
    let (_, tg) = run(&s, prims(), &on_gpu, &base).unwrap();
    let mut worst = 0.0f64;
    for (a, b) in tc.iter().zip(&tg) {
        assert_eq!(a.len(), b.len());
        for (p, q) in a.iter().zip(b) {
            worst = worst.max((p.1 - q.1).abs().max((p.2 - q.2).abs()));
        }
    }
    eprintln!("chemotaxis evaluation: worst centroid difference {worst:.2e} L over 30 steps");
    // f32 against f64 over 30 steps of deterministic primitives (env parity: 7e-7 in 20 steps).
    assert!(worst < 1e-3, "{worst}");
}

/// Every shipped scenario runs on the GPU backend (the corrugated channel, a skill's training
/// scenario, is refused by name): 2 swimmers (those that share one fluid: one
/// fluid of their group), 3 steps of small random actions on both
/// backends, observations and centroids within 1e-5 (walls, the plate, the `stop` rule and
/// the compliant contact included; measured at most 4.2e-7 and 1.3e-6 on lavapipe).
#[test]
fn every_shipped_scenario_runs_on_the_gpu() {
    use chemoswim::env::{EnvBackend, Scenario};
    let Some(ctx) = gpu() else { return };
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/scenarios");
    let mut names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    names.sort();
    let (mut ran, mut shared) = (0, 0);
    for path in names {
        let mut s = Scenario::from_toml(&std::fs::read_to_string(&path).unwrap()).unwrap();
        s.batch = 2;
        let backend = EnvBackend::Gpu(ctx.clone(), GpuSolve::default());
        if s.shared_fluid.is_some() {
            // One fluid of the scenario's group (coupled on the device).
            s.batch = s.shared_fluid.and_then(|f| f.group).unwrap_or(2);
            shared += 1;
        }
        let mut cpu = s.build(&EnvBackend::Cpu { threads: 2 }).unwrap();
        if s.channel.as_ref().is_some_and(|c| c.geometry.bump_period > 0.0) {
            // The corrugated channel (a skill's training scenario) is the CPU's only.
            let e = s.build(&backend).map(|_| ()).expect_err(&s.name).to_string();
            assert!(e.contains("bump_period"), "{}: {e}", s.name);
            continue;
        }
        let mut gpu = s.build(&backend).unwrap_or_else(|e| panic!("{}: {e}", s.name));
        let mut r = rng(51);
        let (mut worst_obs, mut worst_c) = (0f32, 0f64);
        for _ in 0..3 {
            let a: Vec<f64> =
                random_actions(&mut r, s.batch * cpu.swimmer().shape_len()).iter().map(|x| 0.3 * x).collect();
            let (oc, og) = (cpu.step(&a).unwrap(), gpu.step(&a).unwrap());
            assert_eq!(og.frozen_count, 0, "{}", s.name);
            for (x, y) in oc.observations.iter().zip(&og.observations) {
                worst_obs = worst_obs.max((x - y).abs() / x.abs().max(1.0));
            }
            for (x, y) in oc.info.iter().zip(&og.info) {
                worst_c = worst_c.max((x.centroid[0] - y.centroid[0]).abs().max((x.centroid[1] - y.centroid[1]).abs()));
            }
        }
        eprintln!("{}: worst observation {worst_obs:.2e}, centroid {worst_c:.2e}", s.name);
        assert!(worst_obs < 1e-5 && worst_c < 1e-5, "{}: {worst_obs} {worst_c}", s.name);
        ran += 1;
    }
    assert!(ran >= 25 && shared >= 3, "ran {ran}, of them {shared} in one fluid");
}

/// A batch split into shards (here of at most 3 swimmers: 8 in shards of 2, 3 and 3) steps
/// exactly as one shard: the same poses, angles, null flags and pressures bit for bit over
/// 6 steps of the `stop` rule's chain, with a swimmer set and a fault injected by batch index.
#[test]
fn shards_step_exactly_as_one_batch() {
    use chemoswim::sim::dynamics::AtBound;
    let Some(ctx) = gpu() else { return };
    let sw = Swimmer::chain(9).unwrap();
    let state = random_batch(&sw, 8, 61);
    let mut cfg = BatchConfig::new(sw);
    cfg.null_rule.at_bound = AtBound::Stop;
    let mut whole = GpuBackend::new(ctx.clone(), cfg, GpuSolve::default(), &state).unwrap();
    let split = GpuSolve { shard: Some(3), ..GpuSolve::default() };
    let mut parts = GpuBackend::new(ctx, cfg, split, &state).unwrap();
    assert_eq!((whole.shard_sizes(), parts.shard_sizes()), (vec![8], vec![2, 3, 3]));
    let mut r = rng(62);
    let n = sw.hinges();
    for step in 0..6 {
        if step == 2 {
            let theta = vec![0.1; n];
            for g in [&mut whole, &mut parts] {
                g.set_swimmer(6, &[0.5, -0.5, 1.0], &theta).unwrap();
            }
        }
        if step == 4 {
            whole.inject_state_fault(4).unwrap();
            parts.inject_state_fault(4).unwrap();
        }
        let a: Vec<f64> = random_actions(&mut r, 8 * n).iter().map(|x| x.signum() * 0.9).collect();
        let (ow, op) = (whole.step(&a).unwrap(), parts.step(&a).unwrap());
        // Bit for bit (the faulted swimmer's NaN included).
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            (bits(&ow.pose), bits(&ow.theta), &ow.null),
            (bits(&op.pose), bits(&op.theta), &op.null),
            "step {step}"
        );
        assert_eq!(bits(&ow.mean_pressure), bits(&op.mean_pressure), "step {step}");
        let failed = |o: &chemoswim::batch::StepOutput| o.failures.iter().map(|f| f.index).collect::<Vec<_>>();
        assert_eq!(failed(&ow), failed(&op), "step {step}");
        if step == 4 {
            // The environment turns a non-finite state into its swimmer's failure; here the
            // NaN must sit at the faulted swimmer's place only.
            let bad: Vec<usize> = (0..8).filter(|&i| op.pose[3 * i..3 * i + 3].iter().any(|x| x.is_nan())).collect();
            assert_eq!(bad, vec![4], "the fault lands at its batch index");
        }
    }
    let (sw_, sp) = (whole.state().unwrap(), parts.state().unwrap());
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!((bits(&sw_.pose), bits(&sw_.theta)), (bits(&sp.pose), bits(&sp.theta)));
    assert_eq!(whole.flags().unwrap(), parts.flags().unwrap());
}

/// The metrics of `text`'s training run on the CPU and on the GPU backend (3 iterations each).
fn train_on_both(text: &str) -> Vec<Vec<chemoswim::hierarchy::train::Metrics>> {
    use chemoswim::env::EnvBackend;
    use chemoswim::hierarchy::train::{RunOptions, TrainConfig, read_metrics, train};
    let Some(ctx) = gpu() else { return Vec::new() };
    let cfg = TrainConfig::from_toml(text, std::path::Path::new(".")).unwrap();
    let dir = std::env::temp_dir().join(format!("chemoswim-gpu-train-{}-{}", cfg.name, std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut runs = Vec::new();
    for (tag, backend) in
        [("cpu", EnvBackend::Cpu { threads: 1 }), ("gpu", EnvBackend::Gpu(ctx.clone(), GpuSolve::default()))]
    {
        let opts = RunOptions {
            runs_dir: dir.join(tag),
            resume: None,
            backend,
            stop: std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false)),
            progress: false,
            max_iterations: None,
            extend_to: None,
            set: Vec::new(),
        };
        let summary = train(&cfg, &opts).unwrap();
        assert_eq!(summary.iterations, 3, "{tag}");
        assert!(summary.dir.join("policy").exists(), "{tag}: no policy written");
        runs.push(read_metrics(&summary.dir).unwrap());
    }
    std::fs::remove_dir_all(&dir).unwrap();
    runs
}

/// Training on the GPU backend follows training on the CPU: 3 PPO iterations of a small chain
/// skill (N = 5, 4 swimmers, 8-step rollouts) from the same seed on both, the mean reward of
/// every iteration within 1e-4 of the CPU's (f32 pressures and observations: measured 3e-6 on
/// lavapipe; a null decision flipped by round-off would move a mean by 1/32), the GPU run's
/// reward rising (it learns), and its policy and metrics written.
#[test]
fn training_on_the_gpu_follows_the_cpu() {
    let text = "name = \"gpu-small\"\niterations = 3\nseed = 5\nthreads = 1\ncheckpoint_every = 3\n\
                [scenario]\nname = \"gpu-small-chain\"\nbatch = 4\n[scenario.swimmer]\ntopology = \"chain\"\n\
                hinges = 5\n[ppo]\nrollout_steps = 8\nminibatch = 8\nepochs = 2\n[net]\nhidden = [16, 16]\n";
    let runs = train_on_both(text);
    for (c, g) in runs.first().into_iter().flatten().zip(runs.get(1).into_iter().flatten()) {
        let gap = (c.mean_reward - g.mean_reward).abs();
        eprintln!("iteration {}: mean reward cpu {:.6} gpu {:.6}", c.iteration, c.mean_reward, g.mean_reward);
        assert!(gap <= 1e-4 * c.mean_reward.abs().max(1.0), "iteration {}: {gap:e}", c.iteration);
    }
    // And it learns: the GPU run's reward rises over the 3 iterations (-0.072 to 0.106).
    if let Some(g) = runs.get(1) {
        assert!(
            g[2].mean_reward > g[0].mean_reward + 0.05,
            "{:?}",
            g.iter().map(|m| m.mean_reward).collect::<Vec<_>>()
        );
    }
}

/// The upper level trains on the GPU backend as on the CPU: 3 iterations of the static-source
/// chemotaxis over the shipped chain primitives (2 chains, a high-level step of 2 primitive
/// strokes), the mean reward and the mean distance to the source of every iteration within
/// 1e-4 (relative) of the CPU's.
#[test]
fn the_upper_level_trains_on_the_gpu_as_on_the_cpu() {
    let runs = train_on_both(&small_high_training("gpu-high"));
    for (c, g) in runs.first().into_iter().flatten().zip(runs.get(1).into_iter().flatten()) {
        let (dc, dg) = (c.stat("distance_to_target").unwrap(), g.stat("distance_to_target").unwrap());
        eprintln!(
            "iteration {}: mean reward cpu {:.6} gpu {:.6}, distance cpu {dc:.6} gpu {dg:.6}",
            c.iteration, c.mean_reward, g.mean_reward
        );
        assert!(
            (c.mean_reward - g.mean_reward).abs() <= 1e-4 * c.mean_reward.abs().max(1.0),
            "iteration {}",
            c.iteration
        );
        assert!((dc - dg).abs() <= 1e-4 * dc, "iteration {}: distance {dc} vs {dg}", c.iteration);
    }
}

/// GMRES with its copy of the stored system in workgroup memory multiplies the same f32
/// values in the same order as from device memory: the largest chain whose system fits the
/// adapter's room steps bit for bit as with the default, 5 steps of 8 swimmers; the paper's
/// chain is refused by name where it does not fit (lavapipe's 32 KiB).
#[test]
fn the_system_in_workgroup_memory_steps_as_from_device_memory() {
    use chemoswim::gpu::local_matrix_room;
    use chemoswim::sim::stokes::Discretization;
    let Some(ctx) = gpu() else { return };
    let room = local_matrix_room(&ctx.limits);
    let n_of = |sw: &Swimmer| {
        let d = Discretization::new(sw, &DiscretizationConfig::default()).unwrap();
        (2 * d.force.len() + 3).pow(2)
    };
    let paper = Swimmer::chain(9).unwrap();
    let local = GpuSolve { local_matrix: true, ..GpuSolve::default() };
    let cfg = BatchConfig::new(paper);
    let built = GpuBackend::new(ctx.clone(), cfg, local, &BatchState::rest(&paper, 2));
    match built {
        Ok(_) => assert!(n_of(&paper) <= room),
        Err(e) => {
            assert!(n_of(&paper) > room, "{e}");
            assert!(e.to_string().contains("gpu.local_matrix"), "{e}");
        }
    }
    let sw = (3..=9).rev().map(|h| Swimmer::chain(h).unwrap()).find(|sw| n_of(sw) <= room).unwrap();
    eprintln!("workgroup room {room} values: chain N = {} ({} values) fits", sw.hinges(), n_of(&sw));
    let state = random_batch(&sw, 8, 71);
    let cfg = BatchConfig::new(sw);
    let mut global = GpuBackend::new(ctx.clone(), cfg, GpuSolve::default(), &state).unwrap();
    let mut shared = GpuBackend::new(ctx, cfg, local, &state).unwrap();
    let mut r = rng(72);
    for step in 0..5 {
        let a = random_actions(&mut r, 8 * sw.hinges());
        let (og, os) = (global.step(&a).unwrap(), shared.step(&a).unwrap());
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!((bits(&og.pose), bits(&og.theta)), (bits(&os.pose), bits(&os.theta)), "step {step}");
        assert_eq!((bits(&og.mean_pressure), &og.iterations), (bits(&os.mean_pressure), &os.iterations), "step {step}");
    }
    assert!(sw.hinges() >= 4, "only a chain of {} hinges fits: the test says little", sw.hinges());
}
