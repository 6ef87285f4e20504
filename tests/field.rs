//! Chemical fields: the point-source formula, its gradient, superposition and the paper's
//! moving-source trajectories.

use chemoswim::sim::field::{ChemicalField, PointSource, PointSources, SourcePath};
use std::f64::consts::PI;

fn one(strength: f64, path: SourcePath) -> PointSources {
    PointSources { sources: vec![PointSource { strength, path }] }
}

#[test]
fn concentration_of_a_point_source() {
    let f = one(2.0, SourcePath::Static { x: 4.0, y: 0.0 });
    // C = Q / (4 pi r): at the origin r = 4.
    assert!((f.concentration([0.0, 0.0], 0.0) - 2.0 / (16.0 * PI)).abs() < 1e-15);
    assert!((f.concentration([4.0, 3.0], 7.0) - 2.0 / (12.0 * PI)).abs() < 1e-15);
    // Superposition: a disturbance of Q_d/Q = 0.6 at (0, 4).
    let mut two = f.clone();
    two.sources.push(PointSource { strength: 1.2, path: SourcePath::Static { x: 0.0, y: 4.0 } });
    let c = two.concentration([0.0, 0.0], 0.0);
    assert!((c - (2.0 + 1.2) / (16.0 * PI)).abs() < 1e-15);
    // On the source the value is large but finite.
    assert!(f.concentration([4.0, 0.0], 0.0).is_finite());
}

#[test]
fn gradient_matches_finite_differences_and_points_up_the_field() {
    let mut f = one(1.0, SourcePath::Static { x: 4.0, y: 4.0 });
    f.sources.push(PointSource {
        strength: 0.3,
        path: SourcePath::Circle { center: [0.0, 0.0], radius: 2.0, omega: 0.1, phase: 0.5 },
    });
    for &(x, t) in &[([0.3, -0.7], 0.0), ([2.0, 1.0], 3.0), ([-1.5, 5.0], 10.0)] {
        let g = f.gradient(x, t);
        let h = 1e-6;
        let fd = [
            (f.concentration([x[0] + h, x[1]], t) - f.concentration([x[0] - h, x[1]], t)) / (2.0 * h),
            (f.concentration([x[0], x[1] + h], t) - f.concentration([x[0], x[1] - h], t)) / (2.0 * h),
        ];
        for k in 0..2 {
            assert!((g[k] - fd[k]).abs() < 1e-8 * g[k].abs().max(1e-3), "{g:?} vs {fd:?}");
        }
    }
    let g = one(1.0, SourcePath::Static { x: 4.0, y: 0.0 }).gradient([0.0, 0.0], 0.0);
    assert!(g[0] > 0.0 && g[1].abs() < 1e-15, "the gradient points to the source: {g:?}");
}

#[test]
fn the_papers_moving_sources() {
    // Chain: circle 2 L (cos(t/1000), sin(t/1000)).
    let circle = SourcePath::Circle { center: [0.0, 0.0], radius: 2.0, omega: 1e-3, phase: 0.0 };
    let p = circle.position(0.0);
    assert!((p[0] - 2.0).abs() < 1e-15 && p[1].abs() < 1e-15);
    let p = circle.position(500.0 * PI);
    assert!(p[0].abs() < 1e-12 && (p[1] - 2.0).abs() < 1e-12);
    // Speed U_s = omega radius = 2e-3 Omega_hat L.
    let (a, b) = (circle.position(100.0), circle.position(100.001));
    let speed = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt() / 0.001;
    assert!((speed - 2e-3).abs() < 1e-9);
    // Ring: figure eight L (sin(t/4000), sin(t/4000) cos(t/4000)).
    let eight = SourcePath::FigureEight { center: [0.0, 0.0], scale: 1.0, omega: 1.0 / 4000.0 };
    let t = 4000.0 * PI / 4.0;
    let p = eight.position(t);
    let s = (PI / 4.0).sin();
    assert!((p[0] - s).abs() < 1e-12 && (p[1] - s * (PI / 4.0).cos()).abs() < 1e-12);
    let p = eight.position(4000.0 * PI);
    assert!(p[0].abs() < 1e-12 && p[1].abs() < 1e-12, "the eight crosses itself at the centre");
}

#[test]
fn polyline_paths() {
    let open = SourcePath::Polyline { points: vec![[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]], speed: 1.0, closed: false };
    assert_eq!(open.position(0.0), [0.0, 0.0]);
    assert_eq!(open.position(1.5), [1.5, 0.0]);
    assert_eq!(open.position(5.0), [3.0, 2.0]);
    assert_eq!(open.position(100.0), [3.0, 4.0]);
    let closed = SourcePath::Polyline { points: vec![[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]], speed: 1.0, closed: true };
    // Perimeter 3 + 4 + 5 = 12: back at the start.
    let p = closed.position(12.0);
    assert!(p[0].abs() < 1e-12 && p[1].abs() < 1e-12);
    let p = closed.position(12.0 + 9.5);
    // 9.5 = 3 + 4 + 2.5: halfway down the closing leg from (3, 4) to (0, 0).
    assert!((p[0] - 1.5).abs() < 1e-12 && (p[1] - 2.0).abs() < 1e-12, "{p:?}");
}

#[test]
fn bad_sources_are_refused() {
    let bad = one(f64::NAN, SourcePath::Static { x: 0.0, y: 0.0 });
    assert!(bad.validate().unwrap_err().to_string().contains("source.strength"));
    let bad = one(1.0, SourcePath::Circle { center: [0.0, 0.0], radius: -1.0, omega: 1.0, phase: 0.0 });
    assert!(bad.validate().unwrap_err().to_string().contains("source.radius"));
    let bad = one(1.0, SourcePath::Polyline { points: vec![[0.0, 0.0]], speed: 1.0, closed: false });
    assert!(bad.validate().unwrap_err().to_string().contains("at least 2 points"));
    // Configs refuse unknown keys.
    let text = "[[sources]]\nstrength = 1.0\npath = { kind = \"static\", x = 1.0, y = 2.0, z = 3.0 }\n";
    let err = toml::from_str::<PointSources>(text).unwrap_err().to_string();
    assert!(err.contains('z'), "{err}");
    let ok: PointSources = toml::from_str("[[sources]]\nstrength = 1.0\npath = { kind = \"figure-eight\", center = [0.0, 0.0], scale = 1.0, omega = 0.00025 }\n").unwrap();
    ok.validate().unwrap();
}
