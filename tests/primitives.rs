//! Symmetry-encoded primitives: each derived chain primitive swims in its intended direction,
//! and exactly as the symmetry predicts from the trained skill it comes from.

use chemoswim::env::Scenario;
use chemoswim::hierarchy::primitives::{ChainPrimitive, ChainPrimitives};
use chemoswim::hierarchy::train::Policy;
use std::path::Path;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Centroids and mean rotation rates of the six primitives run side by side from straight.
fn run_primitives(prims: &ChainPrimitives, substep: f64, steps: usize) -> (Vec<Vec<[f64; 2]>>, [f64; 6]) {
    let text = std::fs::read_to_string(root().join("configs/scenarios/skill-chain-forward.toml")).unwrap();
    let mut s = Scenario::from_toml(&text).unwrap();
    s.batch = 6;
    s.time.substep = Some(substep);
    let mut env = s.build_cpu(2).unwrap();
    let n = 9;
    let mut traj = vec![Vec::new(); 6];
    let mut rot = [0.0f64; 6];
    for _ in 0..steps {
        let obs = env.observations();
        let mut a = Vec::with_capacity(6 * n);
        for (k, which) in ChainPrimitive::ALL.iter().enumerate() {
            a.extend(prims.act(*which, &obs[k * n..(k + 1) * n]).iter().map(|&x| f64::from(x)));
        }
        let out = env.step(&a).unwrap();
        for k in 0..6 {
            traj[k].push(out.info[k].centroid);
            rot[k] += out.info[k].rotation_rate / steps as f64;
            assert!(!out.info[k].null, "primitive {} took a null step", k + 1);
        }
    }
    (traj, rot)
}

/// The largest deviations from the mirror and the fore-aft symmetries over a run.
// The time index runs over six trajectories at once.
#[allow(clippy::needless_range_loop)]
fn symmetry_errors(traj: &[Vec<[f64; 2]>]) -> (f64, f64) {
    let c0 = [0.5, 0.0];
    let (mut worst_mirror, mut worst_flip) = (0.0f64, 0.0f64);
    for t in 0..traj[0].len() {
        let (f, lf) = (traj[0][t], traj[1][t]);
        let d = |k: usize, w: [f64; 2]| (traj[k][t][0] - w[0]).abs().max((traj[k][t][1] - w[1]).abs());
        worst_mirror = worst_mirror.max(d(5, [lf[0], -lf[1]]));
        worst_flip = worst_flip
            .max(d(3, [2.0 * c0[0] - f[0], -f[1]]))
            .max(d(2, [2.0 * c0[0] - lf[0], -lf[1]]))
            .max(d(4, [2.0 * c0[0] - lf[0], lf[1]]));
    }
    (worst_mirror, worst_flip)
}

#[test]
fn the_six_chain_primitives_follow_their_symmetries() {
    let p = |n: &str| Policy::load(&root().join("policies").join(n)).unwrap();
    let prims = ChainPrimitives::new(p("chain-forward"), p("chain-left-forward")).unwrap();
    let steps = 150;
    let (traj, rot) = run_primitives(&prims, 0.02, steps);
    let last: Vec<[f64; 2]> = traj.iter().map(|t| *t.last().unwrap()).collect();
    eprintln!("end centroids {last:?}, rotation rates {rot:?}");
    let c0 = [0.5, 0.0];
    // Intended directions over the first 20 steps (the turning ones circle later): 1, 2, 6
    // towards the front tip (+x), 3, 4, 5 towards the rear.
    let early: Vec<f64> = traj.iter().map(|t| t[19][0] - c0[0]).collect();
    eprintln!("x displacement after 20 steps: {early:?}");
    for k in [0, 1, 5] {
        assert!(early[k] > 0.01, "primitive {} swims forward: {early:?}", k + 1);
    }
    for k in [2, 3, 4] {
        assert!(early[k] < -0.01, "primitive {} swims backward: {early:?}", k + 1);
    }
    // Left turns counter-clockwise, right turns clockwise (rotation of link 1; for the flipped
    // primitives link 1 is the old front link, whose turn differs by the shape's change).
    assert!(rot[1] > 0.05 && rot[2] > 0.05 && rot[4] < -0.05 && rot[5] < -0.05, "{rot:?}");
    // The symmetries, step by step: backward = forward rotated by pi about the start's
    // centroid; right-forward = left-forward mirrored; left-backward = left-forward rotated by
    // pi; right-backward = left-forward mirrored and rotated.
    let (worst_mirror, worst_flip) = symmetry_errors(&traj);
    eprintln!("worst deviation from the symmetry: mirror {worst_mirror:.2e} L, fore-aft {worst_flip:.2e} L");
    // The mirror keeps the link numbering, so the discrete dynamics mirror exactly.
    assert!(worst_mirror < 1e-9, "mirror symmetry broken by {worst_mirror}");
    // The flipped chain's pose is integrated from its other end (vertex 0 is the old front
    // tip), and the RK2 midpoint rule is not invariant under a change of reference point: the
    // two agree to the time discretization, O(dt^2) (measured 1.05e-3 L for the turning pair
    // after 150 steps, 1.6e-5 L for forward/backward).
    assert!(worst_flip < 3e-3, "fore-aft symmetry broken by {worst_flip}");
    // ... and that is all it is: a 4x smaller substep shrinks it about 16x.
    let (_, fine) = symmetry_errors(&run_primitives(&prims, 0.005, steps).0);
    eprintln!("fore-aft deviation with substep 0.005: {fine:.2e} L");
    assert!(fine < worst_flip / 8.0, "{fine} vs {worst_flip}");
    assert!((rot[5] + rot[1]).abs() < 1e-4 && (rot[4] + rot[2]).abs() < 1e-4, "mirror pairs: {rot:?}");
}

