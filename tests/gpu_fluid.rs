//! Swimmers in one fluid on the GPU backend (f32, block-Jacobi sweeps of `couple.wgsl`)
//! against the CPU's coupled f64 solve (`SharedFluid`, one LU of the group's system): stepped
//! groups in free space, above the floor, between the floor and the plate and in a Brinkman
//! medium, bodies that meet (stepped
//! again on the CPU), shards that keep a fluid whole, and what stays refused.
//! On a machine without any adapter these tests print a skip line; under CI=true a missing
//! adapter is a failure (the software Vulkan driver must be installed).

mod common;
use chemoswim::batch::{Backend, BatchConfig, BatchObstacle, BatchState, BatchWall, CpuBackend, SolveChoice};
use chemoswim::gpu::{GpuBackend, GpuSolve};
use chemoswim::sim::stokes::Medium;
use chemoswim::sim::stokes::wall::{PlaneWall, PlateHydrodynamics, PlateObstacle, Steric};
use chemoswim::sim::swimmer::{Extension, Swimmer};
use common::*;
use rand::RngExt;

/// `fluids` fluids of `k` N = 9 chains each, side by side along +x with their axes `gap`
/// apart, slightly bent and shifted at random; the fluids 4 L apart.
fn side_by_side(sw: &Swimmer, fluids: usize, k: usize, gap: f64, seed: u64) -> BatchState {
    let mut r = rng(seed);
    let b = fluids * k;
    let mut state = BatchState::rest(sw, b);
    let n = sw.shape_len();
    for i in 0..b {
        let th = random_shape(sw, &mut r, 0.1);
        state.theta[i * n..(i + 1) * n].copy_from_slice(&th);
        let (f, m) = (i / k, i % k);
        let x = 4.0 * f as f64 + r.random_range(-0.1..0.1);
        let y = gap * m as f64 + r.random_range(-0.02..0.02);
        state.pose[3 * i..3 * i + 3].copy_from_slice(&[x, y, r.random_range(-0.1..0.1)]);
    }
    state
}

/// A chain's batch config in fluids of `k`, the CPU's direct solve.
fn in_fluids(sw: Swimmer, k: usize) -> BatchConfig {
    let mut cfg = BatchConfig::new(sw);
    cfg.solve = SolveChoice::Direct;
    cfg.shared_fluid = Some(k);
    cfg
}

/// Largest differences over a run: pose, angle, mean vertex pressure (relative to the largest
/// pressure of the step), and the largest pose difference from the same run with every
/// swimmer alone (what the coupling changed).
#[derive(Debug, Default)]
struct Gaps {
    pose: f64,
    theta: f64,
    pressure: f64,
    coupling: f64,
}

/// `steps` RL steps of random actions on the CPU (in fluids), the GPU (in fluids) and the CPU
/// with every swimmer alone; no failures allowed.
fn run(
    cfg: BatchConfig,
    state: &BatchState,
    walls: (Option<BatchWall>, Option<BatchObstacle>),
    steps: usize,
    seed: u64,
) -> Option<(Gaps, u64)> {
    let ctx = gpu()?;
    let (wall, obstacle) = walls;
    let mut cpu = CpuBackend::new(cfg, 2, state).unwrap().with_wall(wall).unwrap();
    let mut alone =
        CpuBackend::new(BatchConfig { shared_fluid: None, ..cfg }, 2, state).unwrap().with_wall(wall).unwrap();
    let mut g = GpuBackend::new(ctx, cfg, GpuSolve::default(), state).unwrap().with_wall(wall).unwrap();
    cpu.set_obstacle(obstacle).unwrap();
    alone.set_obstacle(obstacle).unwrap();
    g.set_obstacle(obstacle).unwrap();
    let (b, n) = (state.len(), cfg.swimmer.shape_len());
    let mut r = rng(seed);
    let mut gaps = Gaps::default();
    for step in 0..steps {
        let a: Vec<f64> = random_actions(&mut r, b * n).iter().map(|x| 0.6 * x).collect();
        let (oc, og, oa) = (cpu.step(&a).unwrap(), g.step(&a).unwrap(), alone.step(&a).unwrap());
        assert!(oc.failures.is_empty(), "step {step}: CPU failures {:?}", oc.failures);
        assert!(og.failures.is_empty(), "step {step}: GPU failures {:?}", og.failures);
        assert_eq!(oc.null, og.null, "step {step}: null decisions");
        for (x, y) in oc.pose.iter().zip(&og.pose) {
            gaps.pose = gaps.pose.max((x - y).abs());
        }
        for (x, y) in oc.theta.iter().zip(&og.theta) {
            gaps.theta = gaps.theta.max((x - y).abs());
        }
        let scale = oc.mean_pressure.iter().fold(0.0f64, |m, p| m.max(p.abs()));
        for (x, y) in oc.mean_pressure.iter().zip(&og.mean_pressure) {
            gaps.pressure = gaps.pressure.max((x - y).abs() / scale);
        }
        for (x, y) in oc.pose.iter().zip(&oa.pose) {
            gaps.coupling = gaps.coupling.max((x - y).abs());
        }
    }
    eprintln!("{gaps:?}, refereed {}", g.refereed());
    Some((gaps, g.refereed()))
}

