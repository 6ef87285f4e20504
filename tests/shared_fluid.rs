//! Swimmers in one fluid: the coupled solve against the swimmer alone, symmetry, frame
//! invariance, no slip in the shared flow, and a passive body pushed by its neighbour.

mod common;
use chemoswim::sim::stokes::solver::SolveInput;
use chemoswim::sim::stokes::{DiscretizationConfig, Medium, SharedFluid, SharedSolve, Solver};
use chemoswim::sim::swimmer::{Pose, Swimmer};
use common::*;

fn solver(sw: Swimmer) -> Solver {
    Solver::new(sw, &DiscretizationConfig::default(), 1.0).unwrap()
}

/// The largest difference of two rigid motions.
fn gap(a: &chemoswim::sim::stokes::solver::RigidMotion, b: &chemoswim::sim::stokes::solver::RigidMotion) -> f64 {
    (a.velocity[0] - b.velocity[0])
        .abs()
        .max((a.velocity[1] - b.velocity[1]).abs())
        .max((a.rotation_rate - b.rotation_rate).abs())
}

/// Swimmers `(pose, theta, rates)` solved together; returns their motions.
fn together(
    sw: Swimmer,
    medium: Medium,
    cases: &[(Pose, Vec<f64>, Vec<f64>)],
) -> Vec<chemoswim::sim::stokes::solver::RigidMotion> {
    let mut solvers: Vec<Solver> = cases.iter().map(|_| solver(sw).with_medium(medium).unwrap()).collect();
    let mut refs: Vec<&mut Solver> = solvers.iter_mut().collect();
    let inputs: Vec<SolveInput> = cases.iter().map(|(p, t, r)| input(*p, t, r)).collect();
    SharedFluid::new().solve_motions(&mut refs, &inputs).unwrap()
}

#[test]
fn one_swimmer_in_a_shared_fluid_moves_as_alone() {
    let mut r = rng(31);
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()] {
        let theta = random_shape(&sw, &mut r, 0.8);
        let rates = random_rates(&sw, &theta, &mut r);
        let pose = random_pose(&mut r);
        let alone = solver(sw).solve_motion(&input(pose, &theta, &rates)).unwrap();
        let shared = together(sw, Medium::Newtonian, &[(pose, theta, rates)]);
        assert!(gap(&alone, &shared[0]) < 1e-12 * alone.velocity[0].hypot(alone.velocity[1]).max(1e-3));
    }
}

#[test]
fn two_swimmers_far_apart_move_as_alone_with_the_dipole_decay() {
    // Force- and torque-free swimmers stir the fluid as force dipoles: a neighbour at distance
    // d changes a swimmer's motion by O(1/d^2) (faster than the O(1/d) of a pushed body).
    let sw = Swimmer::chain(9).unwrap();
    let mut r = rng(32);
    let ta = random_shape(&sw, &mut r, 0.8);
    let rates_a = random_rates(&sw, &ta, &mut r);
    let tb = random_shape(&sw, &mut r, 0.8);
    let rb = random_rates(&sw, &tb, &mut r);
    let pa = Pose { x: 0.0, y: 0.0, heading: 0.3 };
    let alone = solver(sw).solve_motion(&input(pa, &ta, &rates_a)).unwrap();
    let mut errors = Vec::new();
    for d in [4.0, 8.0, 16.0, 32.0] {
        let pb = Pose { x: d * 0.8, y: d * 0.6, heading: -1.1 };
        let both = together(sw, Medium::Newtonian, &[(pa, ta.clone(), rates_a.clone()), (pb, tb.clone(), rb.clone())]);
        errors.push((d, gap(&alone, &both[0])));
    }
    eprintln!("change of the motion by a neighbour at distance d: {errors:?}");
    for w in errors.windows(2) {
        let order = (w[0].1 / w[1].1).log2();
        assert!(
            (1.7..2.4).contains(&order),
            "decay order {order:.2} between d = {} and {}: {errors:?}",
            w[0].0,
            w[1].0
        );
    }
    assert!(errors[3].1 < 1e-3 * alone.velocity[0].hypot(alone.velocity[1]), "{errors:?}");
}

