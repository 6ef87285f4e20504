//! The no-slip plane wall and the steric contact force on the GPU backend (f32) against the
//! CPU's f64 `Solver::with_wall`: the assembled system and the first solve of a step swimmer by
//! swimmer, a time-stepped run near the wall, contact failures and refused strokes, and the
//! wall-free path.
//! On a machine without any adapter these tests print a skip line; under CI=true a missing
//! adapter is a failure (the software Vulkan driver must be installed).

mod common;
use chemoswim::batch::{Backend, BatchConfig, BatchState, BatchWall, CpuBackend, SolveChoice};
use chemoswim::gpu::layout::{FLAG_CONTACT, FLAG_NULL, FLAGS_LEN};
use chemoswim::gpu::{DebugBuffer, GpuBackend, GpuSolve};
use chemoswim::sim::stokes::wall::{PlaneWall, Steric};
use chemoswim::sim::stokes::{DiscretizationConfig, Solver};
use chemoswim::sim::swimmer::{Pose, Swimmer};
use common::*;
use rand::RngExt;
use std::time::Instant;

/// The wall of these tests: off the origin, so that the shift by `wall.y` is exercised, with
/// the default steric contact (range 0.05 L, cutoff 0.5 L).
const WALL_Y: f64 = 0.7;

fn wall(steric: bool) -> BatchWall {
    BatchWall { wall: PlaneWall { y: WALL_Y }, steric: steric.then(Steric::default) }
}

fn lowest_vertex(sw: &Swimmer, pose: &[f64], theta: &[f64]) -> f64 {
    let pose = Pose { x: pose[0], y: pose[1], heading: pose[2] };
    sw.vertices(pose, theta).iter().map(|p| p[1]).fold(f64::INFINITY, f64::min) - WALL_Y
}

/// `b` random shapes and headings whose lowest vertex lies `lo..hi` above the wall (log-uniform,
/// so that about half of `0.05..2` lies inside the steric cutoff 0.5).
fn near_wall_batch(sw: &Swimmer, b: usize, seed: u64, lo: f64, hi: f64) -> BatchState {
    let mut r = rng(seed);
    let mut state = BatchState::rest(sw, b);
    let n = sw.hinges();
    for i in 0..b {
        let th = random_shape(sw, &mut r, 0.7);
        state.theta[i * n..(i + 1) * n].copy_from_slice(&th);
        let p = random_pose(&mut r);
        let mut pose = [p.x, p.y, p.heading];
        let h = (r.random_range(lo.ln()..hi.ln())).exp();
        pose[1] += h - lowest_vertex(sw, &pose, &th);
        state.pose[3 * i..3 * i + 3].copy_from_slice(&pose);
    }
    state
}

/// Worst errors of one kernel-parity run, relative as in the assertions.
#[derive(Default, Debug)]
struct Worst {
    matrix: f64,
    rhs: f64,
    motion: f64,
    /// The same swimmers' rigid motion without the wall, for comparison.
    free_motion: f64,
}

