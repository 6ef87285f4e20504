//! The Brinkman medium's kernel against the Brinkman equations, its limits (Stokes as
//! `alpha -> 0`, the singular Brinkmanlet as `eps -> 0`), Brinkman's drag on a sphere, and the
//! swimmer's solve in the medium (symmetry, frame invariance, the Stokes limit).

mod common;
use chemoswim::sim::stokes::kernel::{pressure_3d, velocity_3d};
use chemoswim::sim::stokes::medium::{SERIES_BELOW, brinkman_pressure_potential, brinkman_rests, brinkman_velocity_3d};
use chemoswim::sim::stokes::{DiscretizationConfig, Medium, Solver};
use chemoswim::sim::swimmer::{Pose, Swimmer};
use common::*;
use rand::RngExt;
use std::f64::consts::PI;

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn shifted(x: [f64; 3], k: usize, h: f64) -> [f64; 3] {
    let mut y = x;
    y[k] += h;
    y
}

/// The singular Brinkmanlet in its textbook form (Howells; Pozrikidis), written out
/// independently of the code's split into a Stokeslet and rests: `u = H1 f + H2 (f.x) x` with
/// `H1 = ((1 + z + z^2) e^(-z) - 1) / (4 pi mu alpha^2 r^3)`,
/// `H2 = (3 - (3 + 3z + z^2) e^(-z)) / (4 pi mu alpha^2 r^5)`, `z = alpha r`.
fn singular_brinkmanlet(f: [f64; 3], x: [f64; 3], mu: f64, alpha: f64) -> [f64; 3] {
    let r = norm(x);
    let z = alpha * r;
    let ez = (-z).exp();
    let h1 = ((1.0 + z + z * z) * ez - 1.0) / (4.0 * PI * mu * alpha * alpha * r.powi(3));
    let h2 = (3.0 - (3.0 + 3.0 * z + z * z) * ez) / (4.0 * PI * mu * alpha * alpha * r.powi(5));
    let fx = dot(f, x);
    [h1 * f[0] + h2 * fx * x[0], h1 * f[1] + h2 * fx * x[1], h1 * f[2] + h2 * fx * x[2]]
}

#[test]
fn the_rests_are_continuous_where_series_and_closed_forms_switch() {
    let below = brinkman_rests(SERIES_BELOW * (1.0 - 1e-14));
    let above = brinkman_rests(SERIES_BELOW * (1.0 + 1e-14));
    for (a, b) in [(below.0, above.0), (below.1, above.1), (below.2, above.2)] {
        assert!((a - b).abs() < 1e-14 * a.abs().max(1.0), "jump at the switch: {a} vs {b}");
    }
    // Small z: the leading Taylor terms C = -z/8 + z^2/15, D = 2/3 - 3z/8, z C' = -z/8 + 2z^2/15.
    for z in [1e-8, 1e-6, 1e-4] {
        let (c, zc, d) = brinkman_rests(z);
        // The next term is -z^3 / 48.
        assert!((c - (-z / 8.0 + z * z / 15.0)).abs() < z.powi(3) / 40.0, "C({z}) = {c}");
        assert!((d - (2.0 / 3.0 - 3.0 * z / 8.0)).abs() < z * z, "D({z}) = {d}");
        assert!((zc - (-z / 8.0 + 2.0 * z * z / 15.0)).abs() < z.powi(3), "zC'({z}) = {zc}");
    }
}

#[test]
fn series_and_closed_forms_agree_on_both_sides_of_the_switch() {
    // The closed form evaluated below the switch (by hand, here) against the code's series.
    let closed = |z: f64| {
        let ez = (-z).exp();
        let a = (1.0 - (1.0 + z) * ez) / (z * z * z);
        let e = ez / z;
        (3.0 * a - e - 0.5 / z, a - e + 0.5 / z)
    };
    for k in 0..=20 {
        let z = SERIES_BELOW * (0.5 + 0.5 * k as f64 / 20.0) - 1e-9;
        let (c, _, d) = brinkman_rests(z);
        let (cc, dc) = closed(z);
        assert!((c - cc).abs() < 1e-13 && (d - dc).abs() < 1e-13, "z = {z}: ({c}, {d}) vs ({cc}, {dc})");
    }
}

