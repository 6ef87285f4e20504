//! The concentration in the constriction channel, solved on a grid (`chemoswim::sim::channel`):
//! the method of images when the plate is gone or far, a flat plate against its mirror image,
//! the free field near the source, no flux through the plate, refinement, bad settings.
//!
//! Grids here are coarser than the default (spacings x 1.4 to x 4) so the file runs in seconds;
//! each test prints what it measured (`cargo test --release --test channel -- --nocapture`).

use chemoswim::Error;
use chemoswim::sim::channel::{ChannelField, ChannelGeometry, ChannelSettings, FarField, GridSettings};
use chemoswim::sim::field::{ChemicalField, PointSource, PointSources, SourcePath};
use std::f64::consts::PI;

fn source(x: f64, y: f64) -> PointSources {
    PointSources { sources: vec![PointSource { strength: 1.0, path: SourcePath::Static { x, y } }] }
}

/// The default channel (the chain's, gap 0.3) on a grid `factor` times coarser.
fn channel(factor: f64) -> ChannelSettings {
    let mut s = ChannelSettings::default();
    s.grid = s.grid.scaled(factor);
    s
}

/// `Q / (4 pi |r - s|)` and its gradient in the plane z = 0.
fn point(p: [f64; 2], s: [f64; 2]) -> (f64, [f64; 2]) {
    let d = [p[0] - s[0], p[1] - s[1]];
    let r = d[0].hypot(d[1]);
    (1.0 / (4.0 * PI * r), [-d[0] / (4.0 * PI * r.powi(3)), -d[1] / (4.0 * PI * r.powi(3))])
}

fn norm(v: [f64; 2]) -> f64 {
    v[0].hypot(v[1])
}

/// Normal derivatives of the field and of the exact part `G` along the plate's lower surface
/// in z = 0 (`x` in `[-6.5, 6.5]`, every 0.01), as (max |dC/dn|, max |dG/dn|, where).
fn lower_surface_flux(f: &ChannelField) -> (f64, f64, f64) {
    let g = &f.settings().geometry;
    let (mut worst, mut scale, mut at) = (0.0f64, 0.0f64, 0.0);
    for m in 0..=1300 {
        let x = -6.5 + 0.01 * m as f64;
        let p = [x, g.lower_surface(x)];
        let s = g.lower_slope(x);
        let n = [-s / (1.0 + s * s).sqrt(), 1.0 / (1.0 + s * s).sqrt()];
        let c = f.gradient(p, 0.0);
        let dc = c[0] * n[0] + c[1] * n[1];
        let gi = f.images(p).1;
        scale = scale.max((gi[0] * n[0] + gi[1] * n[1]).abs());
        if dc.abs() > worst {
            worst = dc.abs();
            at = x;
        }
    }
    (worst, scale, at)
}

#[test]
fn without_the_plate_or_far_from_it_the_field_is_the_floors_method_of_images() {
    // Removed: nothing is solved and the field is the source plus its mirror image in y = 0,
    // to round-off.
    let mut s = channel(2.0);
    s.geometry.plate = false;
    let f = ChannelField::solve(&s, &source(1.0, 0.7)).unwrap();
    for p in [[0.0, 0.0], [1.3, 0.2], [-3.0, 1.9], [5.0, 4.0]] {
        let (a, ga) = point(p, [1.0, 0.7]);
        let (b, gb) = point(p, [1.0, -0.7]);
        let c = f.concentration(p, 0.0);
        let g = f.gradient(p, 0.0);
        assert!((c - (a + b)).abs() <= 1e-14 * (a + b), "{p:?}: {c} vs {}", a + b);
        assert!(norm([g[0] - ga[0] - gb[0], g[1] - ga[1] - gb[1]]) <= 1e-14 * norm([ga[0] + gb[0], ga[1] + gb[1]]));
    }

    // Far: the same plate (and bump) lifted to H = 12, the source 1 above the floor. An
    // infinite no-flux plane at y = H would add two images 2H - 2 or more away, i.e. at most
    // Q / (4 pi) * 2 / (2 H - 2 - 2) near the source; the finite plate (2 wide in z) reflects far
    // less. Tolerance: |C - images| below 10% of that plane bound, relative to the images.
    let mut s = channel(2.0);
    s.geometry.height = 12.0;
    s.geometry.gap = 12.0 - 1.7;
    let f = ChannelField::solve(&s, &source(0.0, 1.0)).unwrap();
    let bound = 2.0 / (4.0 * PI * (2.0 * 12.0 - 4.0));
    let mut worst = 0.0f64;
    for p in [[0.0, 0.5], [0.5, 1.0], [-1.0, 1.5], [1.0, 0.1], [0.0, 2.0]] {
        let img = point(p, [0.0, 1.0]).0 + point(p, [0.0, -1.0]).0;
        worst = worst.max((f.concentration(p, 0.0) - img).abs() / img);
        assert!((f.concentration(p, 0.0) - img).abs() <= 0.1 * bound, "{p:?}");
    }
    println!("plate at H = 12: max |C - images| / images = {worst:.2e} (plane bound {bound:.2e} absolute)");
}

