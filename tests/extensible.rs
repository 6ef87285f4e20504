//! Extensible links: strains as shape variables, against rigid links, symmetry, reversibility,
//! and the ring's closure in angles and lengths together.

mod common;
use chemoswim::sim::config::SwimmerConfig;
use chemoswim::sim::dynamics::{State, Stepper, TimeConfig};
use chemoswim::sim::stokes::solver::SolveInput;
use chemoswim::sim::stokes::{DiscretizationConfig, Solver};
use chemoswim::sim::swimmer::{BoundKind, Extension, Gap, Pose, Swimmer};
use common::*;
use rand::RngExt;
use std::f64::consts::PI;

const STRETCHY: Extension = Extension { strain: 0.3, rate: 1.0 };

fn solver(sw: Swimmer) -> Solver {
    Solver::new(sw, &DiscretizationConfig::default(), 1.0).unwrap()
}

fn input<'a>(pose: Pose, theta: &'a [f64], rates: &'a [f64]) -> SolveInput<'a> {
    SolveInput { pose, theta, rates, flow: None, time: 0.0 }
}

fn stepper(sw: Swimmer, substep: Option<f64>) -> Stepper {
    let time = TimeConfig { substep, ..TimeConfig::default() };
    Stepper::new(solver(sw), time, sw.bounds(BoundKind::default()).unwrap(), 1.0).unwrap()
}

/// `theta` with `strains` appended.
fn with(theta: &[f64], strains: &[f64]) -> Vec<f64> {
    theta.iter().chain(strains).copied().collect()
}

#[test]
fn unstretched_extensible_links_are_the_rigid_ones() {
    let mut r = rng(31);
    for rigid in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap(), Swimmer::star(3, 3, 1.0).unwrap()] {
        let stretchy = rigid.with_extension(STRETCHY).unwrap();
        assert_eq!(stretchy.shape_len(), rigid.hinges() + rigid.links());
        let zeros = vec![0.0; rigid.links()];
        let (mut a, mut b) = (solver(rigid), solver(stretchy));
        for _ in 0..5 {
            let theta = random_shape(&rigid, &mut r, 0.6);
            let mut rates: Vec<f64> = (0..rigid.hinges()).map(|_| r.random_range(-1.0..1.0)).collect();
            let mut admissible = rates.clone();
            rigid.admissible_rates(&theta, &rates, 1.0, &mut admissible);
            rates = admissible;
            let pose = random_pose(&mut r);
            let sa = a.solve(&input(pose, &theta, &rates)).unwrap();
            let (te, re) = (with(&theta, &zeros), with(&rates, &zeros));
            let sb = b.solve(&input(pose, &te, &re)).unwrap();
            assert_eq!(sa.motion, sb.motion, "{:?}", rigid.topology());
            assert_eq!(sa.pressure, sb.pressure);
            assert_eq!(sa.centroid_velocity, sb.centroid_velocity);
            // The vertices sum the same links in another order (the rigid path accumulates
            // the heading, the extensible one each link's direction): round-off apart.
            for (p, q) in rigid.vertices(pose, &theta).iter().zip(stretchy.vertices(pose, &te)) {
                assert!((p[0] - q[0]).hypot(p[1] - q[1]) < 1e-14, "{p:?} vs {q:?}");
            }
        }
    }
    // A chain's whole trajectory under a stroke of the angles alone, bit for bit.
    let rigid = Swimmer::chain(9).unwrap();
    let stretchy = rigid.with_extension(STRETCHY).unwrap();
    let wave = |t: f64, _: &[f64], out: &mut [f64]| {
        for (i, o) in out.iter_mut().enumerate().take(9) {
            *o = 0.5 * (1.1 * t - 0.7 * i as f64).cos();
        }
    };
    let mut a = State { pose: Pose::default(), theta: rigid.rest_shape(), time: 0.0 };
    let mut b = State { pose: Pose::default(), theta: stretchy.rest_shape(), time: 0.0 };
    let (mut sa, mut sb) = (stepper(rigid, None), stepper(stretchy, None));
    for _ in 0..5 {
        sa.advance(&mut a, 0.2, &wave).unwrap();
        sb.advance(&mut b, 0.2, &wave).unwrap();
        assert_eq!(a.pose, b.pose);
        assert_eq!(a.theta[..], b.theta[..9]);
    }
}

#[test]
fn a_straight_chain_stretching_evenly_keeps_its_centroid() {
    // Front-back symmetry: the body grows about its middle, which stays put; vertex 0 recedes
    // at half the growth of the contour length.
    let sw = Swimmer::chain(9).unwrap().with_extension(STRETCHY).unwrap();
    let mut s = solver(sw);
    for (strain, rate) in [(0.0, 0.5), (0.2, -0.8), (-0.25, 1.0)] {
        let theta = with(&[0.0; 9], &[strain; 10]);
        let rates = with(&[0.0; 9], &[rate; 10]);
        let heading = 0.4;
        let sol = s.solve(&input(Pose { x: 1.0, y: -2.0, heading }, &theta, &rates)).unwrap();
        let c = sol.centroid_velocity;
        assert!(c[0].hypot(c[1]) < 1e-12, "centroid moves at {c:?}");
        assert!(sol.motion.rotation_rate.abs() < 1e-12);
        let u = sol.motion.velocity;
        let want = -0.5 * rate * sw.length();
        assert!((u[0] - want * heading.cos()).abs() < 1e-12 && (u[1] - want * heading.sin()).abs() < 1e-12, "{u:?}");
        assert!(sol.force_residual < 1e-10 && sol.torque_residual < 1e-10);
    }
}

