//! The constriction scenario (paper Fig. 6): the shipped channel configs build, the
//! swimmers sense the channel's field, the plate's steric contact keeps every vertex out of it,
//! and starts outside the fluid are refused with a message.

use chemoswim::batch::{Backend, BatchObstacle, BatchState, StepOutput};
use chemoswim::env::{EnvBackend, Scenario, VecEnv};
use chemoswim::sim::channel::{ChannelField, GridSettings};
use chemoswim::sim::field::ChemicalField;
use chemoswim::sim::stokes::flow::FlowConfig;
use chemoswim::sim::stokes::wall::{PlateHydrodynamics, PlateObstacle, Steric};
use chemoswim::sim::swimmer::Pose;
use rand::{RngExt, SeedableRng, rngs::StdRng};
use std::time::Instant;

const CONFIGS: [&str; 4] =
    ["constriction-chain-0.3", "constriction-chain-0.2", "constriction-ring-0.5", "constriction-ring-0.4"];

fn shipped(name: &str) -> Scenario {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("configs/scenarios/{name}.toml"));
    Scenario::from_toml(&std::fs::read_to_string(&path).unwrap()).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Every vertex of every swimmer of `env`.
fn vertices(env: &VecEnv) -> Vec<Vec<[f64; 2]>> {
    let st = env.state();
    let n = env.swimmer().hinges();
    (0..env.len())
        .map(|i| {
            let p = &st.pose[3 * i..3 * i + 3];
            env.swimmer().vertices(Pose { x: p[0], y: p[1], heading: p[2] }, &st.theta[n * i..n * (i + 1)])
        })
        .collect()
}

#[test]
fn every_constriction_config_parses_builds_and_steps() {
    for name in CONFIGS {
        let mut s = shipped(name);
        assert_eq!(s.name, name);
        let ch = s.channel.clone().expect("a [channel]");
        let gap: f64 = name.rsplit('-').next().unwrap().parse().unwrap();
        assert_eq!(ch.geometry.gap, gap, "{name}");
        let wall = s.effective_wall().unwrap();
        assert_eq!((wall.wall.y, wall.steric), (0.0, Some(Steric::default())), "{name}");
        assert_eq!(s.obstacle().unwrap().steric, wall.steric.unwrap(), "{name}: the plate's law is the floor's");
        assert_eq!(s.obstacle().unwrap().plate, ch.geometry.obstacle().unwrap());
        assert_eq!(s.obstacle().unwrap().hydrodynamics, PlateHydrodynamics::TangentPlane, "{name}");
        let limit = if name.contains("chain") { 2000.0 } else { 6000.0 };
        assert_eq!((s.success.radius, s.success.time_limit), (0.25, limit), "{name}");
        s.batch = 2;
        let t = Instant::now();
        let mut env = s.build_cpu(1).unwrap();
        let built = t.elapsed().as_secs_f64();
        for v in vertices(&env).iter().flatten() {
            assert!(ch.geometry.in_fluid(*v) && v[1] > 0.0 && v[1] < ch.geometry.lower_surface(v[0]), "{name}: {v:?}");
        }
        let n = s.swimmer.hinges;
        let out = env.step(&vec![0.0; 2 * n]).unwrap();
        assert!(out.failures.is_empty(), "{name}: {:?}", out.failures);
        let c = out.info[0].centroid;
        assert!((c[0] + 3.0).abs() < 0.05 && (c[1] - 1.0).abs() < 0.05, "{name}: centroid {c:?}");
        assert!(out.info.iter().all(|i| i.distance_to_target.is_some_and(|d| (d - 6.0).abs() < 0.1)), "{name}");
        eprintln!("{name}: built (channel field solved) in {built:.1} s, centroid {c:?}");
    }
}