#[test]
fn a_large_flat_plate_reflects_like_a_plane_wall() {
    // The grid solver alone: no floor, no bump, a 12 x 12 plate at y = 2 (its flat lower
    // surface on grid faces), the source 1 below its centre. Near the centre the field is the
    // source plus its mirror image at y = 3, up to the finite plate's effect: smooth, on the
    // plate's scale R = 6 (about Q / (4 pi R) in value, nearly constant here, so values are
    // compared after removing the value at a reference point, and gradients as they are).
    let mut s = channel(2.0);
    s.geometry.floor = false;
    s.geometry.gap = s.geometry.height;
    s.geometry.half_length = 6.0;
    s.geometry.half_width = 6.0;
    let f = ChannelField::solve(&s, &source(0.0, 1.0)).unwrap();
    let exact = |p: [f64; 2]| {
        let (a, ga) = point(p, [0.0, 1.0]);
        let (b, gb) = point(p, [0.0, 3.0]);
        (a + b, [ga[0] + gb[0], ga[1] + gb[1]])
    };
    let reference = [0.0, 0.0];
    let (c0, e0) = (f.concentration(reference, 0.0), exact(reference).0);
    let (mut dv, mut dg, mut gmax) = (0.0f64, 0.0f64, 0.0f64);
    for p in [[0.0, 0.5], [0.5, 1.5], [-0.7, 1.9], [0.0, 2.0], [1.0, 2.0], [-1.5, 1.0], [0.3, 0.3], [1.2, 1.7]] {
        let (e, ge) = exact(p);
        let g = f.gradient(p, 0.0);
        dv = dv.max(((f.concentration(p, 0.0) - c0) - (e - e0)).abs() / e);
        dg = dg.max(norm([g[0] - ge[0], g[1] - ge[1]]));
        gmax = gmax.max(norm(ge));
    }
    let dg = dg / gmax;
    println!("flat plate (h = 0.2): max rel. error of C - C(0, 0) {dv:.2e}, of grad C (against its largest) {dg:.2e}");
    // Measured 3.0e-3 and 1.1e-3. Most of the first is the finite plate, not the grid: 2.8e-3
    // on a grid twice as fine, 1.0e-3 with a 20 x 20 plate on this grid. Tolerances 1% and 0.5%.
    assert!(dv < 0.01, "{dv}");
    assert!(dg < 0.005, "{dg}");
    // On the wall: dC/dy = 0 where the mirror-image field has it exactly. Measured 5.9e-3 of
    // |dG/dy| at the foot of the source; tolerance 2%.
    let (_, scale) = point([0.0, 2.0], [0.0, 1.0]);
    let wall = (0..=10).map(|m| f.gradient([-1.0 + 0.2 * m as f64, 2.0], 0.0)[1].abs()).fold(0.0, f64::max);
    println!("flat plate: max |dC/dy| on the wall / |dG/dy| at its foot = {:.2e}", wall / scale[1].abs());
    assert!(wall < 0.02 * scale[1].abs(), "{wall}");
}