/// The verdict of a [`run`] in which no bodies meet: the kernels stepped every fluid, the GPU
/// followed the CPU (poses and angles to 2e-5, pressures to 3e-4 of their scale) and, where
/// `coupled`, the coupling moved the swimmers by far more than that.
fn assert_follows_the_cpu(outcome: (Gaps, u64), coupled: bool) {
    let (gaps, refereed) = outcome;
    assert_eq!(refereed, 0, "the kernels stepped every fluid");
    assert!(gaps.pose < 2e-5 && gaps.theta < 2e-5 && gaps.pressure < 3e-4, "{gaps:?}");
    assert!(!coupled || gaps.coupling > 50.0 * gaps.pose.max(1e-6), "{gaps:?}");
}

#[test]
fn chains_in_one_fluid_step_as_on_the_cpu() {
    // Two fluids of four chains 0.4 L apart, 8 steps.
    let sw = Swimmer::chain(9).unwrap();
    let state = side_by_side(&sw, 2, 4, 0.4, 71);
    // The coupling is what both backends computed: alone the chains end elsewhere.
    let Some(outcome) = run(in_fluids(sw, 4), &state, (None, None), 8, 72) else { return };
    assert_follows_the_cpu(outcome, true);
}

/// Two pairs of chains 0.3 L apart, the floor 0.3 L below the lower chain and, given, the
/// `obstacle` above them: 6 steps against the CPU.
fn pairs_by_walls(obstacle: Option<BatchObstacle>, seed: u64) {
    let sw = Swimmer::chain(9).unwrap();
    let state = side_by_side(&sw, 2, 2, 0.3, seed);
    let wall = BatchWall { wall: PlaneWall { y: -0.3 }, steric: None };
    let Some(outcome) = run(in_fluids(sw, 2), &state, (Some(wall), obstacle), 6, seed + 1) else { return };
    assert_follows_the_cpu(outcome, true);
}

#[test]
fn a_pair_above_the_floor_steps_as_on_the_cpu() {
    // The source's images in the floor enter the cross flow.
    pairs_by_walls(None, 73);
}

#[test]
fn a_pair_between_the_floor_and_the_plate_steps_as_on_the_cpu() {
    // The plate (with its tangent plane's images) 0.3 L above the upper chain: each source's
    // images in both of its planes enter the cross flow.
    let plate = PlateObstacle {
        height: 0.6,
        half_length: 1e3,
        bump_amplitude: 0.0,
        bump_half_width: 1.0,
        thickness: 1.0,
        bump_period: 0.0,
    };
    pairs_by_walls(
        Some(BatchObstacle { plate, steric: Steric::default(), hydrodynamics: PlateHydrodynamics::TangentPlane }),
        81,
    );
}

#[test]
fn a_pair_in_a_brinkman_medium_steps_as_on_the_cpu() {
    let sw = Swimmer::chain(9).unwrap();
    let state = side_by_side(&sw, 1, 2, 0.3, 75);
    let cfg = BatchConfig { medium: Medium::Brinkman { alpha: 2.0 }, ..in_fluids(sw, 2) };
    let Some(outcome) = run(cfg, &state, (None, None), 6, 76) else { return };
    assert_follows_the_cpu(outcome, true);
}

#[test]
fn rings_in_one_fluid_under_the_stop_rule_step_as_on_the_cpu() {
    // The ring's bound rule: the host plans the held strokes, the kernels couple the fluid.
    use chemoswim::sim::dynamics::AtBound;
    let sw = Swimmer::ring(20).unwrap();
    let mut state = side_by_side(&sw, 2, 2, 0.5, 83);
    state.theta = BatchState::rest(&sw, 4).theta;
    let mut cfg = in_fluids(sw, 2);
    cfg.null_rule.at_bound = AtBound::Stop;
    let Some(outcome) = run(cfg, &state, (None, None), 6, 84) else { return };
    assert_follows_the_cpu(outcome, true);
}

