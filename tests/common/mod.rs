//! Helpers shared by the integration tests: random valid configurations.
#![allow(dead_code)]

use chemoswim::sim::stokes::solver::SolveInput;
use chemoswim::sim::swimmer::{BoundKind, Pose, Swimmer, Topology};
use rand::{RngExt, SeedableRng, rngs::StdRng};

pub fn rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

/// A random admissible shape within the symmetric bound, no crossing links.
pub fn random_shape(sw: &Swimmer, rng: &mut StdRng, fraction: f64) -> Vec<f64> {
    let b = sw.bounds(BoundKind::default()).unwrap();
    loop {
        let half = 0.5 * (b.upper - b.lower) * fraction;
        // Angles, then (extensible links) strains within the same fraction of their bound.
        let strain = sw.extension().map_or(0.0, |e| e.strain * fraction);
        let delta: Vec<f64> = (0..sw.shape_len())
            .map(|i| if i < sw.hinges() { rng.random_range(-half..half) } else { rng.random_range(-strain..strain) })
            .collect();
        let theta = match sw.topology() {
            Topology::Chain | Topology::Star => delta,
            Topology::Ring => sw.closed_shape_near(&delta).unwrap(),
        };
        if sw.validate_shape(&theta, &b).is_ok() {
            return theta;
        }
    }
}

pub fn random_rates(sw: &Swimmer, theta: &[f64], rng: &mut StdRng) -> Vec<f64> {
    let a: Vec<f64> = (0..sw.shape_len()).map(|_| rng.random_range(-1.0..1.0)).collect();
    let a = sw.scale_action(&a, 1.0);
    let mut out = vec![0.0; a.len()];
    sw.admissible_rates(theta, &a, 1.0, &mut out);
    out
}

pub fn random_pose(rng: &mut StdRng) -> Pose {
    Pose { x: rng.random_range(-3.0..3.0), y: rng.random_range(-3.0..3.0), heading: rng.random_range(-3.1..3.1) }
}

pub fn input<'a>(pose: Pose, theta: &'a [f64], rates: &'a [f64]) -> SolveInput<'a> {
    SolveInput { pose, theta, rates, flow: None, time: 0.0 }
}

pub fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// The GPU of the GPU tests: `None` (with a skip line) on a machine without any adapter; under
/// CI=true a missing adapter is a failure, since the software Vulkan driver must be installed.
pub fn gpu() -> Option<std::sync::Arc<chemoswim::gpu::GpuContext>> {
    match chemoswim::gpu::GpuContext::new().expect("GPU device request") {
        Some(ctx) => {
            eprintln!("GPU adapter: {}", ctx.adapter);
            Some(ctx)
        }
        None if std::env::var("CI").is_ok_and(|v| v == "true") => {
            panic!("CI=true but no GPU adapter: install mesa-vulkan-drivers libvulkan1")
        }
        None => {
            eprintln!("skip: no GPU adapter on this machine");
            None
        }
    }
}

/// Swimmer `i` of a batch as the CPU reference sees one RL step of `rl_step` under the raw
/// `actions`: its pose, shape, admissible rates (zeroed when the step is null) and whether
/// the step is null (the shape path leaves the bounds or crosses links).
pub fn cpu_step_of(
    sw: &Swimmer,
    stepper: &mut chemoswim::sim::dynamics::Stepper,
    state: &chemoswim::batch::BatchState,
    actions: &[f64],
    i: usize,
    rl_step: f64,
) -> (Pose, Vec<f64>, Vec<f64>, bool) {
    let nh = sw.shape_len();
    let theta = state.theta[i * nh..(i + 1) * nh].to_vec();
    let pose = Pose { x: state.pose[3 * i], y: state.pose[3 * i + 1], heading: state.pose[3 * i + 2] };
    // Strain rates have their own bound (Omega_hat = 1 here).
    let raw = sw.scale_action(&actions[i * nh..(i + 1) * nh], 1.0);
    let mut rates = vec![0.0; nh];
    sw.admissible_rates(&theta, &raw, 1.0, &mut rates);
    let st = chemoswim::sim::dynamics::State { pose, theta: theta.clone(), time: 0.0 };
    let law = |_t: f64, th: &[f64], out: &mut [f64]| sw.admissible_rates(th, &raw, 1.0, out);
    let null = !stepper.shape_path_admissible(&st, rl_step, &law);
    if null {
        rates.iter_mut().for_each(|r| *r = 0.0);
    }
    (pose, theta, rates, null)
}