#[test]
fn a_mirrored_pair_moves_mirror_symmetrically() {
    // Swimmer B is swimmer A reflected about y = 0: angles and rates negated, pose mirrored
    // (the bodies at least 0.2 L apart at these shapes).
    let mut r = rng(33);
    for medium in [Medium::Newtonian, Medium::Brinkman { alpha: 3.0 }] {
        let sw = Swimmer::chain(9).unwrap();
        let theta = random_shape(&sw, &mut r, 0.8);
        let rates = random_rates(&sw, &theta, &mut r);
        let pa = Pose { x: 0.2, y: 0.35, heading: 0.4 };
        let pb = Pose { x: 0.2, y: -0.35, heading: -0.4 };
        let neg = |v: &[f64]| v.iter().map(|x| -x).collect::<Vec<_>>();
        let m = together(sw, medium, &[(pa, theta.clone(), rates.clone()), (pb, neg(&theta), neg(&rates))]);
        let (a, b) = (&m[0], &m[1]);
        let scale = a.velocity[0].hypot(a.velocity[1]);
        assert!((a.velocity[0] - b.velocity[0]).abs() < 1e-10 * scale, "{a:?} vs {b:?}");
        assert!((a.velocity[1] + b.velocity[1]).abs() < 1e-10 * scale, "{a:?} vs {b:?}");
        assert!((a.rotation_rate + b.rotation_rate).abs() < 1e-10 * scale.max(a.rotation_rate.abs()));
        // And the neighbour matters at this distance (measured: 4.6e-4 of the speed).
        let alone = solver(sw).with_medium(medium).unwrap().solve_motion(&input(pa, &theta, &rates)).unwrap();
        assert!(gap(&alone, a) > 1e-4 * scale, "the pair moves as if alone: {alone:?} vs {a:?}");
    }
}

#[test]
fn the_coupled_solve_is_frame_invariant() {
    let mut r = rng(34);
    let sw = Swimmer::chain(9).unwrap();
    let cases: Vec<(Pose, Vec<f64>, Vec<f64>)> = (0..3)
        .map(|i| {
            let theta = random_shape(&sw, &mut r, 0.8);
            let rates = random_rates(&sw, &theta, &mut r);
            (Pose { x: 0.7 * i as f64, y: 0.4 * (i as f64).sin(), heading: 0.5 * i as f64 }, theta, rates)
        })
        .collect();
    let base = together(sw, Medium::Newtonian, &cases);
    let (phi, shift) = (0.9_f64, [1.3, -2.1]);
    let (c, s) = (phi.cos(), phi.sin());
    let rot = |v: [f64; 2]| [c * v[0] - s * v[1], s * v[0] + c * v[1]];
    let moved: Vec<(Pose, Vec<f64>, Vec<f64>)> = cases
        .iter()
        .map(|(p, t, rt)| {
            let q = rot([p.x, p.y]);
            (Pose { x: q[0] + shift[0], y: q[1] + shift[1], heading: p.heading + phi }, t.clone(), rt.clone())
        })
        .collect();
    let turned = together(sw, Medium::Newtonian, &moved);
    for (a, b) in base.iter().zip(&turned) {
        let ra = rot(a.velocity);
        assert!((ra[0] - b.velocity[0]).abs() < 1e-10 && (ra[1] - b.velocity[1]).abs() < 1e-10, "{a:?} vs {b:?}");
        assert!((a.rotation_rate - b.rotation_rate).abs() < 1e-10);
    }
}

#[test]
fn the_shared_flow_satisfies_no_slip_on_every_body_and_each_is_force_free() {
    // The flow of all swimmers' forces together, evaluated at a vertex of each, is that
    // vertex's velocity; and each swimmer's forces balance on their own.
    let mut r = rng(35);
    let sw = Swimmer::chain(9).unwrap();
    let cases: Vec<(Pose, Vec<f64>, Vec<f64>)> = [(0.0, 0.0, 0.2), (0.2, 1.3, -0.4), (1.0, -1.2, 2.8)]
        .iter()
        .map(|&(x, y, h)| {
            let theta = random_shape(&sw, &mut r, 0.8);
            let rates = random_rates(&sw, &theta, &mut r);
            (Pose { x, y, heading: h }, theta, rates)
        })
        .collect();
    let mut solvers: Vec<Solver> = cases.iter().map(|_| solver(sw)).collect();
    let inputs: Vec<SolveInput> = cases.iter().map(|(p, t, rt)| input(*p, t, rt)).collect();
    let mut shared = SharedFluid::new();
    let motions = {
        let mut refs: Vec<&mut Solver> = solvers.iter_mut().collect();
        shared.solve_motions(&mut refs, &inputs).unwrap()
    };
    let refs: Vec<&Solver> = solvers.iter().collect();
    let mut all = Vec::new();
    for k in 0..cases.len() {
        let forces = shared.lab_forces(&refs, k);
        let total = forces.iter().fold([0.0, 0.0], |a, (_, f)| [a[0] + f[0], a[1] + f[1]]);
        assert!(total[0].hypot(total[1]) < 1e-10, "swimmer {k} is not force free: {total:?}");
        all.extend(forces);
    }
    let eps = DiscretizationConfig::default().epsilon;
    for (k, ((p, _, _), mo)) in cases.iter().zip(&motions).enumerate() {
        let mut u = [0.0; 3];
        for (x, f) in &all {
            let v =
                chemoswim::sim::stokes::kernel::velocity_3d([f[0], f[1], 0.0], [p.x - x[0], p.y - x[1], 0.0], eps, 1.0);
            u[0] += v[0];
            u[1] += v[1];
        }
        let scale = mo.velocity[0].hypot(mo.velocity[1]);
        assert!(
            (u[0] - mo.velocity[0]).abs() < 1e-9 * scale.max(1.0)
                && (u[1] - mo.velocity[1]).abs() < 1e-9 * scale.max(1.0),
            "swimmer {k}: flow {u:?} at vertex 0, body {:?}",
            mo.velocity
        );
    }
}

