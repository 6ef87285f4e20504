//! The force- and torque-free solve with a no-slip plane wall (`Solver::with_wall`) and the
//! steric contact force: the wall-free limit, the symmetries the wall leaves, Blake's mobility
//! correction, the force balance with external forces, no slip on the wall, and time stepping
//! into the wall.

mod common;
use chemoswim::sim::dynamics::{AtContact, Integrator, NullRule, State, Stepper, TimeConfig};
use chemoswim::sim::gait::Gait;
use chemoswim::sim::stokes::flow::FlowConfig;
use chemoswim::sim::stokes::krylov::GmresConfig;
use chemoswim::sim::stokes::solver::{RigidMotion, SolveInput};
use chemoswim::sim::stokes::wall::{PlaneWall, PlateHydrodynamics, PlateObstacle, Steric};
use chemoswim::sim::stokes::{DiscretizationConfig, HardContact, SolveMode, Solver};
use chemoswim::sim::swimmer::{BoundKind, Pose, Swimmer};
use common::*;
use rand::RngExt;
use std::f64::consts::PI;

fn solver(sw: Swimmer) -> Solver {
    Solver::new(sw, &DiscretizationConfig::default(), 1.0).unwrap()
}

fn wall_solver(sw: Swimmer, y: f64, steric: Option<Steric>) -> Solver {
    solver(sw).with_wall(PlaneWall { y }, steric).unwrap()
}

fn motion_diff(a: &RigidMotion, b: &RigidMotion) -> f64 {
    (a.velocity[0] - b.velocity[0])
        .abs()
        .max((a.velocity[1] - b.velocity[1]).abs())
        .max((a.rotation_rate - b.rotation_rate).abs())
}

fn motion_scale(a: &RigidMotion) -> f64 {
    a.velocity[0].abs().max(a.velocity[1].abs()).max(a.rotation_rate.abs())
}

fn lowest_vertex(sw: &Swimmer, pose: Pose, theta: &[f64]) -> f64 {
    sw.vertices(pose, theta).iter().map(|p| p[1]).fold(f64::INFINITY, f64::min)
}

/// A random shape, rates and pose whose lowest vertex lies `lo..hi` above the wall `y = 0`
/// (inside the default steric cutoff 0.5, so the contact force acts).
fn near_wall_case(sw: &Swimmer, r: &mut rand::rngs::StdRng, lo: f64, hi: f64) -> (Vec<f64>, Vec<f64>, Pose) {
    let theta = random_shape(sw, r, 0.8);
    let rates = random_rates(sw, &theta, r);
    let mut pose = random_pose(r);
    let target = r.random_range(lo..hi);
    pose.y += target - lowest_vertex(sw, pose, &theta);
    (theta, rates, pose)
}

#[test]
fn far_from_the_wall_the_solve_is_the_free_one() {
    // A swimmer is force-free, so its images are those of force dipoles and the motion changes
    // by O(1/h^2): h^2 |difference| / scale must be the same at h = 1e2, 1e3, 1e4 (within 5 %),
    // and tiny at h = 1e4 (measured up to 6e-12: tolerance 1e-10). At h = 1e8 only rounding is
    // left, 1e-14 of the motion (the free block is computed from body-frame offsets, so the
    // large heights cost no accuracy).
    let mut r = rng(1);
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()] {
        let mut free = solver(sw);
        for _ in 0..4 {
            let theta = random_shape(&sw, &mut r, 0.8);
            let rates = random_rates(&sw, &theta, &mut r);
            let pose = random_pose(&mut r);
            let a = free.solve(&input(pose, &theta, &rates)).unwrap().motion;
            let scale = motion_scale(&a);
            let mut scaled = Vec::new();
            for h in [1e2, 1e3, 1e4, 1e8] {
                let mut w = wall_solver(sw, pose.y - h, Some(Steric::default()));
                let b = w.solve(&input(pose, &theta, &rates)).unwrap().motion;
                let rel = motion_diff(&a, &b) / scale;
                eprintln!("{:?} h = {h:e}: relative difference {rel:.3e}, h^2 x it {:.3e}", sw.topology(), h * h * rel);
                if h < 1e5 {
                    scaled.push(h * h * rel);
                }
                if h == 1e4 {
                    assert!(rel < 1e-10, "h = {h}: {rel:e}");
                }
                if h == 1e8 {
                    assert!(rel < 1e-14, "h = {h}: {rel:e}");
                }
            }
            for s in &scaled[1..] {
                assert!((s / scaled[0] - 1.0).abs() < 0.05, "not O(1/h^2): {scaled:?}");
            }
        }
    }
}

#[test]
fn translation_along_the_wall_leaves_the_motion_unchanged() {
    // Shifting along x, or shifting the wall and the swimmer together along y, is an exact
    // symmetry; only the rounding of the lab positions differs: 1e-10 of the motion (velocities
    // here are O(0.01-1)). Configurations 0.005-0.3 L above the wall, steric force on.
    let mut r = rng(2);
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()] {
        let mut s = wall_solver(sw, 0.0, Some(Steric::default()));
        let mut lifted = wall_solver(sw, -2.75, Some(Steric::default()));
        for _ in 0..5 {
            let (theta, rates, pose) = near_wall_case(&sw, &mut r, 0.005, 0.3);
            let a = s.solve(&input(pose, &theta, &rates)).unwrap();
            let scale = motion_scale(&a.motion).max(1e-3);
            for dx in [3.7, -12.3] {
                let moved = Pose { x: pose.x + dx, ..pose };
                let b = s.solve(&input(moved, &theta, &rates)).unwrap();
                let d = motion_diff(&a.motion, &b.motion);
                eprintln!("{:?} shift dx = {dx}: difference {d:.2e} of {scale:.2e}", sw.topology());
                assert!(d < 1e-10 * scale, "dx = {dx}: {d:e}");
            }
            let down = Pose { y: pose.y - 2.75, ..pose };
            let b = lifted.solve(&input(down, &theta, &rates)).unwrap();
            let d = motion_diff(&a.motion, &b.motion);
            eprintln!("{:?} wall and swimmer shifted together: difference {d:.2e}", sw.topology());
            assert!(d < 1e-10 * scale, "wall and swimmer shifted together: {d:e}");
        }
    }
}

