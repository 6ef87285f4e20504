//! The compliant contact (`null_rule.at_contact = "comply"`): hard contact whose wall forces
//! also turn the hinges. Against the kinematic hard contact (`constrain`) as the compliance
//! vanishes, the complementarity of the forces and the velocities it leaves, a ring kept
//! closed, a wedged stroke that gives way instead of being refused, and rings stroking on in
//! a channel narrower than their strokes where `refuse` holds them still.

mod common;
use chemoswim::batch::{Backend, BatchConfig, BatchObstacle, BatchState, BatchWall, CpuBackend};
use chemoswim::sim::dynamics::{AtBound, AtContact, NullRule, State, Stepper, TimeConfig};
use chemoswim::sim::stokes::solver::{HardContact, RigidMotion};
use chemoswim::sim::stokes::wall::{PlaneWall, PlateHydrodynamics, PlateObstacle, Steric};
use chemoswim::sim::stokes::{DiscretizationConfig, Solver};
use chemoswim::sim::swimmer::{BoundKind, Gap, HeldGap, Pose, ShapeHold, Swimmer, Topology};
use common::*;
use rand::RngExt;

const REACH: f64 = 0.02;

fn contact(compliance: Option<f64>) -> HardContact {
    HardContact { reach: REACH, max_force: 1e3, compliance }
}

/// A solver above the floor `y = 0` without a steric force (so that the strokes press the
/// vertices on and the contact forces do the work), with the hard contact `rule`.
fn floor_solver(sw: Swimmer, rule: Option<HardContact>) -> Solver {
    let mut s =
        Solver::new(sw, &DiscretizationConfig::default(), 1.0).unwrap().with_wall(PlaneWall { y: 0.0 }, None).unwrap();
    s.set_hard_contact(rule).unwrap();
    s
}

/// A random shape, rates and pose with the lowest vertex `lo..hi` above the floor.
fn pressed_case(sw: &Swimmer, r: &mut rand::rngs::StdRng, lo: f64, hi: f64) -> (Vec<f64>, Vec<f64>, Pose) {
    let theta = random_shape(sw, r, 0.8);
    let rates = random_rates(sw, &theta, r);
    let mut pose = random_pose(r);
    let low = sw.vertices(pose, &theta).iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
    pose.y += r.random_range(lo..hi) - low;
    (theta, rates, pose)
}

/// No vertex within the reach of the floor moves into it (1e-7 of the vertices' velocity scale).
fn assert_none_moves_into_the_floor(sw: &Swimmer, pose: Pose, theta: &[f64], rates: &[f64], motion: &RigidMotion) {
    let v = vertex_velocities(sw, pose, theta, rates, motion);
    let scale = v.iter().fold(1e-3f64, |a, p| a.max(p[0].abs()).max(p[1].abs()));
    for (k, p) in sw.vertices(pose, theta).iter().enumerate() {
        if p[1] < REACH {
            assert!(v[k][1] >= -1e-7 * scale, "{:?} vertex {k} moves into the wall: {:?}", sw.topology(), v[k]);
        }
    }
}

/// A ring's shape rates move none of its three closure rows (1e-10).
fn assert_rates_keep_the_ring_closed(sw: &Swimmer, theta: &[f64], rates: &[f64]) {
    let n = sw.shape_len();
    let mut jac = vec![0.0; 3 * n];
    sw.closure_jacobian(theta, &mut jac);
    for row in 0..3 {
        let drift: f64 = (0..n).map(|j| jac[row * n + j] * rates[j]).sum();
        assert!(drift.abs() < 1e-10, "closure row {row} moves at {drift:e}");
    }
}

fn motion_gap(a: &RigidMotion, b: &RigidMotion) -> f64 {
    let scale = a.velocity[0].hypot(a.velocity[1]).max(a.rotation_rate.abs()).max(1e-3);
    (a.velocity[0] - b.velocity[0])
        .abs()
        .max((a.velocity[1] - b.velocity[1]).abs())
        .max((a.rotation_rate - b.rotation_rate).abs())
        / scale
}

