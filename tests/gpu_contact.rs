//! Hard contact (`null_rule.at_contact = "constrain"`, and `comply` on top of it) on the GPU backend (f32, `contact.wgsl`)
//! against the CPU's f64 `Solver::constrain_contacts`: the first solve of a step swimmer by
//! swimmer (chains and rings pressed on the floor, and in the channel against the plate), the
//! verdicts (held out, or refused as wedged or as needing more than the force limit), stepped
//! runs near the walls (under `comply` too), and a chain pressed on the floor by a flow without
//! any steric force.
//! On a machine without any adapter these tests print a skip line; under CI=true a missing
//! adapter is a failure (the software Vulkan driver must be installed).

mod common;
use chemoswim::batch::{
    Backend, BatchConfig, BatchObstacle, BatchState, BatchWall, CpuBackend, SolveChoice, StepOutput,
};
use chemoswim::gpu::layout::{FLAG_CONTACT, FLAG_NULL, FLAGS_LEN};
use chemoswim::gpu::{DebugBuffer, GpuBackend, GpuSolve};
use chemoswim::sim::channel::ChannelGeometry;
use chemoswim::sim::dynamics::{AtContact, NullRule};
use chemoswim::sim::stokes::solver::HardContact;
use chemoswim::sim::stokes::wall::{PlaneWall, PlateHydrodynamics, PlateObstacle, Steric};
use chemoswim::sim::stokes::{DiscretizationConfig, Solver};
use chemoswim::sim::swimmer::{Pose, Swimmer, Topology};
use common::*;
use rand::RngExt;

/// The floor `y = 0` with the default steric law (or none).
fn floor(steric: bool) -> BatchWall {
    BatchWall { wall: PlaneWall { y: 0.0 }, steric: steric.then(Steric::default) }
}

/// The plate of the swimmer's constriction (gap 0.3 for chains, 0.5 for rings).
fn plate_of(sw: &Swimmer) -> PlateObstacle {
    let g = if sw.topology() == Topology::Ring { ChannelGeometry::ring() } else { ChannelGeometry::chain() };
    g.obstacle().unwrap()
}

/// The plate with its image plane and no steric force (`alpha1 = 0`): a steric force this
/// close to a wall pushes the body off harder than any stroke, leaving the contact forces
/// nothing to do.
fn obstacle(sw: &Swimmer) -> BatchObstacle {
    let steric = Steric { alpha1: 0.0, ..Steric::default() };
    BatchObstacle { plate: plate_of(sw), steric, hydrodynamics: PlateHydrodynamics::TangentPlane }
}

/// The hard contact rule with the force limit `max_force` (reach: the default 0.02).
fn constrain(max_force: f64) -> NullRule {
    NullRule { at_contact: AtContact::Constrain, contact_force: Some(max_force), ..NullRule::default() }
}

fn pose_of(p: &[f64]) -> Pose {
    Pose { x: p[0], y: p[1], heading: p[2] }
}

/// The lowest vertex's height above the floor and the smallest signed distance to the plate.
fn clearance(sw: &Swimmer, plate: Option<&PlateObstacle>, pose: &[f64], theta: &[f64]) -> (f64, f64) {
    match plate {
        Some(pl) => {
            let (d, low) = plate_clearance(sw, pl, pose, theta);
            (low, d)
        }
        None => {
            let low = sw.vertices(pose_of(pose), theta).iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
            (low, f64::INFINITY)
        }
    }
}