#[test]
fn the_swimmers_sense_the_channel_field() {
    let mut s = shipped("constriction-chain-0.3");
    // A chain just below the flat plate, 0.3 under it between the bump and the source, and one
    // 9 beyond the plate's end (inside the grid's box, which ends 10 beyond it).
    let near = Pose { x: 1.2, y: 1.7, heading: 0.0 };
    let far = Pose { x: -16.0, y: 1.0, heading: 0.0 };
    s.batch = 1;
    s.start = near;
    let mut far_s = s.clone();
    far_s.name = "far".into();
    far_s.start = far;
    let (env, _) = Scenario::build_mixed(&[s.clone(), far_s], &EnvBackend::Cpu { threads: 1 }).unwrap();
    let ch = s.channel.clone().unwrap();
    let sources = s.env.field.clone().unwrap();
    let field = ChannelField::solve(&ch, &sources).unwrap();
    let (mut worst_near, mut worst_far) = (0.0f64, 0.0f64);
    for i in 0..2 {
        let sensed = env.hinge_concentrations(i);
        for (x, c) in env.hinge_points(i).iter().zip(&sensed) {
            // The installed field is the channel field (solved again: the parallel conjugate
            // gradients agree to their rounding).
            let direct = field.concentration(*x, 0.0);
            assert!((c - direct).abs() <= 1e-9 * direct, "swimmer {i} at {x:?}: {c} against {direct}");
            let images = field.images(*x).0;
            let rel = (c - images).abs() / images;
            if i == 0 {
                worst_near = worst_near.max(rel)
            } else {
                worst_far = worst_far.max(rel)
            }
            // And not the free-space one (the floor alone about doubles it mid-channel).
            assert!((c - sources.concentration(*x, 0.0)).abs() > 0.3 * c, "swimmer {i} at {x:?}");
        }
    }
    eprintln!("channel field against the floor's images: near the plate {worst_near:.3e}, far {worst_far:.3e}");
    // Measured: 0.43 near the plate, 6e-3 far from it. The plate's correction has no monopole
    // (a dipole, ~ 1 / r^2 against the sources' 1 / r), so relative to the images it fades as
    // ~ 1 / r away from the plate.
    assert!(worst_near > 0.2, "the plate should change the field near it: {worst_near}");
    assert!(worst_far < 1e-2, "far from the plate the field approaches the images': {worst_far}");
}

/// Runs `steps` RL steps of `env` with random actions, checking after each that no swimmer
/// failed and every vertex is in the fluid; returns the smallest distance of a vertex from the
/// plate.
fn drive(env: &mut VecEnv, plate: &PlateObstacle, steps: usize, seed: u64) -> f64 {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let n = env.swimmer().hinges();
    let mut closest = f64::INFINITY;
    for k in 0..steps {
        let a: Vec<f64> = (0..n * env.len()).map(|_| rng.random_range(-1.0..1.0)).collect();
        let out = env.step(&a).unwrap();
        assert!(out.failures.is_empty(), "step {k}: {:?}", out.failures);
        for v in vertices(env).iter().flatten() {
            assert!(!plate.contains(*v) && v[1] > 0.0, "step {k}: vertex {v:?} left the fluid");
            closest = closest.min(plate.distance(*v).0);
        }
    }
    closest
}

#[test]
fn a_chain_pushed_into_the_plate_never_enters_it() {
    let mut s = shipped("constriction-chain-0.3");
    s.channel.as_mut().unwrap().grid = GridSettings::default().scaled(2.0); // the field is not the point here
    s.batch = 2;
    s.jitter.heading = 0.3;
    let plate = s.obstacle().unwrap().plate;
    // Against the bump's flank: a flow of 0.05 (2-3x the chain's swimming speed) along +x
    // carries the swimming chain from x = -1.6 into the flank at y = 1 (|x| = 0.44 there).
    let mut flank = s.clone();
    flank.start = Pose { x: -1.6, y: 1.0, heading: 0.0 };
    flank.flow = Some(FlowConfig::Uniform { ux: 0.05, uy: 0.0 });
    let t = Instant::now();
    let mut env = flank.build_cpu(2).unwrap();
    let closest = drive(&mut env, &plate, 150, 1);
    let x_front = vertices(&env).iter().flatten().map(|v| v[0]).fold(f64::NEG_INFINITY, f64::max);
    eprintln!("flank: closest {closest:.4}, front x {x_front:.3} after 150 steps ({:.1} s)", t.elapsed().as_secs_f64());
    // With the configs' (default) law the flow's drag is balanced a few hundredths off the
    // flank; strokes that would reach it are refused.
    assert!(closest < 0.15, "the chain should have reached the flank: {closest}");
    assert!(x_front < 0.0, "the chain cannot pass the bump at y = 1: {x_front}");
    // Up into the tip: the chain under the bump, 0.15 above the floor, pushed up at 0.05.
    let mut tip = s.clone();
    tip.start = Pose { x: -0.5, y: 0.15, heading: 0.0 };
    tip.jitter.heading = 0.0;
    tip.flow = Some(FlowConfig::Uniform { ux: 0.0, uy: 0.05 });
    let mut env = tip.build_cpu(2).unwrap();
    let closest = drive(&mut env, &plate, 60, 2);
    eprintln!("tip: closest {closest:.4}");
    assert!(closest < 0.15, "the chain should have reached the tip: {closest}");
    // Into the corner between the floor and the bump's foot, stroking at random (the learned
    // free-space policy's chains stall at the bump's foot).
    let mut corner = s.clone();
    corner.start = Pose { x: -2.0, y: 0.3, heading: 0.0 };
    corner.flow = Some(FlowConfig::Uniform { ux: 0.04, uy: -0.02 });
    let mut env = corner.build_cpu(2).unwrap();
    let closest = drive(&mut env, &plate, 300, 3);
    let lowest = vertices(&env).iter().flatten().map(|v| v[1]).fold(f64::INFINITY, f64::min);
    eprintln!("corner: closest to the plate {closest:.4}, lowest vertex {lowest:.4}");
    assert!(closest < 0.15, "the chain should have reached the flank: {closest}");
}