/// The first solve of a step with the wall and the steric force, swimmer by swimmer: the
/// assembled matrix (free block plus the rotated images), the right-hand side (with the
/// external force and torque in the balance rows) and the rigid motion of the f32 GMRES solve
/// against the CPU's f64 assembly and direct solve.
fn wall_kernel_parity(sw: Swimmer, matrix_free: bool, seed: u64) -> Worst {
    let Some(ctx) = gpu() else { return Worst::default() };
    let b = 8;
    let state = near_wall_batch(&sw, b, seed, 0.05, 2.0);
    let cfg = BatchConfig::new(sw);
    let solve = GpuSolve { tolerance: 1e-6, restart: 30, cycles: 4, matrix_free, ..GpuSolve::default() };
    let mut g = GpuBackend::new(ctx.clone(), cfg, solve, &state).unwrap().with_wall(Some(wall(true))).unwrap();
    let mut r = rng(seed + 1);
    let actions = random_actions(&mut r, b * sw.hinges());
    g.first_solve(&actions).unwrap();
    let mut free = GpuBackend::new(ctx, cfg, solve, &state).unwrap();
    free.first_solve(&actions).unwrap();
    let free_vecs = free.read_buffer(DebugBuffer::Vectors).unwrap();
    let mut free_cpu = Solver::new(sw, &DiscretizationConfig::default(), 1.0).unwrap();
    let l = g.layout();
    let n = l.n;
    let mat = g.read_buffer(DebugBuffer::Matrix).unwrap();
    let vecs = g.read_buffer(DebugBuffer::Vectors).unwrap();
    let flags = g.flags().unwrap();
    let dc = DiscretizationConfig::default();
    let w = wall(true);
    let mut cpu = Solver::new(sw, &dc, 1.0).unwrap().with_wall(w.wall, w.steric).unwrap();
    let mut stepper = null_check_stepper(Solver::new(sw, &dc, 1.0).unwrap(), &cfg);
    let nh = sw.hinges();
    let mut worst = Worst::default();
    let mut pushed = 0;
    for i in 0..b {
        let (pose, theta, rates, null) = cpu_step_of(&sw, &mut stepper, &state, &actions, i, cfg.time.rl_step);
        assert_eq!(flags[FLAGS_LEN as usize * i + FLAG_NULL as usize] == 1, null, "swimmer {i}: null decision");
        assert_eq!(
            flags[FLAGS_LEN as usize * i + FLAG_CONTACT as usize],
            0,
            "swimmer {i}: contact flagged above the wall"
        );
        let input = input(pose, &theta, &rates);
        let (k, rhs) = cpu.assembled_system(&input);
        let (k, rhs) = (k.to_vec(), rhs.to_vec());
        // The right-hand side, balance rows (the steric force and torque) included.
        let grhs = &vecs[i * l.vec_stride()..i * l.vec_stride() + n];
        let rmax = rhs.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-3);
        let rerr = rhs.iter().zip(grhs).map(|(a, &b)| (a - f64::from(b)).abs()).fold(0.0, f64::max) / rmax;
        worst.rhs = worst.rhs.max(rerr);
        assert!(rerr < 5e-5, "swimmer {i}: rhs differs by {rerr:e} of its largest entry {rmax:e}");
        if rhs[n - 3..].iter().any(|&v| v != 0.0) {
            pushed += 1;
        }
        // The stored diagonal (the Jacobi preconditioner) holds the wall's images too.
        worst.matrix = worst.matrix.max(matrix_error(&k, &mat, i, n, matrix_free, n));
        let x = i * l.vec_stride() + l.x()..i * l.vec_stride() + l.x() + n;
        let sol = cpu.solve(&input).unwrap();
        let merr = motion_error(&vecs[x.clone()], pose, &sol.motion);
        worst.motion = worst.motion.max(merr);
        // The free parity test allows 1e-4 of the motion's scale.
        assert!(merr < 1e-4, "swimmer {i}: rigid motion differs by {merr:e} of its scale");
        let free_sol = free_cpu.solve(&input).unwrap();
        worst.free_motion = worst.free_motion.max(motion_error(&free_vecs[x], pose, &free_sol.motion));
    }
    assert!(pushed > 0, "no swimmer within the steric cutoff: the test would not check the force");
    eprintln!(
        "{:?} N={nh} matrix_free={matrix_free}: worst {} {:.2e}, rhs {:.2e}, rigid motion {:.2e} (relative; \
         {:.2e} for the same swimmers without the wall); {pushed}/{b} with a steric force",
        sw.topology(),
        if matrix_free { "diagonal" } else { "matrix" },
        worst.matrix,
        worst.rhs,
        worst.motion,
        worst.free_motion
    );
    worst
}

#[test]
fn wall_kernels_match_the_cpu_chain() {
    wall_kernel_parity(Swimmer::chain(9).unwrap(), false, 101);
}

#[test]
fn wall_kernels_match_the_cpu_ring() {
    wall_kernel_parity(Swimmer::ring(20).unwrap(), false, 201);
}

#[test]
fn matrix_free_wall_kernels_match_the_cpu() {
    wall_kernel_parity(Swimmer::chain(9).unwrap(), true, 301);
    wall_kernel_parity(Swimmer::ring(20).unwrap(), true, 401);
}

