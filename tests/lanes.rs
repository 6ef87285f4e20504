//! The solve in SIMD lanes (`LaneSolver`) against the scalar f64 solve on random swimmers:
//! chain and ring (and extensible bodies), free space, an ambient flow, a wall with its steric force, the plate's
//! tangent-plane images; fewer swimmers than lanes; a swimmer in contact beside healthy ones.

mod common;
use chemoswim::sim::stokes::flow::FlowConfig;
use chemoswim::sim::stokes::solver::{RigidMotion, SolveInput};
use chemoswim::sim::stokes::wall::{PlaneWall, PlateHydrodynamics, PlateObstacle, Steric};
use chemoswim::sim::stokes::{DiscretizationConfig, LaneKind, LaneSolver, QuadratureWeights, Solver};
use chemoswim::sim::swimmer::{Pose, Swimmer};
use common::*;
use rand::RngExt;

/// Every kind this machine runs: the detected one and both portable widths.
fn kinds() -> Vec<LaneKind> {
    let mut kinds = vec![LaneKind::Portable(4), LaneKind::Portable(8)];
    match LaneKind::detect() {
        Some(k) => kinds.push(k),
        None => eprintln!("this CPU has no AVX2+FMA or AVX-512: only the portable lanes are tested"),
    }
    kinds
}

#[derive(Clone, Copy)]
enum Around {
    Free,
    Flow,
    Wall,
    Plate,
}

fn solver_for(sw: Swimmer, around: Around, weights: QuadratureWeights) -> Solver {
    let disc = DiscretizationConfig { quadrature_weights: weights, ..DiscretizationConfig::default() };
    let s = Solver::new(sw, &disc, 0.7).unwrap();
    match around {
        Around::Free | Around::Flow => s,
        Around::Wall => s.with_wall(PlaneWall { y: -4.0 }, Some(Steric::default())).unwrap(),
        Around::Plate => {
            let plate = PlateObstacle {
                height: 4.5,
                half_length: 1e3,
                bump_amplitude: 0.3,
                bump_half_width: 1.0,
                thickness: 1.0,
                bump_period: 0.0,
            };
            s.with_wall(PlaneWall { y: -4.0 }, Some(Steric::default()))
                .unwrap()
                .with_obstacle(plate, Steric::default(), PlateHydrodynamics::TangentPlane)
                .unwrap()
        }
    }
}

struct Case {
    pose: Pose,
    theta: Vec<f64>,
    rates: Vec<f64>,
}

fn diff(a: &RigidMotion, b: &RigidMotion) -> f64 {
    let scale = a.velocity[0].abs().max(a.velocity[1].abs()).max(a.rotation_rate.abs()).max(1e-3);
    let d = (a.velocity[0] - b.velocity[0])
        .abs()
        .max((a.velocity[1] - b.velocity[1]).abs())
        .max((a.rotation_rate - b.rotation_rate).abs());
    d / scale
}