#[test]
fn alpha_to_zero_gives_the_stokeslet() {
    let mut r = rng(11);
    let eps = 0.01;
    for _ in 0..200 {
        let x = [r.random_range(-0.3..0.3), r.random_range(-0.3..0.3), r.random_range(-0.1..0.1)];
        let f = [r.random_range(-1.0..1.0), r.random_range(-1.0..1.0), r.random_range(-1.0..1.0)];
        let s = velocity_3d(f, x, eps, 1.3);
        let b = brinkman_velocity_3d(f, x, eps, 1.3, 1e-9);
        let diff = norm([s[0] - b[0], s[1] - b[1], s[2] - b[2]]);
        assert!(diff < 1e-8 * norm(s), "velocity at {x:?}: {s:?} vs {b:?}");
        let m = Medium::Brinkman { alpha: 1e-9 };
        let (ps, pb) = (pressure_3d(f, x, eps), m.pressure_3d(f, x, eps));
        assert!((ps - pb).abs() < 1e-8 * ps.abs().max(1e-12), "pressure at {x:?}: {ps} vs {pb}");
    }
    // At alpha = 0 exactly the kernel is the Stokeslet to rounding.
    let m = Medium::Brinkman { alpha: 0.0 };
    let (a, b) = (m.plane_velocity_block(0.03, -0.02, 1e-4), Medium::Newtonian.plane_velocity_block(0.03, -0.02, 1e-4));
    assert!((a.0 - b.0).abs() < 1e-12 * b.0 && (a.1 - b.1).abs() < 1e-12 * b.0 && (a.2 - b.2).abs() < 1e-12 * b.0);
}

/// `mu (Lap - alpha^2) u - grad p`, by central differences of step `h`, and `div u`.
fn brinkman_residual(m: &Medium, f: [f64; 3], x: [f64; 3], eps: f64, mu: f64, h: f64) -> ([f64; 3], f64, f64) {
    let alpha = m.alpha().unwrap();
    let u = |y: [f64; 3]| m.velocity_3d(f, y, eps, mu);
    let p = |y: [f64; 3]| m.pressure_3d(f, y, eps);
    let u0 = u(x);
    let mut lap = [0.0; 3];
    let mut grad_p = [0.0; 3];
    let mut div = 0.0;
    for k in 0..3 {
        let (up, um) = (u(shifted(x, k, h)), u(shifted(x, k, -h)));
        for d in 0..3 {
            lap[d] += (up[d] - 2.0 * u0[d] + um[d]) / (h * h);
        }
        div += (up[k] - um[k]) / (2.0 * h);
        grad_p[k] = (p(shifted(x, k, h)) - p(shifted(x, k, -h))) / (2.0 * h);
    }
    let res = [0, 1, 2].map(|d| mu * (lap[d] - alpha * alpha * u0[d]) - grad_p[d]);
    let scale = norm(lap) * mu + norm(grad_p);
    (res, div, scale)
}

#[test]
fn the_kernel_solves_the_brinkman_equations_with_its_own_blob() {
    // mu (Lap - alpha^2) u - grad p = -f phi_B, with phi_B = Lap G_B a radial blob: the residual
    // is along f, equals the blob there, and the velocity is divergence free.
    let mut r = rng(12);
    let (eps, mu) = (0.01, 0.7);
    for alpha in [0.5, 3.0, 30.0] {
        let m = Medium::Brinkman { alpha };
        for _ in 0..40 {
            let dist = eps * r.random_range(0.2..20.0);
            let dir = [r.random_range(-1.0..1.0), r.random_range(-1.0..1.0), r.random_range(-1.0..1.0)];
            let x = dir.map(|v| v * dist / norm(dir));
            let f = [r.random_range(-1.0..1.0), r.random_range(-1.0..1.0), r.random_range(-1.0..1.0)];
            let h = 1e-3 * eps;
            let (res, div, scale) = brinkman_residual(&m, f, x, eps, mu, h);
            let fh = f.map(|v| v / norm(f));
            let along = dot(res, fh);
            let perp = norm([res[0] - along * fh[0], res[1] - along * fh[1], res[2] - along * fh[2]]);
            // Differencing noise measured at 5e-7 of the scale; a kernel paired with the Stokeslet's
            // pressure leaves 4e-5.
            assert!(perp < 5e-6 * scale, "alpha {alpha}, x {x:?}: residual off f: {perp:e} (scale {scale:e})");
            assert!(div.abs() < 2e-6 * scale * eps, "alpha {alpha}, x {x:?}: div u = {div:e}");
            // The blob: phi_B = Lap G_B by differences of the potential.
            let g = |y: [f64; 3]| brinkman_pressure_potential(dot(y, y), eps * eps, alpha);
            let phi: f64 =
                (0..3).map(|k| g(shifted(x, k, h)) - 2.0 * g(x) + g(shifted(x, k, -h))).sum::<f64>() / (h * h);
            assert!(
                (along + norm(f) * phi).abs() < 5e-6 * scale,
                "alpha {alpha}, x {x:?}: residual {along:e} vs -|f| phi_B = {:e}",
                -norm(f) * phi
            );
        }
    }
}

