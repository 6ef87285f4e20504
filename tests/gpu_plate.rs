//! The constriction's plate on the GPU backend (f32) against the CPU's f64
//! `Solver::with_obstacle`: the plate's image plane, steric load, assembled system and first
//! solve swimmer by swimmer (chains and a ring near the bump and under the flat plate, with the
//! floor, without it, and with `PlateHydrodynamics::None`), time-stepped runs in the channel,
//! refused strokes into the plate, bodies starting inside it, the obstacle-free path and the
//! channel scenarios on `--backend gpu`.
//! On a machine without any adapter these tests print a skip line; under CI=true a missing
//! adapter is a failure (the software Vulkan driver must be installed).

mod common;
use chemoswim::batch::{Backend, BatchConfig, BatchObstacle, BatchState, BatchWall, CpuBackend, SolveChoice};
use chemoswim::gpu::layout::{FLAG_CONTACT, FLAG_FAILED, FLAG_NULL, FLAGS_LEN};
use chemoswim::gpu::{DebugBuffer, GpuBackend, GpuSolve};
use chemoswim::sim::channel::ChannelGeometry;
use chemoswim::sim::stokes::wall::{PlaneWall, PlateHydrodynamics, PlateObstacle, Steric};
use chemoswim::sim::stokes::{DiscretizationConfig, Solver};
use chemoswim::sim::swimmer::{Pose, Swimmer, Topology};
use common::*;
use rand::RngExt;

/// The channel's floor `y = 0` with the default steric law.
fn floor() -> BatchWall {
    BatchWall { wall: PlaneWall { y: 0.0 }, steric: Some(Steric::default()) }
}

/// The channel plate of the swimmer's constriction config (gap 0.3 for chains, 0.5 for rings).
fn plate_of(sw: &Swimmer) -> PlateObstacle {
    let g = if sw.topology() == Topology::Ring { ChannelGeometry::ring() } else { ChannelGeometry::chain() };
    g.obstacle().unwrap()
}

fn obstacle(sw: &Swimmer, hydrodynamics: PlateHydrodynamics) -> BatchObstacle {
    BatchObstacle { plate: plate_of(sw), steric: Steric::default(), hydrodynamics }
}

fn lab_vertices(sw: &Swimmer, pose: &[f64], theta: &[f64]) -> Vec<[f64; 2]> {
    sw.vertices(Pose { x: pose[0], y: pose[1], heading: pose[2] }, theta)
}

/// The smallest signed plate distance of the vertices and the lowest vertex's height.
fn clearance(sw: &Swimmer, plate: &PlateObstacle, pose: &[f64], theta: &[f64]) -> (f64, f64) {
    plate_clearance(sw, plate, pose, theta)
}

/// `b` random shapes in the channel whose vertex nearest the plate lies `lo..hi` from it
/// (log-uniform) with every vertex at least 0.05 above the floor: the even ones near the bump
/// (centroid at |x| < 1.3, nearly level for a chain, which must fit the gap), the odd ones
/// under the flat plate (centroid at 2 < |x| < 5, any heading).
fn channel_batch(sw: &Swimmer, b: usize, seed: u64, lo: f64, hi: f64) -> BatchState {
    let plate = plate_of(sw);
    let mut r = rng(seed);
    let mut state = BatchState::rest(sw, b);
    let n = sw.hinges();
    let mut i = 0;
    while i < b {
        let th = random_shape(sw, &mut r, 0.7);
        let (xc, heading) = if i % 2 == 0 {
            let tilt = if sw.topology() == Topology::Chain { 0.25 } else { 3.1 };
            let flip = if r.random_range(0.0..1.0) < 0.5 { 0.0 } else { std::f64::consts::PI };
            (r.random_range(-1.3..1.3), flip + r.random_range(-tilt..tilt))
        } else {
            let side = if r.random_range(0.0..1.0) < 0.5 { -1.0 } else { 1.0 };
            (side * r.random_range(2.0..5.0), r.random_range(-3.1..3.1))
        };
        let target = r.random_range(lo.ln()..hi.ln()).exp();
        let Some(pose) = pose_below_plate(sw, &plate, xc, heading, &th, target) else { continue };
        state.theta[i * n..(i + 1) * n].copy_from_slice(&th);
        state.pose[3 * i..3 * i + 3].copy_from_slice(&pose);
        i += 1;
    }
    state
}