/// Lane solves of `count` random swimmers against their scalar solves: motion and vertex
/// pressures to `tol` relative (measured: ~1e-13 for the motion, the pressures likewise).
fn check(sw: Swimmer, around: Around, weights: QuadratureWeights, count: usize, kind: LaneKind, seed: u64) {
    let tol = 1e-10;
    let mut r = rng(seed);
    let flow = FlowConfig::Vortices { speed: 0.3, cell: 1.0 };
    let cases: Vec<Case> = (0..count)
        .map(|_| {
            let theta = random_shape(&sw, &mut r, 0.8);
            let rates = random_rates(&sw, &theta, &mut r);
            let pose =
                Pose { x: r.random_range(-2.0..2.0), y: r.random_range(-1.5..1.5), heading: r.random_range(-3.1..3.1) };
            Case { pose, theta, rates }
        })
        .collect();
    let inputs: Vec<SolveInput> = cases
        .iter()
        .map(|c| SolveInput {
            pose: c.pose,
            theta: &c.theta,
            rates: &c.rates,
            flow: matches!(around, Around::Flow).then_some(&flow as _),
            time: 0.3,
        })
        .collect();
    let mut scalar: Vec<Solver> = (0..count).map(|_| solver_for(sw, around, weights)).collect();
    let mut laned: Vec<Solver> = (0..count).map(|_| solver_for(sw, around, weights)).collect();
    let mut lanes = LaneSolver::new(&laned[0], kind).unwrap();
    assert!(count <= lanes.lanes());
    let want: Vec<RigidMotion> = scalar.iter_mut().zip(&inputs).map(|(s, i)| s.solve_motion(i).unwrap()).collect();
    let mut refs: Vec<&mut Solver> = laned.iter_mut().collect();
    let got = lanes.solve_motions(&mut refs, &inputs);
    let vertices = sw.vertices_count();
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        let g = g.as_ref().unwrap();
        let d = diff(w, g);
        assert!(d < tol, "{:?} lane {i}: motion differs by {d:e} relative ({g:?} vs {w:?})", kind);
        let (mut pw, mut pg) = (vec![0.0f64; vertices], vec![0.0f64; vertices]);
        scalar[i].vertex_pressures(&mut pw);
        laned[i].vertex_pressures(&mut pg);
        let scale = pw.iter().fold(0.0f64, |a, p| a.max(p.abs()));
        for (a, b) in pg.iter().zip(&pw) {
            assert!((a - b).abs() <= tol * scale, "{kind:?} lane {i}: pressure {a} vs {b}");
        }
    }
}

#[test]
fn lanes_match_the_scalar_solve_for_chains_in_free_space_and_in_a_flow() {
    for kind in kinds() {
        let w = kind.lanes();
        for weights in [QuadratureWeights::Trapezoid, QuadratureWeights::Uniform] {
            check(Swimmer::chain(9).unwrap(), Around::Free, weights, w, kind, 1);
        }
        check(Swimmer::chain(9).unwrap(), Around::Flow, QuadratureWeights::Uniform, w, kind, 2);
        check(Swimmer::chain(5).unwrap(), Around::Free, QuadratureWeights::Trapezoid, w - 1, kind, 3);
    }
}

#[test]
fn lanes_match_the_scalar_solve_for_rings() {
    for kind in kinds() {
        check(Swimmer::ring(20).unwrap(), Around::Free, QuadratureWeights::Trapezoid, kind.lanes(), kind, 4);
        check(Swimmer::ring(20).unwrap(), Around::Flow, QuadratureWeights::Uniform, 1, kind, 5);
    }
}

/// Stretching links: each lane carries its own quadrature weights (they stretch with its
/// links), so lane mates of different lengths solve as they would alone.
#[test]
fn lanes_match_the_scalar_solve_for_extensible_bodies() {
    let extension = chemoswim::sim::swimmer::Extension { strain: 0.3, rate: 1.0 };
    for kind in kinds() {
        let w = kind.lanes();
        check(
            Swimmer::chain(9).unwrap().with_extension(extension).unwrap(),
            Around::Free,
            QuadratureWeights::Trapezoid,
            w,
            kind,
            10,
        );
        check(
            Swimmer::ring(20).unwrap().with_extension(extension).unwrap(),
            Around::Plate,
            QuadratureWeights::Uniform,
            w,
            kind,
            11,
        );
        check(
            Swimmer::star(3, 3, 1.0).unwrap().with_extension(extension).unwrap(),
            Around::Flow,
            QuadratureWeights::Trapezoid,
            3,
            kind,
            12,
        );
    }
}

#[test]
fn lanes_match_the_scalar_solve_above_a_wall_and_under_the_plate() {
    for kind in kinds() {
        let w = kind.lanes();
        check(Swimmer::chain(9).unwrap(), Around::Wall, QuadratureWeights::Trapezoid, w, kind, 6);
        check(Swimmer::ring(20).unwrap(), Around::Wall, QuadratureWeights::Uniform, w, kind, 7);
        check(Swimmer::chain(9).unwrap(), Around::Plate, QuadratureWeights::Uniform, w, kind, 8);
        check(Swimmer::ring(12).unwrap(), Around::Plate, QuadratureWeights::Trapezoid, 2, kind, 9);
    }
}