#[test]
fn the_blob_integrates_to_one_and_is_close_to_the_stokeslets_at_small_alpha_eps() {
    let eps: f64 = 0.01;
    let cfm = |r: f64| 15.0 * eps.powi(4) / (8.0 * PI * (r * r + eps * eps).powf(3.5));
    for (alpha, close) in [(1.0, 0.01), (10.0, 0.1), (100.0, f64::INFINITY)] {
        let h = 1e-4 * eps;
        let phi = |r: f64| {
            // Radial Laplacian (1/r^2) d/dr (r^2 dG/dr) of G_B(r), by differences.
            let g = |s: f64| brinkman_pressure_potential(s * s, eps * eps, alpha);
            let (gp, g0, gm) = (g(r + h), g(r), g(r - h));
            (gp - 2.0 * g0 + gm) / (h * h) + (gp - gm) / (h * r)
        };
        // Simpson over r in (0, 400 eps].
        let n = 8000;
        let top = 400.0 * eps;
        let dr = top / n as f64;
        let mut total = 0.0;
        let mut worst: f64 = 0.0;
        for k in 1..=n {
            let rr = k as f64 * dr;
            let w = if k == n {
                1.0
            } else if k % 2 == 1 {
                4.0
            } else {
                2.0
            };
            let v = phi(rr);
            total += w * 4.0 * PI * rr * rr * v;
            if rr < 5.0 * eps {
                worst = worst.max((v - cfm(rr)).abs() / cfm(0.0));
            }
        }
        total *= dr / 3.0;
        assert!((total - 1.0).abs() < 2e-3, "alpha = {alpha}: the blob integrates to {total}");
        assert!(worst < close, "alpha eps = {}: the blob differs from the Stokeslet's by {worst}", alpha * eps);
    }
}

#[test]
fn eps_to_zero_gives_the_singular_brinkmanlet_at_second_order() {
    let (mu, alpha) = (1.0, 3.0);
    let x = [0.3, -0.2, 0.15];
    let f = [0.4, 1.0, -0.5];
    let exact = singular_brinkmanlet(f, x, mu, alpha);
    let p_exact = dot(f, x) / (4.0 * PI * norm(x).powi(3));
    let m = Medium::Brinkman { alpha };
    let err = |eps: f64| {
        let u = m.velocity_3d(f, x, eps, mu);
        (norm([u[0] - exact[0], u[1] - exact[1], u[2] - exact[2]]), (m.pressure_3d(f, x, eps) - p_exact).abs())
    };
    let (e1, q1) = err(0.02);
    let (e2, q2) = err(0.01);
    let (e3, q3) = err(0.005);
    for (a, b, what) in [(e1, e2, "velocity"), (e2, e3, "velocity"), (q1, q2, "pressure"), (q2, q3, "pressure")] {
        let order = (a / b).log2();
        assert!((1.8..2.2).contains(&order), "{what}: order {order:.3} ({a:e} -> {b:e})");
    }
    assert!(e3 < 1e-3 * norm(exact), "velocity off by {e3:e}");
}

