//! The regularized image system for the no-slip wall `y = 0` (`stokes::wall`) against exact
//! properties (no slip, incompressibility, the in-plane reduction) and against Blake's (1971)
//! singular image solution, written here independently in Blake's own coordinates.

use chemoswim::sim::stokes::kernel::*;
use chemoswim::sim::stokes::wall::*;
use rand::{RngExt, SeedableRng, rngs::StdRng};
use std::f64::consts::PI;

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn random_vec(rng: &mut StdRng) -> [f64; 3] {
    [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)]
}

/// Blake's singular solution for a force `f` at `x0` above the wall `y = 0`, in Blake's
/// coordinates (wall `x3 = 0`, force at height `h`):
/// `8 pi mu u_i = [d_ij/r + r_i r_j/r^3 - d_ij/R - R_i R_j/R^3
///                 + 2h D_jk d/dR_k (h R_i/R^3 - (d_i3/R + R_i R_3/R^3))] f_j`,
/// `D = diag(1, 1, -1)`, `r = x - x0`, `R = x - x0*`. Our `(x, y, z)` is Blake's `(x1, x3, x2)`.
fn blake(f: [f64; 3], x0: [f64; 3], x: [f64; 3], mu: f64) -> [f64; 3] {
    let to_blake = |v: [f64; 3]| [v[0], v[2], v[1]];
    let (f, x0, x) = (to_blake(f), to_blake(x0), to_blake(x));
    let h = x0[2];
    let r = sub(x, x0);
    let rr = [r[0], r[1], x[2] + h];
    let (a, b) = (norm(r), norm(rr));
    let d = |i: usize, j: usize| if i == j { 1.0 } else { 0.0 };
    let mut u = [0.0; 3];
    for i in 0..3 {
        for j in 0..3 {
            let mut k_ij = d(i, j) / a + r[i] * r[j] / a.powi(3) - d(i, j) / b - rr[i] * rr[j] / b.powi(3);
            for k in 0..3 {
                let d_jk = if k == 2 { -d(j, k) } else { d(j, k) };
                let grad = h * (d(i, k) / b.powi(3) - 3.0 * rr[i] * rr[k] / b.powi(5)) + d(i, 2) * rr[k] / b.powi(3)
                    - (d(i, k) * rr[2] + rr[i] * d(2, k)) / b.powi(3)
                    + 3.0 * rr[i] * rr[2] * rr[k] / b.powi(5);
                k_ij += 2.0 * h * d_jk * grad;
            }
            u[i] += k_ij * f[j] / (8.0 * PI * mu);
        }
    }
    [u[0], u[2], u[1]]
}

/// The image part of the velocity: the total minus the free regularized Stokeslet.
fn image_part(f: [f64; 3], x0: [f64; 3], x: [f64; 3], eps: f64, mu: f64) -> [f64; 3] {
    let u = wall_velocity_3d(f, x0, x, eps, mu);
    sub(u, velocity_3d(f, sub(x, x0), eps, mu))
}

#[test]
fn velocity_vanishes_on_the_wall() {
    // The images cancel the Stokeslet exactly on y = 0, so only rounding is left: 1e-12 of the
    // largest velocity the force makes anywhere, |f| / (4 pi mu eps) (at its centre).
    let mut rng = StdRng::seed_from_u64(11);
    let mut worst = 0.0f64;
    for _ in 0..50 {
        let eps = rng.random_range(0.01..0.2);
        let mu = rng.random_range(0.5..2.0);
        let x0 = [rng.random_range(-1.0..1.0), rng.random_range(0.05..2.0), rng.random_range(-1.0..1.0)];
        let f = random_vec(&mut rng);
        let scale = norm(f) / (mu * eps);
        for _ in 0..20 {
            let x = [x0[0] + rng.random_range(-3.0..3.0), 0.0, x0[2] + rng.random_range(-3.0..3.0)];
            let u = wall_velocity_3d(f, x0, x, eps, mu);
            worst = worst.max(norm(u) / scale);
        }
    }
    eprintln!("no slip: max |u| mu eps / |f| on the wall = {worst:.2e}");
    assert!(worst < 1e-12, "{worst:e}");
}