#[test]
fn a_passive_body_is_pushed_by_its_neighbours_flow() {
    // A straight rigid chain beside a dragged one (unit load): it moves along with it, less
    // the farther it is, and not at all alone.
    let sw = Swimmer::chain(9).unwrap();
    let (theta, zero) = (vec![0.0; 9], vec![0.0; 9]);
    let mut speeds = Vec::new();
    for d in [0.2, 0.5, 1.0, 2.0] {
        let mut dragged = solver(sw);
        dragged.set_load([0.0, 1.0], 0.0).unwrap();
        let mut passive = solver(sw);
        let inputs =
            [input(Pose::default(), &theta, &zero), input(Pose { x: 0.0, y: -d, heading: 0.0 }, &theta, &zero)];
        let m = SharedFluid::new().solve_motions(&mut [&mut dragged, &mut passive], &inputs).unwrap();
        assert!(m[1].velocity[1] > 0.0 && m[1].velocity[1] < m[0].velocity[1], "d = {d}: {m:?}");
        speeds.push(m[1].velocity[1]);
    }
    assert!(speeds.windows(2).all(|w| w[0] > w[1]), "{speeds:?}");
    // In the gel the push dies off faster.
    let mut far = Vec::new();
    for medium in [Medium::Newtonian, Medium::Brinkman { alpha: 10.0 }] {
        let mut dragged = solver(sw).with_medium(medium).unwrap();
        dragged.set_load([0.0, 1.0], 0.0).unwrap();
        let mut passive = solver(sw).with_medium(medium).unwrap();
        let inputs =
            [input(Pose::default(), &theta, &zero), input(Pose { x: 0.0, y: -1.0, heading: 0.0 }, &theta, &zero)];
        let m = SharedFluid::new().solve_motions(&mut [&mut dragged, &mut passive], &inputs).unwrap();
        far.push(m[1].velocity[1] / m[0].velocity[1]);
    }
    assert!(far[1] < 0.2 * far[0], "relative push at 1 L: water {}, gel {}", far[0], far[1]);
}

#[test]
fn mismatched_swimmers_or_walls_are_refused() {
    let chain = Swimmer::chain(9).unwrap();
    let ring = Swimmer::ring(20).unwrap();
    let (tc, rc) = (vec![0.0; 9], vec![0.0; 9]);
    let (tr, rr) = (ring.rest_shape(), vec![0.0; 20]);
    let mut a = solver(chain);
    let mut b = solver(ring);
    let inputs = [input(Pose::default(), &tc, &rc), input(Pose { x: 3.0, y: 0.0, heading: 0.0 }, &tr, &rr)];
    let err = SharedFluid::new().solve_motions(&mut [&mut a, &mut b], &inputs).unwrap_err().to_string();
    assert!(err.contains("shared fluid") && err.contains("swimmer 1"), "{err}");
    let mut c = solver(chain).with_wall(chemoswim::sim::stokes::wall::PlaneWall { y: -1.0 }, None).unwrap();
    let mut d = solver(chain);
    let inputs = [input(Pose::default(), &tc, &rc), input(Pose { x: 3.0, y: 0.0, heading: 0.0 }, &tc, &rc)];
    let err = SharedFluid::new().solve_motions(&mut [&mut c, &mut d], &inputs).unwrap_err().to_string();
    assert!(err.contains("share its wall"), "{err}");
}