#[test]
fn the_far_field_decays_faster_than_the_stokeslets() {
    let (eps, alpha) = (0.0025, 3.0);
    let m = Medium::Brinkman { alpha };
    let f = [1.0, 0.0, 0.0];
    let dir = [0.6, 0.8, 0.0];
    let at = |r: f64| norm(m.velocity_3d(f, dir.map(|v| v * r), eps, 1.0));
    let stokes = |r: f64| norm(velocity_3d(f, dir.map(|v| v * r), eps, 1.0));
    // Beyond a few 1/alpha the Brinkmanlet is a potential dipole, u ~ r^-3.
    for r in [5.0, 10.0] {
        let ratio = at(2.0 * r) / at(r);
        assert!((ratio - 0.125).abs() < 0.01, "r = {r}: u(2r)/u(r) = {ratio} (r^-3: 0.125)");
        assert!(at(r) < 0.02 * stokes(r), "r = {r}: {} against Stokes {}", at(r), stokes(r));
    }
    // Near the force (alpha r << 1) the medium barely matters.
    assert!((at(0.01) / stokes(0.01) - 1.0).abs() < 0.05);
}

#[test]
fn a_sphere_of_blobs_feels_brinkmans_drag() {
    // Brinkman's drag on a solid sphere, 6 pi mu a U (1 + alpha a + alpha^2 a^2 / 9), plus the
    // network's resistance to the fluid the shell of blobs holds inside (which moves with it),
    // mu alpha^2 (4/3) pi a^3 U: 6 pi mu a U (1 + alpha a + alpha^2 a^2 / 3).
    for alpha in [0.0, 1.0, 3.0] {
        let expected = 1.0 + alpha + alpha * alpha / 3.0;
        let m = Medium::Brinkman { alpha };
        let drag = sphere_drag(800, 0.5, |f, x, eps| m.velocity_3d(f, x, eps, 1.0));
        let err = (drag / expected - 1.0).abs();
        eprintln!(
            "alpha a = {alpha}: drag / (6 pi mu a U) = {drag:.4}, expected {expected:.4} ({:+.2} %)",
            100.0 * (drag / expected - 1.0)
        );
        assert!(err < 0.02, "alpha a = {alpha}: drag {drag:.4} against {expected:.4} ({:.2} %)", 100.0 * err);
    }
}

fn brinkman_solver(sw: Swimmer, alpha: f64) -> Solver {
    Solver::new(sw, &DiscretizationConfig::default(), 1.0).unwrap().with_medium(Medium::Brinkman { alpha }).unwrap()
}

#[test]
fn the_swimmer_in_a_vanishing_medium_moves_as_in_stokes_flow() {
    let mut r = rng(13);
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()] {
        let mut stokes = Solver::new(sw, &DiscretizationConfig::default(), 1.0).unwrap();
        let mut gel = brinkman_solver(sw, 1e-10);
        for _ in 0..5 {
            let theta = random_shape(&sw, &mut r, 0.8);
            let rates = random_rates(&sw, &theta, &mut r);
            let pose = random_pose(&mut r);
            let a = stokes.solve(&input(pose, &theta, &rates)).unwrap();
            let b = gel.solve(&input(pose, &theta, &rates)).unwrap();
            let scale = a.motion.velocity[0].abs().max(a.motion.velocity[1].abs()).max(a.motion.rotation_rate.abs());
            let d = (a.motion.velocity[0] - b.motion.velocity[0])
                .abs()
                .max((a.motion.velocity[1] - b.motion.velocity[1]).abs())
                .max((a.motion.rotation_rate - b.motion.rotation_rate).abs());
            assert!(d < 1e-8 * scale, "{sw:?}: motion differs by {d:e} (scale {scale:e})");
            for (p, q) in a.pressure.iter().zip(&b.pressure) {
                assert!((p - q).abs() < 1e-8 * p.abs().max(1.0), "pressure {p} vs {q}");
            }
        }
    }
}