#[test]
fn mirror_image_about_a_line_normal_to_the_wall_mirrors_the_motion() {
    // Reflecting x -> 2c - x maps the wall to itself. Chain: vertex 0 goes to its mirror
    // point, the heading phi to pi - phi, the angles and rates change sign, and (U, V, Omega)
    // goes to (-U, V, -Omega). Ring: the mirror turns clockwise, so it is traversed the other
    // way to stay a ring: vertex k goes to the mirror of vertex N - k, the heading is
    // -(direction of the last link), the angles and rates are reversed (theta'_k =
    // theta_{N-2-k}, theta'_{N-1} = theta_{N-1}), and link 1's rotation rate is minus that of
    // the last link, -(Omega + sum_{j<N-1} rate_j). Up to rounding: 1e-10 of the motion.
    let mut r = rng(3);
    let c = 0.8;
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()] {
        let mut s = wall_solver(sw, 0.0, Some(Steric::default()));
        let n = sw.hinges();
        for _ in 0..5 {
            let (theta, rates, pose) = near_wall_case(&sw, &mut r, 0.005, 0.3);
            let a = s.solve(&input(pose, &theta, &rates)).unwrap().motion;
            let (mt, mr, heading, spin): (Vec<f64>, Vec<f64>, f64, f64) = match sw.topology() {
                chemoswim::Topology::Chain => {
                    (theta.iter().map(|t| -t).collect(), rates.iter().map(|t| -t).collect(), PI - pose.heading, 0.0)
                }
                chemoswim::Topology::Ring => {
                    let rev = |v: &[f64]| -> Vec<f64> {
                        (0..n).map(|k| v[if k + 1 < n { n - 2 - k } else { n - 1 }]).collect()
                    };
                    let last = pose.heading + theta[..n - 1].iter().sum::<f64>();
                    (rev(&theta), rev(&rates), -last, rates[..n - 1].iter().sum())
                }
                chemoswim::Topology::Star => unreachable!("only the chain and the ring are looped over"),
            };
            let mp = Pose { x: 2.0 * c - pose.x, y: pose.y, heading };
            let b = s.solve(&input(mp, &mt, &mr)).unwrap().motion;
            let mirrored =
                RigidMotion { velocity: [-b.velocity[0], b.velocity[1]], rotation_rate: -b.rotation_rate - spin };
            let d = motion_diff(&a, &mirrored);
            eprintln!("{:?} mirror: difference {d:.2e} of {:.2e}", sw.topology(), motion_scale(&a));
            assert!(d < 1e-10 * motion_scale(&a).max(1e-3), "mirror: {d:e} ({a:?} vs {b:?})");
        }
    }
}

/// The centroid velocity of a rigid straight chain (N = 9, length 1) lying parallel to the
/// wall at height `h` (no wall for `None`) under a unit load through its centroid along `f`.
fn dragged_chain_velocity(h: Option<f64>, f: [f64; 2]) -> [f64; 2] {
    let sw = Swimmer::chain(9).unwrap();
    let mut s = match h {
        Some(_) => wall_solver(sw, 0.0, None),
        None => solver(sw),
    };
    // The centroid is at (0.5, 0) from vertex 0: torque about vertex 0 = 0.5 f_y.
    s.set_load(f, 0.5 * f[1]).unwrap();
    let (theta, zero) = (vec![0.0; 9], vec![0.0; 9]);
    s.solve(&input(Pose { x: 0.3, y: h.unwrap_or(0.0), heading: 0.0 }, &theta, &zero)).unwrap().centroid_velocity
}

#[test]
fn dragged_rigid_chain_follows_blakes_mobility_correction() {
    // The wall slows the chain (ratio U_wall / U_free < 1, rising monotonically to 1 with h),
    // and for h >> L the reflection method gives the single-blob Blake-Faxen result: the
    // images of the total force F at the body are a uniform flow I F with I = -3 / (16 pi mu h)
    // normal to the wall and -3 / (32 pi mu h) parallel to it, so
    // U_wall / U_free = 1 + I F / U_free. The next terms are relative O((L/h)^2) to the
    // correction 1 - ratio (the image varies along the body; the second reflection is a
    // stresslet's): measured 0.054-0.076 (L/h)^2 for h = 1..100, tolerance 0.1 (L/h)^2.
    for (name, f, pick, coeff) in
        [("normal", [0.0, -1.0], 1usize, 3.0 / (16.0 * PI)), ("parallel", [1.0, 0.0], 0usize, 3.0 / (32.0 * PI))]
    {
        let free = dragged_chain_velocity(None, f)[pick] / (f[0] + f[1]);
        let mut last = 0.0;
        for h in [0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0] {
            let ratio = dragged_chain_velocity(Some(h), f)[pick] / (f[0] + f[1]) / free;
            let predicted = 1.0 - coeff / (h * free);
            let err = ((1.0 - ratio) / (1.0 - predicted) - 1.0).abs();
            eprintln!("{name} h = {h}: U_wall/U_free = {ratio:.6}, Blake-Faxen {predicted:.6}, its error {err:.2e}");
            assert!(ratio < 1.0 && ratio > last, "{name} h = {h}: ratio {ratio} after {last}");
            if h >= 1.0 {
                assert!(err < 0.1 / (h * h), "{name} h = {h}: {err:e}");
            }
            last = ratio;
        }
    }
}