/// `b` random shapes and poses with their lowest vertex `lo..hi` above the floor (log-uniform),
/// or (`under_plate`) their vertex nearest the plate `lo..hi` below it with every vertex at
/// least 0.05 above the floor: the even ones under the bump's flank, the odd ones under the
/// flat plate.
fn pressed_batch(sw: &Swimmer, b: usize, seed: u64, lo: f64, hi: f64, under_plate: bool) -> BatchState {
    let mut r = rng(seed);
    let mut state = BatchState::rest(sw, b);
    let n = sw.shape_len();
    let plate = plate_of(sw);
    let mut i = 0;
    while i < b {
        let th = random_shape(sw, &mut r, 0.7);
        let target = r.random_range(lo.ln()..hi.ln()).exp();
        let heading = r.random_range(-3.1..3.1);
        let pose = if under_plate {
            let side = if r.random_range(0.0..1.0) < 0.5 { -1.0 } else { 1.0 };
            let xc = if i % 2 == 0 { side * r.random_range(0.9..1.6) } else { side * r.random_range(2.0..5.0) };
            let Some(pose) = pose_below_plate(sw, &plate, xc, heading, &th, target) else { continue };
            pose
        } else {
            let p = random_pose(&mut r);
            let mut pose = [p.x, p.y, heading];
            pose[1] += target - clearance(sw, None, &pose, &th).0;
            pose
        };
        state.theta[i * n..(i + 1) * n].copy_from_slice(&th);
        state.pose[3 * i..3 * i + 3].copy_from_slice(&pose);
        i += 1;
    }
    state
}

/// What one kernel-parity run saw.
#[derive(Default, Debug)]
struct Tally {
    /// Swimmers whose motion the contact forces changed on the CPU.
    held: usize,
    /// Swimmers whose solve the CPU refused (wedged or beyond the force limit).
    refused: usize,
    /// Verdicts (held out or refused) that differ.
    differ: usize,
    /// Worst rigid motion error of the swimmers both kept, relative to its scale.
    motion: f64,
}

/// The first solve of a step under hard contact with force limit `max_force`, swimmer by
/// swimmer, on `b` swimmers pressed on the floor (or the plate), no steric force: the GPU's rigid motion (after
/// its contact forces) against the CPU's f64 direct solve with `Solver::set_hard_contact`, and
/// the verdict: the GPU flags contact exactly where the CPU refuses the solve. Null steps are
/// solved without contact forces on both (a resting body is held by the walls).
fn contact_kernel_parity(sw: Swimmer, under_plate: bool, matrix_free: bool, max_force: f64, seed: u64) -> Tally {
    let Some(ctx) = gpu() else { return Tally::default() };
    let b = 16;
    let state = pressed_batch(&sw, b, seed, 0.002, 0.015, under_plate);
    let mut cfg = BatchConfig::new(sw);
    cfg.null_rule = constrain(max_force);
    let solve = GpuSolve { tolerance: 1e-6, restart: 30, cycles: 4, matrix_free, ..GpuSolve::default() };
    let ob = under_plate.then(|| obstacle(&sw));
    let mut g = GpuBackend::new(ctx, cfg, solve, &state).unwrap().with_wall(Some(floor(false))).unwrap();
    g.set_obstacle(ob).unwrap();
    let mut r = rng(seed + 1);
    let actions = random_actions(&mut r, b * sw.shape_len());
    g.first_solve(&actions).unwrap();
    let l = g.layout();
    assert!(l.hard_contact);
    let n = l.n;
    let vecs = g.read_buffer(DebugBuffer::Vectors).unwrap();
    let flags = g.flags().unwrap();
    let dc = DiscretizationConfig::default();
    let solver = || {
        let w = floor(false);
        let s = Solver::new(sw, &dc, 1.0).unwrap().with_wall(w.wall, w.steric).unwrap();
        match ob {
            Some(o) => s.with_obstacle(o.plate, o.steric, o.hydrodynamics).unwrap(),
            None => s,
        }
    };
    let (mut free, mut hard) = (solver(), solver());
    hard.set_hard_contact(Some(HardContact { reach: 0.02, max_force, compliance: None })).unwrap();
    let mut stepper = null_check_stepper(Solver::new(sw, &dc, 1.0).unwrap(), &cfg);
    let mut tally = Tally::default();
    for i in 0..b {
        let (pose, theta, rates, null) = cpu_step_of(&sw, &mut stepper, &state, &actions, i, cfg.time.rl_step);
        let flag = |f: u32| flags[FLAGS_LEN as usize * i + f as usize];
        assert_eq!(flag(FLAG_NULL) == 1, null, "swimmer {i}: null decision");
        let input = input(pose, &theta, &rates);
        let without = free.solve(&input).unwrap();
        let x = &vecs[i * l.vec_stride() + l.x()..i * l.vec_stride() + l.x() + n];
        if null {
            assert_eq!(flag(FLAG_CONTACT), 0, "swimmer {i}: a null step meets no contact forces");
            tally.motion = tally.motion.max(motion_error(x, pose, &without.motion));
            continue;
        }
        match hard.solve(&input) {
            Ok(sol) => {
                tally.held += usize::from(sol.motion != without.motion);
                if flag(FLAG_CONTACT) == 1 {
                    eprintln!("swimmer {i}: refused on the GPU only");
                    tally.differ += 1;
                    continue;
                }
                let e = motion_error(x, pose, &sol.motion);
                tally.motion = tally.motion.max(e);
                // The wall parity tests allow 1e-4 of the motion's scale; the contact forces
                // come from three more f32 solves (the mobility) at the same tolerance.
                assert!(e < 1e-4, "swimmer {i}: rigid motion differs by {e:e} of its scale");
            }
            Err(chemoswim::Error::Contact(why)) => {
                tally.refused += 1;
                if flag(FLAG_CONTACT) == 0 {
                    eprintln!("swimmer {i}: refused on the CPU only ({why})");
                    tally.differ += 1;
                }
            }
            Err(e) => panic!("swimmer {i}: {e}"),
        }
    }
    eprintln!(
        "{:?} N={} under_plate={under_plate} matrix_free={matrix_free} force limit {max_force}: {} of {b} held out by \
         contact forces, {} refused, {} verdicts differ; worst rigid motion {:.2e} of its scale",
        sw.topology(),
        sw.hinges(),
        tally.held,
        tally.refused,
        tally.differ,
        tally.motion
    );
    tally
}