#[test]
fn the_straight_chains_middle_hinge_is_mirror_symmetric_in_the_gel() {
    for alpha in [1.0, 10.0] {
        let n = 9;
        let sw = Swimmer::chain(n).unwrap();
        let mut s = brinkman_solver(sw, alpha);
        let theta = vec![0.0; n];
        let mut rates = vec![0.0; n];
        rates[n / 2] = 0.8;
        let sol = s.solve(&input(Pose::default(), &theta, &rates)).unwrap();
        assert!((sol.motion.rotation_rate + 0.4).abs() < 1e-13, "alpha {alpha}: {}", sol.motion.rotation_rate);
        assert!(sol.motion.velocity[0].abs() < 1e-14, "alpha {alpha}: rear tip {:?}", sol.motion.velocity);
        assert!(sol.motion.velocity[1].abs() > 1e-4);
        assert!((sol.pressure[0] - sol.pressure[n + 1]).abs() < 1e-12 * sol.pressure[0].abs().max(1.0));
        assert!(sol.force_residual < 1e-10 && sol.torque_residual < 1e-10);
    }
}

#[test]
fn the_gel_solve_is_frame_invariant_and_satisfies_no_slip() {
    let mut r = rng(14);
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(12).unwrap()] {
        let mut s = brinkman_solver(sw, 3.0);
        for _ in 0..5 {
            let theta = random_shape(&sw, &mut r, 0.8);
            let rates = random_rates(&sw, &theta, &mut r);
            let a = s.solve(&input(Pose::default(), &theta, &rates)).unwrap();
            let moved = random_pose(&mut r);
            let b = s.solve(&input(moved, &theta, &rates)).unwrap();
            let (c, sn) = (moved.heading.cos(), moved.heading.sin());
            let rot = |v: [f64; 2]| [c * v[0] - sn * v[1], sn * v[0] + c * v[1]];
            let ra = rot(a.motion.velocity);
            assert!((ra[0] - b.motion.velocity[0]).abs() < 1e-10 && (ra[1] - b.motion.velocity[1]).abs() < 1e-10);
            assert!((a.motion.rotation_rate - b.motion.rotation_rate).abs() < 1e-10);
            for (p, q) in a.pressure.iter().zip(&b.pressure) {
                assert!((p - q).abs() < 1e-10 * p.abs().max(1.0));
            }
            // The flow the forces make, evaluated with the medium's kernel, moves vertex 0 with
            // the body.
            let u = b.velocity_at([moved.x, moved.y, 0.0]);
            let v = b.motion.velocity;
            assert!(
                (u[0] - v[0]).abs() < 1e-3 * v[0].hypot(v[1]).max(1e-3)
                    && (u[1] - v[1]).abs() < 1e-3 * v[0].hypot(v[1]).max(1e-3),
                "no slip at vertex 0: {u:?} vs {v:?}"
            );
        }
    }
}

#[test]
fn the_gel_slows_a_rigid_drag_and_shortens_the_flows_reach() {
    // A straight chain dragged sideways by a unit force: the medium resists it more.
    let sw = Swimmer::chain(9).unwrap();
    let theta = vec![0.0; 9];
    let zero = vec![0.0; 9];
    let mut speeds = Vec::new();
    for medium in [Medium::Newtonian, Medium::Brinkman { alpha: 1.0 }, Medium::Brinkman { alpha: 10.0 }] {
        let mut s = Solver::new(sw, &DiscretizationConfig::default(), 1.0).unwrap().with_medium(medium).unwrap();
        s.set_load([0.0, 1.0], 0.0).unwrap();
        let sol = s.solve(&input(Pose::default(), &theta, &zero)).unwrap();
        speeds.push(sol.motion.velocity[1]);
        // Far from the body the flow of the gel has died off.
        let far = sol.velocity_at([0.5, 5.0, 0.0]);
        if medium.alpha() == Some(10.0) {
            assert!(far[1].abs() < 1e-3 * sol.motion.velocity[1], "the gel's flow reaches {far:?}");
        }
    }
    assert!(speeds[0] > speeds[1] && speeds[1] > speeds[2] && speeds[2] > 0.0, "{speeds:?}");
}

#[test]
fn a_negative_or_nan_resistance_is_refused_by_name() {
    for alpha in [-1.0, f64::NAN, f64::INFINITY] {
        let err = Medium::Brinkman { alpha }.validate().unwrap_err().to_string();
        assert!(err.contains("medium.alpha"), "{err}");
        let sw = Swimmer::chain(9).unwrap();
        assert!(
            Solver::new(sw, &DiscretizationConfig::default(), 1.0)
                .unwrap()
                .with_medium(Medium::Brinkman { alpha })
                .is_err()
        );
    }
}