/// Worst errors of one kernel-parity run.
#[derive(Default, Debug)]
struct Worst {
    plane: f64,
    matrix: f64,
    rhs: f64,
    motion: f64,
}

/// The first solve of a step in the channel (floor when `with_floor`, plate with
/// `hydrodynamics`), swimmer by swimmer: the image plane (height of vertex 0 above it, normal)
/// and the plate's steric load of the plate kernel, the assembled matrix (or its diagonal), the
/// right-hand side and the rigid motion of the f32 GMRES solve against the CPU's f64 assembly
/// and direct solve.
fn plate_kernel_parity(
    sw: Swimmer,
    matrix_free: bool,
    with_floor: bool,
    hydrodynamics: PlateHydrodynamics,
    seed: u64,
) -> Worst {
    let Some(ctx) = gpu() else { return Worst::default() };
    let b = 8;
    let state = channel_batch(&sw, b, seed, 0.01, 1.0);
    let cfg = BatchConfig::new(sw);
    let solve = GpuSolve { tolerance: 1e-6, restart: 30, cycles: 4, matrix_free, ..GpuSolve::default() };
    let wall = with_floor.then(floor);
    let ob = obstacle(&sw, hydrodynamics);
    let mut g =
        GpuBackend::new(ctx, cfg, solve, &state).unwrap().with_wall(wall).unwrap().with_obstacle(Some(ob)).unwrap();
    assert_eq!((g.wall(), g.obstacle()), (wall, Some(ob)));
    let mut r = rng(seed + 1);
    let actions = random_actions(&mut r, b * sw.hinges());
    g.first_solve(&actions).unwrap();
    let l = g.layout();
    let n = l.n;
    let mat = g.read_buffer(DebugBuffer::Matrix).unwrap();
    let vecs = g.read_buffer(DebugBuffer::Vectors).unwrap();
    let geo = g.read_buffer(DebugBuffer::Geometry).unwrap();
    let flags = g.flags().unwrap();
    let dc = DiscretizationConfig::default();
    let mut cpu = Solver::new(sw, &dc, 1.0).unwrap();
    if let Some(w) = wall {
        cpu = cpu.with_wall(w.wall, w.steric).unwrap();
    }
    let mut cpu = cpu.with_obstacle(ob.plate, ob.steric, hydrodynamics).unwrap();
    let mut stepper = null_check_stepper(Solver::new(sw, &dc, 1.0).unwrap(), &cfg);
    let mut worst = Worst::default();
    let mut pushed = 0;
    for i in 0..b {
        let (pose, theta, rates, null) = cpu_step_of(&sw, &mut stepper, &state, &actions, i, cfg.time.rl_step);
        assert_eq!(flags[FLAGS_LEN as usize * i + FLAG_NULL as usize] == 1, null, "swimmer {i}: null decision");
        assert_eq!(
            flags[FLAGS_LEN as usize * i + FLAG_CONTACT as usize],
            0,
            "swimmer {i}: contact flagged in the fluid"
        );
        let input = input(pose, &theta, &rates);
        let sol = cpu.solve(&input).unwrap();
        let pb = &geo[i * l.geo_stride() + l.plate()..i * l.geo_stride() + l.plate() + 8];
        assert_eq!(pb[7], 0.0, "swimmer {i}: plate contact in the plate block");
        // The image plane: the CPU's lab plane seen from the body frame.
        match sol.plate_plane {
            Some(plane) => {
                assert_eq!(hydrodynamics, PlateHydrodynamics::TangentPlane);
                assert_eq!(pb[3], 1.0, "swimmer {i}: no image plane on the GPU");
                let nl = plane.normal;
                let (c, s) = (pose.heading.cos(), pose.heading.sin());
                let nb = [c * nl[0] + s * nl[1], c * nl[1] - s * nl[0]];
                let h0 = nl[0] * (pose.x - plane.origin[0]) + nl[1] * (pose.y - plane.origin[1]);
                let e = (h0 - f64::from(pb[0]))
                    .abs()
                    .max((nb[0] - f64::from(pb[1])).abs())
                    .max((nb[1] - f64::from(pb[2])).abs());
                worst.plane = worst.plane.max(e);
                // f32 lab positions of a few L (round-off 2e-7) through the nearest point,
                // its bisection and the normal's division by the distance (0.01 L at least).
                assert!(
                    e < 2e-5,
                    "swimmer {i}: image plane differs by {e:e} (h0 {h0} vs {}, n {nb:?} vs {pb:?})",
                    pb[0]
                );
            }
            None => assert_eq!(pb[3], 0.0, "swimmer {i}: an image plane on the GPU only"),
        }
        let (k, rhs) = cpu.assembled_system(&input);
        let (k, rhs) = (k.to_vec(), rhs.to_vec());
        let grhs = &vecs[i * l.vec_stride()..i * l.vec_stride() + n];
        let rmax = rhs.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-3);
        let rerr = rhs.iter().zip(grhs).map(|(a, &b)| (a - f64::from(b)).abs()).fold(0.0, f64::max) / rmax;
        worst.rhs = worst.rhs.max(rerr);
        // As the wall test: f32 of the steric law's exponential and of the normals.
        assert!(rerr < 5e-5, "swimmer {i}: rhs differs by {rerr:e} of its largest entry {rmax:e}");
        if sol.external_force.iter().any(|&v| v != 0.0) {
            pushed += 1;
        }
        worst.matrix = worst.matrix.max(matrix_error(&k, &mat, i, n, matrix_free, 2 * l.nf));
        let x = i * l.vec_stride() + l.x()..i * l.vec_stride() + l.x() + n;
        let merr = motion_error(&vecs[x], pose, &sol.motion);
        worst.motion = worst.motion.max(merr);
        // The free and wall parity tests allow 1e-4 of the motion's scale.
        assert!(merr < 1e-4, "swimmer {i}: rigid motion differs by {merr:e} of its scale");
    }
    assert!(pushed > 0, "no swimmer within the steric cutoff: the test would not check the force");
    eprintln!(
        "{:?} N={} matrix_free={matrix_free} floor={with_floor} {hydrodynamics:?}: worst plane {:.2e}, {} {:.2e}, rhs \
         {:.2e}, rigid motion {:.2e} (relative); {pushed}/{b} with a steric force",
        sw.topology(),
        sw.hinges(),
        worst.plane,
        if matrix_free { "diagonal" } else { "matrix" },
        worst.matrix,
        worst.rhs,
        worst.motion
    );
    worst
}

