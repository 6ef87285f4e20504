//! Physics of the Stokes core against analytic results, symmetries and invariants.

mod common;
use chemoswim::sim::dynamics::{Integrator, State, Stepper, TimeConfig};
use chemoswim::sim::gait::Gait;
use chemoswim::sim::stokes::flow::FlowConfig;
use chemoswim::sim::stokes::kernel::{plane_pressure_row, plane_velocity_block, pressure_3d, velocity_3d};
use chemoswim::sim::stokes::solver::SolveInput;
use chemoswim::sim::stokes::{DiscretizationConfig, Method, SolveMode, Solver};
use chemoswim::sim::swimmer::{BoundKind, Pose, Swimmer};
use common::*;
use std::f64::consts::PI;

fn solver(sw: Swimmer) -> Solver {
    Solver::new(sw, &DiscretizationConfig::default(), 1.0).unwrap()
}

#[test]
fn single_blob_velocity_at_its_centre() {
    let (eps, mu) = (0.0025, 1.7);
    let f = [0.3, -1.2, 0.7];
    let u = velocity_3d(f, [0.0; 3], eps, mu);
    for d in 0..3 {
        let expected = f[d] / (4.0 * PI * mu * eps);
        assert!(rel(u[d], expected) < 1e-12, "u[{d}] = {} vs {expected}", u[d]);
    }
}

#[test]
fn far_field_tends_to_the_singular_stokeslet() {
    let eps = 0.01;
    let f = [1.0, 0.5, -0.25];
    let mut last = f64::INFINITY;
    for &r in &[0.1, 1.0, 10.0] {
        let x = [r * 0.6, r * 0.0, r * 0.8];
        let u = velocity_3d(f, x, eps, 1.0);
        let fx = f[0] * x[0] + f[1] * x[1] + f[2] * x[2];
        let s: Vec<f64> = (0..3).map(|d| (f[d] / r + fx * x[d] / r.powi(3)) / (8.0 * PI)).collect();
        let err =
            (0..3).map(|d| (u[d] - s[d]).abs()).fold(0.0, f64::max) / s.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        // The regularization error falls like (eps / r)^2.
        assert!(err < 3.0 * (eps / r).powi(2), "r = {r}: error {err}");
        assert!(err < last / 50.0);
        last = err;
        // Pressure tends to the singular pressure (f.x) / (4 pi r^3).
        let p = pressure_3d(f, x, eps);
        assert!(rel(p, fx / (4.0 * PI * r.powi(3))) < 5.0 * (eps / r).powi(2));
    }
}

#[test]
fn in_plane_blocks_equal_the_3d_kernel() {
    let mut r = rng(1);
    for _ in 0..100 {
        let x = random_pose(&mut r);
        let (dx, dy, eps) = (x.x * 0.1, x.y * 0.1, 0.003);
        let (sxx, sxy, syy) = plane_velocity_block(dx, dy, eps * eps);
        let ux = velocity_3d([1.0, 0.0, 0.0], [dx, dy, 0.0], eps, 1.0);
        let uy = velocity_3d([0.0, 1.0, 0.0], [dx, dy, 0.0], eps, 1.0);
        let uz = velocity_3d([0.0, 0.0, 1.0], [dx, dy, 0.0], eps, 1.0);
        for (a, b) in [(sxx, ux[0]), (sxy, ux[1]), (sxy, uy[0]), (syy, uy[1])] {
            assert!((a - b).abs() <= 1e-13 * b.abs().max(1.0));
        }
        // No coupling between the plane and z: the reduction to 2 unknowns is exact.
        assert_eq!(ux[2], 0.0);
        assert_eq!(uy[2], 0.0);
        assert_eq!(uz[0], 0.0);
        assert_eq!(uz[1], 0.0);
        let (px, py) = plane_pressure_row(dx, dy, eps * eps);
        assert!((px - pressure_3d([1.0, 0.0, 0.0], [dx, dy, 0.0], eps)).abs() < 1e-12 * px.abs().max(1.0));
        assert!((py - pressure_3d([0.0, 1.0, 0.0], [dx, dy, 0.0], eps)).abs() < 1e-12 * py.abs().max(1.0));
    }
}