#[test]
fn near_the_source_the_field_is_the_free_one() {
    // C = Q / (4 pi r) + R with R smooth near the source (the floor's image and the plate's
    // reflection), so |C / C_free - 1| = |R| / C_free falls like r. R is at most the floor's
    // image 1 / (4 pi * 2 y_s) plus an infinite plane's pair of images at y = H: bound used
    // |R| <= Q / (4 pi) (1 / (2 y_s - r) + 2 / (2 (H - y_s) - r)).
    let s = channel(2.0);
    let ys = 1.0;
    let f = ChannelField::solve(&s, &source(4.0, ys)).unwrap();
    let mut last = f64::INFINITY;
    for r in [0.4, 0.2, 0.1, 0.05, 0.02] {
        let mut worst = 0.0f64;
        for k in 0..8 {
            let a = k as f64 * PI / 4.0 + 0.3;
            let p = [4.0 + r * a.cos(), ys + r * a.sin()];
            let free = point(p, [4.0, ys]).0;
            worst = worst.max((f.concentration(p, 0.0) / free - 1.0).abs());
        }
        let bound = r * (1.0 / (2.0 * ys - r) + 2.0 / (2.0 * (2.0 - ys) - r));
        println!("r = {r}: max |C / C_free - 1| = {worst:.3e} (bound {bound:.3e})");
        assert!(worst <= bound, "r = {r}: {worst} > {bound}");
        assert!(worst < last);
        last = worst;
    }
    assert!(last < 0.02);
}

#[test]
fn no_flux_through_the_plate_and_the_floor() {
    // Along the plate's lower surface (bump included) in z = 0, the normal derivative of the
    // interpolated field against the largest normal derivative of the exact part G there (which
    // the correction must cancel). Measured 1.5e-3 / 8.8e-2 = 1.7% on this grid (spacings 0.14,
    // 0.07, 0.035 at the tip), worst at the bump's tip (curvature radius 0.12); 1.2% on the
    // default grid. Tolerance 5%.
    let s = channel(2f64.sqrt());
    let f = ChannelField::solve(&s, &source(4.0, 1.0)).unwrap();
    let (worst, scale, at) = lower_surface_flux(&f);
    println!("lower surface: max |dC/dn| = {worst:.2e} at x = {at:.2}, max |dG/dn| = {scale:.2e}");
    assert!(worst < 0.05 * scale, "{worst} vs {scale}");
    // Away from the bump's tip it is smaller: measured 0.52%, worst where the bump meets the
    // flat part (a jump in curvature); tolerance 2%.
    let g = &s.geometry;
    let mut flat = 0.0f64;
    for m in 0..=120 {
        let x = 0.5 + 0.05 * m as f64;
        let p = [x, g.lower_surface(x)];
        let sl = g.lower_slope(x);
        let c = f.gradient(p, 0.0);
        let v: f64 = ((-sl * c[0] + c[1]) / (1.0 + sl * sl).sqrt()).abs();
        flat = flat.max(v);
    }
    println!("lower surface, 0.5 <= x <= 6.5: max |dC/dn| / max |dG/dn| = {:.2e}", flat / scale);
    assert!(flat < 0.02 * scale);
    // The floor: the interpolant is mirrored about y = 0, so dC/dy vanishes there to round-off.
    for x in [-3.0, -0.5, 0.0, 0.3, 4.0, 6.9] {
        let g = f.gradient([x, 0.0], 0.0);
        assert!(g[1].abs() <= 1e-12 * norm(g).max(1e-3), "{x}: {g:?}");
    }
}