#[test]
fn above_a_wall_the_shared_flow_with_images_satisfies_no_slip_on_every_body() {
    // Three chains above the wall y = -1: the flow of all their forces and their images,
    // evaluated at each one's vertex 0, is that vertex's velocity; the wall slows them.
    use chemoswim::sim::stokes::wall::{PlaneWall, plane_wall_velocity_block};
    let mut r = rng(36);
    let sw = Swimmer::chain(9).unwrap();
    let wall = PlaneWall { y: -1.0 };
    let cases: Vec<(Pose, Vec<f64>, Vec<f64>)> = [(0.0, -0.5, 0.1), (0.3, 0.4, -0.3), (-1.4, -0.6, 3.0)]
        .iter()
        .map(|&(x, y, h)| {
            let theta = random_shape(&sw, &mut r, 0.3);
            let rates = random_rates(&sw, &theta, &mut r);
            (Pose { x, y, heading: h }, theta, rates)
        })
        .collect();
    let mut solvers: Vec<Solver> = cases.iter().map(|_| solver(sw).with_wall(wall, None).unwrap()).collect();
    let inputs: Vec<SolveInput> = cases.iter().map(|(p, t, rt)| input(*p, t, rt)).collect();
    for solve in [SharedSolve::Direct, SharedSolve::Iterative] {
        let mut shared = SharedFluid::with_solve(solve);
        let motions = {
            let mut refs: Vec<&mut Solver> = solvers.iter_mut().collect();
            shared.solve_motions(&mut refs, &inputs).unwrap()
        };
        let refs: Vec<&Solver> = solvers.iter().collect();
        let all: Vec<([f64; 2], [f64; 2])> = (0..cases.len()).flat_map(|k| shared.lab_forces(&refs, k)).collect();
        let e2 = DiscretizationConfig::default().epsilon.powi(2);
        for (k, ((p, _, _), mo)) in cases.iter().zip(&motions).enumerate() {
            let mut u = [0.0; 2];
            for (x, f) in &all {
                let b = plane_wall_velocity_block([p.x, p.y - wall.y], [x[0], x[1] - wall.y], e2);
                u[0] += b.0 * f[0] + b.1 * f[1];
                u[1] += b.2 * f[0] + b.3 * f[1];
            }
            let scale = mo.velocity[0].hypot(mo.velocity[1]).max(1e-3);
            assert!(
                (u[0] - mo.velocity[0]).abs() < 1e-9 * scale && (u[1] - mo.velocity[1]).abs() < 1e-9 * scale,
                "{solve:?}, swimmer {k}: flow {u:?} at vertex 0, body {:?}",
                mo.velocity
            );
        }
        // Without the wall the same group moves otherwise.
        let free = together(sw, Medium::Newtonian, &cases);
        assert!(free.iter().zip(&motions).any(|(a, b)| gap(a, b) > 1e-3 * a.velocity[0].hypot(a.velocity[1])));
    }
}

#[test]
fn a_pair_stroking_at_a_wall_is_refused_there_and_never_fails() {
    // Two chains 0.1 L above the wall, stroking at random: strokes into the wall are refused
    // (null and contact) for the swimmer that meets it, and every vertex stays above the wall.
    let s = chemoswim::env::Scenario::from_toml(
        r#"
name = "pair at a wall"
batch = 2
seed = 3
start = { x = 0.0, y = -0.9, heading = 0.0 }
formation = [{ x = 0.0, y = 0.0, heading = 0.0 }, { x = 1.3, y = 0.0, heading = 0.0 }]
[wall]
wall = { y = -1.0 }
[shared_fluid]
[swimmer]
topology = "chain"
hinges = 9
[env]
sensors = ["angles"]
"#,
    )
    .unwrap();
    let mut e = s.build_cpu(2).unwrap();
    let sw = s.swimmer.build().unwrap();
    let mut contacts = 0;
    for k in 0..40 {
        // Curl one way, then the other: the body's middle or its tips swing down.
        let sign = if (k / 8) % 2 == 0 { 1.0 } else { -1.0 };
        let a: Vec<f64> = (0..18).map(|i| sign * (0.8 + 0.2 * (1.3 * i as f64).sin())).collect();
        let out = e.step(&a).unwrap();
        assert!(out.failures.is_empty(), "step {k}: {:?}", out.failures);
        contacts += out.info.iter().filter(|i| i.contact).count();
        let st = e.state();
        for i in 0..2 {
            let p = &st.pose[3 * i..3 * i + 3];
            let pose = Pose { x: p[0], y: p[1], heading: p[2] };
            let low = sw.vertices(pose, &st.theta[9 * i..9 * i + 9]).iter().map(|v| v[1]).fold(f64::INFINITY, f64::min);
            assert!(low > -1.0, "step {k}: swimmer {i} at {low}");
        }
    }
    assert!(contacts > 0, "no stroke met the wall");
}