/// Under hard contact (`constrain`) a chain pushed into the 0.3 L gap by a flow (0.05 along
/// +x, 2-3x its speed), stroking at random, keeps every vertex in the fluid and never jumps:
/// the contact forces are held to `contact_force` (0.1 per vertex), beyond which a stroke is
/// refused. Without that limit, in the nearly parallel gap under the tip a stroke that thickens
/// the body is met by contact forces that grow without bound and shoot it out sideways (an
/// evaluation saw a centroid move 6 L in one time unit).
#[test]
fn under_hard_contact_a_chain_in_the_gap_never_jumps() {
    let mut s = shipped("constriction-chain-0.3");
    s.channel.as_mut().unwrap().grid = GridSettings::default().scaled(2.0);
    s.batch = 2;
    s.jitter.heading = 0.0;
    s.null_rule.at_contact = chemoswim::sim::dynamics::AtContact::Constrain;
    s.start = Pose { x: -0.9, y: 0.12, heading: 0.0 };
    s.flow = Some(FlowConfig::Uniform { ux: 0.05, uy: 0.0 });
    let plate = s.obstacle().unwrap().plate;
    for limit in [None, Some(1e3)] {
        let mut c = s.clone();
        c.null_rule.contact_force = limit;
        let mut env = c.build_cpu(2).unwrap();
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        let n = env.swimmer().hinges();
        let (mut jump, mut furthest) = (0.0f64, f64::NEG_INFINITY);
        let mut before: Vec<[f64; 2]> = (0..env.len()).map(|i| env.centroid(i)).collect();
        for k in 0..150 {
            let a: Vec<f64> = (0..n * env.len()).map(|_| rng.random_range(-1.0..1.0)).collect();
            let out = env.step(&a).unwrap();
            assert!(out.failures.is_empty(), "step {k}: {:?}", out.failures);
            for v in vertices(&env).iter().flatten() {
                assert!(!plate.contains(*v) && v[1] > 0.0, "step {k}: vertex {v:?} left the fluid");
            }
            for (i, info) in out.info.iter().enumerate() {
                let d = (info.centroid[0] - before[i][0]).hypot(info.centroid[1] - before[i][1]);
                jump = jump.max(d);
                furthest = furthest.max(info.centroid[0]);
                before[i] = info.centroid;
            }
        }
        eprintln!("contact_force {limit:?}: largest centroid step {jump:.4} L, furthest x {furthest:.3}");
        if limit.is_none() {
            assert!(jump < 0.02, "a centroid moved {jump} L in one RL step");
        }
    }
}