#[test]
fn a_mirrored_stroke_of_angles_and_lengths_gives_the_mirrored_motion() {
    let sw = Swimmer::chain(9).unwrap().with_extension(STRETCHY).unwrap();
    let mut s = solver(sw);
    let mut r = rng(32);
    for _ in 0..10 {
        let angles = random_shape(&Swimmer::chain(9).unwrap(), &mut r, 0.6);
        let strains: Vec<f64> = (0..10).map(|_| r.random_range(-0.25..0.25)).collect();
        let rates: Vec<f64> = (0..19).map(|_| r.random_range(-1.0..1.0)).collect();
        let theta = with(&angles, &strains);
        let a = s.solve(&input(Pose::default(), &theta, &rates)).unwrap();
        // The mirror image in the x axis: angles and their rates change sign, lengths do not.
        let flip = |v: &[f64]| -> Vec<f64> { v.iter().enumerate().map(|(i, x)| if i < 9 { -x } else { *x }).collect() };
        let b = s.solve(&input(Pose::default(), &flip(&theta), &flip(&rates))).unwrap();
        let (ua, ub) = (a.motion.velocity, b.motion.velocity);
        let scale = ua[0].hypot(ua[1]).max(a.motion.rotation_rate.abs());
        assert!((ua[0] - ub[0]).abs() < 1e-11 * scale && (ua[1] + ub[1]).abs() < 1e-11 * scale, "{ua:?} vs {ub:?}");
        assert!((a.motion.rotation_rate + b.motion.rotation_rate).abs() < 1e-11 * scale);
    }
}

#[test]
fn a_reciprocal_length_stroke_gives_no_net_displacement() {
    // A bent chain whose links stretch and shrink along one path and back (the scallop
    // theorem): it returns to its start to the integrator's error, which falls with the substep.
    let sw = Swimmer::chain(5).unwrap().with_extension(STRETCHY).unwrap();
    let stroke = |t: f64, _: &[f64], out: &mut [f64]| {
        out.iter_mut().for_each(|o| *o = 0.0);
        for k in 0..6 {
            out[5 + k] = 0.25 * ((k as f64 + 1.0) * 0.9).sin() * PI * (PI * t).cos();
        }
    };
    let bent = [0.4, -0.3, 0.5, 0.2, -0.45];
    let drift = |substep: f64| {
        let mut st = stepper(sw, Some(substep));
        let mut state = State { pose: Pose::default(), theta: with(&bent, &[0.0; 6]), time: 0.0 };
        let mut far: f64 = 0.0;
        for _ in 0..10 {
            st.advance(&mut state, 0.2, &stroke).unwrap();
            far = far.max(state.pose.x.hypot(state.pose.y));
        }
        assert!(state.theta[5..].iter().all(|e| e.abs() < 1e-3), "the lengths return: {:?}", &state.theta[5..]);
        // The stroke does move the body on the way.
        assert!(far > 1e-3, "the stroke moved the chain only {far}");
        state.pose.x.hypot(state.pose.y) + state.pose.heading.abs()
    };
    assert_drift_converges(drift(0.05), drift(0.025), 1e-4);
}

#[test]
fn the_extensible_ring_stays_closed_over_ten_thousand_random_steps() {
    let sw = Swimmer::ring(20).unwrap().with_extension(STRETCHY).unwrap();
    let mut st = stepper(sw, None);
    let rest = sw.rest_shape();
    let mut state = State { pose: Pose::default(), theta: rest.clone(), time: 0.0 };
    let mut r = rng(33);
    let mut worst: f64 = 0.0;
    let mut moved: f64 = 0.0;
    for _ in 0..10_000 {
        // Random rates pulled back towards the rest shape, so that the shape wanders but stays a
        // sensible polygon; the closure projection then makes them admissible.
        let kick: Vec<f64> = (0..sw.shape_len()).map(|_| r.random_range(-1.0..1.0)).collect();
        let pull: Vec<f64> = state.theta.iter().zip(&rest).zip(&kick).map(|((t, q), k)| k - 2.0 * (t - q)).collect();
        let law = move |_: f64, theta: &[f64], out: &mut [f64]| sw.admissible_rates(theta, &pull, 1.0, out);
        st.advance_shape(&mut state, 0.2, &law);
        let g = sw.closure_residual(&state.theta);
        worst = worst.max(g[0].hypot(g[1]).max(g[2].abs()));
        moved = moved.max(state.theta[20..].iter().fold(0.0f64, |m, e| m.max(e.abs())));
    }
    assert!(worst < 1e-10, "closure residual {worst:e}");
    assert!(moved > 0.05, "the lengths hardly moved ({moved})");
}