#[test]
fn a_mirrored_pair_of_wavy_chains_stays_mirrored_and_swims_unlike_one_alone() {
    use chemoswim::sim::dynamics::{LaneMember, RateLaw, State, Stepper, TimeConfig, advance_in_shared_fluid};
    use chemoswim::sim::gait::Gait;
    let sw = Swimmer::chain(9).unwrap();
    let gait = Gait::TravellingWave { amplitude: 0.5, omega: 1.6, wavenumber: 2.0 * std::f64::consts::PI / 9.0 }
        .resolve(sw, 1.0)
        .unwrap();
    // The mirror image's rates: negated, at the negated shape.
    let mirrored = |t: f64, theta: &[f64], out: &mut [f64]| {
        let neg: Vec<f64> = theta.iter().map(|x| -x).collect();
        gait.rates(t, &neg, out);
        out.iter_mut().for_each(|r| *r = -*r);
    };
    let stepper = || {
        Stepper::new(solver(sw), TimeConfig::default(), sw.bounds(Default::default()).unwrap(), 1.0)
            .unwrap()
            .record_pressure(true)
    };
    let start = gait.initial_shape();
    let mut sa = State { pose: Pose { x: 0.0, y: 0.8, heading: 0.0 }, theta: start.clone(), time: 0.0 };
    let mut sb =
        State { pose: Pose { x: 0.0, y: -0.8, heading: 0.0 }, theta: start.iter().map(|x| -x).collect(), time: 0.0 };
    let mut lone = sa.clone();
    let (mut pa, mut pb, mut pl) = (stepper(), stepper(), stepper());
    let mut shared = SharedFluid::new();
    let mut last = Vec::new();
    for _ in 0..40 {
        let mut group = [
            LaneMember { stepper: &mut pa, state: &mut sa, law: &gait },
            LaneMember { stepper: &mut pb, state: &mut sb, law: &mirrored },
        ];
        last = advance_in_shared_fluid(&mut group, &mut shared, 0.2).unwrap();
        pl.advance(&mut lone, 0.2, &gait).unwrap();
    }
    assert!(
        (sa.pose.x - sb.pose.x).abs() < 1e-9 && (sa.pose.y + sb.pose.y).abs() < 1e-9,
        "{:?} vs {:?}",
        sa.pose,
        sb.pose
    );
    assert!((sa.pose.heading + sb.pose.heading).abs() < 1e-9);
    // Mirror images see the same pressures at mirrored vertices (a true scalar).
    for (p, q) in last[0].mean_pressure.iter().zip(&last[1].mean_pressure) {
        assert!((p - q).abs() < 1e-8 * p.abs().max(1.0), "{p} vs {q}");
    }
    // The neighbour changes the path.
    let (da, dl) = (sa.pose.x.hypot(sa.pose.y - 0.8), lone.pose.x.hypot(lone.pose.y - 0.8));
    assert!((da - dl).abs() > 1e-4 * dl, "the pair swims as one alone: {da} vs {dl}");
}

fn pair_scenario(extra: &str) -> chemoswim::env::Scenario {
    chemoswim::env::Scenario::from_toml(&format!(
        r#"
name = "pair"
batch = 2
seed = 3
start = {{ x = 0.0, y = 0.0, heading = 0.0 }}
jitter = {{ position = 4.0 }}
{extra}
[swimmer]
topology = "chain"
hinges = 9
[env]
sensors = ["angles"]
"#
    ))
    .unwrap()
}

#[test]
fn a_scenario_puts_its_swimmers_in_one_fluid() {
    // The same two chains and actions, each in its own fluid and both in one.
    let alone = pair_scenario("");
    let one = pair_scenario("[shared_fluid]\ngroup = 1");
    let both = pair_scenario("[shared_fluid]");
    let run = |s: &chemoswim::env::Scenario| {
        let mut e = s.build_cpu(2).unwrap();
        let mut rewards = Vec::new();
        for k in 0..30 {
            let a: Vec<f64> = (0..18).map(|i| (0.7 * i as f64 + 0.9 * k as f64).sin()).collect();
            let out = e.step(&a).unwrap();
            assert!(out.failures.is_empty(), "{:?}", out.failures);
            rewards.extend(out.rewards.iter().map(|&r| f64::from(r)));
        }
        (e.state().pose.clone(), rewards)
    };
    let (pa, ra) = run(&alone);
    let (p1, r1) = run(&one);
    let (p2, r2) = run(&both);
    // Groups of one are the swimmers alone (another LU, so to rounding).
    assert!(pa.iter().zip(&p1).all(|(a, b)| (a - b).abs() < 1e-9), "{pa:?} vs {p1:?}");
    assert!(ra.iter().zip(&r1).all(|(a, b)| (a - b).abs() < 1e-4 * a.abs().max(1.0)));
    // Together they move and sense differently.
    let moved = pa.iter().zip(&p2).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(moved > 1e-5, "the pair moved as two alone ({moved:e})");
    assert!(ra.iter().zip(&r2).any(|(a, b)| (a - b).abs() > 1e-6 * a.abs().max(1.0)));
}

#[test]
fn shared_fluid_settings_are_checked() {
    let text = |extra: &str| format!("name = \"x\"\nbatch = 4\n{extra}\n[swimmer]\ntopology = \"chain\"\nhinges = 9\n");
    let err = chemoswim::env::Scenario::from_toml(&text("[shared_fluid]\ngroup = 3")).unwrap_err();
    assert!(err.contains("shared_fluid.group"), "{err}");
    assert!(chemoswim::env::Scenario::from_toml(&text("[wall]\nwall = { y = -1.0 }\n[shared_fluid]")).is_ok());
    let hard = "[wall]\nwall = { y = -1.0 }\n[null_rule]\nat_contact = \"constrain\"\n[shared_fluid]";
    let err = chemoswim::env::Scenario::from_toml(&text(hard)).unwrap_err();
    assert!(err.contains("at_contact"), "{err}");
    let err = chemoswim::env::Scenario::from_toml(&text("[shared_fluid]\nsize = 2")).unwrap_err();
    assert!(err.contains("size"), "{err}");
    assert!(chemoswim::env::Scenario::from_toml(&text("[shared_fluid]\ngroup = 2")).is_ok());
    let err = chemoswim::env::Scenario::from_toml(&text("[shared_fluid]\nsolve = \"lu\"")).unwrap_err();
    assert!(err.contains("solve") && err.contains("iterative"), "{err}");
    for (word, solve) in
        [("direct", SharedSolve::Direct), ("iterative", SharedSolve::Iterative), ("auto", SharedSolve::Auto)]
    {
        let s = chemoswim::env::Scenario::from_toml(&text(&format!("[shared_fluid]\nsolve = \"{word}\""))).unwrap();
        assert_eq!(s.batch_config().unwrap().shared_solve, solve);
    }
}