#[test]
fn the_interpolant_is_smooth_and_its_gradient_is_its_derivative() {
    // C1: the gradient is the exact derivative of the interpolated value (central differences
    // of step 1e-6 agree to 1e-6 relative) and it is continuous across cell boundaries (the
    // gradient at 1e-9 either side of a grid line agrees to 1e-6).
    let s = channel(2.0);
    let f = ChannelField::solve(&s, &source(4.0, 1.0)).unwrap();
    let g = s.geometry.clone();
    for p in [[0.03, 0.1], [0.21, 0.28], [-0.6, 1.0], [1.0, 1.95], [3.3, 0.01], [6.95, 1.99], [7.2, 2.3], [-2.0, 3.0]] {
        assert!(g.in_fluid(p));
        let gr = f.gradient(p, 0.0);
        let h = 1e-6;
        let fd = [
            (f.concentration([p[0] + h, p[1]], 0.0) - f.concentration([p[0] - h, p[1]], 0.0)) / (2.0 * h),
            (f.concentration([p[0], p[1] + h], 0.0) - f.concentration([p[0], p[1] - h], 0.0)) / (2.0 * h),
        ];
        assert!(norm([gr[0] - fd[0], gr[1] - fd[1]]) <= 1e-6 * norm(gr), "{p:?}: {gr:?} vs {fd:?}");
    }
    // Sweep a segment through the gap finely: no jumps in value or gradient.
    let n = 4000;
    let mut prev = f.gradient([-0.5, 0.15], 0.0);
    let mut prev_c = f.concentration([-0.5, 0.15], 0.0);
    for m in 1..=n {
        let p = [-0.5 + m as f64 / n as f64, 0.15];
        let (c, gr) = (f.concentration(p, 0.0), f.gradient(p, 0.0));
        assert!((c - prev_c).abs() <= 2.0 * norm(gr) / n as f64 + 1e-12);
        assert!(norm([gr[0] - prev[0], gr[1] - prev[1]]) <= 0.02 * norm(gr), "{p:?}");
        prev = gr;
        prev_c = c;
    }
}

#[test]
fn the_error_falls_as_the_grid_is_refined() {
    // (1) The channel: C at points in the channel and the gap on grids x 4, x 2.8, x 2, x 1.4
    // the default spacings, against the default grid. The cut cells along the bump and the
    // plate's edges (thin-plate rims, w ~ r^(2/3)) make the scheme about first order here.
    let pts: Vec<[f64; 2]> = [-5.0, -3.0, -1.2, -0.6, -0.2, 0.0, 0.2, 0.6, 1.2, 3.0, 5.0]
        .iter()
        .flat_map(|&x| [0.1, 0.25, 1.0].map(|y| [x, y]))
        .filter(|&[x, y]| y < ChannelGeometry::chain().lower_surface(x) - 0.05)
        .collect();
    let fine = ChannelField::solve(&channel(1.0), &source(4.0, 1.0)).unwrap();
    let reference: Vec<f64> = pts.iter().map(|&p| fine.concentration(p, 0.0)).collect();
    let mut errors = Vec::new();
    for factor in [4.0, 2f64.powf(1.5), 2.0, 2f64.sqrt()] {
        let f = ChannelField::solve(&channel(factor), &source(4.0, 1.0)).unwrap();
        let e = (pts.iter().zip(&reference).map(|(&p, r)| ((f.concentration(p, 0.0) - r) / r).powi(2)).sum::<f64>()
            / pts.len() as f64)
            .sqrt();
        println!("channel, spacings x {factor:.2}: rms relative error of C {e:.3e}");
        errors.push((factor, e));
    }
    for w in errors.windows(2) {
        assert!(w[1].1 < w[0].1, "{errors:?}");
    }
    // The error against a reference at factor 1 is K (h^p - 1^p): fit p on the coarse end.
    let order = fit_order(&errors, 1.0);
    println!("channel: observed order {order:.2}");
    assert!(order > 0.7, "{order}");

    // (2) Analytic: the flat plate's no-flux condition dC/dy = 0 on its lower surface, against
    // the exact |dG/dy| there (no reference grid needed).
    let mut errors = Vec::new();
    for factor in [4.0, 2f64.powf(1.5), 2.0, 2f64.sqrt()] {
        let mut s = channel(factor);
        s.geometry.floor = false;
        s.geometry.gap = s.geometry.height;
        s.geometry.half_length = 4.0;
        s.geometry.half_width = 4.0;
        let f = ChannelField::solve(&s, &source(0.0, 1.0)).unwrap();
        let e = (0..=20)
            .map(|m| {
                let p = [-1.0 + 0.1 * m as f64, 2.0];
                f.gradient(p, 0.0)[1].abs() / f.images(p).1[1].abs()
            })
            .fold(0.0, f64::max);
        println!("flat plate, spacings x {factor:.2}: max |dC/dy| / |dG/dy| on the wall {e:.3e}");
        errors.push((factor, e));
    }
    for w in errors.windows(2) {
        assert!(w[1].1 < w[0].1, "{errors:?}");
    }
    let order = fit_order(&errors, 0.0);
    println!("flat plate wall flux: observed order {order:.2}");
    assert!(order > 1.2, "{order}");
}