#[test]
fn hard_contact_kernels_match_the_cpu_on_the_floor() {
    let mut held = 0;
    for (sw, seed) in [(Swimmer::chain(9).unwrap(), 11), (Swimmer::ring(20).unwrap(), 21)] {
        let t = contact_kernel_parity(sw, false, false, 1e3, seed);
        assert_eq!(t.differ, 0, "{t:?}");
        held += t.held;
    }
    // The test checks the contact forces only where there are some.
    assert!(held >= 8, "only {held} swimmers met a contact force");
}

#[test]
fn hard_contact_kernels_match_the_cpu_under_the_plate() {
    let mut held = 0;
    for (sw, seed) in [(Swimmer::chain(9).unwrap(), 31), (Swimmer::ring(20).unwrap(), 41)] {
        let t = contact_kernel_parity(sw, true, false, 1e3, seed);
        assert_eq!(t.differ, 0, "{t:?}");
        held += t.held;
    }
    assert!(held >= 8, "only {held} swimmers met a contact force");
}

#[test]
fn matrix_free_hard_contact_matches_the_cpu() {
    let t = contact_kernel_parity(Swimmer::chain(9).unwrap(), false, true, 1e3, 51);
    assert!(t.differ == 0 && t.held >= 3, "{t:?}");
}

/// A force limit of 0.02 per vertex refuses some strokes and holds others, with the same
/// verdict on both backends (a swimmer whose largest force lies within f32 round-off of the
/// limit could part: at most one of 32).
#[test]
fn the_force_limit_refuses_the_same_strokes() {
    let (mut refused, mut held, mut differ) = (0, 0, 0);
    for (sw, seed) in [(Swimmer::chain(9).unwrap(), 61), (Swimmer::ring(20).unwrap(), 71)] {
        let t = contact_kernel_parity(sw, false, false, 0.02, seed);
        (refused, held, differ) = (refused + t.refused, held + t.held, differ + t.differ);
    }
    assert!(refused >= 2 && held >= 2, "refused {refused}, held {held}: the limit decided too little");
    assert!(differ <= 1, "{differ} verdicts differ");
}