#[test]
fn the_rotlet_term_sign_is_what_makes_the_wall_no_slip() {
    // The eps-dependent rotlet term -6 h eps^2 [n (f.R) - f R_n] / (8 pi mu D^5) vanishes as
    // eps -> 0, so Blake's limit cannot fix its sign; no slip does. With it flipped, the wall
    // velocity is O(h eps^2 / D^4) relative to |f| / mu: here well above 1e-3 of the scale.
    let (eps, mu, x0, f) = (0.1, 1.0, [0.0, 0.2, 0.0], [0.6, 0.0, 0.8]);
    let x = [0.15, 0.0, -0.05];
    let rv = [x[0] - x0[0], x[1] + x0[1], x[2] - x0[2]];
    let d2 = norm(rv).powi(2) + eps * eps;
    let fr = f[0] * rv[0] + f[1] * rv[1] + f[2] * rv[2];
    let c = -6.0 * x0[1] * eps * eps / (8.0 * PI * mu * d2 * d2 * d2.sqrt());
    let rotlet = [-c * f[0] * rv[1], c * (fr - f[1] * rv[1]), -c * f[2] * rv[1]];
    let u = wall_velocity_3d(f, x0, x, eps, mu);
    let flipped = [u[0] - 2.0 * rotlet[0], u[1] - 2.0 * rotlet[1], u[2] - 2.0 * rotlet[2]];
    let scale = norm(f) / (mu * eps);
    eprintln!(
        "rotlet sign: |u| = {:.2e}, flipped |u| = {:.2e} (of |f|/(mu eps))",
        norm(u) / scale,
        norm(flipped) / scale
    );
    assert!(norm(u) / scale < 1e-12);
    assert!(norm(flipped) / scale > 1e-3);
}

#[test]
fn tends_to_blakes_singular_solution_as_eps_vanishes() {
    // Away from the force, regularization changes each singularity by a relative O(eps^2 / d^2),
    // d = |x - x0|: the error is C eps^2 / d^2 of |f| / (8 pi mu d) with C of order 1 (the
    // image terms carry factors h / |R| <= 1): C < 2, and C the same (5 %) for every eps, i.e.
    // the error falls as eps^2.
    let mut rng = StdRng::seed_from_u64(12);
    let points: Vec<([f64; 3], [f64; 3], [f64; 3])> = (0..200)
        .map(|_| {
            let x0 = [0.0, rng.random_range(0.2..2.0), 0.0];
            let mut x;
            loop {
                x = [rng.random_range(-3.0..3.0), rng.random_range(0.0..4.0), rng.random_range(-3.0..3.0)];
                if norm(sub(x, x0)) > 0.5 {
                    break;
                }
            }
            (random_vec(&mut rng), x0, x)
        })
        .collect();
    // The reference itself must satisfy no slip: it shares no code with the library.
    for &(f, x0, x) in &points {
        let u = blake(f, x0, [x[0], 0.0, x[2]], 1.0);
        assert!(norm(u) < 1e-14 * norm(f) / norm(sub(x, x0)), "Blake reference slips: {u:?}");
    }
    let mut last = f64::INFINITY;
    for eps in [0.04, 0.02, 0.01, 0.005] {
        let mut c_max = 0.0f64;
        for &(f, x0, x) in &points {
            let d = norm(sub(x, x0));
            let err = norm(sub(wall_velocity_3d(f, x0, x, eps, 1.3), blake(f, x0, x, 1.3)));
            c_max = c_max.max(err / (norm(f) / (8.0 * PI * 1.3 * d)) / (eps * eps / (d * d)));
        }
        eprintln!("Blake limit: eps = {eps}: max error / (eps^2/d^2 |f|/(8 pi mu d)) = {c_max:.3}");
        assert!(c_max < 2.0, "eps {eps}: C = {c_max}");
        if last.is_finite() {
            assert!((c_max / last - 1.0).abs() < 0.05, "the error must fall as eps^2");
        }
        last = c_max;
    }
}