#[test]
fn plate_kernels_match_the_cpu_chain() {
    plate_kernel_parity(Swimmer::chain(9).unwrap(), false, true, PlateHydrodynamics::TangentPlane, 1101);
}

#[test]
fn plate_kernels_match_the_cpu_ring() {
    plate_kernel_parity(Swimmer::ring(20).unwrap(), false, true, PlateHydrodynamics::TangentPlane, 1201);
}

#[test]
fn matrix_free_plate_kernels_match_the_cpu() {
    plate_kernel_parity(Swimmer::chain(9).unwrap(), true, true, PlateHydrodynamics::TangentPlane, 1301);
    plate_kernel_parity(Swimmer::ring(20).unwrap(), true, true, PlateHydrodynamics::TangentPlane, 1401);
}

/// Contact only, and the plate without the floor (its images alone).
#[test]
fn plate_kernels_match_the_cpu_without_images_or_floor() {
    plate_kernel_parity(Swimmer::chain(9).unwrap(), false, true, PlateHydrodynamics::None, 1501);
    plate_kernel_parity(Swimmer::ring(20).unwrap(), true, true, PlateHydrodynamics::None, 1601);
    plate_kernel_parity(Swimmer::chain(9).unwrap(), false, false, PlateHydrodynamics::TangentPlane, 1701);
}