#[test]
fn regularized_forces_balance_the_steric_force() {
    // With the steric force the regularized forces sum to the external force and their torque
    // about vertex 0 to its torque: 1e-10 of the force scale max(1, |F|) (the LU solve leaves
    // rounding). The external force itself is checked against an independent sum of
    // alpha1 / (e^(alpha2 d) - 1) over the vertices within the cutoff (d held at the law's
    // saturation distance below it; 1e-12 relative), and a
    // load adds to it.
    let mut r = rng(4);
    let st = Steric::default();
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()] {
        let mut s = wall_solver(sw, 0.0, Some(st));
        for k in 0..10 {
            let (theta, rates, pose) = near_wall_case(&sw, &mut r, 0.002, 0.2);
            let load = if k % 2 == 1 { ([0.01, -0.02], 0.003) } else { ([0.0; 2], 0.0) };
            s.set_load(load.0, load.1).unwrap();
            let sol = s.solve(&SolveInput { pose, theta: &theta, rates: &rates, flow: None, time: 0.0 }).unwrap();
            let verts = sw.vertices(pose, &theta);
            let (mut fy, mut torque) = (load.0[1], load.1);
            for v in &verts {
                // The law, held below its saturation distance.
                let d = v[1].max(st.saturation());
                let f = if v[1] < st.cutoff { st.alpha1 / ((st.alpha2 * d).exp() - 1.0) } else { 0.0 };
                fy += f;
                torque += (v[0] - pose.x) * f;
            }
            let fx = load.0[0];
            assert!(rel(sol.external_force[1], fy) < 1e-12 && (sol.external_force[0] - fx).abs() < 1e-14);
            assert!(rel(sol.external_torque, torque) < 1e-12);
            let sum = sol.quad_forces.iter().fold([0.0; 2], |a, f| [a[0] + f[0], a[1] + f[1]]);
            let t: f64 = sol
                .quad_points
                .iter()
                .zip(&sol.quad_forces)
                .map(|(x, f)| (x[0] - pose.x) * f[1] - (x[1] - pose.y) * f[0])
                .sum();
            let scale = fy.abs().max(1.0);
            eprintln!(
                "{:?} balance: |F_ext| = {:.3e}, force error {:.2e}, torque error {:.2e}",
                sw.topology(),
                fy.hypot(fx),
                (sum[0] - fx).hypot(sum[1] - fy),
                (t - torque).abs()
            );
            assert!((sum[0] - fx).abs() < 1e-10 * scale && (sum[1] - fy).abs() < 1e-10 * scale, "{sum:?} vs {fy}");
            assert!((t - torque).abs() < 1e-10 * scale, "{t} vs {torque}");
            assert!(sol.force_residual < 1e-10 * scale && sol.torque_residual < 1e-10 * scale);
        }
    }
}

#[test]
fn steric_force_pushes_a_resting_chain_away_from_the_wall() {
    // A straight rigid chain at rest 0.05 L above the wall, no flow: the steric force
    // (N + 2) F(0.05) on its vertices, centred by symmetry, moves it straight up (V > 0,
    // no sideways motion or rotation beyond rounding, 1e-12 of V), and exactly as the same
    // total force applied as a load through the centroid does (same force and torque about
    // vertex 0: 1e-12 of V).
    let sw = Swimmer::chain(9).unwrap();
    let (theta, zero) = (vec![0.0; 9], vec![0.0; 9]);
    let pose = Pose { x: -0.4, y: 0.05, heading: 0.0 };
    let st = Steric::default();
    let mut s = wall_solver(sw, 0.0, Some(st));
    let a = s.solve(&input(pose, &theta, &zero)).unwrap();
    let total = 11.0 * st.force(0.05);
    assert!(rel(a.external_force[1], total) < 1e-12);
    let v = a.centroid_velocity[1];
    eprintln!("steric push at d = 0.05: total force {total:.4e}, V = {v:.4e}");
    assert!(v > 0.0, "the chain must move away from the wall: {v}");
    assert!(a.centroid_velocity[0].abs() < 1e-12 * v && a.motion.rotation_rate.abs() < 1e-12 * v);
    let mut l = wall_solver(sw, 0.0, None);
    l.set_load([0.0, total], 0.5 * total).unwrap();
    let b = l.solve(&input(pose, &theta, &zero)).unwrap();
    assert!(motion_diff(&a.motion, &b.motion) < 1e-12 * v);
    // Beyond the cutoff nothing acts.
    let far = s.solve(&input(Pose { y: 0.6, ..pose }, &theta, &zero)).unwrap();
    assert_eq!(far.external_force, [0.0, 0.0]);
    assert!(motion_scale(&far.motion) < 1e-12);
}

#[test]
fn no_slip_on_the_wall_and_on_the_body() {
    // The field of the solved forces (free Stokeslets plus images) vanishes on the wall: the
    // image system cancels each force exactly there, so only rounding is left, 1e-12 of the
    // largest force's own velocity |f| / (4 pi mu eps). And it equals the body's velocity at
    // the vertices (collocation points), which checks that the body-frame system (lab wall
    // block rotated by the heading) is the lab-frame flow: rigid chains and rings under a load
    // with the steric force on, all vertices, 1e-11 of the velocity scale (measured 1e-14: the
    // solve's rounding against blobs of eps = 0.0025).
    let mut r = rng(5);
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()] {
        let mut s = wall_solver(sw, 0.4, Some(Steric::default()));
        for _ in 0..3 {
            let (theta, _, mut pose) = near_wall_case(&sw, &mut r, 0.005, 0.3);
            pose.y += 0.4;
            let zero = vec![0.0; sw.hinges()];
            s.set_load([r.random_range(-0.1..0.1), r.random_range(-0.1..0.1)], r.random_range(-0.05..0.05)).unwrap();
            let sol = s.solve(&input(pose, &theta, &zero)).unwrap();
            let fmax = sol.quad_forces.iter().map(|f| f[0].hypot(f[1])).fold(0.0, f64::max);
            let scale = fmax / (4.0 * PI * sol.eps);
            let mut worst = 0.0f64;
            for _ in 0..20 {
                let x = [pose.x + r.random_range(-2.0..2.0), 0.4, r.random_range(-0.5..0.5)];
                let u = sol.velocity_at(x);
                let m = u[0].hypot(u[1]).hypot(u[2]);
                worst = worst.max(m / scale);
                assert!(m < 1e-12 * scale, "u = {u:?} on the wall (scale {scale:e})");
            }
            let mut worst_body = 0.0f64;
            let (v0, om) = (sol.motion.velocity, sol.motion.rotation_rate);
            let vscale = v0[0].hypot(v0[1]).max(om.abs());
            for v in sw.vertices(pose, &theta) {
                let u = sol.velocity_at([v[0], v[1], 0.0]);
                let body = [v0[0] - om * (v[1] - pose.y), v0[1] + om * (v[0] - pose.x)];
                worst_body = worst_body.max((u[0] - body[0]).hypot(u[1] - body[1]) / vscale);
                assert!(
                    (u[0] - body[0]).abs() < 1e-11 * vscale && (u[1] - body[1]).abs() < 1e-11 * vscale,
                    "{u:?} vs {body:?}"
                );
                assert_eq!(u[2], 0.0);
            }
            eprintln!("{:?} no slip: on the wall {worst:.2e}, at the vertices {worst_body:.2e}", sw.topology());
        }
    }
}