/// As the compliance vanishes (1e-9) the compliant contact is the kinematic one: the same
/// motions (1e-6 of their scale) and, to 1e-6, the same rates, on random chains, rings and
/// extensible rings pressed on the floor 0.001-0.015 L away; and where no vertex closes in the
/// rates are the stroke's exactly.
#[test]
fn a_vanishing_compliance_is_the_hard_contact() {
    let mut r = rng(3);
    let ring = Swimmer::ring(20).unwrap();
    let xring = ring.with_extension(chemoswim::sim::swimmer::Extension { strain: 0.3, rate: 0.5 }).unwrap();
    for sw in [Swimmer::chain(9).unwrap(), ring, xring] {
        let (mut hard, mut soft) = (floor_solver(sw, Some(contact(None))), floor_solver(sw, Some(contact(Some(1e-9)))));
        let (mut compared, mut changed) = (0, 0);
        for _ in 0..30 {
            let (theta, rates, pose) = pressed_case(&sw, &mut r, 0.001, 0.015);
            let (Ok(h), Ok(s)) = (hard.solve(&input(pose, &theta, &rates)), soft.solve(&input(pose, &theta, &rates)))
            else {
                continue;
            };
            let gap = motion_gap(&h.motion, &s.motion);
            assert!(gap < 1e-6, "{:?}: motion differs by {gap:e}", sw.topology());
            match soft.take_complied_rates() {
                Some(c) => {
                    changed += 1;
                    let d = c.iter().zip(&rates).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                    assert!(d < 1e-6, "{d}");
                }
                None => assert_eq!(h.motion, s.motion),
            }
            compared += 1;
        }
        eprintln!("{:?}: {compared} cases, {changed} with contact forces", sw.topology());
        assert!(compared >= 20 && changed >= 5, "{compared} {changed}");
    }
}

/// With compliance 10 on the same kind of cases: the vertices in reach move out of the wall
/// or along it at the complied rates (w >= -1e-7 of the velocity scale), the complied rates
/// keep a ring closed (closure Jacobian times rates below 1e-10) and differ from the stroke's,
/// and a softer hinge yields more (compliance 100 moves the rates farther than 10).
#[test]
fn compliant_contact_forces_leave_no_vertex_moving_into_the_wall() {
    let mut r = rng(5);
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()] {
        let mut soft = floor_solver(sw, Some(contact(Some(10.0))));
        let mut softer = floor_solver(sw, Some(contact(Some(100.0))));
        let (mut pressed, mut yielded_more) = (0, 0);
        for _ in 0..30 {
            let (theta, rates, pose) = pressed_case(&sw, &mut r, 0.001, 0.015);
            let sol = soft.solve(&input(pose, &theta, &rates)).unwrap();
            let Some(complied) = soft.take_complied_rates() else { continue };
            pressed += 1;
            assert_none_moves_into_the_floor(&sw, pose, &theta, &complied, &sol.motion);
            if sw.topology() == chemoswim::sim::swimmer::Topology::Ring {
                assert_rates_keep_the_ring_closed(&sw, &theta, &complied);
            }
            let moved = complied.iter().zip(&rates).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
            assert!(moved > 0.0);
            softer.solve(&input(pose, &theta, &rates)).unwrap();
            let further = softer.take_complied_rates().unwrap();
            let moved_more = further.iter().zip(&rates).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
            yielded_more += usize::from(moved_more > moved);
        }
        eprintln!("{:?}: {pressed} pressed cases, softer hinges yielded more in {yielded_more}", sw.topology());
        assert!(pressed >= 8, "{pressed}");
        assert!(yielded_more * 10 >= pressed * 9, "{yielded_more} of {pressed}");
    }
}

