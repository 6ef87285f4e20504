//! The star body plan (arms joined at a hub) against the chain it contains, its symmetries
//! and its geometry rules.

mod common;
use chemoswim::sim::config::SwimmerConfig;
use chemoswim::sim::dynamics::{State, Stepper, TimeConfig};
use chemoswim::sim::stokes::solver::SolveInput;
use chemoswim::sim::stokes::{DiscretizationConfig, QuadratureWeights, Solver};
use chemoswim::sim::swimmer::{BoundKind, Pose, Swimmer, Topology};
use common::*;
use rand::RngExt;
use std::f64::consts::PI;

fn solver(sw: Swimmer, weights: QuadratureWeights) -> Solver {
    let cfg = DiscretizationConfig { quadrature_weights: weights, ..DiscretizationConfig::default() };
    Solver::new(sw, &cfg, 1.0).unwrap()
}

fn input<'a>(pose: Pose, theta: &'a [f64], rates: &'a [f64]) -> SolveInput<'a> {
    SolveInput { pose, theta, rates, flow: None, time: 0.0 }
}

fn stepper(sw: Swimmer) -> Stepper {
    let bounds = sw.bounds(BoundKind::default()).unwrap();
    Stepper::new(solver(sw, QuadratureWeights::default()), TimeConfig::default(), bounds, 1.0).unwrap()
}

/// A travelling wave of every angle, the same law for any body.
fn wave(t: f64, _theta: &[f64], out: &mut [f64]) {
    let n = out.len();
    for (i, o) in out.iter_mut().enumerate() {
        *o = 0.4 * (1.3 * t - 2.0 * PI * i as f64 / n as f64).cos();
    }
}

#[test]
fn a_star_of_one_arm_is_the_chain_bit_for_bit() {
    let (star, chain) = (Swimmer::star(1, 10, 1.0).unwrap(), Swimmer::chain(9).unwrap());
    assert_eq!((star.hinges(), star.links(), star.vertices_count()), (9, 10, 11));
    let mut r = rng(11);
    let theta = random_shape(&chain, &mut r, 0.6);
    let start = State { pose: random_pose(&mut r), theta, time: 0.0 };
    let (mut a, mut b) = (start.clone(), start);
    let (mut sa, mut sb) = (stepper(star), stepper(chain));
    for _ in 0..5 {
        let ra = sa.advance(&mut a, 0.2, &wave).unwrap();
        let rb = sb.advance(&mut b, 0.2, &wave).unwrap();
        assert_eq!(a, b, "the states part");
        assert_eq!(ra.mean_pressure, rb.mean_pressure);
    }
    for w in [QuadratureWeights::Trapezoid, QuadratureWeights::Uniform] {
        let (mut s, mut c) = (solver(star, w), solver(chain, w));
        let rates = vec![0.3; 9];
        let ps = s.solve(&input(a.pose, &a.theta, &rates)).unwrap();
        let pc = c.solve(&input(a.pose, &a.theta, &rates)).unwrap();
        assert_eq!(ps.motion, pc.motion, "{w:?}");
        assert_eq!(ps.pressure, pc.pressure, "{w:?}");
    }
}

/// The star of two arms of `m` links whose hub is the chain's middle vertex: arm 0 runs from
/// the middle to the front tip, arm 1 from the middle back to the rear tip.
fn folded(chain_theta: &[f64], m: usize) -> Vec<f64> {
    let mut out: Vec<f64> = chain_theta[m..].to_vec();
    // The hub: arm 1's first link (the chain's link m - 1 reversed) against its rest
    // direction pi from arm 0's.
    out.push(-chain_theta[m - 1]);
    out.extend((1..m).map(|k| -chain_theta[m - 1 - k]));
    out
}