/// Least-squares slope of log(e) against log(h^p - h_ref^p) found by a scan over p.
fn fit_order(errors: &[(f64, f64)], reference: f64) -> f64 {
    let mut best = (f64::INFINITY, 0.0);
    for m in 1..=400 {
        let p = 0.01 * m as f64;
        // e = K (h^p - reference^p): K from the mean of log ratios, misfit from their spread.
        let logs: Vec<f64> = errors.iter().map(|&(h, e)| (e / (h.powf(p) - reference.powf(p))).ln()).collect();
        let mean = logs.iter().sum::<f64>() / logs.len() as f64;
        let misfit: f64 = logs.iter().map(|l| (l - mean).powi(2)).sum();
        if misfit < best.0 {
            best = (misfit, p);
        }
    }
    best.1
}

#[test]
fn the_box_size_barely_matters_with_the_decay_condition() {
    // The far-field condition on the box: on a coarse grid (x 2), C at channel points with the
    // box 5 and 10 beyond the plate against 40, for both conditions. Decay (dipole) is exact for
    // the leading far field of w; w = 0 is not. Tolerances: 2e-3 (decay, box 5) and 5e-4 (decay,
    // box 10, the default); Dirichlet only has to be worse.
    let pts = [[-4.0, 0.15], [0.0, 0.15], [0.0, 1.0], [4.0, 0.5], [6.0, 1.0], [-6.0, 1.8]];
    let solve = |margin: f64, far: FarField| {
        let mut s = channel(2.0);
        s.grid.box_margin = margin;
        s.grid.far_field = far;
        ChannelField::solve(&s, &source(4.0, 1.0)).unwrap()
    };
    let reference = solve(40.0, FarField::Decay);
    let diff = |f: &ChannelField| {
        pts.iter()
            .map(|&p| {
                ((f.concentration(p, 0.0) - reference.concentration(p, 0.0)) / reference.concentration(p, 0.0)).abs()
            })
            .fold(0.0, f64::max)
    };
    let mut table = Vec::new();
    for far in [FarField::Decay, FarField::Dirichlet] {
        for margin in [5.0, 10.0] {
            let d = diff(&solve(margin, far));
            println!("{far:?}, box {margin} beyond the plate: max relative change of C {d:.2e}");
            table.push(d);
        }
    }
    assert!(table[0] < 2e-3 && table[1] < 5e-4, "{table:?}");
    assert!(table[2] > table[0] && table[3] > table[1], "{table:?}");
}