#[test]
fn ring_primitive_k_swims_along_polarity_k() {
    // The deterministic ring policy reaches a pinched shape (two vertices at the minimum
    // distance) after 41 steps and stays there; measure before.
    ring_primitives_swim_along_their_polarities("ring-forward", "skill-ring-forward", 40);
}

/// The extensible ring's primitives turn the strains with the angles (each link's strain goes
/// with the link): primitive k is the shipped skill's motion turned by 2 pi k / N as well.
/// Measured over 30 steps: between steps 30 and 40 the `stop` rule holds a strain or a vertex
/// pair in one relabelling and not in another (a bound met within round-off), and primitives 5
/// and 10 then part from 0 and 15 by 4.5 % in speed and 0.012 rad in direction.
#[test]
fn extensible_ring_primitive_k_swims_along_polarity_k() {
    ring_primitives_swim_along_their_polarities("extensible-ring-forward", "skill-extensible-ring-forward", 30);
}

fn ring_primitives_swim_along_their_polarities(policy: &str, scenario: &str, steps: usize) {
    use chemoswim::hierarchy::primitives::RingPrimitives;
    let skill = Policy::load(&root().join("policies").join(policy)).unwrap();
    let prims = RingPrimitives::new(skill).unwrap();
    let n = prims.len();
    let text = std::fs::read_to_string(root().join(format!("configs/scenarios/{scenario}.toml"))).unwrap();
    let mut s = Scenario::from_toml(&text).unwrap();
    let ks = [0usize, 1, 5, 10, 15];
    s.batch = ks.len();
    let mut env = s.build_cpu(2).unwrap();
    // Observations per ring (angles, and strains when the links stretch).
    let d = env.observations().len() / ks.len();
    let start: Vec<[f64; 2]> = (0..ks.len()).map(|i| env.centroid(i)).collect();
    for _ in 0..steps {
        let obs = env.observations();
        let a: Vec<f64> = ks
            .iter()
            .enumerate()
            .flat_map(|(i, &k)| prims.act(k, &obs[i * d..(i + 1) * d]).into_iter().map(f64::from).collect::<Vec<_>>())
            .collect();
        env.step(&a).unwrap();
    }
    let disp: Vec<[f64; 2]> =
        (0..ks.len()).map(|i| [env.centroid(i)[0] - start[i][0], env.centroid(i)[1] - start[i][1]]).collect();
    let dir0 = disp[0][1].atan2(disp[0][0]);
    let speed0 = disp[0][0].hypot(disp[0][1]);
    eprintln!("displacements {disp:?}");
    assert!(speed0 > 0.05, "{policy}: primitive 0 swims: {speed0}");
    for (i, &k) in ks.iter().enumerate().skip(1) {
        // Relabelling the regular polygon's vertices by k rotates it by 2 pi k / N, so primitive
        // k's motion is primitive 0's rotated by that angle (up to RK2's reference point, as
        // for the chain's flip).
        let dir = disp[i][1].atan2(disp[i][0]);
        let turn = (dir - dir0).rem_euclid(std::f64::consts::TAU);
        let want = (std::f64::consts::TAU * k as f64 / n as f64).rem_euclid(std::f64::consts::TAU);
        let err = (turn - want + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        let speed = disp[i][0].hypot(disp[i][1]);
        eprintln!("k = {k}: direction turned {turn:.4} rad, expected {want:.4}; speed ratio {:.5}", speed / speed0);
        // Measured: direction within 2e-4 rad, speed within 3.3e-4.
        assert!(err.abs() < 2e-3 && (speed / speed0 - 1.0).abs() < 2e-3, "{policy}: k = {k}");
    }
}