/// Drag on a sphere of radius a built from regularized Stokeslets on a Fibonacci lattice,
/// eps = 0.35 h with h the mean spacing, against Stokes' law 6 pi mu a U.
#[test]
fn sphere_of_blobs_obeys_stokes_law() {
    let errors: Vec<f64> = [200, 800]
        .iter()
        .map(|&n| (sphere_drag(n, 0.35, |f, x, eps| velocity_3d(f, x, eps, 1.0)) - 1.0).abs())
        .collect();
    assert!(errors[1] < 0.01, "800 blobs: drag off by {:.4}", errors[1]);
    assert!(errors[1] < errors[0], "refinement must help: {errors:?}");
}

#[test]
fn force_and_torque_balance_and_fast_matches_reference() {
    let mut r = rng(2);
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap(), Swimmer::chain(3).unwrap()] {
        let mut fast = solver(sw);
        let mut reference = solver(sw).with_mode(SolveMode::Reference);
        for _ in 0..20 {
            let theta = random_shape(&sw, &mut r, 0.9);
            let rates = random_rates(&sw, &theta, &mut r);
            let pose = random_pose(&mut r);
            let a = fast.solve(&input(pose, &theta, &rates)).unwrap();
            let b = reference.solve(&input(pose, &theta, &rates)).unwrap();
            assert!(a.force_residual < 1e-10 && a.torque_residual < 1e-10, "{a:?}");
            assert!(b.force_residual < 1e-10 && b.torque_residual < 1e-10);
            let scale = a.motion.velocity[0].abs().max(a.motion.velocity[1].abs()).max(a.motion.rotation_rate.abs());
            let d = (a.motion.velocity[0] - b.motion.velocity[0])
                .abs()
                .max((a.motion.velocity[1] - b.motion.velocity[1]).abs())
                .max((a.motion.rotation_rate - b.motion.rotation_rate).abs());
            assert!(d < 1e-10 * scale.max(1.0), "fast vs reference differ by {d}");
            for (p, q) in a.pressure.iter().zip(&b.pressure) {
                assert!((p - q).abs() < 1e-9 * p.abs().max(1.0));
            }
        }
    }
}

#[test]
fn frame_invariance_with_a_uniform_flow() {
    let mut r = rng(3);
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(12).unwrap()] {
        let mut s = solver(sw);
        for _ in 0..10 {
            let theta = random_shape(&sw, &mut r, 0.8);
            let rates = random_rates(&sw, &theta, &mut r);
            let flow = FlowConfig::Uniform { ux: 0.3, uy: -0.1 };
            let base = Pose { x: 0.0, y: 0.0, heading: 0.0 };
            let a = s
                .solve(&SolveInput { pose: base, theta: &theta, rates: &rates, flow: Some(&flow), time: 0.0 })
                .unwrap();
            let moved = random_pose(&mut r);
            let (c, sn) = (moved.heading.cos(), moved.heading.sin());
            let rot = |v: [f64; 2]| [c * v[0] - sn * v[1], sn * v[0] + c * v[1]];
            let f2 = rot([0.3, -0.1]);
            let flow2 = FlowConfig::Uniform { ux: f2[0], uy: f2[1] };
            let b = s
                .solve(&SolveInput { pose: moved, theta: &theta, rates: &rates, flow: Some(&flow2), time: 0.0 })
                .unwrap();
            let ra = rot(a.motion.velocity);
            assert!((ra[0] - b.motion.velocity[0]).abs() < 1e-10 && (ra[1] - b.motion.velocity[1]).abs() < 1e-10);
            assert!((a.motion.rotation_rate - b.motion.rotation_rate).abs() < 1e-10);
            let rc = rot(a.centroid_velocity);
            assert!((rc[0] - b.centroid_velocity[0]).abs() < 1e-10 && (rc[1] - b.centroid_velocity[1]).abs() < 1e-10);
            for (p, q) in a.pressure.iter().zip(&b.pressure) {
                assert!((p - q).abs() < 1e-10 * p.abs().max(1.0));
            }
        }
    }
}