#[test]
fn dense_and_iterative_solves_agree_with_the_wall() {
    // Fast (faer LU), Reference (nalgebra LU) and GMRES (tolerance 1e-12) on the same wall
    // systems: the LUs agree to rounding, 1e-10 of the motion (measured 2e-15); GMRES to its
    // tolerance times the conditioning, 1e-9 (measured 2e-12, 22-23 iterations).
    let mut r = rng(6);
    let gm = GmresConfig { restart: 60, max_iterations: 2000, tolerance: 1e-12 };
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()] {
        let mut fast = wall_solver(sw, 0.0, Some(Steric::default()));
        let mut reference = wall_solver(sw, 0.0, Some(Steric::default())).with_mode(SolveMode::Reference);
        let mut iterative = wall_solver(sw, 0.0, Some(Steric::default())).with_mode(SolveMode::Gmres(gm));
        for _ in 0..5 {
            let (theta, rates, pose) = near_wall_case(&sw, &mut r, 0.005, 0.3);
            let a = fast.solve(&input(pose, &theta, &rates)).unwrap().motion;
            let b = reference.solve(&input(pose, &theta, &rates)).unwrap().motion;
            let c = iterative.solve(&input(pose, &theta, &rates)).unwrap().motion;
            let scale = motion_scale(&a);
            eprintln!(
                "{:?} modes: fast-reference {:.2e}, fast-gmres {:.2e} (of {scale:.2e}; {:?})",
                sw.topology(),
                motion_diff(&a, &b),
                motion_diff(&a, &c),
                iterative.last_gmres().map(|g| g.iterations)
            );
            assert!(motion_diff(&a, &b) < 1e-10 * scale, "fast vs reference: {:e}", motion_diff(&a, &b));
            assert!(motion_diff(&a, &c) < 1e-9 * scale, "fast vs gmres: {:e}", motion_diff(&a, &c));
        }
    }
}

/// Time-steps `sw` from `state` with `law`, one substep at a time, and returns the lowest
/// vertex height over all substeps, or the error that stopped the run.
fn lowest_over_run(
    mut st: Stepper,
    mut state: State,
    duration: f64,
    law: &dyn chemoswim::sim::dynamics::RateLaw,
) -> (f64, State, Option<chemoswim::Error>) {
    let sw = *st.swimmer();
    let dt = st.substep();
    let mut lowest = f64::INFINITY;
    for _ in 0..(duration / dt).round() as usize {
        if let Err(e) = st.advance(&mut state, dt, law) {
            return (lowest, state, Some(e));
        }
        lowest = lowest.min(lowest_vertex(&sw, state.pose, &state.theta));
    }
    (lowest, state, None)
}

#[test]
fn rigid_chain_pushed_into_the_wall_by_a_flow_stops_only_with_the_steric_force() {
    // A bent rigid chain tilted towards the wall in a uniform flow 0.1 towards it (RK2,
    // substep 0.02, 15 time units: the flow alone would carry it 1.5 L). A uniform flow makes
    // no forces on a rigid body (it is carried along, the wall's images included), so without
    // the steric force nothing stops it: the run fails when a vertex reaches the wall. With it,
    // every vertex stays in the fluid at every substep (and every RK stage: a stage below the
    // wall would fail the solve), it comes within the force's range (lowest < 0.1 L, so the
    // test is not vacuous: measured 0.042) and it has stopped at the end (normal velocity
    // 1e-3 of the flow's).
    let sw = Swimmer::chain(5).unwrap();
    let bounds = sw.bounds(BoundKind::default()).unwrap();
    let time = TimeConfig { substep: Some(0.02), rl_step: 0.2, integrator: Integrator::Rk2 };
    let still = |_t: f64, _th: &[f64], out: &mut [f64]| out.iter_mut().for_each(|v| *v = 0.0);
    let flow = FlowConfig::Uniform { ux: 0.0, uy: -0.1 };
    let start =
        State { pose: Pose { x: 0.0, y: 0.6, heading: -0.5 }, theta: vec![0.3, -0.2, 0.1, 0.2, -0.1], time: 0.0 };
    let stepper =
        |steric| Stepper::new(wall_solver(sw, 0.0, steric), time, bounds, 1.0).unwrap().with_flow(Box::new(flow));
    let (lowest, end, err) = lowest_over_run(stepper(Some(Steric::default())), start.clone(), 15.0, &still);
    eprintln!("flow into the wall, steric on: lowest vertex {lowest:.4e} L");
    assert!(err.is_none(), "{err:?}");
    assert!(lowest > 0.0 && lowest < 0.1, "{lowest}");
    let zero = vec![0.0; 5];
    let mut s = wall_solver(sw, 0.0, Some(Steric::default()));
    let sol = s
        .solve(&SolveInput { pose: end.pose, theta: &end.theta, rates: &zero, flow: Some(&flow), time: end.time })
        .unwrap();
    assert!(sol.centroid_velocity[1].abs() < 1e-4, "still moving: {:?}", sol.centroid_velocity);
    let (lowest, end, err) = lowest_over_run(stepper(None), start, 15.0, &still);
    eprintln!("flow into the wall, steric off: stopped at t = {:.2}: {err:?}", end.time);
    let err = err.expect("without the steric force the chain must reach the wall");
    assert!(err.to_string().contains("reached the wall"), "{err}");
    assert!(lowest < 0.01 && end.time < 15.0);
}

