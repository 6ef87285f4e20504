//! Criterion benches of the Stokes core: one solve and one RL step (20 solves for the chain,
//! 40 for the ring), paper discretization, one thread; one solve in the Brinkman medium beside
//! the Stokes one; one coupled solve of K chains in one fluid.

use chemoswim::sim::dynamics::{State, Stepper, TimeConfig};
use chemoswim::sim::stokes::solver::SolveInput;
use chemoswim::sim::stokes::{DiscretizationConfig, LaneKind, LaneSolver, Medium, SharedFluid, SharedSolve, Solver};
use chemoswim::sim::swimmer::{BoundKind, Pose, Swimmer};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn cases() -> Vec<(&'static str, Swimmer)> {
    vec![("chain N=9", Swimmer::chain(9).unwrap()), ("ring N=20", Swimmer::ring(20).unwrap())]
}

fn bench_solve(c: &mut Criterion) {
    let media = [("", Medium::Newtonian), (" brinkman alpha=3", Medium::Brinkman { alpha: 3.0 })];
    for ((name, sw), (medium_name, medium)) in cases().into_iter().flat_map(|c| media.map(move |m| (c, m))) {
        let mut solver = Solver::new(sw, &DiscretizationConfig::default(), 1.0).unwrap().with_medium(medium).unwrap();
        let theta =
            sw.closed_shape_near(&(0..sw.hinges()).map(|i| 0.3 * (i as f64).sin()).collect::<Vec<_>>()).unwrap();
        let theta = if sw.topology() == chemoswim::Topology::Chain {
            (0..sw.hinges()).map(|i| 0.3 * (i as f64).sin()).collect()
        } else {
            theta
        };
        let raw: Vec<f64> = (0..sw.hinges()).map(|i| (i as f64).cos()).collect();
        let mut rates = vec![0.0; sw.hinges()];
        sw.admissible_rates(&theta, &raw, 1.0, &mut rates);
        c.bench_function(&format!("solve {name}{medium_name}"), |b| {
            b.iter(|| {
                let input = SolveInput { pose: Pose::default(), theta: &theta, rates: &rates, flow: None, time: 0.0 };
                black_box(solver.solve_motion(black_box(&input)).unwrap())
            })
        });
    }
}

/// One lane solve of `W` swimmers at once (divide by `W` for the time per swimmer), beside
/// the scalar solve above.
fn bench_lane_solve(c: &mut Criterion) {
    let Some(kind) = LaneKind::detect() else {
        eprintln!("no AVX2+FMA or AVX-512 on this CPU: no lane solve to time");
        return;
    };
    for (name, sw) in cases() {
        let w = kind.lanes();
        let mut solvers: Vec<Solver> =
            (0..w).map(|_| Solver::new(sw, &DiscretizationConfig::default(), 1.0).unwrap()).collect();
        let mut lanes = LaneSolver::new(&solvers[0], kind).unwrap();
        let shapes: Vec<(Vec<f64>, Vec<f64>)> = (0..w)
            .map(|l| {
                let raw: Vec<f64> = (0..sw.hinges()).map(|i| 0.3 * (i as f64 + l as f64).sin()).collect();
                let theta = match sw.topology() {
                    chemoswim::Topology::Chain | chemoswim::Topology::Star => raw,
                    chemoswim::Topology::Ring => sw.closed_shape_near(&raw).unwrap(),
                };
                let a: Vec<f64> = (0..sw.hinges()).map(|i| (i as f64 - l as f64).cos()).collect();
                let mut rates = vec![0.0; sw.hinges()];
                sw.admissible_rates(&theta, &a, 1.0, &mut rates);
                (theta, rates)
            })
            .collect();
        c.bench_function(&format!("lane solve {name} x{w} ({})", kind.name()), |b| {
            b.iter(|| {
                let inputs: Vec<SolveInput> = shapes
                    .iter()
                    .map(|(theta, rates)| SolveInput { pose: Pose::default(), theta, rates, flow: None, time: 0.0 })
                    .collect();
                let mut refs: Vec<&mut Solver> = solvers.iter_mut().collect();
                black_box(lanes.solve_motions(&mut refs, black_box(&inputs)))
            })
        });
    }
}

fn bench_rl_step(c: &mut Criterion) {
    for (name, sw) in cases() {
        let bounds = sw.bounds(BoundKind::default()).unwrap();
        let solver = Solver::new(sw, &DiscretizationConfig::default(), 1.0).unwrap();
        let mut stepper = Stepper::new(solver, TimeConfig::default(), bounds, 1.0).unwrap().record_pressure(true);
        let n = sw.hinges();
        c.bench_function(&format!("rl_step {name}"), |b| {
            let mut state = State { pose: Pose::default(), theta: sw.rest_shape(), time: 0.0 };
            let mut k = 0usize;
            b.iter(|| {
                // Alternate the sign so that the shape oscillates inside its bounds.
                let sign = if (k / 2).is_multiple_of(2) { 1.0 } else { -1.0 };
                k += 1;
                let a: Vec<f64> = (0..n).map(|i| sign * 0.8 * (i as f64 * 0.7).cos()).collect();
                let r = stepper.rl_step(&mut state, &a).unwrap();
                assert!(!r.null);
                black_box(r)
            })
        });
    }
}

/// One coupled solve of K chains in one fluid (a row of chains 0.5 L apart), against K, by the
/// direct and the block-preconditioned iterative solve.
fn bench_shared_fluid(c: &mut Criterion) {
    let sw = Swimmer::chain(9).unwrap();
    let theta: Vec<f64> = (0..9).map(|i| 0.3 * (i as f64).sin()).collect();
    let raw: Vec<f64> = (0..9).map(|i| (i as f64).cos()).collect();
    let mut rates = vec![0.0; 9];
    sw.admissible_rates(&theta, &raw, 1.0, &mut rates);
    let mut group = c.benchmark_group("shared fluid");
    group.sample_size(10);
    for k in [1usize, 2, 3, 4, 5, 6, 8, 16, 32] {
        for (name, solve) in [("direct", SharedSolve::Direct), ("iterative", SharedSolve::Iterative)] {
            let mut solvers: Vec<Solver> =
                (0..k).map(|_| Solver::new(sw, &DiscretizationConfig::default(), 1.0).unwrap()).collect();
            let poses: Vec<Pose> = (0..k).map(|i| Pose { x: 0.0, y: 0.5 * i as f64, heading: 0.0 }).collect();
            let mut shared = SharedFluid::with_solve(solve);
            group.bench_function(format!("K={k} chains {name}"), |b| {
                b.iter(|| {
                    let inputs: Vec<SolveInput> = poses
                        .iter()
                        .map(|&pose| SolveInput { pose, theta: &theta, rates: &rates, flow: None, time: 0.0 })
                        .collect();
                    let mut refs: Vec<&mut Solver> = solvers.iter_mut().collect();
                    black_box(shared.solve_motions(&mut refs, &inputs).unwrap())
                })
            });
            if let Some(r) = shared.last_gmres() {
                println!("K={k} iterative: {} GMRES iterations, residual {:.1e}", r.iterations, r.residual);
            }
        }
    }
    group.finish();
}

criterion_group!(benches, bench_solve, bench_lane_solve, bench_rl_step, bench_shared_fluid);
criterion_main!(benches);