#[test]
fn rigid_swimmer_is_carried_by_a_uniform_flow() {
    let sw = Swimmer::chain(5).unwrap();
    let mut s = solver(sw);
    let theta = vec![0.2, -0.3, 0.1, 0.4, -0.2];
    let zero = vec![0.0; 5];
    let flow = FlowConfig::Uniform { ux: 0.7, uy: -0.4 };
    let sol = s
        .solve(&SolveInput { pose: Pose::default(), theta: &theta, rates: &zero, flow: Some(&flow), time: 0.0 })
        .unwrap();
    assert!((sol.motion.velocity[0] - 0.7).abs() < 1e-10 && (sol.motion.velocity[1] + 0.4).abs() < 1e-10);
    assert!(sol.motion.rotation_rate.abs() < 1e-10);
    assert!(sol.quad_forces.iter().all(|f| f[0].abs() < 1e-9 && f[1].abs() < 1e-9));
}

#[test]
fn mirror_symmetry_of_the_straight_chain() {
    for n in [3, 9, 15] {
        let sw = Swimmer::chain(n).unwrap();
        let mut s = solver(sw);
        let theta = vec![0.0; n];
        let mut rates = vec![0.0; n];
        rates[n / 2] = 0.8;
        let sol = s.solve(&input(Pose::default(), &theta, &rates)).unwrap();
        assert!((sol.motion.rotation_rate + 0.4).abs() < 1e-13, "N = {n}: {}", sol.motion.rotation_rate);
        // The rear tip moves perpendicular to the chain.
        assert!(sol.motion.velocity[0].abs() < 1e-14, "N = {n}: {:?}", sol.motion.velocity);
        assert!(sol.motion.velocity[1].abs() > 1e-3);
        // Mirror images of the tips see the same pressure.
        assert!((sol.pressure[0] - sol.pressure[n + 1]).abs() < 1e-12);
    }
}

#[test]
fn reflection_about_the_axis_mirrors_the_motion() {
    // Reflecting y -> -y maps angles and rates to their negatives; velocities reflect, the
    // rotation rate changes sign and the pressure (a true scalar) stays.
    let mut r = rng(4);
    let sw = Swimmer::chain(9).unwrap();
    let mut s = solver(sw);
    for _ in 0..5 {
        let theta = random_shape(&sw, &mut r, 0.8);
        let rates = random_rates(&sw, &theta, &mut r);
        let a = s.solve(&input(Pose::default(), &theta, &rates)).unwrap();
        let mt: Vec<f64> = theta.iter().map(|t| -t).collect();
        let mr: Vec<f64> = rates.iter().map(|t| -t).collect();
        let b = s.solve(&input(Pose::default(), &mt, &mr)).unwrap();
        assert!((a.motion.velocity[0] - b.motion.velocity[0]).abs() < 1e-12);
        assert!((a.motion.velocity[1] + b.motion.velocity[1]).abs() < 1e-12);
        assert!((a.motion.rotation_rate + b.motion.rotation_rate).abs() < 1e-12);
        for (p, q) in a.pressure.iter().zip(&b.pressure) {
            assert!((p - q).abs() < 1e-10 * p.abs().max(1.0));
        }
    }
}

fn stepper(sw: Swimmer, time: TimeConfig) -> Stepper {
    let bounds = sw.bounds(BoundKind::default()).unwrap();
    Stepper::new(solver(sw), time, bounds, 1.0).unwrap()
}

fn run_gait(sw: Swimmer, gait: &Gait, duration: f64, time: TimeConfig) -> State {
    let g = gait.resolve(sw, 1.0).unwrap();
    let mut st = stepper(sw, time);
    let mut state = State { pose: Pose::default(), theta: g.initial_shape(), time: 0.0 };
    st.advance(&mut state, duration, &g).unwrap();
    state
}

#[test]
fn reciprocal_stroke_gives_no_net_displacement() {
    let sw = Swimmer::chain(9).unwrap();
    let profile: Vec<f64> = (0..9).map(|i| (0.7 * i as f64).cos()).collect();
    let gait = Gait::Reciprocal { amplitude: 0.5, period: 4.0, profile: Some(profile) };
    let time = TimeConfig { substep: Some(0.01), rl_step: 0.2, integrator: Integrator::Rk4 };
    let end = run_gait(sw, &gait, 4.0, time);
    let half = run_gait(sw, &gait, 1.0, time);
    let moved = (half.pose.x.powi(2) + half.pose.y.powi(2)).sqrt();
    assert!(moved > 1e-3, "the stroke must move the swimmer in between: {moved}");
    let net = (end.pose.x.powi(2) + end.pose.y.powi(2)).sqrt();
    assert!(net < 1e-8, "net displacement {net:e} L");
    assert!(end.pose.heading.abs() < 1e-8);
}