#[test]
fn swimmer_driven_into_the_wall_never_crosses_it() {
    // A chain (N = 9) swimming with a travelling wave (amplitude 0.5, omega 2; it swims rear
    // tip first at ~0.015 L per time unit), started 0.3 L above the wall heading into it:
    // (a) pressed on by a flow 0.3 towards the wall (20 times its speed; 10 time units): every
    // vertex stays in the fluid at every substep (measured lowest 5.2e-3 L ~ 2 eps: the
    // hardest push of these tests) and it is held there (lowest < 0.02 L);
    // (b) alone, heading straight down (50 time units): the steric force holds it 0.1 L off
    // (lowest 0.109 L, > 0.05), while with the force off hydrodynamics alone lets it close in
    // to 4e-5 L (< 1e-3) and still approaching: the wall kernel slows but does not stop it.
    let sw = Swimmer::chain(9).unwrap();
    let bounds = sw.bounds(BoundKind::default()).unwrap();
    let gait = Gait::TravellingWave { amplitude: 0.5, omega: 2.0, wavenumber: 1.0 }.resolve(sw, 1.0).unwrap();
    let start = |heading| State { pose: Pose { x: 0.0, y: 0.3, heading }, theta: gait.initial_shape(), time: 0.0 };
    let stepper = |steric| Stepper::new(wall_solver(sw, 0.0, steric), TimeConfig::default(), bounds, 1.0).unwrap();
    let flow = FlowConfig::Uniform { ux: 0.0, uy: -0.3 };
    let pressed = stepper(Some(Steric::default())).with_flow(Box::new(flow));
    let (lowest, _, err) = lowest_over_run(pressed, start(PI / 4.0), 10.0, &gait);
    eprintln!("swimmer pressed by a flow 0.3: lowest vertex {lowest:.4e} L");
    assert!(err.is_none(), "{err:?}");
    assert!(lowest > 0.0 && lowest < 0.02, "{lowest}");
    let (lowest, _, err) = lowest_over_run(stepper(Some(Steric::default())), start(PI / 2.0), 50.0, &gait);
    eprintln!("swimmer alone, steric on: lowest vertex {lowest:.4e} L");
    assert!(err.is_none(), "{err:?}");
    assert!(lowest > 0.05 && lowest < 0.3, "{lowest}");
    let (lowest, _, err) = lowest_over_run(stepper(None), start(PI / 2.0), 50.0, &gait);
    eprintln!("swimmer alone, steric off: lowest vertex {lowest:.4e} L ({err:?})");
    assert!(lowest < 1e-3, "{lowest}");
}

#[test]
fn wall_settings_are_validated_and_parsed() {
    let sw = Swimmer::chain(5).unwrap();
    for bad in [
        Steric { alpha1: -1.0, ..Steric::default() },
        Steric { alpha1: f64::NAN, ..Steric::default() },
        Steric { alpha2: 0.0, ..Steric::default() },
        Steric { cutoff: f64::INFINITY, ..Steric::default() },
        Steric { cutoff: 0.0, ..Steric::default() },
    ] {
        let e = solver(sw).with_wall(PlaneWall { y: 0.0 }, Some(bad)).err().expect("must be refused");
        assert!(e.to_string().contains("steric."), "{e}");
    }
    let e = solver(sw).with_wall(PlaneWall { y: f64::NAN }, None).err().expect("must be refused");
    assert!(e.to_string().contains("wall.y"), "{e}");
    // Defaults and TOML: absent keys take the defaults, unknown keys are refused.
    let st: Steric = toml::from_str("alpha1 = 0.2").unwrap();
    assert_eq!(st, Steric { alpha1: 0.2, ..Steric::default() });
    assert_eq!(Steric::default(), Steric { alpha1: 0.05, alpha2: 20.0, cutoff: 0.5 });
    assert!(toml::from_str::<Steric>("alpha3 = 1.0").is_err());
    let w: PlaneWall = toml::from_str("y = -1.5").unwrap();
    assert_eq!(w, PlaneWall { y: -1.5 });
    assert_eq!(toml::from_str::<PlaneWall>("").unwrap(), PlaneWall { y: 0.0 });
    // The force: 0 at and beyond the cutoff, the form of docs/model.md inside, infinite at contact.
    let st = Steric::default();
    assert_eq!(st.force(0.5), 0.0);
    assert!(rel(st.force(0.1), 0.05 * (-2.0f64).exp() / (1.0 - (-2.0f64).exp())) < 1e-14);
    assert_eq!(st.force(0.0), f64::INFINITY);
    // A body reaching the wall is an error naming the vertex, not a panic.
    let mut s = wall_solver(sw, 0.0, Some(st));
    let theta = vec![0.0; 5];
    let e = s.solve(&input(Pose { x: 0.0, y: 0.1, heading: -0.3 }, &theta, &theta)).expect_err("must fail");
    assert!(e.to_string().contains("reached the wall"), "{e}");
    assert!(s.set_load([f64::NAN, 0.0], 0.0).is_err());
    assert_eq!(s.wall(), Some(PlaneWall { y: 0.0 }));
    assert_eq!(s.steric(), Some(st));
}

#[test]
#[ignore = "timing, not a check: cargo test --release --test wall_solver -- --ignored --nocapture"]
fn cost_of_a_solve_with_and_without_the_wall() {
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()] {
        let theta = if sw.topology() == chemoswim::Topology::Chain {
            (0..sw.hinges()).map(|i| 0.3 * (i as f64).sin()).collect()
        } else {
            sw.closed_shape_near(&(0..sw.hinges()).map(|i| 0.3 * (i as f64).sin()).collect::<Vec<_>>()).unwrap()
        };
        let raw: Vec<f64> = (0..sw.hinges()).map(|i| (i as f64).cos()).collect();
        let mut rates = vec![0.0; sw.hinges()];
        sw.admissible_rates(&theta, &raw, 1.0, &mut rates);
        let pose = Pose { x: 0.0, y: 0.3 - lowest_vertex(&sw, Pose::default(), &theta), heading: 0.0 };
        let n = 4000;
        let channel = plate_solver(sw, 1.2, Some(0.0), PlateHydrodynamics::TangentPlane);
        for (name, mut s) in
            [("free", solver(sw)), ("wall", wall_solver(sw, 0.0, Some(Steric::default()))), ("wall + plate", channel)]
        {
            for _ in 0..200 {
                std::hint::black_box(s.solve_motion(&input(pose, &theta, &rates)).unwrap());
            }
            let t0 = std::time::Instant::now();
            for _ in 0..n {
                std::hint::black_box(s.solve_motion(std::hint::black_box(&input(pose, &theta, &rates))).unwrap());
            }
            let us = t0.elapsed().as_secs_f64() / n as f64 * 1e6;
            eprintln!("{:?} N = {}: {name}: {us:.1} us per solve", sw.topology(), sw.hinges());
        }
    }
}