/// `steps` RL steps of random swimmers starting 0.01..0.15 L from the plate (inside the steric
/// range) under random actions, on both backends with the floor and the plate. A stroke refused
/// for contact rests on the GPU but drifts on the CPU, so swimmers refused on either backend, or
/// that took different null decisions, are left out of the comparison (and counted).
fn plate_steps(sw: Swimmer, b: usize, steps: usize, hydrodynamics: PlateHydrodynamics, seed: u64) {
    let Some(ctx) = gpu() else { return };
    let state = channel_batch(&sw, b, seed, 0.01, 0.15);
    let mut cfg = BatchConfig::new(sw);
    cfg.solve = SolveChoice::Direct;
    let (w, ob) = (Some(floor()), Some(obstacle(&sw, hydrodynamics)));
    let mut cpu = CpuBackend::new(cfg, 2, &state).unwrap().with_wall(w).unwrap();
    cpu.set_obstacle(ob).unwrap();
    let mut g = GpuBackend::new(ctx, cfg, GpuSolve::default(), &state).unwrap().with_wall(w).unwrap();
    g.set_obstacle(ob).unwrap();
    let plate = plate_of(&sw);
    let mut r = rng(seed + 1);
    let nh = sw.hinges();
    let mut left_out = vec![false; b];
    let (mut closest, mut lowest) = (f64::INFINITY, f64::INFINITY);
    let mut refused = 0;
    for step in 0..steps {
        let actions = random_actions(&mut r, b * nh);
        let (oc, og) = (cpu.step(&actions).unwrap(), g.step(&actions).unwrap());
        assert!(oc.failures.is_empty(), "step {step}: CPU failures {:?}", oc.failures);
        assert!(og.failures.is_empty(), "step {step}: GPU failures {:?}", og.failures);
        for (i, out_i) in left_out.iter_mut().enumerate() {
            *out_i |= oc.null[i] != og.null[i] || oc.contact[i] || og.contact[i];
            refused += usize::from(oc.contact[i] || og.contact[i]);
            for out in [&oc, &og] {
                let (d, low) = clearance(&sw, &plate, &out.pose[3 * i..3 * i + 3], &out.theta[i * nh..(i + 1) * nh]);
                (closest, lowest) = (closest.min(d), lowest.min(low));
            }
        }
    }
    let (sc, sg) = (cpu.state().unwrap(), g.state().unwrap());
    let (mut worst_pos, mut worst_theta) = (0.0f64, 0.0f64);
    for i in (0..b).filter(|&i| !left_out[i]) {
        for k in 0..3 {
            worst_pos = worst_pos.max((sc.pose[3 * i + k] - sg.pose[3 * i + k]).abs());
        }
        for j in 0..nh {
            worst_theta = worst_theta.max((sc.theta[i * nh + j] - sg.theta[i * nh + j]).abs());
        }
    }
    let compared = left_out.iter().filter(|&&o| !o).count();
    eprintln!(
        "{:?} N={nh} {hydrodynamics:?}: {steps} steps x {b} swimmers in the channel, closest to the plate {closest:.3} L, \
         lowest vertex {lowest:.3} L; worst |d pose| {worst_pos:.2e}, worst |d theta| {worst_theta:.2e} over {compared} \
         swimmers ({refused} refused swimmer-steps)",
        sw.topology()
    );
    assert!(closest > 0.0 && lowest > 0.0, "a vertex reached the plate or the floor");
    assert!(2 * compared >= b, "only {compared} of {b} swimmers compared");
    // The free and wall parity tests allow 5e-4 in pose and 1e-4 rad in angles.
    assert!(worst_pos < 5e-4, "trajectories differ by {worst_pos:e} L / rad");
    assert!(worst_theta < 1e-4, "angles differ by {worst_theta:e} rad");
}