#[test]
fn a_swimmer_in_contact_fails_alone_and_its_lane_mates_still_solve() {
    let sw = Swimmer::chain(9).unwrap();
    let theta = vec![0.0; 9];
    let rates: Vec<f64> = (0..9).map(|i| (i as f64).cos()).collect();
    let make = || solver_for(sw, Around::Wall, QuadratureWeights::Uniform);
    let poses = [
        Pose { x: 0.0, y: 0.0, heading: 0.3 },
        Pose { x: 1.0, y: -4.2, heading: 0.0 }, // below the wall y = -4
        Pose { x: -1.0, y: 1.0, heading: -1.0 },
    ];
    let inputs: Vec<SolveInput> =
        poses.iter().map(|&pose| SolveInput { pose, theta: &theta, rates: &rates, flow: None, time: 0.0 }).collect();
    let mut laned: Vec<Solver> = (0..3).map(|_| make()).collect();
    let kind = LaneKind::detect().unwrap_or(LaneKind::Portable(4));
    let mut lanes = LaneSolver::new(&laned[0], kind).unwrap();
    let mut refs: Vec<&mut Solver> = laned.iter_mut().collect();
    let got = lanes.solve_motions(&mut refs, &inputs);
    assert!(matches!(got[1], Err(chemoswim::Error::Contact(_))), "{:?}", got[1]);
    for i in [0, 2] {
        let want = make().solve_motion(&inputs[i]).unwrap();
        assert!(diff(&want, got[i].as_ref().unwrap()) < 1e-10);
    }
}

#[test]
fn a_lane_solver_refuses_what_it_cannot_solve() {
    let sw = Swimmer::chain(9).unwrap();
    let mut s = solver_for(sw, Around::Wall, QuadratureWeights::Uniform);
    let lanes = LaneSolver::new(&s, LaneKind::Portable(4)).unwrap();
    assert!(lanes.accepts(&s));
    s.set_hard_contact(Some(chemoswim::sim::stokes::HardContact { reach: 0.02, max_force: 1.0, compliance: None }))
        .unwrap();
    assert!(!lanes.accepts(&s), "hard contact needs the swimmer's own factors");
    assert!(!lanes.accepts(&solver_for(Swimmer::chain(5).unwrap(), Around::Free, QuadratureWeights::Uniform)));
    assert!(LaneSolver::new(&s, LaneKind::Portable(3)).is_err());
}

mod batch {
    //! The CPU backend with its solves in lanes against the same backend all scalar: whole RL
    //! steps, with null actions, an ambient flow per swimmer, and strokes that reach a wall
    //! (done again by the swimmer's own stepper).
    use super::*;
    use chemoswim::batch::{Backend, BatchConfig, BatchState, BatchWall, CpuBackend, StepOutput};

    fn backend(cfg: BatchConfig, state: &BatchState, lanes: Option<LaneKind>, wall: Option<BatchWall>) -> CpuBackend {
        CpuBackend::new(cfg, 2, state).unwrap().with_lanes(lanes).unwrap().with_wall(wall).unwrap()
    }

    /// Large random actions: some strokes pass the joint bound and are null.
    fn actions(r: &mut rand::rngs::StdRng, b: usize, n: usize) -> Vec<f64> {
        (0..b * n).map(|_| r.random_range(-1.0..1.0)).collect()
    }

    fn assert_close(a: &StepOutput, b: &StepOutput, tol: f64, what: &str) {
        assert_eq!(a.null, b.null, "{what}: null actions");
        assert_eq!(a.contact, b.contact, "{what}: contacts");
        assert_eq!(a.failures.len(), b.failures.len(), "{what}: failures");
        for (x, y) in a.pose.iter().zip(&b.pose).chain(a.theta.iter().zip(&b.theta)) {
            assert!((x - y).abs() < tol, "{what}: state {x} vs {y}");
        }
        let scale = b.mean_pressure.iter().fold(1e-3f64, |m, p| m.max(p.abs()));
        for (x, y) in a.mean_pressure.iter().zip(&b.mean_pressure) {
            assert!((x - y).abs() < tol * scale, "{what}: pressure {x} vs {y}");
        }
    }