#[test]
fn a_two_armed_star_is_the_chain_held_at_its_middle() {
    let m = 5;
    let (star, chain) = (Swimmer::star(2, m, 1.0).unwrap(), Swimmer::chain(2 * m - 1).unwrap());
    let mut r = rng(12);
    for w in [QuadratureWeights::Trapezoid, QuadratureWeights::Uniform] {
        let (mut s, mut c) = (solver(star, w), solver(chain, w));
        for _ in 0..10 {
            let theta = random_shape(&chain, &mut r, 0.6);
            let rates: Vec<f64> = (0..chain.hinges()).map(|_| r.random_range(-1.0..1.0)).collect();
            let pose = random_pose(&mut r);
            let vc = chain.vertices(pose, &theta);
            let mid = vc[m];
            let heading = (vc[m + 1][1] - mid[1]).atan2(vc[m + 1][0] - mid[0]);
            let (ts, rs) = (folded(&theta, m), folded(&rates, m));
            let star_pose = Pose { x: mid[0], y: mid[1], heading };
            // The same body in the same place.
            let vs = star.vertices(star_pose, &ts);
            // Arm 0's vertices are the chain's from the middle to the front, arm 1's from the
            // middle to the rear.
            let pairs: Vec<(usize, usize)> =
                (0..=m).map(|k| (k, m + k)).chain((1..=m).map(|k| (m + k, m - k))).collect();
            for &(a, b) in &pairs {
                let (p, q) = (vs[a], vc[b]);
                assert!((p[0] - q[0]).hypot(p[1] - q[1]) < 1e-13, "vertex {a}: {p:?} vs {q:?}");
            }
            let sc = c.solve(&input(pose, &theta, &rates)).unwrap();
            let ss = s.solve(&input(star_pose, &ts, &rs)).unwrap();
            // The same motion: the rotation of the middle link (link 1's plus the rates up to it)
            // and the velocity of the middle vertex.
            let spin = sc.motion.rotation_rate + rates[..m].iter().sum::<f64>();
            assert!((ss.motion.rotation_rate - spin).abs() < 1e-10, "{w:?}: {} vs {spin}", ss.motion.rotation_rate);
            let us = ss.motion.velocity;
            let uc = middle_velocity(&chain, pose, &theta, &rates, sc.motion.velocity, sc.motion.rotation_rate, m);
            let scale = uc[0].hypot(uc[1]).max(1e-3);
            assert!((us[0] - uc[0]).hypot(us[1] - uc[1]) < 1e-10 * scale.max(1.0), "{w:?}: {us:?} vs {uc:?}");
            for &(a, b) in &pairs {
                let (p, q) = (ss.pressure[a], sc.pressure[b]);
                assert!((p - q).abs() < 1e-9 * q.abs().max(1.0), "pressure at vertex {a}: {p} vs {q}");
            }
        }
    }
}

/// Lab velocity of the chain's vertex `k`: the rigid motion of link 1 plus the deformation.
fn middle_velocity(
    sw: &Swimmer,
    pose: Pose,
    theta: &[f64],
    rates: &[f64],
    u0: [f64; 2],
    w0: f64,
    k: usize,
) -> [f64; 2] {
    let l = sw.link_length();
    let (mut dir, mut spin) = (pose.heading, w0);
    let (mut vx, mut vy) = (u0[0], u0[1]);
    for j in 0..k {
        // Each link turns at the rigid rotation plus the rates before it.
        vx -= l * spin * dir.sin();
        vy += l * spin * dir.cos();
        dir += theta[j];
        spin += rates[j];
    }
    [vx, vy]
}

/// The angles of a star whose arms all carry the same angles `arm` (the hub's at rest).
fn symmetric(k: usize, arm: &[f64]) -> Vec<f64> {
    let mut out = arm.to_vec();
    for _ in 1..k {
        out.push(0.0);
        out.extend_from_slice(arm);
    }
    out
}

#[test]
fn a_k_fold_symmetric_stroke_does_not_translate_the_hub() {
    let mut r = rng(13);
    for (k, m) in [(3, 3), (4, 3), (5, 2)] {
        let sw = Swimmer::star(k, m, 1.0).unwrap();
        let mut s = solver(sw, QuadratureWeights::Uniform);
        for _ in 0..5 {
            let arm: Vec<f64> = (0..m - 1).map(|_| r.random_range(-0.5..0.5)).collect();
            let arm_rates: Vec<f64> = (0..m - 1).map(|_| r.random_range(-1.0..1.0)).collect();
            let (theta, rates) = (symmetric(k, &arm), symmetric(k, &arm_rates));
            let sol = s.solve(&input(random_pose(&mut r), &theta, &rates)).unwrap();
            let u = sol.motion.velocity;
            assert!(u[0].hypot(u[1]) < 1e-12, "K = {k}: the hub moves at {u:?}");
            // One arm out of step: the hub moves.
            let mut odd = rates.clone();
            odd[0] += 0.5;
            let moved = s.solve(&input(Pose::default(), &theta, &odd)).unwrap().motion.velocity;
            assert!(moved[0].hypot(moved[1]) > 1e-4, "K = {k}: {moved:?}");
        }
    }
}