/// A flat plate at `height`, far wider than the body.
fn flat_plate(height: f64) -> PlateObstacle {
    PlateObstacle {
        height,
        half_length: 1e3,
        bump_amplitude: 0.0,
        bump_half_width: 1.0,
        thickness: 1.0,
        bump_period: 0.0,
    }
}

/// A flat plate far wider than the body, with its tangent-plane images.
fn plate_solver(sw: Swimmer, height: f64, wall: Option<f64>, flow: PlateHydrodynamics) -> Solver {
    let plate = flat_plate(height);
    let s = solver(sw).with_obstacle(plate, Steric::default(), flow).unwrap();
    match wall {
        Some(y) => s.with_wall(PlaneWall { y }, None).unwrap(),
        None => s,
    }
}

#[test]
fn a_flat_plate_above_mirrors_the_wall_below() {
    // Reflecting y -> H - y maps the floor y = 0 to a flat plate y = H: the chain's vertex 0
    // goes to its mirror, the heading and the angles and rates change sign, and (U, V, Omega)
    // goes to (U, -V, -Omega). The plate's images are those of its tangent plane, the plane
    // y = H itself here. Bodies 0.55-1 L from the wall, beyond the steric cutoff; rounding only.
    let (sw, h) = (Swimmer::chain(9).unwrap(), 3.0);
    let mut r = rng(11);
    let mut floor = wall_solver(sw, 0.0, None);
    let mut plate = plate_solver(sw, h, None, PlateHydrodynamics::TangentPlane);
    let mut free = solver(sw);
    for _ in 0..6 {
        let (theta, rates, pose) = near_wall_case(&sw, &mut r, 0.55, 1.0);
        let a = floor.solve(&input(pose, &theta, &rates)).unwrap().motion;
        let neg = |v: &[f64]| v.iter().map(|t| -t).collect::<Vec<f64>>();
        let mp = Pose { x: pose.x, y: h - pose.y, heading: -pose.heading };
        let sol = plate.solve(&input(mp, &neg(&theta), &neg(&rates))).unwrap();
        assert_eq!(sol.plate_plane.map(|p| (p.origin[1], p.normal)), Some((h, [0.0, -1.0])));
        let b = RigidMotion {
            velocity: [sol.motion.velocity[0], -sol.motion.velocity[1]],
            rotation_rate: -sol.motion.rotation_rate,
        };
        let f = free.solve(&input(pose, &theta, &rates)).unwrap().motion;
        let (d, effect) = (motion_diff(&a, &b), motion_diff(&a, &f));
        eprintln!("plate mirror: difference {d:.2e}, the wall's effect {effect:.2e} of {:.2e}", motion_scale(&a));
        assert!(d < 1e-10 * motion_scale(&a), "{a:?} vs mirrored {b:?}");
        assert!(effect > 1e-4 * motion_scale(&a), "the wall should matter at this distance: {effect:e}");
    }
}

#[test]
fn mid_channel_drag_is_symmetric_and_slower_than_near_one_wall() {
    // A rigid straight chain mid-way between the floor y = 0 and a flat plate y = 2, dragged
    // along x through its centroid: the up-down symmetry of the two planes' images leaves no
    // drift across the channel and no rotation (rounding only), while the floor alone turns
    // it (a body dragged along one wall rotates); the second wall slows it further:
    // U_channel < U_floor < U_free. With `none` the plate leaves the floor's solve bit for bit.
    let sw = Swimmer::chain(9).unwrap();
    let (theta, zero) = (vec![0.0; 9], vec![0.0; 9]);
    let pose = Pose { x: 0.3, y: 1.0, heading: 0.0 };
    let drag = |mut s: Solver| {
        s.set_load([1.0, 0.0], 0.0).unwrap();
        s.solve(&input(pose, &theta, &zero)).unwrap()
    };
    let channel = drag(plate_solver(sw, 2.0, Some(0.0), PlateHydrodynamics::TangentPlane));
    let floor = drag(wall_solver(sw, 0.0, None));
    let contact_only = drag(plate_solver(sw, 2.0, Some(0.0), PlateHydrodynamics::None));
    let free = drag(solver(sw));
    let (uc, uf, u0) = (channel.centroid_velocity[0], floor.centroid_velocity[0], free.centroid_velocity[0]);
    eprintln!(
        "dragged mid-channel: U {uc:.6} (floor alone {uf:.6}, free {u0:.6}); V {:.1e}, Omega {:.1e} (floor alone {:.1e})",
        channel.centroid_velocity[1], channel.motion.rotation_rate, floor.motion.rotation_rate
    );
    assert!(uc < uf && uf < u0, "{uc} {uf} {u0}");
    assert!(channel.centroid_velocity[1].abs() < 1e-12 * uc && channel.motion.rotation_rate.abs() < 1e-12 * uc);
    assert!(floor.motion.rotation_rate.abs() > 1e-4 * uf, "{}", floor.motion.rotation_rate);
    assert_eq!(contact_only.motion, floor.motion);
}