#[test]
fn steps_in_the_channel_agree_chain() {
    plate_steps(Swimmer::chain(9).unwrap(), 6, 20, PlateHydrodynamics::TangentPlane, 2101);
}

#[test]
fn steps_in_the_channel_agree_ring() {
    plate_steps(Swimmer::ring(20).unwrap(), 4, 20, PlateHydrodynamics::TangentPlane, 2201);
}

#[test]
fn steps_in_the_channel_agree_without_plate_images() {
    plate_steps(Swimmer::chain(9).unwrap(), 6, 20, PlateHydrodynamics::None, 2301);
}

/// A straight chain 0.01 L below the flat plate curling up (all hinges +1) reaches it within
/// the step without steric contact (`alpha1 = 0`): refused on both backends (null, `contact`),
/// and on the GPU the swimmer rests where the step began (its contact flag set); two at
/// mid-channel curl freely. With the default law swimmer 0 is held off or refused; either way
/// no vertex ends in the plate and nothing fails.
#[test]
fn a_stroke_into_the_plate_is_refused() {
    let sw = Swimmer::chain(9).unwrap();
    let n = sw.hinges();
    let plate = plate_of(&sw);
    let mut state = BatchState::rest(&sw, 3);
    for (i, y) in [plate.height - 0.01, 1.0, 1.0].into_iter().enumerate() {
        state.pose[3 * i..3 * i + 3].copy_from_slice(&[2.5 + 1.5 * i as f64, y, 0.0]);
    }
    let mut actions = vec![1.0; 3 * n];
    actions[2 * n..].iter_mut().for_each(|a| *a = -1.0);
    let cfg = BatchConfig::new(sw);
    let check = |what: &str, out: &chemoswim::batch::StepOutput, after: &BatchState, refused: bool, rests: bool| {
        assert!(out.failures.is_empty(), "{what}: {:?}", out.failures);
        assert_eq!(out.contact, vec![refused, false, false], "{what}");
        assert_eq!(out.null, vec![refused, false, false], "{what}");
        let moved = (0..3).map(|k| (after.pose[k] - state.pose[k]).abs()).fold(0.0, f64::max);
        let bent = (after.theta[0] - state.theta[0]).abs();
        if refused {
            assert!(
                (!rests || moved < 1e-6) && bent < 1e-6,
                "{what}: the refused swimmer moved {moved:e} / bent {bent:e}"
            );
        } else {
            assert!(bent > 0.01, "{what}: swimmer 0 did not bend");
        }
        for i in 0..3 {
            let (d, low) = clearance(&sw, &plate, &after.pose[3 * i..3 * i + 3], &after.theta[i * n..(i + 1) * n]);
            assert!(d > 0.0 && low > 0.0, "{what}: swimmer {i} ends {d:e} from the plate");
        }
    };
    let bare =
        BatchObstacle { steric: Steric { alpha1: 0.0, ..Steric::default() }, ..obstacle(&sw, Default::default()) };
    let wall = Some(BatchWall { steric: None, ..floor() });
    let mut c = CpuBackend::new(cfg, 2, &state).unwrap().with_wall(wall).unwrap();
    c.set_obstacle(Some(bare)).unwrap();
    let out = c.step(&actions).unwrap();
    check("CPU, no steric", &out, &c.state().unwrap(), true, false);
    let Some(ctx) = gpu() else { return };
    let mut g = GpuBackend::new(ctx.clone(), cfg, GpuSolve::default(), &state)
        .unwrap()
        .with_wall(wall)
        .unwrap()
        .with_obstacle(Some(bare))
        .unwrap();
    let out = g.step(&actions).unwrap();
    check("GPU, no steric", &out, &g.state().unwrap(), true, true);
    let flags = g.flags().unwrap();
    // Swimmer 0 failed in contact, swimmer 1 did neither.
    let flag = |i: usize, k: u32| flags[FLAGS_LEN as usize * i + k as usize];
    assert_eq!((flag(0, FLAG_FAILED), flag(0, FLAG_CONTACT)), (1, 1), "the GPU's contact flag: {flags:?}");
    assert_eq!((flag(1, FLAG_FAILED), flag(1, FLAG_CONTACT)), (0, 0), "{flags:?}");
    // With the default law (f32 may decide otherwise than f64 this close to the plate).
    let ob = Some(obstacle(&sw, Default::default()));
    let mut g = GpuBackend::new(ctx, cfg, GpuSolve::default(), &state)
        .unwrap()
        .with_wall(Some(floor()))
        .unwrap()
        .with_obstacle(ob)
        .unwrap();
    let out = g.step(&actions).unwrap();
    check("GPU, steric", &out, &g.state().unwrap(), out.contact[0], true);
}