/// One step's failures on both backends are the swimmers `expected`, the GPU's reasons name
/// `what` (the wall, the plate) with no residual, the GPU left the failed swimmers where the
/// step began (`before`; to 1e-6 in f32) and moved swimmers 0 and 2.
pub fn assert_failed_in_contact(
    cpu: &chemoswim::batch::StepOutput,
    gpu: &chemoswim::batch::StepOutput,
    before: &chemoswim::batch::BatchState,
    after: &chemoswim::batch::BatchState,
    expected: &[usize],
    what: &str,
) {
    let ic: Vec<usize> = cpu.failures.iter().map(|f| f.index).collect();
    let ig: Vec<usize> = gpu.failures.iter().map(|f| f.index).collect();
    assert_eq!(ic, expected, "CPU: {:?}", cpu.failures);
    assert_eq!(ig, expected, "GPU: {:?}", gpu.failures);
    assert!(gpu.failures.iter().all(|f| f.reason.contains(what) && f.residual.is_nan()), "{:?}", gpu.failures);
    for &i in expected {
        for k in 0..3 {
            let (a, b) = (after.pose[3 * i + k], before.pose[3 * i + k]);
            assert!((a - b).abs() < 1e-6, "failed swimmer {i} moved: {a} vs {b}");
        }
    }
    let moved = |i: usize| (0..2).any(|k| (after.pose[3 * i + k] - before.pose[3 * i + k]).abs() > 1e-4);
    assert!(moved(0) && moved(2), "{:?} vs {:?}", after.pose, before.pose);
}

/// The GPU's stored matrix of swimmer `i` (`mat`: the dense `n x n` blocks, or with
/// `matrix_free` the 4 stored rows per unknown, the diagonal last) against the CPU's `k`
/// (row-major `n x n`): asserts f32 accuracy (dense: 2e-6 of the largest entry, the free
/// parity test's bound; diagonal: 1e-5 relative, over the first `diagonal` unknowns) and
/// returns the worst error.
pub fn matrix_error(k: &[f64], mat: &[f32], i: usize, n: usize, matrix_free: bool, diagonal: usize) -> f64 {
    if matrix_free {
        let gm = &mat[i * 4 * n..(i + 1) * 4 * n];
        let mut worst = 0.0f64;
        for d in 0..diagonal {
            let (a, g) = (k[d * n + d], f64::from(gm[3 * n + d]));
            let e = (a - g).abs() / a.abs().max(1e-2);
            worst = worst.max(e);
            assert!(e < 1e-5, "swimmer {i} diagonal {d}: {g} vs {a}");
        }
        worst
    } else {
        let gk = &mat[i * n * n..(i + 1) * n * n];
        let kmax = k.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let kerr = k.iter().zip(gk).map(|(a, &b)| (a - f64::from(b)).abs()).fold(0.0, f64::max) / kmax;
        assert!(kerr < 2e-6, "swimmer {i}: matrix differs by {kerr:e} (relative)");
        kerr
    }
}