#[test]
fn no_slip_on_a_flat_plate_above() {
    // The flow of a swimmer below the plate (images of its tangent plane) vanishes on the
    // plate's surface, to rounding of the body's velocity.
    let sw = Swimmer::chain(9).unwrap();
    let mut r = rng(13);
    let mut s = plate_solver(sw, 1.0, None, PlateHydrodynamics::TangentPlane);
    let (theta, rates, pose) = near_wall_case(&sw, &mut r, 0.05, 0.2);
    let mp = Pose { x: pose.x, y: 1.0 - pose.y, heading: -pose.heading };
    let neg = |v: &[f64]| v.iter().map(|t| -t).collect::<Vec<f64>>();
    let sol = s.solve(&input(mp, &neg(&theta), &neg(&rates))).unwrap();
    let scale = motion_scale(&sol.motion);
    let mut worst = 0.0f64;
    for k in 0..40 {
        let x = [mp.x - 1.0 + 0.08 * k as f64, 1.0, 0.1 * (k % 5) as f64];
        let u = sol.velocity_at(x);
        worst = worst.max(u[0].abs().max(u[1].abs()).max(u[2].abs()));
    }
    let near = sol.velocity_at([mp.x + 0.5, 1.0 - 0.02, 0.0]);
    eprintln!("no slip on the plate: {worst:.2e} of {scale:.2e}; 0.02 below it {:.2e}", near[0].hypot(near[1]));
    assert!(worst < 1e-10 * scale, "{worst:e}");
}

#[test]
fn hard_contact_stops_vertices_moving_into_the_wall_and_balances() {
    // Random shapes and rates of a chain and a ring with the lowest vertex 0.001-0.015 above the
    // floor (hard contact reach 0.02, no steric force, so that the strokes press vertices into
    // the wall; with the steric law that close the force mostly lifts the body): with it no
    // vertex in reach moves down (to 1e-7 of the velocity scale: the central difference of the
    // deformation velocity), vertices pressed on carry the contact force and slide (v_y ~ 0),
    // the contact adds an upward force only, and the regularized forces balance the external
    // load with it (1e-10). Without it a vertex in reach moves down in most of the cases. With
    // a force limit of 0.02 per vertex the contact forces stay within it, and the cases that
    // need more (some, not all) are contacts.
    let mut r = rng(31);
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()] {
        let mut free = wall_solver(sw, 0.0, None);
        let mut hard = wall_solver(sw, 0.0, None);
        hard.set_hard_contact(Some(HardContact { reach: 0.02, max_force: 1e3, compliance: None })).unwrap();
        let mut weak = wall_solver(sw, 0.0, None);
        weak.set_hard_contact(Some(HardContact { reach: 0.02, max_force: 0.02, compliance: None })).unwrap();
        let (mut pressed, mut slid, mut too_weak) = (0, 0, 0);
        for _ in 0..40 {
            let (theta, rates, pose) = near_wall_case(&sw, &mut r, 0.001, 0.015);
            let before = free.solve(&input(pose, &theta, &rates)).unwrap();
            let after = hard.solve(&input(pose, &theta, &rates)).unwrap();
            let verts = sw.vertices(pose, &theta);
            let vb = vertex_velocities(&sw, pose, &theta, &rates, &before.motion);
            let va = vertex_velocities(&sw, pose, &theta, &rates, &after.motion);
            let scale = vb.iter().fold(0.0f64, |a, v| a.max(v[0].abs()).max(v[1].abs()));
            let in_reach: Vec<usize> = (0..verts.len()).filter(|&k| verts[k][1] < 0.02).collect();
            let into = in_reach.iter().any(|&k| vb[k][1] < 0.0);
            pressed += usize::from(into);
            for &k in &in_reach {
                assert!(
                    va[k][1] >= -1e-7 * scale,
                    "{:?} vertex {k} still moves into the wall: {:?}",
                    sw.topology(),
                    va[k]
                );
            }
            let contact = [
                after.external_force[0] - before.external_force[0],
                after.external_force[1] - before.external_force[1],
            ];
            if into {
                assert!(contact[1] > 0.0 && contact[0].abs() < 1e-14, "{contact:?}");
                slid += usize::from(in_reach.iter().any(|&k| va[k][1].abs() < 1e-7 * scale));
            } else {
                assert!(after.motion == before.motion && contact == [0.0; 2]);
            }
            // With a force limit of 0.02 per vertex: within it, or a contact.
            match weak.solve(&input(pose, &theta, &rates)) {
                Ok(w) => {
                    let total = w.external_force[1] - before.external_force[1];
                    assert!(total <= 0.02 * in_reach.len() as f64 * (1.0 + 1e-12), "{total}");
                }
                Err(e) => {
                    assert!(e.to_string().contains("more than the walls exert"), "{e}");
                    too_weak += 1;
                }
            }
            let sum = after.quad_forces.iter().fold([0.0; 2], |a, f| [a[0] + f[0], a[1] + f[1]]);
            let fs = after.external_force[1].abs().max(1.0);
            assert!((sum[0] - after.external_force[0]).abs() < 1e-10 * fs);
            assert!((sum[1] - after.external_force[1]).abs() < 1e-10 * fs, "{sum:?} vs {:?}", after.external_force);
            assert!(after.force_residual < 1e-10 * fs && after.torque_residual < 1e-10 * fs);
        }
        eprintln!(
            "{:?}: {pressed}/40 pressed into the wall, {slid} sliding after the hard contact, {too_weak} needing more than 0.02",
            sw.topology()
        );
        assert!(pressed >= 10 && slid == pressed, "{pressed} {slid}");
        assert!(too_weak > 0 && too_weak < pressed, "{too_weak}");
    }
}