#[test]
fn blob_mobility_near_the_wall_approaches_blake_faxen() {
    // The image velocity at the force point is Blake's -3 f / (32 pi mu h) parallel to the wall
    // and -3 f / (16 pi mu h) normal to it (the 9a/16h and 9a/8h corrections of a sphere of
    // mobility 1/(6 pi mu a)), up to a relative O(eps^2 / h^2): under 1 % at h = 50 eps, and
    // falling with h / eps.
    let (eps, mu) = (0.02, 0.8);
    let mut last = [f64::INFINITY; 2];
    for ratio in [5.0, 10.0, 20.0, 50.0, 100.0] {
        let h = ratio * eps;
        let x0 = [0.3, h, -0.1];
        let par = image_part([1.0, 0.0, 0.0], x0, x0, eps, mu);
        let perp = image_part([0.0, 1.0, 0.0], x0, x0, eps, mu);
        let e_par = (par[0] / (-3.0 / (32.0 * PI * mu * h)) - 1.0).abs();
        let e_perp = (perp[1] / (-3.0 / (16.0 * PI * mu * h)) - 1.0).abs();
        eprintln!("mobility h/eps = {ratio}: relative error parallel {e_par:.2e}, normal {e_perp:.2e}");
        // No cross-coupling at the force point: by symmetry of the mirror image about the normal.
        assert!(par[1].abs() + par[2].abs() + perp[0].abs() + perp[2].abs() < 1e-14 / (mu * h));
        assert!(e_par < last[0] && e_perp < last[1], "the error must fall with h / eps");
        if ratio >= 50.0 {
            assert!(e_par < 0.01 && e_perp < 0.01);
        }
        last = [e_par, e_perp];
    }
}

#[test]
fn image_part_vanishes_like_one_over_h_far_from_the_wall() {
    // For h -> infinity the images at the force point, and at a fixed offset from it, scale as
    // 1/h: h u_img tends to Blake's -3/(32 pi mu) f_par - 3/(16 pi mu) f_n, the offset s
    // entering at relative O(s/h) and eps at O(eps^2/h^2).
    let (eps, mu, f) = (0.05, 1.0, [0.5, -0.7, 0.3]);
    let limit = [-3.0 * f[0] / (32.0 * PI), -3.0 * f[1] / (16.0 * PI), -3.0 * f[2] / (32.0 * PI)];
    let mut last = [f64::INFINITY; 2];
    for h in [1.0, 10.0, 100.0, 1000.0] {
        let x0 = [0.0, h, 0.0];
        let mut errs = [0.0; 2];
        for (e, s) in errs.iter_mut().zip([[0.0; 3], [0.4, -0.3, 0.2]]) {
            let u = image_part(f, x0, [s[0], h + s[1], s[2]], eps, mu);
            *e = norm(sub([h * u[0], h * u[1], h * u[2]], limit)) / norm(limit);
        }
        eprintln!(
            "far from the wall h = {h}: |h u_img - limit| / |limit| = {:.2e} (at x0), {:.2e} (offset)",
            errs[0], errs[1]
        );
        assert!(errs[0] < last[0] && errs[1] < last[1], "h u_img must converge");
        last = errs;
    }
    assert!(last[0] < 1e-6 && last[1] < 1e-3, "{last:?}");
}

#[test]
fn plane_block_is_the_in_plane_part_of_the_3d_velocity() {
    // Two independent codings of one formula: they agree to rounding, 1e-12 of the free
    // Stokeslet's size 1/(8 pi sqrt(r^2 + eps^2)) at that point (the images are no larger).
    let mut rng = StdRng::seed_from_u64(13);
    let mut worst = 0.0f64;
    for _ in 0..500 {
        let eps = rng.random_range(0.01..0.2);
        let x0 = [rng.random_range(-1.0..1.0), rng.random_range(0.05..2.0)];
        let x = [rng.random_range(-3.0..3.0), rng.random_range(0.0..3.0)];
        let (bxx, bxy, byx, byy) = plane_wall_velocity_block(x, x0, eps * eps);
        let (p0, p) = ([x0[0], x0[1], 0.0], [x[0], x[1], 0.0]);
        let ux = wall_velocity_3d([1.0, 0.0, 0.0], p0, p, eps, 1.0);
        let uy = wall_velocity_3d([0.0, 1.0, 0.0], p0, p, eps, 1.0);
        let scale = INV_8PI / (norm(sub(p, p0)).powi(2) + eps * eps).sqrt();
        let diff = [bxx - ux[0], byx - ux[1], bxy - uy[0], byy - uy[1]];
        worst = worst.max(diff.iter().fold(0.0f64, |m, d| m.max(d.abs())) / scale);
    }
    eprintln!("block vs 3D: max difference = {worst:.2e} of the free Stokeslet");
    assert!(worst < 1e-12, "{worst:e}");
}