/// A group of `k` chains with random shapes and rates on a lattice `spacing` apart (rows of
/// four), headings within 0.2 rad.
fn lattice_group(k: usize, spacing: f64, seed: u64) -> Vec<(Pose, Vec<f64>, Vec<f64>)> {
    let sw = Swimmer::chain(9).unwrap();
    let mut r = rng(seed);
    (0..k)
        .map(|i| {
            let theta = random_shape(&sw, &mut r, 0.5);
            let rates = random_rates(&sw, &theta, &mut r);
            let heading = 0.4 * (i as f64 * 1.7 + seed as f64).sin() * 0.5;
            let pose = Pose { x: spacing * 2.0 * (i % 4) as f64, y: spacing * (i / 4) as f64, heading };
            (pose, theta, rates)
        })
        .collect()
}

/// The motions of `cases` solved together with `solve`, and the GMRES report.
fn together_with(
    medium: Medium,
    solve: SharedSolve,
    cases: &[(Pose, Vec<f64>, Vec<f64>)],
) -> (Vec<chemoswim::sim::stokes::solver::RigidMotion>, Option<chemoswim::sim::stokes::krylov::GmresReport>) {
    let sw = Swimmer::chain(9).unwrap();
    let mut solvers: Vec<Solver> = cases.iter().map(|_| solver(sw).with_medium(medium).unwrap()).collect();
    let mut refs: Vec<&mut Solver> = solvers.iter_mut().collect();
    let inputs: Vec<SolveInput> = cases.iter().map(|(p, t, r)| input(*p, t, r)).collect();
    let mut shared = SharedFluid::with_solve(solve);
    let motions = shared.solve_motions(&mut refs, &inputs).unwrap();
    (motions, shared.last_gmres())
}

#[test]
fn the_block_preconditioned_iterative_solve_equals_the_direct_one() {
    // Chains 0.6 L apart (their links 1 along x, rows 0.6 apart): strongly coupled neighbours.
    for (medium, k, seed) in
        [(Medium::Newtonian, 8, 41), (Medium::Brinkman { alpha: 3.0 }, 5, 42), (Medium::Newtonian, 3, 43)]
    {
        let cases = lattice_group(k, 0.6, seed);
        let (direct, none) = together_with(medium, SharedSolve::Direct, &cases);
        assert!(none.is_none());
        let (iterative, report) = together_with(medium, SharedSolve::Iterative, &cases);
        let report = report.expect("the iterative solve reports");
        let scale = direct.iter().map(|m| m.velocity[0].hypot(m.velocity[1])).fold(0.0, f64::max);
        let worst = direct.iter().zip(&iterative).map(|(a, b)| gap(a, b)).fold(0.0, f64::max);
        eprintln!(
            "{medium:?}, K = {k}: {} GMRES iterations, residual {:.1e}, motions differ by {worst:.1e} (scale {scale:.1e})",
            report.iterations, report.residual
        );
        assert!(report.converged && report.iterations > 0 && report.iterations <= 40, "{report:?}");
        assert!(worst < 1e-9 * scale, "{worst:e} against {scale:e}");
        // Auto: iterative above AUTO_DIRECT_UP_TO swimmers.
        let (auto, auto_report) = together_with(medium, SharedSolve::Auto, &cases);
        assert_eq!(auto_report.is_some(), k > chemoswim::sim::stokes::solver::AUTO_DIRECT_UP_TO);
        assert!(direct.iter().zip(&auto).all(|(a, b)| gap(a, b) < 1e-9 * scale));
    }
}

#[test]
fn swimmers_that_meet_in_one_fluid_are_refused_by_name() {
    let sw = Swimmer::chain(9).unwrap();
    let (t, z) = (vec![0.0; 9], vec![0.0; 9]);
    let (mut a, mut b) = (solver(sw), solver(sw));
    // Two straight chains crossing at right angles.
    let inputs = [
        input(Pose { x: 0.0, y: 0.0, heading: 0.0 }, &t, &z),
        input(Pose { x: 0.5, y: -0.5, heading: std::f64::consts::FRAC_PI_2 }, &t, &z),
    ];
    let err = SharedFluid::new().solve_motions(&mut [&mut a, &mut b], &inputs).unwrap_err().to_string();
    assert!(err.contains("swimmers 0 and 1") && err.contains("touch"), "{err}");
    // In a batch the message names the batch's swimmers (tested in the scenario below).
}