/// A chain standing across a flat channel, slightly bent, its tips 0.005 from the floor and
/// the plate, straightening: kinematic hard contact refuses the solve (no rigid motion keeps
/// both tips out), the compliant one lets the hinges give way: the solve goes on at rates
/// that straighten less, with both tips held out of their walls.
#[test]
fn a_wedged_stroke_gives_way_under_compliant_hinges() {
    let (sw, theta, pose, plate) = chain_across_a_channel();
    let tip = sw.vertices_count() - 1;
    let channel = |rule| {
        let mut s =
            floor_solver(sw, None).with_obstacle(plate, Steric::default(), PlateHydrodynamics::TangentPlane).unwrap();
        s.set_hard_contact(Some(rule)).unwrap();
        s
    };
    let straighten = vec![-0.5; 9];
    let err = channel(contact(None)).solve_motion(&input(pose, &theta, &straighten)).unwrap_err();
    assert!(matches!(err, chemoswim::Error::Contact(_)), "{err}");
    let mut soft = channel(contact(Some(10.0)));
    let m = soft.solve_motion(&input(pose, &theta, &straighten)).unwrap();
    let complied = soft.take_complied_rates().expect("the walls pressed");
    let mean = complied.iter().sum::<f64>() / 9.0;
    let vel = vertex_velocities(&sw, pose, &theta, &complied, &m);
    let scale = vel.iter().fold(1e-3f64, |a, p| a.max(p[0].abs()).max(p[1].abs()));
    eprintln!("wedged: mean rate {mean:.4} of the stroke's -0.5; tip velocities {:?} {:?}", vel[0], vel[tip]);
    assert!(mean > -0.5 && mean < 0.5, "{complied:?}");
    assert!(vel[0][1] >= -1e-7 * scale && vel[tip][1] <= 1e-7 * scale, "{:?} {:?}", vel[0], vel[tip]);
}

/// Rings of 20 links (diameter 1) in a flat channel 0.02 higher than the rest shape, started
/// mid-channel (0.01 from each wall, inside the reach), swimming a travelling wave of full
/// amplitude for 30 RL steps: under `refuse` the strokes that would touch a wall are refused;
/// with compliant hinges (the default compliance, no steric force) they go on, the walls
/// shaping the ring: far fewer refused at the walls, every vertex in the fluid, the rings
/// closed to 1e-10.
#[test]
fn rings_stroke_on_in_a_channel_narrower_than_their_strokes() {
    let sw = Swimmer::ring(20).unwrap();
    let b = 4;
    let mut state = BatchState::rest(&sw, b);
    let rest = sw.vertices(Pose { x: 0.0, y: 0.0, heading: 0.0 }, &state.theta[..20]);
    let low = rest.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
    let high = rest.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max);
    for i in 0..b {
        state.pose[3 * i..3 * i + 3].copy_from_slice(&[3.0 * i as f64, 0.01 - low, 0.0]);
    }
    let plate = PlateObstacle {
        height: high - low + 0.02,
        half_length: 1e3,
        bump_amplitude: 0.0,
        bump_half_width: 1.0,
        thickness: 1.0,
        bump_period: 0.0,
    };
    let ob = BatchObstacle {
        plate,
        steric: Steric { alpha1: 0.0, ..Steric::default() },
        hydrodynamics: PlateHydrodynamics::TangentPlane,
    };
    let run = |at_contact| {
        let mut cfg = BatchConfig::new(sw);
        cfg.null_rule = NullRule { at_contact, ..NullRule::default() };
        let mut cpu = CpuBackend::new(cfg, 2, &state)
            .unwrap()
            .with_wall(Some(BatchWall { wall: PlaneWall { y: 0.0 }, steric: None }))
            .unwrap();
        cpu.set_obstacle(Some(ob)).unwrap();
        let mut refused = 0;
        for step in 0..30 {
            let t = step as f64 * cfg.time.rl_step;
            // An elliptic wave (wavenumber 2: the closure takes 0 and 1); ring i a quarter
            // period after ring i - 1.
            let actions: Vec<f64> = (0..b * 20)
                .map(|k| {
                    let (i, j) = (k / 20, k % 20);
                    (t - 2.0 * std::f64::consts::TAU * j as f64 / 20.0 + std::f64::consts::FRAC_PI_2 * i as f64).sin()
                })
                .collect();
            let out = cpu.step(&actions).unwrap();
            assert!(out.failures.is_empty(), "step {step}: {:?}", out.failures);
            refused += out.contact.iter().filter(|&&c| c).count();
        }
        (refused, cpu.state().unwrap())
    };
    let (refused_refuse, _) = run(AtContact::Refuse);
    let (refused_comply, end) = run(AtContact::Comply);
    let mut closest = f64::INFINITY;
    for i in 0..b {
        let theta = &end.theta[i * 20..(i + 1) * 20];
        let g = sw.closure_residual(theta);
        assert!(g.iter().all(|v| v.abs() < 1e-10), "ring {i} open: {g:?}");
        let pose = Pose { x: end.pose[3 * i], y: end.pose[3 * i + 1], heading: end.pose[3 * i + 2] };
        for p in sw.vertices(pose, theta) {
            closest = closest.min(p[1]).min(plate.height - p[1]);
        }
    }
    eprintln!(
        "strokes refused at the walls, of {}: {refused_refuse} under refuse, {refused_comply} under comply; closest \
         to a wall {closest:.4}",
        30 * b
    );
    assert!(closest > 0.0, "a vertex left the fluid");
    assert!(refused_refuse >= 30 * b / 6, "the channel did not hold the strokes: {refused_refuse}");
    assert!(4 * refused_comply <= refused_refuse, "comply {refused_comply}, refuse {refused_refuse}");
}