/// 20 RL steps of random swimmers starting 0.02..0.3 L above the wall (inside the steric
/// range) under random actions, on both backends with the wall and the steric force.
fn wall_steps(sw: Swimmer, b: usize, steps: usize, seed: u64) {
    let Some(ctx) = gpu() else { return };
    let state = near_wall_batch(&sw, b, seed, 0.02, 0.3);
    let mut cfg = BatchConfig::new(sw);
    cfg.solve = SolveChoice::Direct;
    let w = Some(wall(true));
    let mut cpu = CpuBackend::new(cfg, 2, &state).unwrap().with_wall(w).unwrap();
    let mut g = GpuBackend::new(ctx.clone(), cfg, GpuSolve::default(), &state).unwrap().with_wall(w).unwrap();
    assert_eq!((cpu.wall(), g.wall()), (w, w));
    let mut r = rng(seed + 1);
    let nh = sw.hinges();
    let mut flipped = vec![false; b];
    let mut lowest = f64::INFINITY;
    let mut gpu_time = 0.0;
    let mut all_actions = Vec::new();
    for step in 0..steps {
        let actions = random_actions(&mut r, b * nh);
        let oc = cpu.step(&actions).unwrap();
        let t = Instant::now();
        let og = g.step(&actions).unwrap();
        if step > 0 {
            gpu_time += t.elapsed().as_secs_f64();
        }
        assert!(oc.failures.is_empty(), "step {step}: CPU failures {:?}", oc.failures);
        assert!(og.failures.is_empty(), "step {step}: GPU failures {:?}", og.failures);
        for ((f, c), g) in flipped.iter_mut().zip(&oc.null).zip(&og.null) {
            *f |= c != g;
        }
        for i in 0..b {
            lowest = lowest.min(lowest_vertex(&sw, &oc.pose[3 * i..3 * i + 3], &oc.theta[i * nh..(i + 1) * nh]));
        }
        all_actions.push(actions);
    }
    let (sc, sg) = (cpu.state().unwrap(), g.state().unwrap());
    let (mut worst_pos, mut worst_theta) = (0.0f64, 0.0f64);
    for i in (0..b).filter(|&i| !flipped[i]) {
        for k in 0..3 {
            worst_pos = worst_pos.max((sc.pose[3 * i + k] - sg.pose[3 * i + k]).abs());
        }
        for j in 0..nh {
            worst_theta = worst_theta.max((sc.theta[i * nh + j] - sg.theta[i * nh + j]).abs());
        }
    }
    // The cost of a step with the wall against one without, same batch and actions (printed,
    // not asserted: lavapipe's speed is no measure of a GPU's).
    // The first step of each is left out of the timing (pipeline warm-up); without the wall,
    // 5 steps.
    let mut free = GpuBackend::new(ctx, cfg, GpuSolve::default(), &state).unwrap();
    free.step(&all_actions[0]).unwrap();
    let t = Instant::now();
    for a in &all_actions[1..6] {
        free.step(a).unwrap();
    }
    let free_time = t.elapsed().as_secs_f64() / 5.0;
    let flips = flipped.iter().filter(|&&f| f).count();
    eprintln!(
        "{:?} N={nh}: {steps} steps x {b} swimmers near the wall, lowest vertex {lowest:.3} L above it, worst |d pose| \
         {worst_pos:.2e}, worst |d theta| {worst_theta:.2e}, null-decision flips {flips}; GPU step {:.1} ms with the \
         wall, {:.1} ms without",
        sw.topology(),
        1e3 * gpu_time / (steps - 1) as f64,
        1e3 * free_time
    );
    assert!(lowest > 0.0, "a vertex crossed the wall");
    assert!(flips <= 1, "{flips} swimmers took different null decisions");
    // The free parity tests allow 5e-4 in pose and 1e-4 rad in angles after 200 steps.
    assert!(worst_pos < 5e-4, "trajectories differ by {worst_pos:e} L / rad");
    assert!(worst_theta < 1e-4, "angles differ by {worst_theta:e} rad");
}

#[test]
fn steps_near_the_wall_agree_chain() {
    wall_steps(Swimmer::chain(9).unwrap(), 6, 20, 501);
}