#[test]
fn rk2_converges_at_second_order() {
    let sw = Swimmer::chain(5).unwrap();
    let gait = Gait::TravellingWave { amplitude: 0.4, omega: 2.0, wavenumber: 1.0 };
    let t_end = 2.0;
    let tc = |dt: f64, integrator| TimeConfig { substep: Some(dt), rl_step: 0.2, integrator };
    let reference = run_gait(sw, &gait, t_end, tc(0.01, Integrator::Rk4));
    let err = |dt: f64| {
        let s = run_gait(sw, &gait, t_end, tc(dt, Integrator::Rk2));
        ((s.pose.x - reference.pose.x).powi(2) + (s.pose.y - reference.pose.y).powi(2)).sqrt()
            + (s.pose.heading - reference.pose.heading).abs()
    };
    let (e1, e2, e3) = (err(0.2), err(0.1), err(0.05));
    let (o1, o2) = ((e1 / e2).log2(), (e2 / e3).log2());
    assert!(
        (o1 - 2.0).abs() < 0.3 && (o2 - 2.0).abs() < 0.3,
        "orders {o1:.3}, {o2:.3} (errors {e1:e}, {e2:e}, {e3:e})"
    );
}

#[test]
fn ring_stays_closed_and_within_its_rate_bound() {
    let sw = Swimmer::ring(20).unwrap();
    let mut st = stepper(sw, TimeConfig::default());
    let mut r = rng(5);
    let mut state = State { pose: Pose::default(), theta: sw.rest_shape(), time: 0.0 };
    let mut worst_gap: f64 = 0.0;
    let mut worst_rate: f64 = 0.0;
    let mut rates = vec![0.0; 20];
    for _ in 0..10_000 {
        let a: Vec<f64> = (0..20).map(|_| rand::RngExt::random_range(&mut r, -1.0..1.0)).collect();
        sw.admissible_rates(&state.theta, &a, 1.0, &mut rates);
        worst_rate = worst_rate.max(rates.iter().fold(0.0, |m: f64, v| m.max(v.abs())));
        let law = |_t: f64, th: &[f64], out: &mut [f64]| sw.admissible_rates(th, &a, 1.0, out);
        if st.shape_path_admissible(&state, 0.2, &law) {
            st.advance_shape(&mut state, 0.2, &law);
        }
        let g = sw.closure_residual(&state.theta);
        worst_gap = worst_gap.max(g.iter().fold(0.0, |m: f64, v| m.max(v.abs())));
    }
    assert!(worst_gap < 1e-10, "closure drift {worst_gap:e}");
    assert!(worst_rate <= 1.0 + 1e-12);
    // The shape moved far from the regular polygon, so the test was not trivial.
    let dev = state.theta.iter().map(|t| (t - sw.rest_angle()).abs()).fold(0.0, f64::max);
    assert!(dev > 0.1, "{dev}");
}

#[test]
fn ring_projection_keeps_closure_to_first_order() {
    let sw = Swimmer::ring(20).unwrap();
    let mut r = rng(6);
    let theta = random_shape(&sw, &mut r, 0.7);
    let rates = random_rates(&sw, &theta, &mut r);
    let h = 1e-6;
    let moved: Vec<f64> = theta.iter().zip(&rates).map(|(t, w)| t + h * w).collect();
    let g = sw.closure_residual(&moved);
    assert!(g.iter().all(|v| v.abs() < 1e-10), "{g:?}");
}