#[test]
fn a_mirrored_stroke_gives_the_mirrored_motion() {
    let (k, m) = (3, 3);
    let sw = Swimmer::star(k, m, 1.0).unwrap();
    let mut s = solver(sw, QuadratureWeights::Trapezoid);
    let mut r = rng(14);
    // Mirrored in the body's x axis (arm 0's first link): arm 0 onto itself, arm a onto arm
    // K - a, every angle negated.
    let mirror = |v: &[f64]| -> Vec<f64> {
        let arm = |a: usize| &v[a * m..a * m + m - 1];
        let hub = |a: usize| if a == 0 { 0.0 } else { v[a * m - 1] };
        let mut out: Vec<f64> = arm(0).iter().map(|x| -x).collect();
        for a in 1..k {
            let src = k - a;
            out.push(-hub(src));
            out.extend(arm(src).iter().map(|x| -x));
        }
        out
    };
    for _ in 0..10 {
        let theta = random_shape(&sw, &mut r, 0.6);
        let rates: Vec<f64> = (0..sw.hinges()).map(|_| r.random_range(-1.0..1.0)).collect();
        let pose = Pose { x: 0.3, y: -0.2, heading: 0.0 };
        let a = s.solve(&input(pose, &theta, &rates)).unwrap();
        // The primitives' mirror is this one, and undoes itself.
        use chemoswim::hierarchy::primitives::star_mirrored;
        assert_eq!(star_mirrored(&theta, k, m), mirror(&theta));
        assert_eq!(star_mirrored(&star_mirrored(&theta, k, m), k, m), theta);
        let b_ = sw.bounds(BoundKind::default()).unwrap();
        assert_eq!(b_.violations(&theta).is_empty(), b_.violations(&mirror(&theta)).is_empty());
        let mirrored = Pose { x: 0.3, y: 0.2, heading: 0.0 };
        let b = s.solve(&input(mirrored, &mirror(&theta), &mirror(&rates))).unwrap();
        let (ua, ub) = (a.motion.velocity, b.motion.velocity);
        let scale = ua[0].hypot(ua[1]).max(a.motion.rotation_rate.abs());
        assert!((ua[0] - ub[0]).abs() < 1e-11 * scale && (ua[1] + ub[1]).abs() < 1e-11 * scale, "{ua:?} vs {ub:?}");
        assert!((a.motion.rotation_rate + b.motion.rotation_rate).abs() < 1e-11 * scale);
        assert!(a.force_residual < 1e-10 && a.torque_residual < 1e-10);
    }
}

#[test]
fn a_reciprocal_stroke_returns_the_star_to_where_it_started() {
    // Out along a path of shapes and back along the same path: the scallop theorem, to the
    // integrator's error (RK2, falling fourfold when the substep halves).
    let sw = Swimmer::star(3, 3, 1.0).unwrap();
    let out = |t: f64, _: &[f64], o: &mut [f64]| {
        for (i, v) in o.iter_mut().enumerate() {
            *v = 0.5 * ((i as f64 + 1.0) * 0.7).sin() * (PI * t).cos();
        }
    };
    let drift = |substep: f64| {
        let bounds = sw.bounds(BoundKind::default()).unwrap();
        let time = TimeConfig { substep: Some(substep), ..TimeConfig::default() };
        let mut st = Stepper::new(solver(sw, QuadratureWeights::default()), time, bounds, 1.0).unwrap();
        let mut state = State { pose: Pose::default(), theta: sw.rest_shape(), time: 0.0 };
        // One period of cos(pi t): out for t in [0, 1], back in [1, 2].
        st.advance(&mut state, 2.0, &out).unwrap();
        assert!(state.theta.iter().all(|t| t.abs() < 1e-3), "the shape returns: {:?}", state.theta);
        state.pose.x.hypot(state.pose.y) + state.pose.heading.abs()
    };
    assert_drift_converges(drift(0.05), drift(0.025), 1e-5);
}