/// A chain standing across a flat channel, slightly bent, its tips 0.005 from the floor and
/// from the plate: straightening drives both tips into their walls and no rigid motion stops
/// both, so the stroke is refused (null, `contact`) on both backends and the GPU's swimmer
/// rests where it began; bending further is free on both, and they agree.
#[test]
fn a_stroke_that_wedges_the_body_is_refused_on_both_backends() {
    let Some(ctx) = gpu() else { return };
    let (sw, theta, pose, plate) = chain_across_a_channel();
    let ob = BatchObstacle { plate, steric: Steric::default(), hydrodynamics: PlateHydrodynamics::TangentPlane };
    let mut state = BatchState::rest(&sw, 1);
    state.pose.copy_from_slice(&[pose.x, pose.y, pose.heading]);
    state.theta.copy_from_slice(&theta);
    let mut cfg = BatchConfig::new(sw);
    cfg.null_rule = constrain(1e3);
    for (action, wedged) in [(-0.5, true), (0.5, false)] {
        let mut cpu = CpuBackend::new(cfg, 1, &state).unwrap().with_wall(Some(floor(true))).unwrap();
        cpu.set_obstacle(Some(ob)).unwrap();
        let mut g = GpuBackend::new(ctx.clone(), cfg, GpuSolve::default(), &state)
            .unwrap()
            .with_wall(Some(floor(true)))
            .unwrap();
        g.set_obstacle(Some(ob)).unwrap();
        let actions = vec![action; 9];
        let (oc, og) = (cpu.step(&actions).unwrap(), g.step(&actions).unwrap());
        assert!(oc.failures.is_empty() && og.failures.is_empty(), "{:?} {:?}", oc.failures, og.failures);
        assert_eq!((oc.null[0], oc.contact[0]), (wedged, wedged), "CPU, action {action}");
        assert_eq!((og.null[0], og.contact[0]), (wedged, wedged), "GPU, action {action}");
        let (sc, sg) = (cpu.state().unwrap(), g.state().unwrap());
        let gap = sc.theta.iter().zip(&sg.theta).chain(sc.pose.iter().zip(&sg.pose));
        let gap = gap.map(|(a, b)| (a - b).abs()).fold(0.0f64, f64::max);
        if wedged {
            assert!(sg.theta.iter().zip(&theta).all(|(a, b)| (a - b).abs() < 1e-6), "the GPU's wedged shape moved");
        } else {
            assert!(gap < 1e-4, "bending: the backends differ by {gap:e}");
        }
        eprintln!("action {action}: wedged {wedged} on both, backends apart by {gap:.2e}");
    }
}

/// The batch of `b` swimmers pressed on the floor (or under the plate, no steric force) of
/// `pressed_batch`, and three backends holding it with the floor (and the plate): the CPU
/// under `rule`, the CPU under `reference` (what the rule is compared against) and the GPU
/// under `rule`.
fn pressed_backends(
    sw: Swimmer,
    b: usize,
    seed: u64,
    under_plate: bool,
    rule: NullRule,
    reference: NullRule,
) -> Option<(CpuBackend, CpuBackend, GpuBackend)> {
    let ctx = gpu()?;
    let state = pressed_batch(&sw, b, seed, 0.003, 0.02, under_plate);
    let mut cfg = BatchConfig::new(sw);
    cfg.solve = SolveChoice::Direct;
    let (w, ob) = (Some(floor(false)), under_plate.then(|| obstacle(&sw)));
    let backend = |null_rule| {
        let mut c = CpuBackend::new(BatchConfig { null_rule, ..cfg }, 2, &state).unwrap().with_wall(w).unwrap();
        c.set_obstacle(ob).unwrap();
        c
    };
    let (cpu, other) = (backend(rule), backend(reference));
    let mut g = GpuBackend::new(ctx, BatchConfig { null_rule: rule, ..cfg }, GpuSolve::default(), &state)
        .unwrap()
        .with_wall(w)
        .unwrap();
    g.set_obstacle(ob).unwrap();
    Some((cpu, other, g))
}