/// A yield hold (`Solver::set_yield_hold`): the contact forces leave the held hinges and the
/// held gap exactly as the stroke moves them, keep a ring closed and still hold every vertex in
/// reach out of the wall; without the hold the same hinges yield.
#[test]
fn a_yield_hold_keeps_the_held_shape_as_the_stroke_moves_it() {
    let mut r = rng(11);
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()] {
        let is_ring = sw.topology() == Topology::Ring;
        let gap = Gap { vertex: 6, from: 0, to: 0 };
        let hold = ShapeHold {
            hinges: vec![2, 5],
            gaps: if is_ring { vec![HeldGap { gap, distance: 0.0 }] } else { Vec::new() },
            relax_rate: 0.0,
        };
        let mut free = floor_solver(sw, Some(contact(Some(10.0))));
        let mut held = floor_solver(sw, Some(contact(Some(10.0))));
        held.set_yield_hold(Some(hold.clone()));
        let mut grad = vec![0.0; sw.shape_len()];
        let (mut pressed, mut free_moved_held) = (0, 0);
        for _ in 0..30 {
            let (theta, rates, pose) = pressed_case(&sw, &mut r, 0.001, 0.015);
            let sol = held.solve(&input(pose, &theta, &rates)).unwrap();
            let Some(complied) = held.take_complied_rates() else { continue };
            pressed += 1;
            let delta: Vec<f64> = complied.iter().zip(&rates).map(|(c, a)| c - a).collect();
            let size = delta.iter().fold(1e-12f64, |m, d| m.max(d.abs()));
            assert!(delta[2] == 0.0 && delta[5] == 0.0, "{:?}: held hinges yielded {delta:?}", sw.topology());
            if is_ring {
                sw.gap_gradient(&theta, gap, &mut grad);
                let along: f64 = grad.iter().zip(&delta).map(|(g, d)| g * d).sum();
                assert!(along.abs() < 1e-10 * size, "the held gap yields at {along:e}");
                assert_rates_keep_the_ring_closed(&sw, &theta, &complied);
            }
            assert_none_moves_into_the_floor(&sw, pose, &theta, &complied, &sol.motion);
            free.solve(&input(pose, &theta, &rates)).unwrap();
            if let Some(f) = free.take_complied_rates() {
                free_moved_held += usize::from((f[2] - rates[2]).abs() + (f[5] - rates[5]).abs() > 1e-6 * size);
            }
        }
        eprintln!(
            "{:?}: {pressed} pressed, the held hinges yield without the hold in {free_moved_held}",
            sw.topology()
        );
        assert!(pressed >= 8, "{pressed}");
        assert!(free_moved_held * 10 >= pressed * 9, "{free_moved_held} of {pressed}");
    }
}