#[test]
fn bodies_that_meet_are_stepped_again_on_the_cpu() {
    // In each of two fluids a chain lies 0.26 L below another and curls (one fluid's the one
    // way, the other's the other): bodies come within reach, and such a fluid is stepped on
    // the CPU, whose rule (hold the two, then the fluid) decides.
    let Some(ctx) = gpu() else { return };
    let sw = Swimmer::chain(9).unwrap();
    let mut state = side_by_side(&sw, 2, 2, 0.26, 77);
    let n = sw.shape_len();
    state.theta.fill(0.0);
    for i in 0..4 {
        state.pose[3 * i + 2] = 0.0;
    }
    let cfg = in_fluids(sw, 2);
    let mut cpu = CpuBackend::new(cfg, 2, &state).unwrap();
    let mut g = GpuBackend::new(ctx, cfg, GpuSolve::default(), &state).unwrap();
    let (mut worst, mut held) = (0.0f64, 0);
    for step in 0..6 {
        let mut a = vec![0.0; 4 * n];
        a[..n].fill(1.0);
        a[2 * n..3 * n].fill(-1.0);
        let (oc, og) = (cpu.step(&a).unwrap(), g.step(&a).unwrap());
        assert_eq!(oc.null, og.null, "step {step}");
        assert_eq!(oc.contact, og.contact, "step {step}");
        assert_eq!(oc.failures.len(), og.failures.len(), "step {step}");
        held += oc.contact.iter().filter(|&&c| c).count();
        for (x, y) in oc.pose.iter().zip(&og.pose).chain(oc.theta.iter().zip(&og.theta)) {
            worst = worst.max((x - y).abs());
        }
    }
    eprintln!("worst {worst:.2e}, held {held}, refereed {}", g.refereed());
    assert!(held > 0, "the bodies never met");
    assert!(g.refereed() >= 2 && g.refereed() < 24, "refereed {}", g.refereed());
    // (Measured 1.1e-5: the steps before the bodies meet are the GPU's, in f32.)
    assert!(worst < 5e-5, "{worst}");
}

#[test]
fn shards_keep_a_fluid_whole() {
    let Some(ctx) = gpu() else { return };
    let sw = Swimmer::chain(9).unwrap();
    let state = side_by_side(&sw, 3, 2, 0.4, 79);
    let cfg = in_fluids(sw, 2);
    let mut whole = GpuBackend::new(ctx.clone(), cfg, GpuSolve::default(), &state).unwrap();
    let mut parts =
        GpuBackend::new(ctx.clone(), cfg, GpuSolve { shard: Some(3), ..GpuSolve::default() }, &state).unwrap();
    assert_eq!((whole.shard_sizes(), parts.shard_sizes()), (vec![6], vec![2, 2, 2]));
    let mut r = rng(80);
    for _ in 0..3 {
        let a = random_actions(&mut r, 6 * sw.shape_len());
        let (ow, op) = (whole.step(&a).unwrap(), parts.step(&a).unwrap());
        assert_eq!((ow.pose, ow.theta, ow.mean_pressure), (op.pose, op.theta, op.mean_pressure));
    }
    // A fluid larger than a shard, or a batch that is not a whole number of fluids, is refused.
    let err =
        GpuBackend::new(ctx.clone(), in_fluids(sw, 3), GpuSolve { shard: Some(2), ..GpuSolve::default() }, &state)
            .err()
            .unwrap()
            .to_string();
    assert!(err.contains("shared_fluid.group") && err.contains("one shard"), "{err}");
    let err = GpuBackend::new(ctx, in_fluids(sw, 4), GpuSolve::default(), &state).err().unwrap().to_string();
    assert!(err.contains("shared_fluid.group") && err.contains("divide"), "{err}");
}

#[test]
fn what_cannot_share_a_fluid_is_refused_by_name() {
    let Some(ctx) = gpu() else { return };
    let ring = Swimmer::ring(20).unwrap().with_extension(Extension { strain: 0.3, rate: 1.0 }).unwrap();
    let state = BatchState::rest(&ring, 2);
    let err = GpuBackend::new(ctx.clone(), in_fluids(ring, 2), GpuSolve::default(), &state).err().unwrap().to_string();
    assert!(err.contains("extensible"), "{err}");
    let sw = Swimmer::chain(9).unwrap();
    let state = BatchState::rest(&sw, 2);
    let bad = GpuSolve { sweeps: 0, ..GpuSolve::default() };
    let err = GpuBackend::new(ctx, in_fluids(sw, 2), bad, &state).err().unwrap().to_string();
    assert!(err.contains("gpu.sweeps"), "{err}");
}