/// One step of `actions` on the three backends of [`pressed_backends`], asserting that neither
/// the CPU under test nor the GPU failed a swimmer; their outputs.
fn step_without_failures(
    cpu: &mut CpuBackend,
    reference: &mut CpuBackend,
    g: &mut GpuBackend,
    actions: &[f64],
    step: usize,
) -> (StepOutput, StepOutput) {
    let (oc, og) = (cpu.step(actions).unwrap(), g.step(actions).unwrap());
    reference.step(actions).unwrap();
    assert!(oc.failures.is_empty(), "step {step}: CPU failures {:?}", oc.failures);
    assert!(og.failures.is_empty(), "step {step}: GPU failures {:?}", og.failures);
    (oc, og)
}

/// Over the swimmers not `left_out`: the largest pose and angle differences between the CPU's
/// and the GPU's states `sc`, `sg`, and how many end more than 1e-3 from the reference state
/// `sr` (what the rule under test changed).
fn state_differences(
    sc: &BatchState,
    sg: &BatchState,
    sr: &BatchState,
    n: usize,
    left_out: &[bool],
) -> (f64, f64, usize) {
    let (mut worst_pos, mut worst_theta, mut changed) = (0.0f64, 0.0f64, 0);
    for i in (0..left_out.len()).filter(|&i| !left_out[i]) {
        let mut by_rule = 0.0f64;
        for k in 0..3 {
            worst_pos = worst_pos.max((sc.pose[3 * i + k] - sg.pose[3 * i + k]).abs());
            by_rule = by_rule.max((sc.pose[3 * i + k] - sr.pose[3 * i + k]).abs());
        }
        for j in 0..n {
            worst_theta = worst_theta.max((sc.theta[i * n + j] - sg.theta[i * n + j]).abs());
            by_rule = by_rule.max((sc.theta[i * n + j] - sr.theta[i * n + j]).abs());
        }
        changed += usize::from(by_rule > 1e-3);
    }
    (worst_pos, worst_theta, changed)
}

/// `steps` RL steps under hard contact of `b` swimmers pressed on the floor (or in the channel
/// against the plate; no steric force) under random actions, on both backends. Refused strokes rest on the GPU
/// and drift on the CPU, so swimmers refused on either backend, or with different null
/// decisions, are left out of the comparison (counted). A CPU run under `refuse` shows that the
/// hard contact changed the trajectories being compared.
fn contact_steps(sw: Swimmer, b: usize, steps: usize, under_plate: bool, seed: u64) {
    let Some((mut cpu, mut plain, mut g)) =
        pressed_backends(sw, b, seed, under_plate, constrain(1e3), NullRule::default())
    else {
        return;
    };
    let plate = plate_of(&sw);
    let plate = under_plate.then_some(&plate);
    let mut r = rng(seed + 1);
    let n = sw.shape_len();
    let mut left_out = vec![false; b];
    let (mut closest, mut refused) = (f64::INFINITY, 0);
    for step in 0..steps {
        let (oc, og) = step_without_failures(&mut cpu, &mut plain, &mut g, &random_actions(&mut r, b * n), step);
        for (i, out_i) in left_out.iter_mut().enumerate() {
            *out_i |= oc.null[i] != og.null[i] || oc.contact[i] || og.contact[i];
            refused += usize::from(oc.contact[i] || og.contact[i]);
            for out in [&oc, &og] {
                let (low, d) = clearance(&sw, plate, &out.pose[3 * i..3 * i + 3], &out.theta[i * n..(i + 1) * n]);
                closest = closest.min(low).min(d);
            }
        }
    }
    let (sc, sg, sp) = (cpu.state().unwrap(), g.state().unwrap(), plain.state().unwrap());
    let (worst_pos, worst_theta, changed) = state_differences(&sc, &sg, &sp, n, &left_out);
    let compared = left_out.iter().filter(|&&o| !o).count();
    eprintln!(
        "{:?} N={} under_plate={under_plate}: {steps} steps x {b} swimmers under hard contact, closest to a wall \
         {closest:.4} L; worst |d pose| {worst_pos:.2e}, worst |d theta| {worst_theta:.2e} over {compared} swimmers \
         ({changed} of them moved > 1e-3 otherwise under `refuse`; {refused} refused swimmer-steps)",
        sw.topology(),
        sw.hinges()
    );
    assert!(closest > 0.0, "a vertex reached a wall");
    assert!(2 * compared >= b, "only {compared} of {b} swimmers compared");
    assert!(changed > 0, "the hard contact changed none of the compared trajectories");
    // The wall and plate parity tests allow 5e-4 in pose and 1e-4 rad in angles.
    assert!(worst_pos < 5e-4, "trajectories differ by {worst_pos:e} L / rad");
    assert!(worst_theta < 1e-4, "angles differ by {worst_theta:e} rad");
}