#[test]
fn starts_outside_the_fluid_and_bad_walls_are_refused() {
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/scenarios/constriction-chain-0.3.toml"),
    )
    .unwrap();
    let with_start = |x: f64, y: f64| {
        text.replace(
            "start = { x = -3.5, y = 1.0, heading = 0.0 }",
            &format!("start = {{ x = {x}, y = {y}, heading = 0.0 }}"),
        )
    };
    // In the bump (the tip is at y = 0.3 over x = 0), in the flat plate, below the floor.
    let err = Scenario::from_toml(&with_start(-0.5, 0.5)).err().unwrap();
    assert!(err.contains("inside the channel's plate") && err.contains("start"), "{err}");
    let err = Scenario::from_toml(&with_start(-5.0, 2.05)).err().unwrap();
    assert!(err.contains("inside the channel's plate"), "{err}");
    let err = Scenario::from_toml(&with_start(-3.5, -0.1)).err().unwrap();
    assert!(err.contains("below the floor"), "{err}");
    // A jittered start that reaches the plate is refused when the batch is built: a chain
    // turned up by more than 30 degrees from (-3.5, 1.5) reaches y = 2.
    let mut s = Scenario::from_toml(&with_start(-3.5, 1.5)).unwrap();
    s.batch = 8;
    s.jitter.heading = std::f64::consts::PI;
    let err = s.build_cpu(1).err().unwrap().to_string();
    assert!(err.contains("start of swimmer") && err.contains("plate"), "{err}");
    // The lower wall must be the channel's floor, with contact; without a [wall] it is the
    // floor with the default law.
    let err = Scenario::from_toml(&text.replace("wall = { y = 0.0 }", "wall = { y = 0.5 }")).err().unwrap();
    assert!(err.contains("wall.wall.y"), "{err}");
    let no_contact = text.replace("steric = {}\n", "");
    let err = Scenario::from_toml(&no_contact).err().unwrap();
    assert!(err.contains("wall.steric"), "{err}");
    let mut bare = Scenario::from_toml(&text).unwrap();
    bare.wall = None;
    let wall = bare.effective_wall().unwrap();
    assert_eq!((wall.wall.y, wall.steric), (0.0, Some(Steric::default())));
    assert_eq!(bare.obstacle().unwrap().steric, Steric::default());
    let err = Scenario::from_toml(&text.replace("gap = 0.3", "gap = 0.0")).err().unwrap();
    assert!(err.contains("channel.geometry.gap"), "{err}");
    // The plate's hydrodynamics: contact only on request, unknown kinds refused by name.
    let with_flow = |kind: &str| {
        text.replace("[channel.geometry]", &format!("[channel]\nplate_hydrodynamics = \"{kind}\"\n[channel.geometry]"))
    };
    let none = Scenario::from_toml(&with_flow("none")).unwrap();
    assert_eq!(none.obstacle().unwrap().hydrodynamics, PlateHydrodynamics::None);
    let err = Scenario::from_toml(&with_flow("stokeslets")).err().unwrap();
    assert!(err.contains("stokeslets") && err.contains("tangent-plane"), "{err}");
}

/// A backend without obstacles (the GPU's) refuses one through the trait's default, with a
/// message naming the backend; removing it is fine.
#[test]
fn a_backend_without_obstacles_refuses_the_plate() {
    struct Bare;
    impl Backend for Bare {
        fn describe(&self) -> String {
            "gpu (test)".into()
        }
        fn load(&mut self, _: &BatchState) -> chemoswim::error::Result<()> {
            Ok(())
        }
        fn state(&self) -> chemoswim::error::Result<BatchState> {
            unimplemented!()
        }
        fn step(&mut self, _: &[f64]) -> chemoswim::error::Result<StepOutput> {
            unimplemented!()
        }
    }
    let plate = shipped("constriction-chain-0.3").obstacle().unwrap().plate;
    let mut b = Bare;
    let err = b
        .set_obstacle(Some(BatchObstacle { plate, steric: Steric::default(), hydrodynamics: Default::default() }))
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("gpu (test)") && err.contains("CPU backend"), "{err}");
    assert!(b.set_obstacle(None).is_ok() && b.obstacle().is_none());
}