/// Drag of a sphere of `n` regularized point forces (radius 1, a Fibonacci lattice of spacing
/// `h`, `eps = eps_over_h * h`) translating at unit speed along x, over `6 pi mu a`; `velocity`
/// is the kernel `(f, x, eps) -> u` (viscosity 1).
pub fn sphere_drag(n: usize, eps_over_h: f64, velocity: impl Fn([f64; 3], [f64; 3], f64) -> [f64; 3]) -> f64 {
    use std::f64::consts::PI;
    let a = 1.0;
    let pts: Vec<[f64; 3]> = (0..n)
        .map(|i| {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let ph = PI * (3.0 - 5f64.sqrt()) * i as f64;
            [a * r * ph.cos(), a * r * ph.sin(), a * z]
        })
        .collect();
    let eps = eps_over_h * (4.0 * PI * a * a / n as f64).sqrt();
    let size = 3 * n;
    let mut k = nalgebra::DMatrix::<f64>::zeros(size, size);
    for i in 0..n {
        for j in 0..n {
            let x = [pts[i][0] - pts[j][0], pts[i][1] - pts[j][1], pts[i][2] - pts[j][2]];
            for d in 0..3 {
                let mut f = [0.0; 3];
                f[d] = 1.0;
                let u = velocity(f, x, eps);
                for e in 0..3 {
                    k[(3 * i + e, 3 * j + d)] = u[e];
                }
            }
        }
    }
    let mut b = nalgebra::DVector::<f64>::zeros(size);
    for i in 0..n {
        b[3 * i] = 1.0;
    }
    let f = k.lu().solve(&b).expect("the sphere's Stokeslet matrix is regular");
    (0..n).map(|i| f[3 * i]).sum::<f64>() / (6.0 * PI * a)
}

/// Training metrics without the wall-clock fields (what two equal runs share bit for bit).
pub fn timeless(m: &[chemoswim::hierarchy::train::Metrics]) -> Vec<chemoswim::hierarchy::train::Metrics> {
    m.iter()
        .map(|x| chemoswim::hierarchy::train::Metrics {
            steps_per_second: 0.0,
            seconds: 0.0,
            collect_seconds: 0.0,
            update_seconds: 0.0,
            ..x.clone()
        })
        .collect()
}

/// A small training run (the N = 5 chain, 2 swimmers, 4-step rollouts, one hidden layer of 8):
/// milliseconds per iteration, a checkpoint every 2. `{name}`, `{iterations}` and `{seed}`
/// are filled in by [`small_training`].
const SMALL_TRAINING: &str = r#"
name = "{name}"
iterations = {iterations}
seed = {seed}
threads = 1
checkpoint_every = 2
[scenario]
name = "{name}-chain"
batch = 2
[scenario.swimmer]
topology = "chain"
hinges = 5
[ppo]
rollout_steps = 4
minibatch = 4
epochs = 1
[net]
hidden = [8]
"#;

/// [`SMALL_TRAINING`] for `name`, `iterations` and `seed`.
pub fn small_training(name: &str, iterations: usize, seed: u64) -> String {
    SMALL_TRAINING
        .replace("{name}", name)
        .replace("{iterations}", &iterations.to_string())
        .replace("{seed}", &seed.to_string())
}

/// A static-source chemotaxis scenario for the N = 9 chain (the source at (4, 0), start jitter
/// 0.5 L, capture radius 0.5) whose samples run a fraction of a second each: time limit
/// `time_limit`.
pub fn small_source_scenario(name: &str, time_limit: f64) -> String {
    format!(
        "name = \"{name}\"\nstart_at = \"centroid\"\njitter = {{ position = 0.5 }}\n[swimmer]\ntopology = \"chain\"\n\
         hinges = 9\n[env]\nsensors = [\"angles\", \"concentration\"]\n[[env.field.sources]]\nstrength = 1.0\n\
         path = {{ kind = \"static\", x = 4.0, y = 0.0 }}\n[success]\nradius = 0.5\ntime_limit = {time_limit:?}\n"
    )
}

/// A JSON file without its `wall_seconds` fields (at any depth), for exact comparisons of
/// reports.
pub fn timeless_json(path: &std::path::Path) -> serde_json::Value {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                m.remove("wall_seconds");
                m.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let mut v = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    strip(&mut v);
    v
}

