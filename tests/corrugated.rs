//! The corrugated channel (`channel.geometry.bump_period`): the constriction's bump repeated
//! along an endless plate, where a squeezing skill trains without resets. The plate's distance
//! is the Euclidean one to the endless outline, the channel is the same after one period (a
//! ring stepped one or five periods on moves alike), no vertex leaves the fluid, and what it
//! does not have (a solved field, the GPU backend, a period shorter than a bump) is refused by
//! name.

mod common;

use chemoswim::env::Scenario;
use chemoswim::sim::channel::ChannelGeometry;
use chemoswim::sim::swimmer::Pose;
use rand::{RngExt, SeedableRng, rngs::StdRng};

fn shipped() -> Scenario {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs/scenarios/skill-extensible-ring-forward-corrugated-0.4.toml");
    Scenario::from_toml(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

#[test]
fn the_corrugated_plate_distance_is_the_euclidean_one_and_periodic() {
    let s = shipped();
    let plate = s.obstacle().unwrap().plate;
    let (period, w) = (plate.bump_period, plate.bump_half_width);
    assert_eq!((period, w), (2.0, 1.0));
    // The gap is 0.4 over every even x and the lower surface 2 over every odd x.
    for k in -3..=3 {
        let x = f64::from(k) * period;
        assert!((plate.lower_surface(x) - 0.4).abs() < 1e-12 && (plate.lower_surface(x + 1.0) - 2.0).abs() < 1e-12);
    }
    let one = ChannelGeometry { bump_period: 0.0, ..s.channel.as_ref().unwrap().geometry.clone() }.obstacle().unwrap();
    let mut rng = StdRng::seed_from_u64(3);
    for _ in 0..200 {
        let p = [rng.random_range(-6.0..6.0), rng.random_range(0.0..2.0)];
        if plate.contains(p) {
            continue;
        }
        let (d, n) = plate.distance(p);
        // Brute force over the outline of the three periods around p, sampled finely.
        let c = period * (p[0] / period).round();
        let brute = (0..=60_000)
            .map(|k| {
                let x = c - 1.5 * period + 3.0 * period * f64::from(k) / 60_000.0;
                (x - p[0]).hypot(plate.lower_surface(x) - p[1])
            })
            .fold(f64::INFINITY, f64::min);
        assert!((d - brute).abs() < 1e-6, "{p:?}: {d} against {brute}");
        let foot = [p[0] - d * n[0], p[1] - d * n[1]];
        assert!((foot[1] - plate.lower_surface(foot[0])).abs() < 1e-6, "{p:?}: foot {foot:?} off the surface");
        // One period on, the same distance and normal.
        let (d2, n2) = plate.distance([p[0] + period, p[1]]);
        assert!((d2 - d).abs() < 1e-12 && (n2[0] - n[0]).abs() < 1e-9 && (n2[1] - n[1]).abs() < 1e-9, "{p:?}");
        // Under the middle of a bump, nearer it than its neighbours are: the one bump's distance.
        let u = p[0] - c;
        if u.abs() < 0.25 * w && p[1] < 0.4 {
            let (d1, _) = one.distance([u, p[1]]);
            assert!((d1 - d).abs() < 1e-12, "{p:?}: {d} against one bump's {d1}");
        }
    }
}

/// A ring one or five periods farther along the channel moves alike (the floor's and the
/// plate's tangent-plane images are the same after a period), to round-off.
#[test]
fn the_channel_is_the_same_after_one_period() {
    let mut s = shipped();
    s.batch = 1;
    let n = s.swimmer.build().unwrap().shape_len();
    let mut rng = StdRng::seed_from_u64(11);
    let actions: Vec<Vec<f64>> = (0..12).map(|_| (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()).collect();
    let run = |shift: f64| {
        let mut t = s.clone();
        t.start = Pose { x: s.start.x + shift, ..s.start };
        let mut env = t.build_cpu(1).unwrap();
        for a in &actions {
            let out = env.step(a).unwrap();
            assert!(out.failures.is_empty(), "{:?}", out.failures);
        }
        let st = env.state();
        (st.pose[0] - shift, st.pose[1], st.pose[2], st.theta.clone())
    };
    let base = run(0.0);
    assert!((base.0 - s.start.x).hypot(base.1 - s.start.y) > 1e-3, "the ring should have moved: {base:?}");
    for shift in [2.0, 10.0] {
        let other = run(shift);
        let pose = (other.0 - base.0).abs().max((other.1 - base.1).abs()).max((other.2 - base.2).abs());
        let shape = other.3.iter().zip(&base.3).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        eprintln!("shifted by {shift}: pose {pose:.1e}, shape {shape:.1e}");
        assert!(pose < 1e-9 && shape < 1e-9, "shifted by {shift}: pose {pose:e}, shape {shape:e}");
    }
}

/// Stroking at random for 150 steps from the widest point, every vertex of two rings stays
/// above the floor and out of the plate, and some reach the plate (the test is not vacuous).
#[test]
fn rings_stroking_at_random_stay_in_the_fluid() {
    let mut s = shipped();
    s.batch = 2;
    // Off the floor, so that the turned stadium starts in the fluid.
    s.start = Pose { y: 0.5, ..s.start };
    s.jitter.heading = 0.5;
    let plate = s.obstacle().unwrap().plate;
    let mut env = s.build_cpu(2).unwrap();
    let (n, m) = (s.swimmer.build().unwrap().shape_len(), s.swimmer.hinges);
    let mut rng = StdRng::seed_from_u64(2);
    let mut closest = f64::INFINITY;
    for k in 0..150 {
        let a: Vec<f64> = (0..2 * n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let out = env.step(&a).unwrap();
        assert!(out.failures.is_empty(), "step {k}: {:?}", out.failures);
        let st = env.state();
        for i in 0..2 {
            let p = &st.pose[3 * i..3 * i + 3];
            let pose = Pose { x: p[0], y: p[1], heading: p[2] };
            for v in env.swimmer().vertices(pose, &st.theta[n * i..n * i + n]) {
                assert!(!plate.contains(v) && v[1] > 0.0, "step {k}: vertex {v:?} left the fluid");
                closest = closest.min(plate.distance(v).0);
            }
        }
    }
    eprintln!("closest approach to the plate: {closest:.4} ({m} hinges)");
    assert!(closest < 0.1, "no ring came near the plate: {closest}");
}

#[test]
fn what_a_corrugated_channel_lacks_is_refused_by_name() {
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("configs/scenarios/skill-extensible-ring-forward-corrugated-0.4.toml"),
    )
    .unwrap();
    // A period shorter than a bump, or not a number.
    for bad in ["1.5", "nan", "-2.0"] {
        let t = text.replace("bump_period = 2.0", &format!("bump_period = {bad}"));
        let err = Scenario::from_toml(&t).and_then(|s| s.build_cpu(1).map(|_| ()).map_err(|e| e.to_string()));
        let msg = err.expect_err(bad);
        assert!(msg.contains("bump_period"), "{bad}: {msg}");
    }
    // A source needs the channel's solved field, which a corrugated channel does not have.
    let with_source = format!(
        "{}\n[[env.field.sources]]\nstrength = 1.0\npath = {{ kind = \"static\", x = 3.0, y = 1.0 }}\n",
        text.replace("sensors = [\"angles\"]", "sensors = [\"angles\", \"concentration\"]")
    );
    let msg = Scenario::from_toml(&with_source)
        .and_then(|s| s.build_cpu(1).map(|_| ()).map_err(|e| e.to_string()))
        .expect_err("a source in a corrugated channel");
    assert!(msg.contains("bump_period"), "{msg}");
    // A one-bump channel writes no period (configs and checkpoints stay as they were).
    let one = toml::to_string(&ChannelGeometry::default()).unwrap();
    assert!(!one.contains("bump_period"), "{one}");
    // The GPU backend has one bump only.
    let Some(ctx) = common::gpu() else { return };
    let backend = chemoswim::env::EnvBackend::Gpu(ctx, chemoswim::gpu::GpuSolve::default());
    let mut s = shipped();
    s.batch = 2;
    let msg = s.build(&backend).map(|_| ()).expect_err("GPU").to_string();
    assert!(msg.contains("bump_period"), "{msg}");
}

/// The shipped squeezing skill (policies/extensible-ring-forward-corrugated-0.4, trained in the
/// corrugated channel) takes a flat extensible ring through the constriction's single 0.4 gap:
/// from the bump's foot (vertex 0 at x = -1), its deterministic stroke brings vertex 0 past the
/// bump's far end (x > 1) within 2000 steps, with few strokes refused. The confined skill
/// trained between two flat walls does not (its vertex 0 stays behind x = -0.7).
#[test]
fn the_shipped_squeezing_skill_takes_a_flat_ring_through_the_gap() {
    use chemoswim::hierarchy::train::Policy;
    use chemoswim::tools::skill::evaluate;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let through = |name: &str| {
        let mut p = Policy::load(&root.join("policies").join(name)).unwrap();
        let mut s = shipped();
        s.batch = 1;
        let g = &mut s.channel.as_mut().unwrap().geometry;
        (g.bump_period, g.half_length) = (0.0, 7.0);
        p.meta.config.scenario = Some(s);
        let (report, rec) = evaluate(&p, 0, 2000, None).unwrap();
        let x = rec.poses.last().unwrap().x;
        eprintln!("{name}: vertex 0 at x = {x:.3} after 2000 steps, null {:.3}", report.null_fraction);
        (x, report.null_fraction)
    };
    let (x, null) = through("extensible-ring-forward-corrugated-0.4");
    assert!(x > 1.0 && null < 0.1, "x {x}, null {null}");
    let (x, _) = through("extensible-ring-forward-confined-0.4");
    assert!(x < 0.0, "the flat walls' skill should stay in the mouth: x {x}");
}