/// The plate's distance: exact on the flat parts and the ends, along the normal on the bump
/// (the nearest point's normal is parallel to the offset), negative inside.
#[test]
fn the_plate_distance_is_the_euclidean_one() {
    let plate = shipped("constriction-chain-0.3").obstacle().unwrap().plate;
    let (d, n) = plate.distance([-4.0, 1.5]);
    assert!((d - 0.5).abs() < 1e-12 && n == [0.0, -1.0], "{d} {n:?}");
    let (d, n) = plate.distance([-7.3, 2.05]);
    assert!((d - 0.3).abs() < 1e-12 && n == [-1.0, 0.0], "{d} {n:?}");
    let (d, _) = plate.distance([0.0, 0.1]);
    assert!((d - 0.2).abs() < 1e-9, "under the tip: {d}");
    let (d, _) = plate.distance([0.0, 0.35]);
    assert!(d < 0.0 && (d + 0.05).abs() < 1e-9, "inside the tip: {d}");
    // On the flank: brute force over a fine sampling of the outline.
    for p in [[-0.7, 0.8], [0.4, 0.2], [0.9, 1.7], [-0.2, 0.25]] {
        let (d, n) = plate.distance(p);
        let brute = (0..=200_000)
            .map(|k| {
                let x = -1.0 + 2.0 * k as f64 / 200_000.0;
                (x - p[0]).hypot(plate.lower_surface(x) - p[1])
            })
            .fold(f64::INFINITY, f64::min);
        assert!((d - brute).abs() < 1e-6, "{p:?}: {d} against {brute}");
        let q = [p[0] - d * n[0], p[1] - d * n[1]];
        assert!((q[1] - plate.lower_surface(q[0])).abs() < 1e-6, "{p:?}: foot {q:?} off the surface");
    }
    // Anywhere in the channel (the bump's search is skipped where its box is farther than the
    // flat parts): the distance to the whole outline, the bump sampled finely, the straight
    // pieces exactly.
    let (xl, w, h, top) = (plate.half_length, plate.bump_half_width, plate.height, plate.height + plate.thickness);
    let mut rng = StdRng::seed_from_u64(5);
    for _ in 0..300 {
        let p = [rng.random_range(-8.0..8.0), rng.random_range(0.0..2.5)];
        if plate.contains(p) {
            continue;
        }
        let bump = (0..=20_000)
            .map(|k| {
                let x = -w + 2.0 * w * k as f64 / 20_000.0;
                (x - p[0]).hypot(plate.lower_surface(x) - p[1])
            })
            .fold(f64::INFINITY, f64::min);
        let straight = [
            [p[0].clamp(-xl, -w), h],
            [p[0].clamp(w, xl), h],
            [p[0].clamp(-xl, xl), top],
            [-xl, p[1].clamp(h, top)],
            [xl, p[1].clamp(h, top)],
        ]
        .iter()
        .map(|q| (q[0] - p[0]).hypot(q[1] - p[1]))
        .fold(f64::INFINITY, f64::min);
        let (d, _) = plate.distance(p);
        assert!((d - bump.min(straight)).abs() < 1e-6, "{p:?}: {d} against {}", bump.min(straight));
    }
}

/// The evaluation figure of a channel scenario shows the channel's field (the one the swimmers
/// sense), not the free-space one, and no field inside the walls.
#[test]
fn the_figure_shows_the_channel_field() {
    let s = shipped("constriction-chain-0.3");
    let shown = chemoswim::tools::evaluate::figure_concentration(&s, 0.0).unwrap();
    let ch = s.channel.clone().unwrap();
    let sources = s.env.field.clone().unwrap();
    let field = ChannelField::solve(&ch, &sources).unwrap();
    // Under the bump's tip (the gap is 0.3 there) and on its flank.
    for p in [[0.0, 0.15], [-0.4, 0.3], [0.5, 0.2]] {
        let (c, direct, free) = (shown(p[0], p[1]), field.concentration(p, 0.0), sources.concentration(p, 0.0));
        assert!((c - direct).abs() <= 1e-9 * direct, "{p:?}: {c} against the channel's {direct}");
        assert!((c - free).abs() > 0.1 * c, "{p:?}: {c} is the free-space {free}");
    }
    // Inside the bump, the flat plate, below the floor: not field.
    for p in [[0.0, 1.0], [-5.0, 2.05], [3.0, -0.1]] {
        assert!(shown(p[0], p[1]).is_nan(), "{p:?}");
    }
}