#[test]
fn velocities_converge_under_refinement() {
    let sw = Swimmer::chain(9).unwrap();
    let theta: Vec<f64> = (0..9).map(|i| 0.4 * (0.9 * i as f64).sin()).collect();
    let rates: Vec<f64> = (0..9).map(|i| (0.9 * i as f64).cos()).collect();
    let levels = [(4, 8), (8, 16), (16, 64), (32, 128)];
    let v: Vec<[f64; 3]> = levels
        .iter()
        .map(|&(f, q)| {
            let dc = DiscretizationConfig {
                method: Method::Nn,
                force_per_link: Some(f),
                quadrature_per_link: Some(q),
                epsilon: 0.0025,
                ..DiscretizationConfig::default()
            };
            let mut s = Solver::new(sw, &dc, 1.0).unwrap();
            let m = s.solve(&input(Pose::default(), &theta, &rates)).unwrap().motion;
            [m.velocity[0], m.velocity[1], m.rotation_rate]
        })
        .collect();
    let diff = |a: [f64; 3], b: [f64; 3]| (0..3).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max);
    let d: Vec<f64> = (0..3).map(|i| diff(v[i], v[i + 1])).collect();
    let scale = v[3].iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(d[1] < d[0] && d[2] < d[1], "successive differences must shrink: {d:?}");
    assert!(d[2] < 0.05 * scale, "finest change {:.3e} vs scale {scale:.3e}", d[2]);
}

#[test]
fn plain_and_nearest_neighbour_agree_when_refined() {
    let sw = Swimmer::chain(5).unwrap();
    let theta = vec![0.3, -0.2, 0.5, 0.1, -0.4];
    let rates = vec![0.5, -1.0, 0.3, 0.8, -0.2];
    let solve = |method, f, q| {
        let dc = DiscretizationConfig {
            method,
            force_per_link: Some(f),
            quadrature_per_link: Some(q),
            epsilon: 0.0025,
            ..DiscretizationConfig::default()
        };
        Solver::new(sw, &dc, 1.0).unwrap().solve(&input(Pose::default(), &theta, &rates)).unwrap().motion
    };
    let nn = solve(Method::Nn, 16, 64);
    // Plain needs spacing comparable to eps; 1/6 / 64 = 0.0026 ~ eps.
    let plain = solve(Method::Plain, 64, 64);
    let d = (nn.rotation_rate - plain.rotation_rate).abs() / nn.rotation_rate.abs();
    assert!(d < 0.05, "rotation rates nn {} vs plain {}", nn.rotation_rate, plain.rotation_rate);
}

#[test]
fn flow_field_satisfies_no_slip_at_the_vertices() {
    // Vertices are collocation points: the Stokeslet sum there equals the body velocity.
    let mut r = rng(7);
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()] {
        let mut s = solver(sw);
        let theta = random_shape(&sw, &mut r, 0.8);
        let rates = random_rates(&sw, &theta, &mut r);
        let pose = random_pose(&mut r);
        let sol = s.solve(&input(pose, &theta, &rates)).unwrap();
        let u = sol.velocity_at([pose.x, pose.y, 0.0]);
        let scale = sol.motion.velocity[0].hypot(sol.motion.velocity[1]);
        assert!((u[0] - sol.motion.velocity[0]).abs() < 1e-10 * scale.max(1.0), "{u:?} vs {:?}", sol.motion);
        assert!((u[1] - sol.motion.velocity[1]).abs() < 1e-10 * scale.max(1.0));
        assert_eq!(u[2], 0.0);
        // The field decays away from the swimmer (force-free: faster than 1/r).
        let far = sol.velocity_at([pose.x + 50.0, pose.y, 0.0]);
        assert!(far[0].hypot(far[1]) < 1e-3 * scale);
        // Pressure evaluated at a vertex equals the reported vertex pressure.
        assert!(
            (sol.pressure_at([pose.x, pose.y, 0.0]) - sol.pressure[0]).abs() < 1e-9 * sol.pressure[0].abs().max(1.0)
        );
    }
}