#[test]
fn walls_and_channels_are_refused_in_the_gel() {
    use chemoswim::sim::stokes::wall::PlaneWall;
    let sw = Swimmer::chain(9).unwrap();
    let gel = Medium::Brinkman { alpha: 3.0 };
    let walled = Solver::new(sw, &DiscretizationConfig::default(), 1.0).unwrap().with_wall(PlaneWall { y: -1.0 }, None);
    let err = walled.unwrap().with_medium(gel).err().expect("a wall in the gel").to_string();
    assert!(err.contains("medium") && err.contains("Stokes flow only"), "{err}");
    let in_gel = Solver::new(sw, &DiscretizationConfig::default(), 1.0).unwrap().with_medium(gel).unwrap();
    let err = in_gel.with_wall(PlaneWall { y: -1.0 }, None).err().expect("a wall in the gel").to_string();
    assert!(err.contains("wall"), "{err}");
}

#[test]
fn scenario_files_state_the_medium_and_unknown_keys_are_refused() {
    use chemoswim::env::scenario::Scenario;
    let base = "name = \"gel\"\n[swimmer]\ntopology = \"chain\"\nhinges = 9\n";
    let s = Scenario::from_toml(&format!("{base}[medium]\nkind = \"brinkman\"\nalpha = 3.0\n")).unwrap();
    assert_eq!(s.medium, Medium::Brinkman { alpha: 3.0 });
    assert_eq!(s.physics().medium, Medium::Brinkman { alpha: 3.0 });
    assert_eq!(Scenario::from_toml(base).unwrap().medium, Medium::Newtonian);
    let err =
        Scenario::from_toml(&format!("{base}[medium]\nkind = \"brinkman\"\nalpha = 3.0\nbeta = 1\n")).unwrap_err();
    assert!(err.contains("beta"), "{err}");
    let err = Scenario::from_toml(&format!("{base}[medium]\nkind = \"honey\"\n")).unwrap_err();
    assert!(err.contains("honey"), "{err}");
    let err = Scenario::from_toml(&format!("{base}[medium]\nkind = \"brinkman\"\nalpha = -2.0\n")).unwrap_err();
    assert!(err.contains("medium.alpha"), "{err}");
    let err = Scenario::from_toml(&format!(
        "{base}[wall]\nwall = {{ y = -1.0 }}\n[medium]\nkind = \"brinkman\"\nalpha = 1.0\n"
    ))
    .unwrap_err();
    assert!(err.contains("medium"), "{err}");
    // A scenario in the gel round-trips through its serialized form (policies keep it).
    let text = toml::to_string(&s).unwrap();
    assert_eq!(Scenario::from_toml(&text).unwrap(), s);
}

#[test]
fn the_kinematics_command_solves_in_the_gel() {
    let run = |extra: &[&str]| {
        let mut args = vec!["kinematics", "--swimmer", "chain", "--hinges", "9", "--rates", "0,0,0,0,1,0,0,0,0"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--format", "json"]);
        std::process::Command::new(env!("CARGO_BIN_EXE_chemoswim")).args(&args).output().unwrap()
    };
    let json = |out: std::process::Output| -> serde_json::Value {
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let gel = json(run(&["--medium", "brinkman", "--alpha", "3"]));
    let water = json(run(&[]));
    assert_eq!(gel["medium"]["kind"], "brinkman");
    assert_eq!(gel["medium"]["alpha"], 3.0);
    assert_eq!(water["medium"]["kind"], "newtonian");
    // The middle hinge's mirror symmetry holds in both; the rear tip moves differently.
    for r in [&gel, &water] {
        assert!((r["rotation_rate"].as_f64().unwrap() + 0.5).abs() < 1e-12);
    }
    let (vg, vw) = (gel["rear_tip_velocity"][1].as_f64().unwrap(), water["rear_tip_velocity"][1].as_f64().unwrap());
    assert!((vg - vw).abs() > 1e-3 * vw.abs(), "the gel changed nothing: {vg} vs {vw}");
    // --alpha alone is refused (it is the medium's, not the asymmetric bound's).
    let out = run(&["--alpha", "0.3"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--bound-alpha"));
    let out = run(&["--medium", "brinkman"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--alpha"));
}