#[test]
fn steps_near_the_wall_agree_ring() {
    wall_steps(Swimmer::ring(20).unwrap(), 4, 20, 601);
}

/// A vertex at or below the wall fails the swimmer on both backends, which leave it where the
/// step began; the others step on.
#[test]
fn a_vertex_at_the_wall_fails_the_swimmer_on_both_backends() {
    let Some(ctx) = gpu() else { return };
    let sw = Swimmer::chain(9).unwrap();
    let mut state = near_wall_batch(&sw, 4, 701, 0.1, 1.0);
    // Swimmer 1 dips 0.01 L below the wall, swimmer 3 touches it (to within what f32 resolves
    // of a height: 1e-5 L below).
    for (i, depth) in [(1, -0.01), (3, -1e-5)] {
        let n = sw.hinges();
        let lo = lowest_vertex(&sw, &state.pose[3 * i..3 * i + 3], &state.theta[i * n..(i + 1) * n]);
        state.pose[3 * i + 1] += depth - lo;
    }
    let cfg = BatchConfig::new(sw);
    for steric in [true, false] {
        let w = Some(wall(steric));
        let mut cpu = CpuBackend::new(cfg, 2, &state).unwrap().with_wall(w).unwrap();
        let mut g = GpuBackend::new(ctx.clone(), cfg, GpuSolve::default(), &state).unwrap().with_wall(w).unwrap();
        let actions = vec![0.2; 4 * sw.hinges()];
        let (oc, og) = (cpu.step(&actions).unwrap(), g.step(&actions).unwrap());
        let after = g.state().unwrap();
        assert_failed_in_contact(&oc, &og, &state, &after, &[1, 3], "wall");
        // The others moved, and the failed ones' warm starts stay numbers: moved above the
        // wall, they step again.
        let mut lifted = after.clone();
        for i in [1, 3] {
            lifted.pose[3 * i + 1] += 0.5;
        }
        g.load(&lifted).unwrap();
        assert!(g.step(&actions).unwrap().failures.is_empty());
    }
}

/// A stroke that would bring a vertex to the wall is refused (the null action, flagged
/// `contact`): the swimmer rests where the step began, on both backends; a swimmer already at
/// the wall is a failure instead (the test above). Without steric contact a straight chain
/// 0.01 L above the wall curling (all hinges -1) reaches it within the step (its lowest vertex
/// would drop ~0.14 L), two 0.5 L up curl either way freely; with the default steric law the
/// first may be held off or refused. Either way no vertex ends at or below the wall.
#[test]
fn a_stroke_into_the_wall_is_refused_on_both_backends() {
    let sw = Swimmer::chain(9).unwrap();
    let n = sw.hinges();
    let mut state = BatchState::rest(&sw, 3);
    for (i, h) in [0.01, 0.5, 0.5].into_iter().enumerate() {
        state.pose[3 * i..3 * i + 3].copy_from_slice(&[1.5 * i as f64, WALL_Y + h, 0.0]);
    }
    let mut actions = vec![-1.0; 3 * n];
    actions[2 * n..].iter_mut().for_each(|a| *a = 1.0);
    let cfg = BatchConfig::new(sw);
    // A refused swimmer keeps its shape; it rests, except that on the CPU the contact force
    // (when there is one) makes it drift off the wall.
    let check = |what: &str, out: &chemoswim::batch::StepOutput, after: &BatchState, refused: bool, drifts: bool| {
        assert!(out.failures.is_empty(), "{what}: {:?}", out.failures);
        assert_eq!(out.contact, vec![refused, false, false], "{what}");
        assert_eq!(out.null, vec![refused, false, false], "{what}");
        let moved = (0..3).map(|k| (after.pose[k] - state.pose[k]).abs()).fold(0.0, f64::max);
        let bent = (after.theta[0] - state.theta[0]).abs();
        if refused {
            assert!(
                (drifts || moved < 1e-6) && bent < 1e-6,
                "{what}: the refused swimmer moved {moved:e} / bent {bent:e}"
            );
        } else {
            assert!(bent > 0.01, "{what}: swimmer 0 did not bend");
        }
        for i in 0..3 {
            assert!((after.theta[i * n] - state.theta[i * n]).abs() > 0.01 || (i == 0 && refused), "{what}: {i}");
            let lo = lowest_vertex(&sw, &after.pose[3 * i..3 * i + 3], &after.theta[i * n..(i + 1) * n]);
            assert!(lo > 0.0, "{what}: swimmer {i} ends {lo:e} above the wall");
        }
    };
    for steric in [false, true] {
        let mut cpu = CpuBackend::new(cfg, 2, &state).unwrap().with_wall(Some(wall(steric))).unwrap();
        let out = cpu.step(&actions).unwrap();
        // With steric contact the stroke may be held off or refused.
        let refused = if steric { out.contact[0] } else { true };
        check(&format!("CPU, steric {steric}"), &out, &cpu.state().unwrap(), refused, steric);
    }
    let Some(ctx) = gpu() else { return };
    let mut g =
        GpuBackend::new(ctx.clone(), cfg, GpuSolve::default(), &state).unwrap().with_wall(Some(wall(false))).unwrap();
    let out = g.step(&actions).unwrap();
    check("GPU, no steric", &out, &g.state().unwrap(), true, false);
    // With steric contact swimmer 0 is held off or refused (f32 may decide otherwise than
    // f64 this close to the wall). Either way no vertex ends in the wall and nothing fails.
    let mut g = GpuBackend::new(ctx, cfg, GpuSolve::default(), &state).unwrap().with_wall(Some(wall(true))).unwrap();
    let out = g.step(&actions).unwrap();
    check("GPU, steric", &out, &g.state().unwrap(), out.contact[0], false);
}