#[test]
fn two_copies_of_the_shipped_forward_skill_swim_side_by_side() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("policies/chain-forward");
    let policy = chemoswim::hierarchy::train::Policy::load(&dir).unwrap();
    let pair = chemoswim::tools::skill::side_by_side(&policy, 1.0, 0, 50, 100).unwrap();
    // In phase they stay in phase, swim about as fast as one alone, and draw together.
    assert_eq!(pair.phase_lag, [0.0, 0.0]);
    for s in pair.speeds {
        assert!((s / pair.alone_speed - 1.0).abs() < 0.01, "{pair:?}");
    }
    assert!(pair.final_distance < 1.0, "{pair:?}");
    // A quarter stroke apart, the lag holds.
    let late = chemoswim::tools::skill::side_by_side(&policy, 1.0, 3, 50, 100).unwrap();
    assert!(
        (late.phase_lag[0] + 0.23).abs() < 0.05 && (late.phase_lag[1] - late.phase_lag[0]).abs() < 0.05,
        "{late:?}"
    );
    assert!(chemoswim::tools::skill::side_by_side(&policy, -1.0, 0, 50, 100).is_err());
}

#[test]
fn the_group_scenario_places_its_formation_and_shares_each_groups_fluid() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/scenarios");
    let read = |name: &str| {
        chemoswim::env::Scenario::from_toml(&std::fs::read_to_string(dir.join(format!("{name}.toml"))).unwrap())
            .unwrap()
    };
    let group = read("static-source-chain-group-4");
    let apart = read("static-source-chain-group-4-apart");
    assert_eq!(group.batch_config().unwrap().shared_fluid, Some(4));
    assert_eq!(apart.batch_config().unwrap().shared_fluid, None);
    let sw = group.swimmer.build().unwrap();
    let corners = [[-0.75, -0.75], [0.75, -0.75], [-0.75, 0.75], [0.75, 0.75]];
    for i in 0..group.batch {
        let (p, q) = (group.start_pose(i).unwrap(), apart.start_pose(i).unwrap());
        assert_eq!(p, q, "the same starts in both");
        let c = sw.centroid(p, &sw.rest_shape());
        let want = corners[i % 4];
        assert!((c[0] - want[0]).abs() < 1e-12 && (c[1] - want[1]).abs() < 1e-12, "swimmer {i}: centroid {c:?}");
    }
    // One step of the shared-fluid groups: no failure, and the chains feel each other.
    let (mut a, mut b) = (group.build_cpu(2).unwrap(), apart.build_cpu(2).unwrap());
    let act: Vec<f64> = (0..9 * group.batch).map(|i| (0.37 * i as f64).sin()).collect();
    let (oa, ob) = (a.step(&act).unwrap(), b.step(&act).unwrap());
    assert!(oa.failures.is_empty() && ob.failures.is_empty());
    let d = a.state().pose.iter().zip(&b.state().pose).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    assert!(d > 1e-7, "the groups moved as lone chains ({d:e})");
}

#[test]
fn strokes_that_would_bring_two_bodies_together_are_refused_and_nothing_fails() {
    // Two chains nose to nose (tips 0.07 L apart), stroking: strokes that would bring the
    // bodies within reach are refused for both (null and contact), the group never fails.
    let s = chemoswim::env::Scenario::from_toml(
        r#"
name = "nose-to-nose"
batch = 2
start_at = "centroid"
formation = [{ x = -0.535, y = 0.0, heading = 0.0 }, { x = 0.535, y = 0.0, heading = 3.141592653589793 }]
[shared_fluid]
[swimmer]
topology = "chain"
hinges = 9
[env]
sensors = ["angles"]
"#,
    )
    .unwrap();
    let mut e = s.build_cpu(2).unwrap();
    let mut contacts = [0usize; 2];
    for k in 0..60 {
        let a: Vec<f64> = (0..18).map(|i| (0.7 * (i % 9) as f64 + 0.9 * k as f64).sin()).collect();
        let out = e.step(&a).unwrap();
        assert!(out.failures.is_empty(), "step {k}: {:?}", out.failures);
        for (c, info) in contacts.iter_mut().zip(&out.info) {
            *c += usize::from(info.contact);
        }
    }
    assert!(contacts[0] > 0 && contacts[0] == contacts[1], "refused for contact: {contacts:?}");
}