#[test]
fn the_extensible_closure_and_gap_gradients_match_finite_differences() {
    let sw = Swimmer::ring(12).unwrap().with_extension(STRETCHY).unwrap();
    let mut r = rng(34);
    let delta: Vec<f64> =
        (0..sw.shape_len()).map(|i| r.random_range(-0.2..0.2) * if i < 12 { 1.0 } else { 0.5 }).collect();
    let theta = sw.closed_shape_near(&delta).unwrap();
    let w = sw.shape_len();
    let mut jac = vec![0.0; 3 * w];
    sw.closure_jacobian(&theta, &mut jac);
    let h = 1e-6;
    for j in 0..w {
        let (mut p, mut q) = (theta.clone(), theta.clone());
        p[j] += h;
        q[j] -= h;
        let (gp, gq) = (sw.closure_residual(&p), sw.closure_residual(&q));
        for row in 0..3 {
            let fd = (gp[row] - gq[row]) / (2.0 * h);
            assert!((jac[row * w + j] - fd).abs() < 1e-8, "row {row} column {j}: {} vs {fd}", jac[row * w + j]);
        }
    }
    for sw in [sw, Swimmer::star(3, 3, 1.0).unwrap().with_extension(STRETCHY).unwrap()] {
        let theta = if sw.hinges() == 12 {
            theta.clone()
        } else {
            with(
                &random_shape(&Swimmer::star(3, 3, 1.0).unwrap(), &mut r, 0.5),
                &[0.1, -0.2, 0.05, 0.2, -0.1, 0.0, 0.15, -0.05, 0.1],
            )
        };
        for gap in
            [Gap { vertex: 5, from: 8, to: 9 }, Gap { vertex: 0, from: 3, to: 3 }, Gap { vertex: 7, from: 1, to: 2 }]
        {
            let mut grad = vec![0.0; sw.shape_len()];
            sw.gap_gradient(&theta, gap, &mut grad);
            for j in 0..sw.shape_len() {
                let (mut p, mut q) = (theta.clone(), theta.clone());
                p[j] += h;
                q[j] -= h;
                let fd = (sw.gap_length(&p, gap) - sw.gap_length(&q, gap)) / (2.0 * h);
                assert!((grad[j] - fd).abs() < 1e-7, "{:?} {gap:?} variable {j}: {} vs {fd}", sw.topology(), grad[j]);
            }
        }
    }
}

#[test]
fn a_stroke_past_the_strain_bound_is_the_null_action() {
    let sw = Swimmer::chain(5).unwrap().with_extension(STRETCHY).unwrap();
    let mut st = stepper(sw, None);
    let mut state =
        State { pose: Pose::default(), theta: with(&[0.0; 5], &[0.0, 0.0, 0.0, 0.0, 0.0, 0.25]), time: 0.0 };
    // Stretching the last link at the full rate for 0.2 passes 0.3: refused, the body rests.
    let mut action = vec![0.0; 11];
    action[10] = 1.0;
    let before = state.clone();
    assert!(st.rl_step(&mut state, &action).unwrap().null);
    assert_eq!(state.theta, before.theta);
    // Shrinking it is taken, at the strain rate's bound.
    action[10] = -1.0;
    assert!(!st.rl_step(&mut state, &action).unwrap().null);
    assert!((state.theta[10] - (0.25 - 0.2)).abs() < 1e-12, "{}", state.theta[10]);
    let bounds = sw.bounds(BoundKind::default()).unwrap();
    let err = sw.validate_shape(&with(&[0.0; 5], &[0.0, 0.0, 0.0, 0.0, 0.0, 0.35]), &bounds).unwrap_err().to_string();
    assert!(err.contains("index 10") || err.contains("10"), "{err}");
}

#[test]
fn extension_configs_say_what_is_wrong() {
    let parse = |text: &str| {
        toml::from_str::<SwimmerConfig>(text)
            .map_err(|e| e.to_string())
            .and_then(|c| c.build().map_err(|e| e.to_string()))
    };
    let sw = parse("topology = \"ring\"\nhinges = 20\n[extension]\nstrain = 0.3").unwrap();
    assert_eq!(sw.extension(), Some(Extension { strain: 0.3, rate: 1.0 }));
    assert_eq!(sw.shape_len(), 40);
    assert!(
        parse("topology = \"ring\"\nhinges = 20\n[extension]\nstrain = 1.5").unwrap_err().contains("extension.strain")
    );
    assert!(
        parse("topology = \"ring\"\nhinges = 20\n[extension]\nstrain = 0.3\nrate = -1")
            .unwrap_err()
            .contains("extension.rate")
    );
    assert!(
        parse("topology = \"ring\"\nhinges = 20\n[extension]\nstrain = 0.3\nspeed = 1").unwrap_err().contains("speed")
    );
    let back = SwimmerConfig::of(&sw, BoundKind::default());
    assert_eq!(back.build().unwrap(), sw);
}