#[test]
fn steps_under_hard_contact_agree_on_the_floor() {
    contact_steps(Swimmer::chain(9).unwrap(), 8, 12, false, 81);
}

#[test]
fn steps_under_hard_contact_agree_in_the_channel() {
    contact_steps(Swimmer::ring(20).unwrap(), 4, 8, true, 91);
}

/// A chain swimming a travelling wave (the actions of a fixed stroke) pressed on the floor by a
/// flow 0.3 towards it, with no steric force and a force limit of 10: under hard contact it
/// strokes on for 10 time units with every vertex above the floor on both backends (the CPU's
/// `with_hard_contact_alone_a_swimmer_driven_into_the_wall_never_crosses_it` shows it crossing
/// without a contact model), pressed within 0.03 of the floor at the end, and the two
/// backends' paths within 2e-3 of each other.
#[test]
fn a_chain_pressed_on_the_floor_by_a_flow_strokes_on() {
    let Some(ctx) = gpu() else { return };
    let sw = Swimmer::chain(9).unwrap();
    let n = sw.hinges();
    let mut state = BatchState::rest(&sw, 1);
    state.pose.copy_from_slice(&[0.0, 0.3, std::f64::consts::FRAC_PI_4]);
    state.flow = vec![Some(chemoswim::sim::stokes::flow::FlowConfig::Uniform { ux: 0.0, uy: -0.3 })];
    let mut cfg = BatchConfig::new(sw);
    cfg.null_rule = constrain(10.0);
    let w = Some(floor(false));
    let mut cpu = CpuBackend::new(cfg, 1, &state).unwrap().with_wall(w).unwrap();
    let mut g = GpuBackend::new(ctx, cfg, GpuSolve::default(), &state).unwrap().with_wall(w).unwrap();
    let steps = (10.0 / cfg.time.rl_step).round() as usize;
    let (mut lowest, mut gap, mut refused) = (f64::INFINITY, 0.0f64, 0);
    for step in 0..steps {
        let t = step as f64 * cfg.time.rl_step;
        let actions: Vec<f64> = (0..n).map(|j| (2.0 * t - j as f64).sin()).collect();
        let (oc, og) = (cpu.step(&actions).unwrap(), g.step(&actions).unwrap());
        assert!(oc.failures.is_empty() && og.failures.is_empty(), "step {step}: {:?} {:?}", oc.failures, og.failures);
        refused += usize::from(oc.contact[0]) + usize::from(og.contact[0]);
        for out in [&oc, &og] {
            lowest = lowest.min(clearance(&sw, None, &out.pose, &out.theta).0);
        }
        gap = gap.max((0..2).map(|k| (oc.pose[k] - og.pose[k]).abs()).fold(0.0, f64::max));
    }
    let (sc, sg) = (cpu.state().unwrap(), g.state().unwrap());
    let end = [clearance(&sw, None, &sc.pose, &sc.theta).0, clearance(&sw, None, &sg.pose, &sg.theta).0];
    eprintln!(
        "pressed by a flow 0.3 for {steps} steps: lowest vertex {lowest:.4} L, at the end {end:?}; paths apart by \
         {gap:.2e}; {refused} refused strokes"
    );
    assert!(lowest > 0.0, "a vertex crossed the floor");
    assert!(end.iter().all(|&h| h < 0.03), "the flow did not press the chain on the floor: {end:?}");
    assert!(gap < 2e-3, "the backends' paths differ by {gap:e}");
}