#[test]
fn in_plane_forces_make_no_out_of_plane_velocity() {
    // In z = 0 every term of u_z carries an exact zero factor (f_z, r_z, R_z, n_z), so u_z is 0
    // exactly; off the plane u_z is odd in z (mirror symmetry, 1e-14 relative: rounding), and
    // f_z drives no in-plane velocity in z = 0 (exact zero again).
    let mut rng = StdRng::seed_from_u64(14);
    for _ in 0..200 {
        let eps = rng.random_range(0.01..0.2);
        let x0 = [rng.random_range(-1.0..1.0), rng.random_range(0.05..2.0), 0.0];
        let f = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), 0.0];
        let x = [rng.random_range(-3.0..3.0), rng.random_range(0.0..3.0), 0.0];
        assert_eq!(wall_velocity_3d(f, x0, x, eps, 1.0)[2], 0.0);
        let w = wall_velocity_3d([0.0, 0.0, 1.0], x0, x, eps, 1.0);
        assert_eq!((w[0], w[1]), (0.0, 0.0));
        let z = rng.random_range(0.01..1.0);
        let up = wall_velocity_3d(f, x0, [x[0], x[1], z], eps, 1.0);
        let down = wall_velocity_3d(f, x0, [x[0], x[1], -z], eps, 1.0);
        assert!((up[2] + down[2]).abs() <= 1e-14 * norm(up), "{up:?} {down:?}");
    }
}

#[test]
fn plane_block_tends_to_the_free_block_far_above_the_wall() {
    // Far above the wall the block minus the free one is the 1/h mobility correction:
    // h (B - S) -> (-3/(32 pi), 0, 0, -3/(16 pi)), the offset entering at O(s/h).
    let eps2 = 0.05f64.powi(2);
    let s = [0.3, -0.2];
    let limit = [-3.0 / (32.0 * PI), 0.0, 0.0, -3.0 / (16.0 * PI)];
    let mut last = f64::INFINITY;
    for h in [1.0, 10.0, 100.0, 1000.0] {
        let (bxx, bxy, byx, byy) = plane_wall_velocity_block([s[0], h + s[1]], [0.0, h], eps2);
        let (sxx, sxy, syy) = plane_velocity_block(s[0], s[1], eps2);
        let d = [bxx - sxx, bxy - sxy, byx - sxy, byy - syy];
        let err = d.iter().zip(limit).map(|(d, l)| (h * d - l).abs()).fold(0.0, f64::max) / limit[3].abs();
        let rel = d.iter().fold(0.0f64, |m, d| m.max(d.abs())) / sxx.abs();
        eprintln!("free limit h = {h}: |h (B - S) - limit| = {err:.2e} of 3/(16 pi); |B - S| / S_xx = {rel:.2e}");
        assert!(err < last, "h (B - S) must converge");
        last = err;
    }
    assert!(last < 1e-3, "{last:e}");
}