/// Chains lying on the floor (no steric force) with some hinges at their bound and strokes
/// that press them down: under `comply` every step the stepper admits ends in the admissible
/// shapes, and what the walls would bend past a bound or too close is held, so few strokes
/// are refused.
#[test]
fn compliant_steps_end_in_admissible_shapes() {
    let sw = Swimmer::chain(9).unwrap();
    let bounds = sw.bounds(BoundKind::default()).unwrap();
    let rule = NullRule {
        at_contact: AtContact::Comply,
        at_bound: AtBound::Stop,
        min_vertex_distance: Some(0.03),
        ..NullRule::default()
    };
    let mut stepper =
        Stepper::new(floor_solver(sw, None), TimeConfig::default(), bounds, 1.0).unwrap().with_null_rule(rule).unwrap();
    let mut r = rng(17);
    let (mut steps, mut refused) = (0, 0);
    while steps < 80 {
        let mut theta = random_shape(&sw, &mut r, 0.9);
        for angle in theta.iter_mut().take(sw.hinges()) {
            if r.random_range(0.0..1.0) < 0.4 {
                *angle = if *angle > 0.0 { bounds.upper - 1e-9 } else { bounds.lower + 1e-9 };
            }
        }
        if stepper.validate_state(&State { pose: Pose::default(), theta: theta.clone(), time: 0.0 }).is_err() {
            continue;
        }
        let mut pose = random_pose(&mut r);
        let low = sw.vertices(pose, &theta).iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
        pose.y += r.random_range(0.002..0.01) - low;
        let mut state = State { pose, theta, time: 0.0 };
        let action = random_actions(&mut r, sw.shape_len());
        let report = stepper.rl_step(&mut state, &action).unwrap();
        steps += 1;
        refused += usize::from(report.null && report.contact);
        assert!(stepper.shape_admissible(&state.theta), "step {steps} ended outside the shape rules");
        let low = sw.vertices(state.pose, &state.theta).iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
        assert!(low > 0.0, "step {steps}: a vertex left the fluid ({low:e})");
    }
    eprintln!("{refused} of {steps} strokes refused at the floor");
    assert!(refused * 20 <= steps, "{refused} of {steps} refused");
}

#[test]
fn the_compliance_is_checked_and_applies_to_comply_only() {
    let rule: NullRule = toml::from_str("at_contact = \"comply\"\ncontact_compliance = 5.0").unwrap();
    assert_eq!(rule.hard_contact(), Some(HardContact { reach: 0.02, max_force: 0.1, compliance: Some(5.0) }));
    let default = NullRule { at_contact: AtContact::Comply, ..NullRule::default() }.hard_contact().unwrap();
    assert_eq!(default.compliance, Some(1000.0));
    let wrong = NullRule { at_contact: AtContact::Constrain, contact_compliance: Some(5.0), ..NullRule::default() };
    let err = wrong.validate().unwrap_err().to_string();
    assert!(err.contains("null_rule.contact_compliance") && err.contains("comply"), "{err}");
    for bad in [0.0, -1.0, f64::NAN] {
        let rule = NullRule { at_contact: AtContact::Comply, contact_compliance: Some(bad), ..NullRule::default() };
        assert!(rule.validate().unwrap_err().to_string().contains("null_rule.contact_compliance"));
    }
    let reach = NullRule { at_contact: AtContact::Comply, contact_reach: Some(0.01), ..NullRule::default() };
    assert!(reach.validate().is_ok());
}