/// The walls of the figure: the floor's band across the view, the plate's outline on its lower
/// surface with the bump's tip the gap above the floor; a plane wall alone gives its band, no
/// walls none.
#[test]
fn the_solid_outlines_follow_the_floor_and_the_plate() {
    use chemoswim::tools::evaluate::solid_outlines;
    let s = shipped("constriction-chain-0.3");
    let g = s.channel.clone().unwrap().geometry;
    let bounds = ((-8.0, 8.0), (-0.6, 2.8));
    let solids = solid_outlines(&s, bounds);
    assert_eq!(solids.len(), 2, "{solids:?}");
    let floor = &solids[0];
    assert!(floor.iter().all(|p| p.1 <= 0.0) && floor.iter().any(|p| p.1 == 0.0) && floor.len() == 4, "{floor:?}");
    let xs = floor.iter().map(|p| p.0);
    assert_eq!((xs.clone().fold(f64::INFINITY, f64::min), xs.fold(f64::NEG_INFINITY, f64::max)), bounds.0);
    assert_eq!(floor.iter().map(|p| p.1).fold(f64::INFINITY, f64::min), bounds.1.0);
    let plate = &solids[1];
    assert!(plate.iter().any(|p| p.1 == g.top()) && plate.iter().all(|p| p.0.abs() <= g.half_length));
    let lower: Vec<(f64, f64)> = plate.iter().copied().filter(|p| p.1 < g.top() - 1e-12).collect();
    assert!(lower.iter().filter(|p| p.0.abs() < g.bump_half_width).count() >= 199, "the bump sampled finely");
    for p in lower.iter().filter(|p| p.0.abs() < g.half_length) {
        assert!((p.1 - g.lower_surface(p.0)).abs() <= 1e-12, "{p:?} off the lower surface");
    }
    let lowest = lower.iter().copied().fold((0.0, f64::INFINITY), |a, p| if p.1 < a.1 { p } else { a });
    assert!(lowest.0 == 0.0 && (lowest.1 - 0.0 - g.gap).abs() <= 1e-9, "the tip {lowest:?}");
    assert!(lower.iter().any(|p| p.0 == -g.half_length) && lower.iter().any(|p| p.0 == g.half_length));
    // A plane wall alone; one below the view; no walls.
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/scenarios/static-source-chain.toml"),
    )
    .unwrap();
    let free = Scenario::from_toml(&text).unwrap();
    assert!(solid_outlines(&free, bounds).is_empty());
    let walled = Scenario::from_toml(&format!("{text}\n[wall]\nwall = {{ y = -0.5 }}\nsteric = {{}}\n")).unwrap();
    assert_eq!(solid_outlines(&walled, bounds), vec![vec![(-8.0, -0.6), (8.0, -0.6), (8.0, -0.5), (-8.0, -0.5)]]);
    assert!(solid_outlines(&walled, ((-8.0, 8.0), (0.0, 3.0))).is_empty());
}

/// The figure's view: a channel shown whole in a wide picture, a free-space figure square, both
/// with equal axis scales and about square heatmap cells.
#[test]
fn the_figure_view_shows_the_channel_with_equal_scales() {
    use chemoswim::tools::plot::{Background, FieldFigure, field_view};
    let one = |_: f64, _: f64| 1.0;
    let paths = vec![vec![(-3.0, 1.0), (-1.0, 0.4), (0.5, 0.2)]];
    let fig = |extent, paths: &[Vec<(f64, f64)>]| {
        let view = field_view(&FieldFigure {
            title: "t",
            background: Background::LogPositive(&one),
            paths,
            marks: &[[3.0, 1.0]],
            radius: 0.25,
            source_paths: &[],
            solids: &[],
            extent,
        })
        .unwrap();
        // The plotting area: the picture less the caption (30), margins (10) and labels (40, 30).
        let (pw, ph) = (f64::from(view.size.0 - 60), f64::from(view.size.1 - 80));
        let (sx, sy) = (pw / (view.x.1 - view.x.0), ph / (view.y.1 - view.y.0));
        assert!((sx / sy - 1.0).abs() < 1e-9, "{view:?}: scales {sx} {sy}");
        let (cx, cy) = ((view.x.1 - view.x.0) / view.cells.0 as f64, (view.y.1 - view.y.0) / view.cells.1 as f64);
        assert!((cx / cy - 1.0).abs() < 0.05, "{view:?}: cells {cx} x {cy}");
        view
    };
    let channel = fig(Some(((-7.0, 7.0), (0.0, 2.1))), &paths);
    assert_eq!(channel.size.0, 1400, "{channel:?}");
    assert!((350..500).contains(&channel.size.1), "{channel:?}");
    assert!(channel.x.0 < -7.0 && channel.x.1 > 7.0 && channel.x.0 > -8.0, "{channel:?}");
    assert!(channel.y.0 < 0.0 && channel.y.0 > -1.5 && channel.y.1 > 2.1 && channel.y.1 < 3.6, "{channel:?}");
    let square = fig(None, &[vec![(-2.0, -1.0), (0.0, 3.0), (2.5, 1.5)]]);
    assert_eq!(square.size, (800, 800), "{square:?}");
}