/// A stroke whose last substep alone brings the tip into the plate (no stage's start sees it):
/// refused on both backends as the CPU's end-of-step check does, and on the GPU the swimmer is
/// put back where the step began. The gap is set from free-space runs of the step and of the
/// step less one substep (the hydrodynamics is free space here: plate without images or steric
/// force, no floor), so that the tip ends 0.1 of a substep's rise inside the plate.
#[test]
fn a_stroke_reaching_the_plate_in_its_last_substep_is_refused() {
    let sw = Swimmer::chain(9).unwrap();
    let n = sw.hinges();
    let plate = plate_of(&sw);
    let top = |st: &BatchState| lab_vertices(&sw, &st.pose, &st.theta).iter().map(|p| p[1]).fold(f64::MIN, f64::max);
    let mut state = BatchState::rest(&sw, 1);
    state.pose[0] = 3.0;
    let actions = vec![1.0; n];
    let cfg = BatchConfig::new(sw);
    let rise = |rl_step: f64| {
        let mut cfg = cfg;
        cfg.time.rl_step = rl_step;
        let mut c = CpuBackend::new(cfg, 1, &state).unwrap();
        c.step(&actions).unwrap();
        top(&c.state().unwrap()) - top(&state)
    };
    let dt = cfg.time.substep_for(sw.topology());
    let (full, less) = (rise(cfg.time.rl_step), rise(cfg.time.rl_step - dt));
    assert!(full - less > 1e-3, "the tip rises {full} in the step, {less} one substep before its end");
    let gap = full - 0.1 * (full - less);
    state.pose[1] = plate.height - gap;
    let bare = BatchObstacle {
        steric: Steric { alpha1: 0.0, ..Steric::default() },
        ..obstacle(&sw, PlateHydrodynamics::None)
    };
    let mut c = CpuBackend::new(cfg, 1, &state).unwrap();
    c.set_obstacle(Some(bare)).unwrap();
    let out = c.step(&actions).unwrap();
    assert_eq!((out.null.clone(), out.contact.clone()), (vec![true], vec![true]), "CPU: {:?}", out.failures);
    let Some(ctx) = gpu() else { return };
    // Without the plate the GPU's tip ends inside it.
    let mut free = GpuBackend::new(ctx.clone(), cfg, GpuSolve::default(), &state).unwrap();
    free.step(&actions).unwrap();
    let end = free.state().unwrap();
    assert!(lab_vertices(&sw, &end.pose, &end.theta).iter().any(|&p| plate.contains(p)), "gap {gap}");
    let mut g = GpuBackend::new(ctx, cfg, GpuSolve::default(), &state).unwrap().with_obstacle(Some(bare)).unwrap();
    let out = g.step(&actions).unwrap();
    assert!(out.failures.is_empty(), "{:?}", out.failures);
    assert_eq!((out.null.clone(), out.contact.clone()), (vec![true], vec![true]), "GPU");
    let after = g.state().unwrap();
    assert_eq!((out.pose.clone(), out.theta.clone()), (after.pose.clone(), after.theta.clone()));
    let moved = after.pose.iter().zip(&state.pose).chain(after.theta.iter().zip(&state.theta));
    assert!(moved.map(|(a, b)| (a - b).abs()).fold(0.0, f64::max) < 1e-6, "{after:?}");
    // Put back, it steps on (the same stroke is refused again, nothing fails).
    let out = g.step(&actions).unwrap();
    assert!(out.failures.is_empty() && out.contact[0], "{:?}", out.failures);
    eprintln!("tip rise {full:.4} in the step, {less:.4} one substep before; gap {gap:.4}: refused at the end");
}