#[test]
fn the_wall_flow_is_divergence_free() {
    // Every image term is divergence-free, so only the central-difference error remains: with a
    // step dx = 1e-4 L (L = sqrt(|x - x0|^2 + eps^2)) truncation is (dx^2 / 6) |u'''| ~ 1e-8 C
    // of the gradient scale |f| / (8 pi mu L^2), C up to ~ 30 for Stokeslet third derivatives,
    // and rounding ~ 1e-16 L / dx = 1e-12: tolerance 1e-6.
    let mut rng = StdRng::seed_from_u64(15);
    let mut worst = 0.0f64;
    for _ in 0..200 {
        let eps = rng.random_range(0.01..0.2);
        let x0 = [rng.random_range(-1.0..1.0), rng.random_range(0.05..2.0), rng.random_range(-1.0..1.0)];
        let f = random_vec(&mut rng);
        let x = [rng.random_range(-2.0..2.0), rng.random_range(0.0..3.0), rng.random_range(-2.0..2.0)];
        let l = (norm(sub(x, x0)).powi(2) + eps * eps).sqrt();
        let dx = 1e-4 * l;
        let mut div = 0.0;
        for k in 0..3 {
            let (mut a, mut b) = (x, x);
            a[k] += dx;
            b[k] -= dx;
            div += (wall_velocity_3d(f, x0, a, eps, 1.0)[k] - wall_velocity_3d(f, x0, b, eps, 1.0)[k]) / (2.0 * dx);
        }
        worst = worst.max(div.abs() / (norm(f) / (8.0 * PI * l * l)));
    }
    eprintln!("divergence: max |div u| = {worst:.2e} of |f|/(8 pi mu L^2)");
    assert!(worst < 1e-6, "{worst:e}");
}

/// A tilted no-slip plane (`TiltedWall`): the image velocity plus the free Stokeslet vanishes
/// on the plane for any tilt and force, the wall `y = y_w` is the tilt 0 exactly, and the
/// in-plane block turned into the lab frame is the in-plane part of the 3D image velocity.
#[test]
fn a_tilted_wall_is_the_rotated_wall() {
    let mut rng = StdRng::seed_from_u64(41);
    let (eps, mu) = (0.05, 1.3);
    for _ in 0..20 {
        let a: f64 = rng.random_range(-PI..PI);
        let plane = TiltedWall {
            origin: [rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)],
            normal: [a.cos(), a.sin()],
        };
        let (t, n) = (plane.tangent(), plane.normal);
        let f = random_vec(&mut rng);
        // A force point 0.02..1 above the plane, targets on the plane.
        let (s, h) = (rng.random_range(-1.0..1.0), rng.random_range(0.02..1.0));
        let x0 =
            [plane.origin[0] + s * t[0] + h * n[0], plane.origin[1] + s * t[1] + h * n[1], rng.random_range(-0.3..0.3)];
        let scale = norm(f) / (mu * eps);
        for _ in 0..5 {
            let q = rng.random_range(-2.0..2.0);
            let x = [plane.origin[0] + q * t[0], plane.origin[1] + q * t[1], rng.random_range(-1.0..1.0)];
            let free = velocity_3d(f, sub(x, x0), eps, mu);
            let img = plane.image_velocity_3d(f, x0, x, eps, mu);
            let u = [free[0] + img[0], free[1] + img[1], free[2] + img[2]];
            assert!(norm(u) < 1e-12 * scale, "tilt {a}: velocity on the plane {u:?}");
        }
        // The block of in-plane forces at in-plane points, against the 3D image velocity.
        let x = [plane.origin[0] + 0.3 * t[0] + 0.4 * n[0], plane.origin[1] + 0.3 * t[1] + 0.4 * n[1], 0.0];
        let (xw, x0w) = (plane.to_frame([x[0], x[1]]), plane.to_frame([x0[0], x0[1]]));
        let b = plane.block_to_lab(plane_wall_image_block(xw[0] - x0w[0], xw[1], x0w[1], eps * eps));
        let x0p = [x0[0], x0[1], 0.0];
        for (k, col) in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]].into_iter().enumerate() {
            let v = plane.image_velocity_3d(col, x0p, x, eps, mu);
            let (bx, by) = if k == 0 { (b.0, b.2) } else { (b.1, b.3) };
            assert!((v[0] - bx / mu).abs() < 1e-12 && (v[1] - by / mu).abs() < 1e-12, "column {k}: {v:?} vs {b:?}");
        }
    }
    // Tilt 0 is PlaneWall { y } bit for bit in the image part.
    let (wall, plane) = (PlaneWall { y: 0.7 }, TiltedWall { origin: [0.0, 0.7], normal: [0.0, 1.0] });
    let (f, x0, x) = ([0.3, -0.2, 0.5], [0.1, 1.2, 0.05], [-0.4, 0.9, 0.3]);
    let from_wall = sub(wall.velocity_3d(f, x0, x, eps, mu), velocity_3d(f, sub(x, x0), eps, mu));
    let from_plane = plane.image_velocity_3d(f, x0, x, eps, mu);
    assert!(norm(sub(from_wall, from_plane)) < 1e-15 * norm(from_wall), "{from_wall:?} vs {from_plane:?}");
}