/// Centroid of a rigid (non-deforming) chain released in cellular vortices against a fluid
/// tracer started at the same point, after the same time, relative to the cell size.
fn vortex_tracking_error(cell: f64) -> f64 {
    let sw = Swimmer::chain(3).unwrap();
    let flow = FlowConfig::Vortices { speed: 1.0, cell };
    let bounds = sw.bounds(BoundKind::default()).unwrap();
    let time = TimeConfig { substep: Some(0.01 * cell), rl_step: 0.2 * cell, integrator: Integrator::Rk4 };
    let mut st = Stepper::new(solver(sw), time, bounds, 1.0).unwrap().with_flow(Box::new(flow));
    let theta = vec![0.0; 3];
    // Start off the cell's centre and separatrices, heading at an angle.
    let start = [0.3 * cell, 0.2 * cell];
    let mut state = State { pose: Pose { x: start[0], y: start[1], heading: 0.4 }, theta: theta.clone(), time: 0.0 };
    let c0 = sw.centroid(state.pose, &theta);
    let duration = 2.0 * cell;
    let still = |_t: f64, _th: &[f64], out: &mut [f64]| out.iter_mut().for_each(|v| *v = 0.0);
    st.advance(&mut state, duration, &still).unwrap();
    let c1 = sw.centroid(state.pose, &state.theta);
    // The tracer: RK4 on the flow itself from the initial centroid.
    let u = |x: [f64; 2]| chemoswim::sim::stokes::AmbientFlow::velocity(&flow, x, 0.0);
    let (mut x, h) = (c0, 1e-3 * cell);
    for _ in 0..(duration / h).round() as usize {
        let k1 = u(x);
        let k2 = u([x[0] + 0.5 * h * k1[0], x[1] + 0.5 * h * k1[1]]);
        let k3 = u([x[0] + 0.5 * h * k2[0], x[1] + 0.5 * h * k2[1]]);
        let k4 = u([x[0] + h * k3[0], x[1] + h * k3[1]]);
        x[0] += h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]);
        x[1] += h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]);
    }
    let moved = ((c1[0] - c0[0]).powi(2) + (c1[1] - c0[1]).powi(2)).sqrt();
    assert!(moved > 0.1 * cell, "the swimmer must be carried across its cell: {moved}");
    ((c1[0] - x[0]).powi(2) + (c1[1] - x[1]).powi(2)).sqrt() / cell
}

#[test]
fn small_rigid_swimmer_follows_the_vortex_streamlines() {
    // Swimmer length L = 1 against cells of 4 L and 8 L: the finite-size error falls like (L/l)^2.
    let (e4, e8) = (vortex_tracking_error(4.0), vortex_tracking_error(8.0));
    let order = (e4 / e8).log2();
    eprintln!("vortex tracking: error/cell {e4:.3e} (l = 4 L), {e8:.3e} (l = 8 L), order {order:.2}");
    assert!(e8 < 1e-2, "tracking error {e8:e} of a cell");
    assert!((order - 2.0).abs() < 0.35, "error ratio gives order {order:.3} ({e4:e}, {e8:e})");
}

#[test]
fn vortex_vorticity_is_the_curl_of_the_velocity() {
    use chemoswim::sim::stokes::AmbientFlow;
    let flow = FlowConfig::Vortices { speed: 0.05, cell: 1.3 };
    let h = 1e-5;
    for &(x, y) in &[(0.1, 0.2), (0.7, -0.4), (2.3, 1.9), (-1.1, 0.65)] {
        let v = |p: [f64; 2]| flow.velocity(p, 0.0);
        let dvdx = (v([x + h, y])[1] - v([x - h, y])[1]) / (2.0 * h);
        let dudy = (v([x, y + h])[0] - v([x, y - h])[0]) / (2.0 * h);
        let w = flow.vorticity([x, y]);
        assert!((w - (dvdx - dudy)).abs() < 1e-8, "vorticity {w} against {} at ({x}, {y})", dvdx - dudy);
    }
    assert_eq!(FlowConfig::Uniform { ux: 1.0, uy: 2.0 }.vorticity([0.3, 0.4]), 0.0);
}