/// A small upper-level training run `name`: static-source chemotaxis of 2 chains over the
/// shipped primitives (a high-level step of 2 strokes), 3-step rollouts, one hidden layer of
/// 16, 3 iterations with a checkpoint after each.
pub fn small_high_training(name: &str) -> String {
    format!(
        "name = \"{name}\"\n{}",
        r#"iterations = 3
seed = 5
threads = 1
checkpoint_every = 1
[scenario]
name = "static-small"
batch = 2
jitter = { heading = 3.0 }
[scenario.swimmer]
topology = "chain"
hinges = 9
[scenario.env]
sensors = ["angles", "concentration"]
[[scenario.env.field.sources]]
strength = 1.0
path = { kind = "static", x = 4.0, y = 0.0 }
[high]
interval = 2
reselect_every = 3
observation = "sensors"
[ppo]
rollout_steps = 3
minibatch = 6
epochs = 2
[net]
hidden = [16]
"#
    )
}

/// The drift of a reciprocal stroke after one period at two substeps (`fine` at half of
/// `coarse`'s): below `limit`, and, above round-off, falling with the substep as the
/// integrator's error does (at least threefold for RK2).
pub fn assert_drift_converges(coarse: f64, fine: f64, limit: f64) {
    println!("drift {coarse:e} (coarse substep), {fine:e} (half of it)");
    assert!(fine < limit, "drift {coarse} then {fine}");
    assert!(coarse < 1e-13 || fine < coarse / 3.0, "drift {coarse} then {fine}");
}

/// Uniform random actions in [-1, 1).
pub fn random_actions(r: &mut StdRng, len: usize) -> Vec<f64> {
    (0..len).map(|_| r.random_range(-1.0..1.0)).collect()
}

/// The GPU's body-frame solution `gx` (its last 3 values the rigid motion) in the lab against
/// the CPU's rigid motion, relative to the motion's scale (at least 1e-3).
pub fn motion_error(gx: &[f32], pose: Pose, cpu: &chemoswim::sim::stokes::solver::RigidMotion) -> f64 {
    let n = gx.len();
    let (cu, cw) = (cpu.velocity, cpu.rotation_rate);
    let (c, s) = (pose.heading.cos(), pose.heading.sin());
    let (bu, bv) = (f64::from(gx[n - 3]), f64::from(gx[n - 2]));
    let lab = [c * bu - s * bv, s * bu + c * bv];
    let scale = cu[0].hypot(cu[1]).max(cw.abs()).max(1e-3);
    (lab[0] - cu[0]).abs().max((lab[1] - cu[1]).abs()).max((f64::from(gx[n - 1]) - cw).abs()) / scale
}

/// Lab velocities of the vertices under the shape `rates` and the rigid motion `m` (the
/// deformation part by central differences of step 1e-6).
pub fn vertex_velocities(
    sw: &Swimmer,
    pose: Pose,
    theta: &[f64],
    rates: &[f64],
    m: &chemoswim::sim::stokes::solver::RigidMotion,
) -> Vec<[f64; 2]> {
    let h = 1e-6;
    let shifted = |sign: f64| -> Vec<f64> { theta.iter().zip(rates).map(|(t, r)| t + sign * h * r).collect() };
    let (ahead, behind) = (sw.vertices(pose, &shifted(1.0)), sw.vertices(pose, &shifted(-1.0)));
    let at = sw.vertices(pose, theta);
    at.iter()
        .zip(ahead.iter().zip(&behind))
        .map(|(p, (a, b))| {
            let r = [p[0] - at[0][0], p[1] - at[0][1]];
            [
                m.velocity[0] - m.rotation_rate * r[1] + (a[0] - b[0]) / (2.0 * h),
                m.velocity[1] + m.rotation_rate * r[0] + (a[1] - b[1]) / (2.0 * h),
            ]
        })
        .collect()
}