#[test]
fn star_geometry_hub_arms_and_crossing() {
    let sw = Swimmer::star(3, 2, 1.0).unwrap();
    assert_eq!((sw.hinges(), sw.links(), sw.vertices_count(), sw.tips()), (5, 6, 7, vec![2, 4, 6]));
    let v = sw.vertices(Pose::default(), &sw.rest_shape());
    let l = 1.0 / 6.0;
    for a in 0..3 {
        let dir = 2.0 * PI * a as f64 / 3.0;
        for (i, vertex) in [(1, 2 * a + 1), (2, 2 * a + 2)] {
            let want = [i as f64 * l * dir.cos(), i as f64 * l * dir.sin()];
            assert!((v[vertex][0] - want[0]).abs() < 1e-15 && (v[vertex][1] - want[1]).abs() < 1e-15);
        }
    }
    // Rest: the centroid is the hub.
    let c = sw.centroid(Pose::default(), &sw.rest_shape());
    assert!(c[0].abs() < 1e-15 && c[1].abs() < 1e-15);
    assert_eq!(sw.crossing(&sw.rest_shape()), None);
    // Arm 1 turned onto arm 0 at the hub (rest 2 pi / 3 away) folds onto it.
    let mut folded = sw.rest_shape();
    folded[1] = -2.0 * PI / 3.0;
    assert_eq!(sw.crossing(&folded), Some((0, 2)));
    // Arm 0's outer link bent round onto arm 1 crosses its first link.
    let three = Swimmer::star(3, 3, 1.0).unwrap();
    let mut bent = three.rest_shape();
    (bent[0], bent[1]) = (2.0, 1.4);
    assert_eq!(three.crossing(&bent), Some((2, 3)));
    // Non-adjacent vertices: the first vertices of two arms are 2 l sin(pi / 3) apart.
    let d = sw.min_vertex_distance(&sw.rest_shape());
    assert!((d - 2.0 * l * (PI / 3.0).sin()).abs() < 1e-14, "{d}");
}

#[test]
fn a_gap_gradient_of_the_star_matches_finite_differences() {
    let sw = Swimmer::star(3, 3, 1.0).unwrap();
    let mut r = rng(15);
    let theta = random_shape(&sw, &mut r, 0.5);
    let n = sw.hinges();
    for gap in [
        chemoswim::sim::swimmer::Gap { vertex: 3, from: 6, to: 6 },
        chemoswim::sim::swimmer::Gap { vertex: 9, from: 4, to: 5 },
        chemoswim::sim::swimmer::Gap { vertex: 0, from: 2, to: 3 },
    ] {
        let mut grad = vec![0.0; n];
        sw.gap_gradient(&theta, gap, &mut grad);
        for j in 0..n {
            let h = 1e-6;
            let (mut p, mut q) = (theta.clone(), theta.clone());
            p[j] += h;
            q[j] -= h;
            let fd = (sw.gap_length(&p, gap) - sw.gap_length(&q, gap)) / (2.0 * h);
            assert!((grad[j] - fd).abs() < 1e-7, "{gap:?} angle {j}: {} vs {fd}", grad[j]);
        }
    }
}

/// Relabelling the arms (the star primitives' symmetry) describes the same body: turned by k
/// arms, with the pose moved to arm k's first link, the star has the same vertices and, under
/// the turned rates, the same centroid velocity; its frame turns with arm k's hub rate added.
#[test]
fn turning_a_star_by_whole_arms_is_the_same_body() {
    use chemoswim::hierarchy::primitives::star_turned;
    let mut r = rng(16);
    for (k_arms, m) in [(3, 3), (4, 2)] {
        let sw = Swimmer::star(k_arms, m, 1.0).unwrap();
        let mut s = solver(sw, QuadratureWeights::Uniform);
        for by in 0..k_arms {
            let theta = random_shape(&sw, &mut r, 0.6);
            let rates: Vec<f64> = (0..sw.hinges()).map(|_| r.random_range(-1.0..1.0)).collect();
            let (tt, tr) = (star_turned(&theta, k_arms, m, by), star_turned(&rates, k_arms, m, by));
            assert_eq!(star_turned(&tt, k_arms, m, (k_arms - by) % k_arms), theta, "turning back");
            let pose = random_pose(&mut r);
            let hub = |v: &[f64], a: usize| if a == 0 { 0.0 } else { v[a * m - 1] };
            let turned_pose =
                Pose { heading: pose.heading + 2.0 * PI * by as f64 / k_arms as f64 + hub(&theta, by), ..pose };
            let (va, vb) = (sw.vertices(pose, &theta), sw.vertices(turned_pose, &tt));
            for (j, q) in vb.iter().enumerate().skip(1) {
                // Vertex j of the turned star is vertex j + by M (mod the arms) of the original.
                let arm = (j - 1) / m;
                let p = va[((arm + by) % k_arms) * m + (j - 1) % m + 1];
                assert!((p[0] - q[0]).hypot(p[1] - q[1]) < 1e-13, "K = {k_arms}, by {by}, vertex {j}");
            }
            let (a, b) =
                (s.solve(&input(pose, &theta, &rates)).unwrap(), s.solve(&input(turned_pose, &tt, &tr)).unwrap());
            let (ca, cb) = (a.centroid_velocity, b.centroid_velocity);
            assert!((ca[0] - cb[0]).hypot(ca[1] - cb[1]) < 1e-11, "centroid {ca:?} vs {cb:?}");
            let spin = a.motion.rotation_rate + hub(&rates, by);
            assert!((b.motion.rotation_rate - spin).abs() < 1e-11);
        }
    }
}