/// A body starting with a vertex inside the plate (0.01 L into the flat part, 1e-3 L into the
/// bump's tip) fails on both backends, which leave it where the step began; the others step on,
/// and moved back out the failed ones step again.
#[test]
fn a_body_starting_inside_the_plate_fails() {
    let Some(ctx) = gpu() else { return };
    let sw = Swimmer::chain(9).unwrap();
    let n = sw.hinges();
    let plate = plate_of(&sw);
    let mut state = BatchState::rest(&sw, 4);
    // 0 and 2 mid-channel; 1 tilted up under the flat plate, its tip 0.01 L inside; 3 level
    // under the bump, vertex 5 at the tip (x = 0) 1e-3 L above the lower surface.
    let tilt: f64 = 0.2;
    let tip = plate.height + 0.01 - tilt.sin();
    let poses = [[-4.0, 1.0, 0.0], [3.0, tip, tilt], [4.0, 1.0, 0.0], [-0.5, plate.lower_surface(0.0) + 1e-3, 0.0]];
    for (i, p) in poses.iter().enumerate() {
        state.pose[3 * i..3 * i + 3].copy_from_slice(p);
    }
    for i in [1, 3] {
        let inside = lab_vertices(&sw, &state.pose[3 * i..3 * i + 3], &state.theta[i * n..(i + 1) * n])
            .iter()
            .filter(|&&p| plate.contains(p))
            .count();
        assert_eq!(inside, 1, "swimmer {i}");
    }
    let cfg = BatchConfig::new(sw);
    for hydrodynamics in [PlateHydrodynamics::TangentPlane, PlateHydrodynamics::None] {
        let ob = Some(obstacle(&sw, hydrodynamics));
        let mut c = CpuBackend::new(cfg, 2, &state).unwrap().with_wall(Some(floor())).unwrap();
        c.set_obstacle(ob).unwrap();
        let mut g = GpuBackend::new(ctx.clone(), cfg, GpuSolve::default(), &state)
            .unwrap()
            .with_wall(Some(floor()))
            .unwrap()
            .with_obstacle(ob)
            .unwrap();
        let actions = vec![0.2; 4 * n];
        let (oc, og) = (c.step(&actions).unwrap(), g.step(&actions).unwrap());
        let after = g.state().unwrap();
        assert_failed_in_contact(&oc, &og, &state, &after, &[1, 3], "plate");
        let mut lowered = after.clone();
        lowered.pose[3 + 1] -= 0.3;
        lowered.pose[3 * 3 + 1] -= 0.1;
        g.load(&lowered).unwrap();
        let out = g.step(&actions).unwrap();
        assert!(out.failures.is_empty(), "{hydrodynamics:?}: {:?}", out.failures);
    }
}