/// The plate's image plane: for a body below the flat part it is the plane `y = H` with the
/// normal `-e_y`; near the bump every vertex lies at least half the nearest distance above it.
#[test]
fn the_plate_image_plane_keeps_the_body_on_its_fluid_side() {
    let plate = PlateObstacle {
        height: 2.0,
        half_length: 7.0,
        bump_amplitude: 0.85,
        bump_half_width: 1.0,
        thickness: 0.1,
        bump_period: 0.0,
    };
    let flat: Vec<[f64; 2]> = (0..10).map(|k| [-5.0 + 0.1 * k as f64, 1.2 + 0.02 * k as f64]).collect();
    let p = plate.image_plane(flat.iter().copied()).unwrap();
    assert!(p.normal == [0.0, -1.0] && p.origin[1] == 2.0, "{p:?}");
    let mut rng = StdRng::seed_from_u64(43);
    let mut moved = 0;
    for _ in 0..200 {
        // A straight segment of 10 vertices, length 1, somewhere under the bump, in the fluid.
        let (cx, cy, a) = (rng.random_range(-1.5..1.5), rng.random_range(0.05..1.5), rng.random_range(-PI..PI));
        let body: Vec<[f64; 2]> =
            (0..10).map(|k| [cx + (k as f64 / 9.0 - 0.5) * a.cos(), cy + (k as f64 / 9.0 - 0.5) * a.sin()]).collect();
        if body.iter().any(|&v| plate.contains(v) || v[1] <= 0.0) {
            continue;
        }
        let near = body.iter().map(|&v| plate.distance(v).0).fold(f64::INFINITY, f64::min);
        let p = plate.image_plane(body.iter().copied()).unwrap();
        let lowest = body.iter().map(|&v| p.to_frame(v)[1]).fold(f64::INFINITY, f64::min);
        assert!(lowest >= 0.5 * near - 1e-12, "vertex {lowest} above the plane, nearest {near}");
        assert!(lowest <= near + 1e-12, "the plane is no nearer than the plate: {lowest} vs {near}");
        moved += usize::from(lowest < near - 1e-9);
    }
    eprintln!("plate image planes moved back for {moved} of the bodies");
    assert!(moved > 0, "no body reached around the tangent plane");
}

/// The steric law is held below 0.05 / alpha2 (0.0025 L by default) at 19.5 alpha1, so that a
/// vertex very close to a wall is not launched across the channel by one explicit substep;
/// above that it is the paper's form, and zero from the cutoff on.
#[test]
fn the_steric_force_saturates_close_to_the_wall() {
    let st = Steric::default();
    let held = st.force(st.saturation());
    assert!((held / st.alpha1 - 1.0 / 0.05f64.exp_m1()).abs() < 1e-12 && (held / st.alpha1 - 19.5042).abs() < 1e-4);
    for d in [1e-9, 1e-5, 1e-3, 0.5 * st.saturation()] {
        assert_eq!(st.force(d), held, "d = {d}");
    }
    let d = 0.05;
    assert!((st.force(d) - st.alpha1 * (-st.alpha2 * d).exp() / (1.0 - (-st.alpha2 * d).exp())).abs() < 1e-15);
    assert_eq!(st.force(st.cutoff), 0.0);
    assert!(st.force(0.0).is_infinite());
}