#[test]
fn a_stroke_that_wedges_the_body_between_two_walls_is_a_contact() {
    // A chain standing across a channel (floor y = 0, a flat plate), slightly bent, with its tips 0.005 from each wall, and straightening: its height grows, so both
    // tips move into their walls and no rigid motion can stop both. With the hard contact that
    // solve is a contact (the stroke will be refused); bending further instead is free.
    let sw = Swimmer::chain(9).unwrap();
    let theta = vec![0.05; 9];
    let v = sw.vertices(Pose { x: 0.0, y: 0.0, heading: 0.0 }, &theta);
    // Turn the chain so that its tips are one above the other, vertex 0 0.005 above the floor,
    // and put the plate 0.005 above the upper tip.
    let tip = v.len() - 1;
    let (dx, dy) = (v[tip][0] - v[0][0], v[tip][1] - v[0][1]);
    let pose = Pose { x: 0.0, y: 0.005, heading: PI / 2.0 - dy.atan2(dx) };
    let tips = sw.vertices(pose, &theta);
    let top = tips.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max);
    let low = tips.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
    assert!((low - 0.005).abs() < 1e-9 && (top - tips[tip][1]).abs() < 1e-12, "{low} {top}");
    let height = top + 0.005;
    let plate = flat_plate(height);
    let mut s = solver(sw)
        .with_wall(PlaneWall { y: 0.0 }, Some(Steric::default()))
        .unwrap()
        .with_obstacle(plate, Steric::default(), PlateHydrodynamics::TangentPlane)
        .unwrap();
    s.set_hard_contact(Some(HardContact { reach: 0.02, max_force: 1e3, compliance: None })).unwrap();
    let straighten = vec![-0.5; 9];
    let err = s.solve_motion(&input(pose, &theta, &straighten)).unwrap_err();
    assert!(matches!(err, chemoswim::Error::Contact(_)), "{err}");
    eprintln!("wedged: {err}");
    let bend = vec![0.5; 9];
    assert!(s.solve_motion(&input(pose, &theta, &bend)).is_ok());
}

#[test]
fn with_hard_contact_alone_a_swimmer_driven_into_the_wall_never_crosses_it() {
    // The swimmer of `swimmer_driven_into_the_wall_never_crosses_it` without any steric force:
    // (a) pressed on by a flow 0.3 towards the wall, hydrodynamics alone lets a vertex cross
    // within 10 time units (a contact error), while with the hard contact (reach 0.02) it
    // strokes on for the whole run with every vertex above the wall; (b) heading straight
    // down, the hard contact holds it at the reach: the lowest vertex stays within
    // [0.01, 0.02] L (the explicit substeps may overshoot the reach by a velocity times a
    // substep) where hydrodynamics alone closes in to 4e-5 L.
    let sw = Swimmer::chain(9).unwrap();
    let bounds = sw.bounds(BoundKind::default()).unwrap();
    let gait = Gait::TravellingWave { amplitude: 0.5, omega: 2.0, wavenumber: 1.0 }.resolve(sw, 1.0).unwrap();
    let start = |heading| State { pose: Pose { x: 0.0, y: 0.3, heading }, theta: gait.initial_shape(), time: 0.0 };
    // The flow's push needs more than the default force limit (0.1): a limit of 10.
    let hard = NullRule { at_contact: AtContact::Constrain, contact_force: Some(10.0), ..NullRule::default() };
    let stepper = |rule: NullRule| {
        Stepper::new(wall_solver(sw, 0.0, None), TimeConfig::default(), bounds, 1.0)
            .unwrap()
            .with_null_rule(rule)
            .unwrap()
    };
    let flow = FlowConfig::Uniform { ux: 0.0, uy: -0.3 };
    let (lowest, _, err) =
        lowest_over_run(stepper(NullRule::default()).with_flow(Box::new(flow)), start(PI / 4.0), 10.0, &gait);
    eprintln!("pressed by a flow 0.3, no contact model: lowest {lowest:.3e} ({err:?})");
    assert!(matches!(err, Some(chemoswim::Error::Contact(_))), "{err:?}");
    let (lowest, end, err) = lowest_over_run(stepper(hard).with_flow(Box::new(flow)), start(PI / 4.0), 10.0, &gait);
    eprintln!("pressed by a flow 0.3, hard contact: lowest {lowest:.3e}, end time {}", end.time);
    assert!(err.is_none(), "{err:?}");
    assert!(lowest > 0.0 && lowest < 0.02, "{lowest}");
    let (lowest, _, err) = lowest_over_run(stepper(hard), start(PI / 2.0), 50.0, &gait);
    eprintln!("alone, hard contact: lowest {lowest:.4e}");
    assert!(err.is_none(), "{err:?}");
    assert!((0.01..0.02).contains(&lowest), "{lowest}");
}

#[test]
fn hard_contact_settings_are_validated() {
    let sw = Swimmer::chain(9).unwrap();
    let bounds = sw.bounds(BoundKind::default()).unwrap();
    let with = |rule: NullRule| {
        Stepper::new(wall_solver(sw, 0.0, None), TimeConfig::default(), bounds, 1.0).unwrap().with_null_rule(rule)
    };
    let constrain = |reach| NullRule { at_contact: AtContact::Constrain, contact_reach: reach, ..NullRule::default() };
    let err = with(NullRule { contact_reach: Some(0.02), ..NullRule::default() }).err().unwrap().to_string();
    assert!(err.contains("null_rule.contact_reach") && err.contains("constrain"), "{err}");
    for bad in [-0.01, 0.0, f64::NAN] {
        let err = with(constrain(Some(bad))).err().unwrap().to_string();
        assert!(err.contains("null_rule.contact_reach"), "{err}");
    }
    assert_eq!(
        with(constrain(None)).unwrap().solver_mut().hard_contact(),
        Some(HardContact { reach: 0.02, max_force: 0.1, compliance: None })
    );
    let rule: NullRule =
        toml::from_str("at_contact = \"constrain\"\ncontact_reach = 0.01\ncontact_force = 0.5").unwrap();
    assert_eq!(rule.hard_contact(), Some(HardContact { reach: 0.01, max_force: 0.5, compliance: None }));
    let err = with(NullRule { contact_force: Some(0.1), ..NullRule::default() }).err().unwrap().to_string();
    assert!(err.contains("null_rule.contact_force"), "{err}");
    let err = with(NullRule { contact_force: Some(-1.0), ..constrain(None) }).err().unwrap().to_string();
    assert!(err.contains("null_rule.contact_force"), "{err}");
    assert_eq!(NullRule::default().hard_contact(), None);
    assert!(toml::from_str::<NullRule>("at_contact = \"glue\"").is_err());
}