/// The hub's bound is on the separations of neighbouring arms, so it holds for every
/// labelling of the arms: a shape and its turned copies are admissible together.
#[test]
fn the_hub_bound_is_the_same_for_every_labelling_of_the_arms() {
    use chemoswim::hierarchy::primitives::star_turned;
    let sw = Swimmer::star(3, 3, 1.0).unwrap();
    let b = sw.bounds(BoundKind::default()).unwrap();
    let hat = b.upper;
    let mut r = rng(17);
    let (mut inside, mut outside) = (0, 0);
    for _ in 0..2000 {
        let theta: Vec<f64> = (0..sw.hinges()).map(|_| r.random_range(-1.5 * hat..1.5 * hat)).collect();
        let ok = b.violations(&theta).is_empty();
        for by in 1..3 {
            assert_eq!(b.violations(&star_turned(&theta, 3, 3, by)).is_empty(), ok, "{theta:?} turned by {by}");
        }
        if ok { inside += 1 } else { outside += 1 }
    }
    assert!(inside > 30 && outside > 100, "{inside} inside, {outside} outside");
    // Arm 2 turned hat + 0.1 away from arm 0 (arm 1 following by 0.3) breaks the bound between
    // arms 2 and 0 only (arm 0's side has no variable: arm 2's hub angle is held); arms 1 and 2
    // turned together by 0.6 break none.
    let mut t = sw.rest_shape();
    (t[2], t[5]) = (-0.3, -(hat + 0.1));
    assert_eq!(b.violations(&t), vec![5]);
    let (mut u, mut w) = (sw.rest_shape(), sw.rest_shape());
    (u[2], u[5]) = (0.6, 0.6);
    assert!(0.6 < hat && b.violations(&u).is_empty());
    // Arm 1 against arm 2: both hub angles are held.
    (w[2], w[5]) = (0.5, -0.5);
    assert_eq!(b.violations(&w), vec![2, 5]);
}

#[test]
fn star_configs_say_what_they_lack() {
    let parse = |text: &str| toml::from_str::<SwimmerConfig>(text).unwrap().build();
    let sw = parse("topology = \"star\"\narms = 4\narm_links = 3").unwrap();
    assert_eq!((sw.topology(), sw.arms(), sw.arm_links(), sw.hinges()), (Topology::Star, 4, 3, 11));
    assert!(parse("topology = \"star\"\narms = 4\narm_links = 3\nhinges = 11").is_ok());
    let err = |text: &str| parse(text).unwrap_err().to_string();
    assert!(err("topology = \"star\"\narms = 4\narm_links = 3\nhinges = 9").contains("has 11"));
    assert!(err("topology = \"star\"\narms = 4").contains("arm_links"));
    assert!(err("topology = \"chain\"\nhinges = 9\narms = 2").contains("star only"));
    assert!(err("topology = \"chain\"").contains("hinges"));
    assert!(err("topology = \"star\"\narms = 0\narm_links = 3").contains("arms"));
    assert!(Swimmer::new(Topology::Star, 8, 1.0).unwrap_err().to_string().contains("arms"));
    // Round trip through the config.
    let back = SwimmerConfig::of(&sw, BoundKind::default());
    assert_eq!(back.build().unwrap(), sw);
}