/// `eval` on the channel: the figure shows the walls (gray polygons) in a wide picture.
#[test]
fn the_channel_eval_figure_draws_the_walls() {
    use chemoswim::hierarchy::primitives::{default_primitives, load_primitives};
    use chemoswim::tools::evaluate::{EvalOptions, run_baseline, scenario_with};
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/scenarios/constriction-chain-0.3.toml"),
    )
    .unwrap();
    let mut s = scenario_with(&text, "success.time_limit", 5.0).unwrap();
    s.channel.as_mut().unwrap().grid = GridSettings::default().scaled(2.0); // the field is not the point here
    let prims = load_primitives(chemoswim::Topology::Chain, &default_primitives(chemoswim::Topology::Chain)).unwrap();
    let t = Instant::now();
    let opts = EvalOptions { samples: 1, seed: 1, threads: 2, gpu: None, progress: false, squeeze_reach: None };
    let (report, traj) = run_baseline(&s, prims, &opts, 20).unwrap();
    assert!(traj[0].len() > 1 && report.outcomes[0].failure.is_none(), "{report:?}");
    let dir = std::env::temp_dir().join(format!("chemoswim-channel-figure-{}", std::process::id()));
    chemoswim::tools::evaluate::write_outputs(&dir, &s, &report, &traj).unwrap();
    eprintln!("eval and figure in {:.1} s", t.elapsed().as_secs_f64());
    let png = std::fs::read(dir.join("trajectories.png")).unwrap();
    // The PNG header's width and height (big-endian at bytes 16 and 20): a wide picture.
    let dim = |k: usize| u32::from_be_bytes(png[k..k + 4].try_into().unwrap());
    assert!(png.len() > 1000 && dim(16) == 1400 && dim(20) < 500, "{} x {}", dim(16), dim(20));
    let svg = std::fs::read_to_string(dir.join("trajectories.svg")).unwrap();
    let c = chemoswim::tools::plot::SOLID_FILL;
    let fill = format!("<polygon opacity=\"1\" fill=\"#{:02X}{:02X}{:02X}\"", c.0, c.1, c.2);
    assert_eq!(svg.matches(&fill).count(), 2, "the floor and the plate");
    assert!(svg.contains("log10 C"));
    std::fs::remove_dir_all(dir).unwrap();
}

/// Timing, for BENCHMARKS.md: one RL step of 8 chains in the channel of
/// constriction-chain-0.3 (the floor's image system, steric contact with the floor and the
/// plate, the channel field sensed), the same with the hard contact (`constrain`), and the
/// same chains in free space, alternated, medians of 15 steps each.
#[test]
#[ignore = "timing, not a check: cargo test --release --test constriction -- --ignored --nocapture"]
fn cost_of_a_step_in_the_channel() {
    let mut channel = shipped("constriction-chain-0.3");
    channel.batch = 8;
    channel.jitter.position = 0.3;
    channel.jitter.heading = 0.5;
    let free = Scenario { channel: None, wall: None, ..channel.clone() };
    let mut hard = channel.clone();
    hard.null_rule.at_contact = chemoswim::sim::dynamics::AtContact::Constrain;
    let mut envs = [channel.build_cpu(2).unwrap(), hard.build_cpu(2).unwrap(), free.build_cpu(2).unwrap()];
    let n = envs[0].swimmer().hinges();
    let mut times = [Vec::new(), Vec::new(), Vec::new()];
    for k in 0..17 {
        let a: Vec<f64> = (0..8 * n).map(|i| (0.7 * (i + k) as f64).sin()).collect();
        for (env, t) in envs.iter_mut().zip(times.iter_mut()) {
            let t0 = Instant::now();
            let out = env.step(&a).unwrap();
            assert!(out.failures.is_empty());
            if k >= 2 {
                t.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let [c, h, f] = times.each_mut().map(median);
    eprintln!(
        "8 chains, one RL step: channel {c:.1} ms, with hard contact {h:.1} ms, free {f:.1} ms; ratios {:.2}, {:.2}",
        c / f,
        h / f
    );
}