/// The compliant contact (`comply`) on the GPU: the kernels step under hard contact and the
/// swimmers a wall pushed are stepped again by the CPU's stepper in f64 (whose hinges yield to
/// the wall), so chains pressed on the floor (no steric force) under random strokes follow the
/// CPU backend's `comply` run: every null decision alike, poses within 5e-4 and angles within
/// 1e-4 (the other wall tests' tolerances) after `steps` steps. A CPU run under `constrain` shows
/// that the hinges' yield changed the trajectories compared, and the GPU's count of swimmer-steps
/// stepped again that the CPU did take part.
fn compliant_steps(sw: Swimmer, b: usize, steps: usize, under_plate: bool, seed: u64) {
    let comply = NullRule { at_contact: AtContact::Comply, ..constrain(1e3) };
    let Some((mut cpu, mut hard, mut g)) = pressed_backends(sw, b, seed, under_plate, comply, constrain(1e3)) else {
        return;
    };
    let mut r = rng(seed + 1);
    let n = sw.shape_len();
    let (mut left_out, mut nulls) = (vec![false; b], 0);
    for step in 0..steps {
        let (oc, og) = step_without_failures(&mut cpu, &mut hard, &mut g, &random_actions(&mut r, b * n), step);
        for (i, out_i) in left_out.iter_mut().enumerate() {
            *out_i |= oc.null[i] != og.null[i];
            nulls += usize::from(oc.null[i]);
        }
    }
    let (sc, sg, sh) = (cpu.state().unwrap(), g.state().unwrap(), hard.state().unwrap());
    let (worst_pos, worst_theta, changed) = state_differences(&sc, &sg, &sh, n, &left_out);
    let compared = left_out.iter().filter(|&&o| !o).count();
    eprintln!(
        "{:?} N={} under_plate={under_plate}: {steps} steps x {b} swimmers under `comply`: {} swimmer-steps \
         stepped again on the CPU, {nulls} null; worst |d pose| {worst_pos:.2e}, worst |d theta| {worst_theta:.2e} \
         over {compared} swimmers ({changed} of them moved > 1e-3 otherwise under `constrain`)",
        sw.topology(),
        sw.hinges(),
        g.refereed()
    );
    assert_eq!(compared, b, "null decisions differ for {} swimmers", b - compared);
    assert!(g.refereed() > 0, "no swimmer was stepped again on the CPU");
    assert!(changed > 0, "the hinges' yield changed none of the compared trajectories");
    assert!(worst_pos < 5e-4, "trajectories differ by {worst_pos:e} L / rad");
    assert!(worst_theta < 1e-4, "angles differ by {worst_theta:e} rad");
}

#[test]
fn steps_under_compliant_contact_agree_on_the_floor() {
    compliant_steps(Swimmer::chain(9).unwrap(), 8, 12, false, 81);
}

#[test]
fn steps_under_compliant_contact_agree_in_the_channel() {
    compliant_steps(Swimmer::ring(20).unwrap(), 4, 8, true, 91);
}