/// A chain of 9 hinges bent evenly by 0.05, standing across a flat channel with its tips
/// 0.005 above the floor `y = 0` and 0.005 below the plate: its angles, pose and the plate.
/// Straightening drives both tips into their walls (a stroke that wedges it).
pub fn chain_across_a_channel() -> (Swimmer, Vec<f64>, Pose, chemoswim::sim::stokes::wall::PlateObstacle) {
    let sw = Swimmer::chain(9).unwrap();
    let theta = vec![0.05; 9];
    let v = sw.vertices(Pose { x: 0.0, y: 0.0, heading: 0.0 }, &theta);
    let tip = v.len() - 1;
    let (dx, dy) = (v[tip][0] - v[0][0], v[tip][1] - v[0][1]);
    let pose = Pose { x: 0.0, y: 0.005, heading: std::f64::consts::FRAC_PI_2 - dy.atan2(dx) };
    let top = sw.vertices(pose, &theta).iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max);
    let plate = chemoswim::sim::stokes::wall::PlateObstacle {
        height: top + 0.005,
        half_length: 1e3,
        bump_amplitude: 0.0,
        bump_half_width: 1.0,
        thickness: 1.0,
        bump_period: 0.0,
    };
    (sw, theta, pose, plate)
}

/// The stepper whose null-action check the kernel parity tests compare with ([`cpu_step_of`]):
/// `solver` under `cfg`'s time stepping and bounds, `Omega_hat = 1`.
pub fn null_check_stepper(
    solver: chemoswim::sim::stokes::Solver,
    cfg: &chemoswim::batch::BatchConfig,
) -> chemoswim::sim::dynamics::Stepper {
    chemoswim::sim::dynamics::Stepper::new(solver, cfg.time, cfg.bounds().unwrap(), 1.0).unwrap()
}

/// The smallest signed distance of the swimmer's vertices from `plate` (-1 inside it) and the
/// lowest vertex's height.
pub fn plate_clearance(
    sw: &Swimmer,
    plate: &chemoswim::sim::stokes::wall::PlateObstacle,
    pose: &[f64],
    theta: &[f64],
) -> (f64, f64) {
    let v = sw.vertices(Pose { x: pose[0], y: pose[1], heading: pose[2] }, theta);
    let d = v.iter().map(|&p| if plate.contains(p) { -1.0 } else { plate.distance(p).0 }).fold(f64::INFINITY, f64::min);
    (d, v.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min))
}

/// The pose with the centroid above `xc`, heading `heading`, at the height where the vertex
/// nearest `plate` lies `target` below it (bisection on vertex 0's height: the distance falls
/// as the body rises), or `None` when that cannot be met to 1e-9 (of `target`, at least 1) or
/// puts a vertex less than 0.05 above the floor `y = 0`.
pub fn pose_below_plate(
    sw: &Swimmer,
    plate: &chemoswim::sim::stokes::wall::PlateObstacle,
    xc: f64,
    heading: f64,
    theta: &[f64],
    target: f64,
) -> Option<[f64; 3]> {
    // The centroid at xc: vertex 0 is off it by the rotated body-frame centroid.
    let v0 = sw.vertices(Pose { x: 0.0, y: 0.0, heading }, theta);
    let x = xc - v0.iter().map(|p| p[0]).sum::<f64>() / v0.len() as f64;
    let (mut ya, mut yb) = (-1.0, 2.5);
    for _ in 0..60 {
        let ym = 0.5 * (ya + yb);
        if plate_clearance(sw, plate, &[x, ym, heading], theta).0 > target { ya = ym } else { yb = ym }
    }
    let pose = [x, ya, heading];
    let (d, low) = plate_clearance(sw, plate, &pose, theta);
    ((d - target).abs() <= 1e-9 * target.max(1.0) && low >= 0.05).then_some(pose)
}