/// Without a wall the kernels run the free path: a backend whose wall was set and removed
/// gives bit for bit what a backend that never had one gives; and a wall 1000 L below gives
/// the free motion to within its O(1/h^2) effect and f32 round-off.
#[test]
fn without_a_wall_the_gpu_is_unchanged() {
    let Some(ctx) = gpu() else { return };
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()] {
        let b = 4;
        let state = near_wall_batch(&sw, b, 801, 0.1, 2.0);
        let cfg = BatchConfig::new(sw);
        let mut r = rng(802);
        let actions: Vec<Vec<f64>> = (0..3).map(|_| random_actions(&mut r, b * sw.hinges())).collect();
        let mut plain = GpuBackend::new(ctx.clone(), cfg, GpuSolve::default(), &state).unwrap();
        let mut toggled = GpuBackend::new(ctx.clone(), cfg, GpuSolve::default(), &state)
            .unwrap()
            .with_wall(Some(wall(true)))
            .unwrap()
            .with_wall(None)
            .unwrap();
        let far = Some(BatchWall { wall: PlaneWall { y: -1e3 }, steric: Some(Steric::default()) });
        let mut distant =
            GpuBackend::new(ctx.clone(), cfg, GpuSolve::default(), &state).unwrap().with_wall(far).unwrap();
        let mut worst = 0.0f64;
        for a in &actions {
            let (op, ot, od) = (plain.step(a).unwrap(), toggled.step(a).unwrap(), distant.step(a).unwrap());
            assert_eq!(op, ot, "{:?}: removing the wall did not restore the free path", sw.topology());
            assert!(od.failures.is_empty());
            for (x, y) in op.pose.iter().zip(&od.pose) {
                worst = worst.max((x - y).abs());
            }
        }
        eprintln!("{:?}: a wall 1000 L below moves the poses by {worst:.2e} in 3 steps", sw.topology());
        assert!(worst < 1e-5, "{worst}");
    }
}