/// The authors' solver weighs every quadrature point the same, the chain's tips included; on
/// the bent, deforming chain theta_i = 0.3 sin(-2 pi i / 9), rates cos(-2 pi i / 9), it gives
/// p_front - p_rear = -1.967 (their unbounded flagellar swimmer, the paper's discretization).
/// Uniform weights reproduce that to 1 %; the trapezoid rule (half weight at the tips) gives
/// -2.51, while the motion moves by a few per cent. A ring has no tips: both rules agree.
#[test]
fn uniform_quadrature_weights_reproduce_the_authors_tip_pressure() {
    use chemoswim::sim::stokes::QuadratureWeights;
    let sw = Swimmer::chain(9).unwrap();
    let k = -2.0 * std::f64::consts::PI / 9.0;
    let theta: Vec<f64> = (0..9).map(|i| 0.3 * (k * i as f64).sin()).collect();
    let rates: Vec<f64> = (0..9).map(|i| (k * i as f64).cos()).collect();
    let solve = |weights| {
        let dc = DiscretizationConfig { quadrature_weights: weights, ..DiscretizationConfig::default() };
        Solver::new(sw, &dc, 1.0).unwrap().solve(&input(Pose::default(), &theta, &rates)).unwrap()
    };
    let (uniform, trapezoid) = (solve(QuadratureWeights::Uniform), solve(QuadratureWeights::Trapezoid));
    let dp = |s: &chemoswim::sim::stokes::Solution| s.pressure[s.pressure.len() - 1] - s.pressure[0];
    let (du, dt) = (dp(&uniform), dp(&trapezoid));
    let speed = |s: &chemoswim::sim::stokes::Solution| s.centroid_velocity[0].hypot(s.centroid_velocity[1]);
    let dv = (speed(&uniform) - speed(&trapezoid)).abs() / speed(&trapezoid);
    eprintln!(
        "p_front - p_rear: uniform {du:.4}, trapezoid {dt:.4} (authors -1.967); centroid speeds differ by {dv:.2e}"
    );
    assert!((du + 1.967).abs() < 0.01 * 1.967, "uniform weights: {du}");
    assert!((dt + 2.509).abs() < 0.005 * 2.509, "trapezoid weights: {dt}");
    assert!(dv < 0.1, "the motion depends on the weights far less than the tip pressure: {dv}");
    assert!(uniform.force_residual < 1e-10 && uniform.torque_residual < 1e-10);
    let ring = Swimmer::ring(12).unwrap();
    let ring_solve = |weights| {
        let dc = DiscretizationConfig { quadrature_weights: weights, ..DiscretizationConfig::default() };
        let shape = ring.rest_shape();
        let raw: Vec<f64> = (0..12).map(|i| (0.7 * i as f64).sin()).collect();
        let mut rates = vec![0.0; 12];
        ring.admissible_rates(&shape, &raw, 1.0, &mut rates);
        Solver::new(ring, &dc, 1.0).unwrap().solve(&input(Pose::default(), &shape, &rates)).unwrap()
    };
    let (a, b) = (ring_solve(QuadratureWeights::Uniform), ring_solve(QuadratureWeights::Trapezoid));
    assert!(a.motion.velocity[0].abs() + a.motion.rotation_rate.abs() > 1e-4, "the ring moves");
    assert_eq!(a.pressure, b.pressure);
    assert_eq!(a.motion.velocity, b.motion.velocity);
}

/// The `stop` rule's gap rows: the analytic gradient of a vertex-vertex and a vertex-link gap
/// against central differences of the gap's length, ring and chain.
#[test]
fn gap_gradients_match_finite_differences() {
    use chemoswim::sim::swimmer::Gap;
    let length = |sw: &Swimmer, theta: &[f64], g: Gap| {
        let v = sw.vertices(Pose::default(), theta);
        let (p, a, b) = (v[g.vertex], v[g.from], v[g.to]);
        let e = [b[0] - a[0], b[1] - a[1]];
        let len2 = e[0] * e[0] + e[1] * e[1];
        let t = if len2 > 0.0 { (((p[0] - a[0]) * e[0] + (p[1] - a[1]) * e[1]) / len2).clamp(0.0, 1.0) } else { 0.0 };
        (p[0] - a[0] - t * e[0]).hypot(p[1] - a[1] - t * e[1])
    };
    let mut r = rng(17);
    for sw in [Swimmer::ring(20).unwrap(), Swimmer::chain(9).unwrap()] {
        let theta = random_shape(&sw, &mut r, 0.5);
        let n = sw.hinges();
        let nv = sw.vertices_count();
        let gaps = [
            Gap { vertex: 7, from: 2, to: 2 },
            Gap { vertex: 1, from: 5, to: 6 },
            Gap { vertex: nv - 1, from: 3, to: 4 },
            Gap { vertex: 4, from: nv - 3, to: nv - 2 },
        ];
        let mut grad = vec![0.0; n];
        for g in gaps {
            let d = sw.gap_gradient(&theta, g, &mut grad);
            assert!((d - length(&sw, &theta, g)).abs() < 1e-14);
            let h = 1e-6;
            for j in 0..n {
                let mut up = theta.clone();
                up[j] += h;
                let mut down = theta.clone();
                down[j] -= h;
                let fd = (length(&sw, &up, g) - length(&sw, &down, g)) / (2.0 * h);
                assert!((grad[j] - fd).abs() < 1e-7, "{g:?} j {j}: {} vs {fd}", grad[j]);
            }
        }
    }
}