#[test]
fn bad_settings_are_refused_naming_the_key() {
    let key_of = |e: Error| match e {
        Error::InvalidSetting { key, .. } => key,
        other => panic!("expected an invalid setting, got {other}"),
    };
    let src = source(4.0, 1.0);
    let refused = |s: ChannelSettings, src: &PointSources| key_of(ChannelField::solve(&s, src).unwrap_err());
    let with = |edit: &dyn Fn(&mut ChannelSettings)| {
        let mut s = channel(4.0);
        edit(&mut s);
        s
    };
    assert_eq!(refused(with(&|s| s.grid.spacing = -0.1), &src), "channel.grid.spacing");
    assert_eq!(refused(with(&|s| s.grid.gap_spacing = 0.0), &src), "channel.grid.gap_spacing");
    assert_eq!(refused(with(&|s| s.grid.gap_spacing = f64::NAN), &src), "channel.grid.gap_spacing");
    assert_eq!(refused(with(&|s| s.geometry.gap = 0.0), &src), "channel.geometry.gap");
    assert_eq!(refused(with(&|s| s.geometry.gap = -0.2), &src), "channel.geometry.gap");
    assert_eq!(refused(with(&|s| s.geometry.gap = 2.5), &src), "channel.geometry.gap");
    assert_eq!(refused(with(&|s| s.geometry.height = f64::NAN), &src), "channel.geometry.height");
    assert_eq!(refused(with(&|s| s.geometry.thickness = 0.0), &src), "channel.geometry.thickness");
    assert_eq!(refused(with(&|s| s.geometry.half_width = f64::INFINITY), &src), "channel.geometry.half_width");
    assert_eq!(refused(with(&|s| s.geometry.bump_half_width = 8.0), &src), "channel.geometry.bump_half_width");
    assert_eq!(refused(with(&|s| s.grid.tolerance = f64::NAN), &src), "channel.grid.tolerance");
    assert_eq!(refused(with(&|s| s.grid.growth = 0.9), &src), "channel.grid.growth");
    assert_eq!(refused(with(&|s| s.grid.box_margin = 0.2), &src), "channel.grid.box_margin");
    assert_eq!(refused(with(&|s| s.grid.max_iterations = 0), &src), "channel.grid.max_iterations");
    assert_eq!(refused(with(&|s| s.grid.max_cells = 1000), &src), "channel.grid.max_cells");
    assert_eq!(refused(with(&|s| s.grid.gap_spacing = 1e-7), &src), "channel.grid.gap_spacing");
    // The gap must hold at least one cell.
    assert_eq!(refused(with(&|s| s.grid.tip_spacing = 0.31), &src), "channel.grid.tip_spacing");
    // Sources: static, above the floor, in the fluid and not within a cell of the plate.
    let moving = PointSources {
        sources: vec![PointSource {
            strength: 1.0,
            path: SourcePath::Circle { center: [0.0, 1.0], radius: 0.5, omega: 1e-3, phase: 0.0 },
        }],
    };
    assert_eq!(refused(channel(4.0), &moving), "source.path");
    assert_eq!(refused(channel(4.0), &source(4.0, -0.5)), "source.y");
    assert_eq!(refused(channel(4.0), &source(0.0, 1.0)), "source.path");
    assert_eq!(refused(channel(4.0), &source(4.0, 1.98)), "source");
    assert_eq!(refused(channel(4.0), &source(f64::NAN, 1.0)), "source.x");
    // The message names the key too.
    let e = ChannelField::solve(&with(&|s| s.grid.spacing = -0.1), &src).unwrap_err();
    assert!(e.to_string().contains("channel.grid.spacing"), "{e}");
    // Settings parse from TOML with defaults for what is left out, and unknown keys are refused.
    let s: ChannelSettings = toml::from_str("[geometry]\ngap = 0.5\n[grid]\nspacing = 0.2\n").unwrap();
    assert_eq!(s.geometry, ChannelGeometry::ring());
    assert_eq!(s.grid.spacing, 0.2);
    assert_eq!(s.grid.gap_spacing, GridSettings::default().gap_spacing);
    assert!(toml::from_str::<ChannelSettings>("[grid]\nspacingg = 0.2\n").is_err());
}

#[test]
fn a_solve_that_does_not_converge_is_an_error() {
    let mut s = channel(4.0);
    s.grid.max_iterations = 3;
    match ChannelField::solve(&s, &source(4.0, 1.0)) {
        Err(Error::SolveFailed(m)) => {
            assert!(m.contains("max_iterations"), "{m}");
            println!("{m}");
        }
        other => panic!("expected SolveFailed, got {other:?}"),
    }
}