/// A refused stroke on the CPU: the shape holds still while the body drifts rigidly for the
/// step. In a uniform flow of 0.05 away from the wall (no steric force) the force-free body is
/// carried exactly with the flow, 0.05 rl_step up, unbent; without the flow it rests.
#[test]
fn a_refused_stroke_drifts_with_the_flow_on_the_cpu() {
    let sw = Swimmer::chain(9).unwrap();
    let n = sw.hinges();
    let mut state = BatchState::rest(&sw, 2);
    for i in 0..2 {
        state.pose[3 * i..3 * i + 3].copy_from_slice(&[2.0 * i as f64, WALL_Y + 0.01, 0.0]);
    }
    let uy = 0.05;
    state.flow = vec![Some(chemoswim::sim::stokes::flow::FlowConfig::Uniform { ux: 0.0, uy }), None];
    let cfg = BatchConfig::new(sw);
    let mut cpu = CpuBackend::new(cfg, 1, &state).unwrap().with_wall(Some(wall(false))).unwrap();
    let out = cpu.step(&vec![-1.0; 2 * n]).unwrap();
    assert_eq!((out.contact.clone(), out.null.clone()), (vec![true, true], vec![true, true]), "{:?}", out.failures);
    let after = cpu.state().unwrap();
    let rise = after.pose[1] - state.pose[1];
    assert!((rise - uy * cfg.time.rl_step).abs() < 1e-9, "rise {rise} vs {}", uy * cfg.time.rl_step);
    assert!((after.pose[0] - state.pose[0]).abs() < 1e-9 && (after.pose[2] - state.pose[2]).abs() < 1e-9);
    assert!(after.theta.iter().zip(&state.theta).all(|(a, b)| (a - b).abs() < 1e-12), "the shape moved");
    assert!((0..3).all(|k| (after.pose[3 + k] - state.pose[3 + k]).abs() < 1e-12), "the still swimmer moved");
}

/// `null_rule.at_contact = "yield"`: a stroke that would reach the wall is retried at 1/2 and
/// 1/4 of its rates. A straight chain 0.05 L above the wall curling at full rate reaches it;
/// yielding, it bends by a half or a quarter of the full stroke's angle change and stays in
/// the fluid, on the GPU as on the CPU.
#[test]
fn a_yielding_stroke_bends_less_and_stays_in_the_fluid() {
    let sw = Swimmer::chain(9).unwrap();
    let n = sw.hinges();
    let mut state = BatchState::rest(&sw, 1);
    state.pose[1] = WALL_Y + 0.05;
    let mut cfg = BatchConfig::new(sw);
    let mut refuse = CpuBackend::new(cfg, 1, &state).unwrap().with_wall(Some(wall(false))).unwrap();
    assert_eq!(refuse.step(&vec![-1.0; n]).unwrap().null, vec![true]);
    cfg.null_rule.at_contact = chemoswim::sim::dynamics::AtContact::Yield;
    let mut free = CpuBackend::new(cfg, 1, &state).unwrap();
    free.step(&vec![-1.0; n]).unwrap();
    let full = free.state().unwrap().theta[0] - state.theta[0];
    let mut cpu = CpuBackend::new(cfg, 1, &state).unwrap().with_wall(Some(wall(false))).unwrap();
    let out = cpu.step(&vec![-1.0; n]).unwrap();
    let after = cpu.state().unwrap();
    let bent = after.theta[0] - state.theta[0];
    eprintln!("yield: bent {bent:.4} of the full stroke's {full:.4}");
    assert_eq!((out.contact.clone(), out.null.clone()), (vec![true], vec![false]), "{:?}", out.failures);
    assert!([0.5, 0.25].iter().any(|f| (bent - f * full).abs() < 1e-9), "bent {bent} of {full}");
    assert!(lowest_vertex(&sw, &after.pose, &after.theta) > 0.0);
    let Some(ctx) = gpu() else { return };
    let mut g = GpuBackend::new(ctx, cfg, GpuSolve::default(), &state).unwrap().with_wall(Some(wall(false))).unwrap();
    let og = g.step(&vec![-1.0; n]).unwrap();
    assert_eq!((og.contact, og.null), (vec![true], vec![false]), "{:?}", og.failures);
    let on_gpu = g.state().unwrap();
    let gap = on_gpu.theta.iter().zip(&after.theta).map(|(a, b)| (a - b).abs()).fold(0f64, f64::max);
    assert!(gap < 1e-5, "the GPU bent {} where the CPU bent {bent} (gap {gap:e})", on_gpu.theta[0] - state.theta[0]);
}