/// The held rates keep a ring closed, its held angles still and its held gaps relaxing to
/// their length at the stated rate (before the rate cap, which only scales them).
#[test]
fn held_rates_respect_every_held_row() {
    use chemoswim::sim::swimmer::{Gap, HeldGap, ShapeHold};
    let sw = Swimmer::ring(20).unwrap();
    let mut r = rng(23);
    let theta = random_shape(&sw, &mut r, 0.6);
    let a: Vec<f64> = (0..20).map(|_| rand::RngExt::random_range(&mut r, -0.3..0.3)).collect();
    let gaps = [Gap { vertex: 9, from: 2, to: 2 }, Gap { vertex: 14, from: 4, to: 5 }];
    let mut grad = vec![0.0; 20];
    let held: Vec<HeldGap> =
        gaps.iter().map(|&g| HeldGap { gap: g, distance: sw.gap_gradient(&theta, g, &mut grad) * 1.01 }).collect();
    let hold = ShapeHold { hinges: vec![3, 11], gaps: held.clone(), relax_rate: 5.0 };
    let mut rates = vec![0.0; 20];
    // Omega_hat large enough that the cap does not act.
    sw.admissible_rates_held(&theta, &a, 1e3, &hold, &mut rates);
    assert!(rates[3] == 0.0 && rates[11] == 0.0);
    let mut jac = vec![0.0; 60];
    sw.closure_jacobian(&theta, &mut jac);
    for row in jac.chunks(20) {
        let v: f64 = row.iter().zip(&rates).map(|(j, w)| j * w).sum();
        assert!(v.abs() < 1e-12, "closure rate {v}");
    }
    for h in &held {
        let d = sw.gap_gradient(&theta, h.gap, &mut grad);
        let rate: f64 = grad.iter().zip(&rates).map(|(g, w)| g * w).sum();
        assert!((rate - 5.0 * (h.distance - d)).abs() < 1e-12, "{rate} vs {}", 5.0 * (h.distance - d));
    }
    // The projection moved the action, but not by more than it had to: the rates differ.
    assert!(rates.iter().zip(&a).any(|(w, x)| (w - x).abs() > 1e-3));
}

/// The closure correction with held variables (the `stop` rule's held hinges) leaves them
/// exactly where they were and still closes the ring to 1e-12, rigid and extensible.
#[test]
fn the_closure_correction_leaves_held_hinges_still() {
    use rand::RngExt;
    let mut r = rng(23);
    let ring = Swimmer::ring(20).unwrap();
    let stretching = ring.with_extension(chemoswim::sim::swimmer::Extension { strain: 0.3, rate: 0.5 }).unwrap();
    for sw in [ring, stretching] {
        for _ in 0..20 {
            let mut theta = random_shape(&sw, &mut r, 0.6);
            theta.iter_mut().for_each(|t| *t += r.random_range(-1e-3..1e-3));
            let held = [2usize, 7, 13, 25.min(sw.shape_len() - 1)];
            let before = theta.clone();
            sw.project_closed_holding(&mut theta, &held);
            for &i in &held {
                assert_eq!(theta[i], before[i], "held variable {i} moved");
            }
            let g = sw.closure_residual(&theta);
            assert!(g.iter().all(|v| v.abs() < 1e-12), "not closed: {g:?}");
            assert!(theta.iter().zip(&before).any(|(a, b)| a != b), "nothing was corrected");
        }
    }
}