/// Without an obstacle the kernels run the plate-free path: a backend whose obstacle was set
/// and removed gives bit for bit what a backend that never had one gives (and reports none).
#[test]
fn without_an_obstacle_the_gpu_is_unchanged() {
    let Some(ctx) = gpu() else { return };
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()] {
        let b = 4;
        let state = channel_batch(&sw, b, 3101, 0.05, 0.5);
        let cfg = BatchConfig::new(sw);
        let mut r = rng(3102);
        let actions: Vec<Vec<f64>> = (0..3).map(|_| random_actions(&mut r, b * sw.hinges())).collect();
        let w = Some(floor());
        let mut plain = GpuBackend::new(ctx.clone(), cfg, GpuSolve::default(), &state).unwrap().with_wall(w).unwrap();
        let mut toggled = GpuBackend::new(ctx.clone(), cfg, GpuSolve::default(), &state)
            .unwrap()
            .with_wall(w)
            .unwrap()
            .with_obstacle(Some(obstacle(&sw, Default::default())))
            .unwrap()
            .with_obstacle(None)
            .unwrap();
        assert_eq!(toggled.obstacle(), None);
        for a in &actions {
            let (op, ot) = (plain.step(a).unwrap(), toggled.step(a).unwrap());
            assert_eq!(op, ot, "{:?}: removing the obstacle did not restore the plate-free path", sw.topology());
        }
    }
}

/// A plate far above (its flat surface 1000 L up) changes the motion by about nothing: the
/// plate kernel's images and load vanish where they should.
#[test]
fn a_distant_plate_changes_nothing_much() {
    let Some(ctx) = gpu() else { return };
    let sw = Swimmer::chain(9).unwrap();
    let b = 4;
    let state = channel_batch(&sw, b, 3201, 0.5, 1.5);
    let cfg = BatchConfig::new(sw);
    let w = Some(floor());
    let far =
        BatchObstacle { plate: PlateObstacle { height: 1e3, ..plate_of(&sw) }, ..obstacle(&sw, Default::default()) };
    let mut plain = GpuBackend::new(ctx.clone(), cfg, GpuSolve::default(), &state).unwrap().with_wall(w).unwrap();
    let mut distant = GpuBackend::new(ctx, cfg, GpuSolve::default(), &state)
        .unwrap()
        .with_wall(w)
        .unwrap()
        .with_obstacle(Some(far))
        .unwrap();
    let mut r = rng(3202);
    let mut worst = 0.0f64;
    for _ in 0..3 {
        let a = random_actions(&mut r, b * sw.hinges());
        let (op, od) = (plain.step(&a).unwrap(), distant.step(&a).unwrap());
        assert!(od.failures.is_empty());
        for (x, y) in op.pose.iter().zip(&od.pose) {
            worst = worst.max((x - y).abs());
        }
    }
    eprintln!("a plate 1000 L up moves the poses by {worst:.2e} in 3 steps");
    assert!(worst < 1e-5, "{worst}");
}

/// The channel scenarios build and step on `--backend gpu`, under `yield` and under hard
/// contact (`constrain`) too.
#[test]
fn channel_scenarios_run_on_the_gpu_backend() {
    let Some(ctx) = gpu() else { return };
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/scenarios/constriction-chain-0.3.toml");
    let mut s = chemoswim::env::Scenario::from_toml(&std::fs::read_to_string(&path).unwrap()).unwrap();
    s.channel.as_mut().unwrap().grid = chemoswim::sim::channel::GridSettings::default().scaled(2.0);
    s.batch = 2;
    let backend = chemoswim::env::EnvBackend::Gpu(ctx, GpuSolve::default());
    let mut env = s.build(&backend).unwrap();
    let n = s.swimmer.hinges;
    let out = env.step(&vec![0.0; 2 * n]).unwrap();
    assert!(out.failures.is_empty(), "{:?}", out.failures);
    let c = out.info[0].centroid;
    assert!((c[0] + 3.0).abs() < 0.05 && (c[1] - 1.0).abs() < 0.05, "centroid {c:?}");
    s.null_rule.at_contact = chemoswim::sim::dynamics::AtContact::Yield;
    s.build(&backend).unwrap();
    s.null_rule.at_contact = chemoswim::sim::dynamics::AtContact::Constrain;
    let mut env = s.build(&backend).unwrap();
    let out = env.step(&vec![0.0; 2 * n]).unwrap();
    assert!(out.failures.is_empty(), "{:?}", out.failures);
}