#[test]
fn a_pair_in_the_constriction_channel_shares_its_fluid() {
    // The channel scenario with two chains in one fluid (the plate seen through each one's
    // tangent plane): the steps run without failure, and the pair moves unlike two alone.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/scenarios/constriction-chain-0.3.toml");
    let text = std::fs::read_to_string(path).unwrap().replace("batch = 30", "batch = 2").replace(
        "start = { x = -3.5, y = 1.0, heading = 0.0 }",
        "start = { x = -3.5, y = 0.7, heading = 0.0 }\nformation = [{ x = 0.0, y = 0.0, heading = 0.0 }, { x = 0.3, y = 0.6, heading = 0.0 }]",
    );
    let alone = chemoswim::env::Scenario::from_toml(&text).unwrap();
    let shared = chemoswim::env::Scenario::from_toml(&format!("{text}\n[shared_fluid]\n")).unwrap();
    assert_eq!(shared.batch_config().unwrap().shared_fluid, Some(2));
    let run = |s: &chemoswim::env::Scenario| {
        let mut e = s.build_cpu(2).unwrap();
        for k in 0..12 {
            let a: Vec<f64> = (0..18).map(|i| (0.9 * i as f64 + 1.1 * k as f64).sin()).collect();
            let out = e.step(&a).unwrap();
            assert!(out.failures.is_empty(), "{}, step {k}: {:?}", s.name, out.failures);
        }
        e.state().pose.clone()
    };
    let (pa, ps) = (run(&alone), run(&shared));
    let moved = pa.iter().zip(&ps).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(moved > 1e-5, "the pair moved as two alone ({moved:e})");
}

#[test]
fn still_bodies_in_one_fluid_are_carried_by_a_uniform_flow_exactly() {
    // Rigid, force-free bodies in a uniform stream move with it and exert no force, however
    // close: every swimmer's motion is the stream's, the forces vanish.
    use chemoswim::sim::stokes::flow::FlowConfig;
    let sw = Swimmer::chain(9).unwrap();
    let mut r = rng(37);
    let flow = FlowConfig::Uniform { ux: 0.3, uy: -0.2 };
    let cases: Vec<(Pose, Vec<f64>)> = (0..5)
        .map(|i| {
            (
                Pose { x: 1.2 * i as f64, y: 0.4 * (i % 2) as f64, heading: 0.1 * i as f64 },
                random_shape(&sw, &mut r, 0.4),
            )
        })
        .collect();
    let zero = vec![0.0; 9];
    for solve in [SharedSolve::Direct, SharedSolve::Iterative] {
        let mut solvers: Vec<Solver> = cases.iter().map(|_| solver(sw)).collect();
        let inputs: Vec<SolveInput> = cases
            .iter()
            .map(|(p, t)| SolveInput { pose: *p, theta: t, rates: &zero, flow: Some(&flow), time: 0.0 })
            .collect();
        let mut shared = SharedFluid::with_solve(solve);
        let mut refs: Vec<&mut Solver> = solvers.iter_mut().collect();
        for (k, m) in shared.solve_motions(&mut refs, &inputs).unwrap().iter().enumerate() {
            assert!(
                (m.velocity[0] - 0.3).abs() < 1e-10
                    && (m.velocity[1] + 0.2).abs() < 1e-10
                    && m.rotation_rate.abs() < 1e-10,
                "{solve:?}, swimmer {k}: {m:?}"
            );
        }
    }
}

#[test]
fn rings_in_one_fluid_stay_closed_and_feel_each_other() {
    // Two N = 20 rings side by side under the ring's bound rule (`stop`), 10 RL steps of
    // persistent strokes: every stage's midpoint is closed only to O(dt^2) and must still be
    // solved, every step ends closed (1e-8), and together they move otherwise than alone.
    use chemoswim::batch::{Backend, BatchConfig, BatchState, CpuBackend, SolveChoice};
    use chemoswim::sim::dynamics::AtBound;
    let sw = Swimmer::ring(20).unwrap();
    let mut state = BatchState::rest(&sw, 2);
    state.pose[4] = 0.5;
    let mut cfg = BatchConfig::new(sw);
    (cfg.solve, cfg.null_rule.at_bound) = (SolveChoice::Direct, AtBound::Stop);
    let mut together = CpuBackend::new(BatchConfig { shared_fluid: Some(2), ..cfg }, 2, &state).unwrap();
    let mut alone = CpuBackend::new(cfg, 2, &state).unwrap();
    let a: Vec<f64> = (0..40).map(|i| (0.7 * i as f64).sin()).collect();
    let mut moved = 0.0f64;
    for step in 0..10 {
        let (ot, oa) = (together.step(&a).unwrap(), alone.step(&a).unwrap());
        assert!(ot.failures.is_empty(), "step {step}: {:?}", ot.failures);
        for i in 0..2 {
            sw.check_shape(&ot.theta[20 * i..20 * (i + 1)]).unwrap();
        }
        moved = ot.pose.iter().zip(&oa.pose).map(|(x, y)| (x - y).abs()).fold(moved, f64::max);
    }
    assert!(moved > 1e-4, "the rings moved as alone ({moved:e})");
}