    fn random_state(sw: &Swimmer, b: usize, r: &mut rand::rngs::StdRng, y: f64) -> BatchState {
        let mut state = BatchState::rest(sw, b);
        let n = sw.hinges();
        for i in 0..b {
            let theta = random_shape(sw, r, 0.6);
            state.theta[i * n..(i + 1) * n].copy_from_slice(&theta);
            state.pose[3 * i] = 3.0 * i as f64;
            state.pose[3 * i + 1] = y;
            state.pose[3 * i + 2] = r.random_range(-3.1..3.1);
        }
        state
    }

    #[test]
    fn lane_steps_match_scalar_steps_with_null_actions_and_flows() {
        let kind = LaneKind::detect().unwrap_or(LaneKind::Portable(4));
        for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(12).unwrap()] {
            let mut r = rng(11);
            let b = kind.lanes() + 3;
            let mut state = random_state(&sw, b, &mut r, 0.0);
            state.flow[1] = Some(FlowConfig::Vortices { speed: 0.2, cell: 1.0 });
            let cfg = BatchConfig::new(sw);
            let mut laned = backend(cfg, &state, Some(kind), None);
            let mut scalar = backend(cfg, &state, None, None);
            assert!(laned.describe().contains("lanes") && scalar.describe().contains("scalar"));
            let mut nulls = 0;
            for step in 0..4 {
                let a = actions(&mut r, b, sw.hinges());
                let (x, y) = (laned.step(&a).unwrap(), scalar.step(&a).unwrap());
                assert_close(&x, &y, 1e-9, &format!("{:?} step {step}", sw.topology()));
                nulls += y.null.iter().filter(|&&v| v).count();
            }
            assert!(nulls > 0, "the actions should hit the joint bound now and then");
        }
    }

    #[test]
    fn a_swimmer_steps_the_same_in_any_batch() {
        // Lanes do not mix: a swimmer's trajectory is bitwise the same alone, in a full group
        // or in a padded one.
        let kind = LaneKind::detect().unwrap_or(LaneKind::Portable(4));
        let sw = Swimmer::chain(9).unwrap();
        let mut r = rng(12);
        let big = random_state(&sw, 2 * kind.lanes() + 1, &mut r, 0.0);
        let mut alone = BatchState::rest(&sw, 1);
        alone.pose.copy_from_slice(&big.pose[..3]);
        alone.theta.copy_from_slice(&big.theta[..sw.hinges()]);
        let cfg = BatchConfig::new(sw);
        let (mut many, mut one) = (backend(cfg, &big, Some(kind), None), backend(cfg, &alone, Some(kind), None));
        for _ in 0..3 {
            let a = actions(&mut r, 2 * kind.lanes() + 1, sw.hinges());
            let (x, y) = (many.step(&a).unwrap(), one.step(&a[..sw.hinges()]).unwrap());
            assert_eq!(&x.pose[..3], &y.pose[..], "the pose differs");
            assert_eq!(&x.theta[..sw.hinges()], &y.theta[..], "the shape differs");
        }
    }

    #[test]
    fn strokes_that_reach_the_wall_are_refused_as_in_the_scalar_steps() {
        let kind = LaneKind::detect().unwrap_or(LaneKind::Portable(4));
        let sw = Swimmer::chain(9).unwrap();
        let mut r = rng(13);
        let b = kind.lanes() + 1;
        // Straight swimmers along the wall y = 0, 0.01 above it: a bend takes some vertex into it.
        let mut state = BatchState::rest(&sw, b);
        for i in 0..b {
            state.pose[3 * i] = 3.0 * i as f64;
            state.pose[3 * i + 1] = 0.01;
        }
        let wall = Some(BatchWall { wall: PlaneWall { y: 0.0 }, steric: None });
        let cfg = BatchConfig::new(sw);
        let mut laned = backend(cfg, &state, Some(kind), wall);
        let mut scalar = backend(cfg, &state, None, wall);
        let mut contacts = 0;
        for step in 0..4 {
            let a = actions(&mut r, b, 9);
            let (x, y) = (laned.step(&a).unwrap(), scalar.step(&a).unwrap());
            assert_close(&x, &y, 1e-9, &format!("step {step}"));
            contacts += y.contact.iter().filter(|&&v| v).count();
        }
        assert!(contacts > 0, "some strokes should reach the wall");
    }
}