/// The `yield` contact rule on the GPU: 16 chains lying along the wall 0.01-0.1 L above it,
/// curling towards it at full or 0.6 of the full rate (some reach it, some only at a slower
/// rate, some not at all), 3 steps, the GPU loaded with the CPU's state before each. A stroke
/// refused at the wall is swum again at 1/2, then 1/4 of its rates on both backends: the
/// outcome (advanced, yielded or refused) agrees in >= 90 % of the swimmer-steps, a step's
/// angles within 1e-5 and its pose within 5e-5 where it ends more than 1e-3 L above the wall
/// (one step of f32 against f64), and at least 8 swimmer-steps yielded. A stroke refused even at 1/4 holds its shape on both, but the CPU
/// lets the body drift rigidly under the contact force where the GPU rests, so only its
/// angles are compared.
#[test]
fn the_yield_rule_agrees_near_the_wall() {
    use chemoswim::sim::dynamics::AtContact;
    let Some(ctx) = gpu() else { return };
    let sw = Swimmer::chain(9).unwrap();
    let (b, n) = (16, sw.hinges());
    let mut state = BatchState::rest(&sw, b);
    for i in 0..b {
        state.pose[3 * i] = 3.0 * i as f64;
        state.pose[3 * i + 1] = WALL_Y + 0.01 + 0.09 * (i as f64 / (b - 1) as f64);
    }
    let mut cfg = BatchConfig::new(sw);
    cfg.solve = SolveChoice::Direct;
    cfg.null_rule.at_contact = AtContact::Yield;
    let w = Some(wall(false));
    let mut cpu = CpuBackend::new(cfg, 2, &state).unwrap().with_wall(w).unwrap();
    let mut g = GpuBackend::new(ctx, cfg, GpuSolve::default(), &state).unwrap().with_wall(w).unwrap();
    let actions: Vec<f64> = (0..b * n).map(|k| if (k / n) % 2 == 0 { -1.0 } else { -0.6 }).collect();
    let (mut yielded, mut refused, mut differ, mut compared) = (0usize, 0usize, 0usize, 0usize);
    let (mut worst_pos, mut worst_theta) = (0f64, 0f64);
    let steps = 3;
    for step in 0..steps {
        g.load(&cpu.state().unwrap()).unwrap();
        let (oc, og) = (cpu.step(&actions).unwrap(), g.step(&actions).unwrap());
        assert!(oc.failures.is_empty() && og.failures.is_empty(), "step {step}: {:?} {:?}", oc.failures, og.failures);
        let largest = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0f64, f64::max);
        for i in 0..b {
            if (oc.null[i], oc.contact[i]) != (og.null[i], og.contact[i]) {
                differ += 1;
                continue;
            }
            worst_theta = worst_theta.max(largest(&oc.theta[i * n..(i + 1) * n], &og.theta[i * n..(i + 1) * n]));
            if oc.contact[i] && oc.null[i] {
                refused += 1;
                continue;
            }
            yielded += usize::from(oc.contact[i]);
            // f32 resolves the wall's images to ~1e-3 L of it (the parity tests above start
            // at 0.02 L); chains that end a step nearer are compared in their angles only.
            if lowest_vertex(&sw, &oc.pose[3 * i..3 * i + 3], &oc.theta[i * n..(i + 1) * n]) > 1e-3 {
                compared += 1;
                worst_pos = worst_pos.max(largest(&oc.pose[3 * i..3 * i + 3], &og.pose[3 * i..3 * i + 3]));
            }
        }
    }
    eprintln!(
        "yield: {steps} steps x {b} chains along the wall, yielded {yielded}, refused {refused}, outcomes differing \
         {differ}, largest one-step |d theta| {worst_theta:.2e}, |d pose| {worst_pos:.2e} over the {compared} \
         ending > 1e-3 L above the wall"
    );
    assert!(yielded >= 8 && compared >= 8, "only {yielded} strokes yielded, {compared} compared in pose");
    assert!(differ * 10 <= steps * b, "{differ} of {} outcomes differ", steps * b);
    assert!(worst_pos < 5e-5 && worst_theta < 1e-5, "{worst_pos:e} {worst_theta:e}");
}
