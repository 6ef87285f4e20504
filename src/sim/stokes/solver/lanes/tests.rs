//! The lane kernels on their own: the assembly is the scalar one bit for bit, and the lane LU
//! solves systems that need pivoting and reports singular lanes.

use super::*;
use crate::sim::stokes::DiscretizationConfig;
use crate::sim::stokes::wall::{PlaneWall, PlateHydrodynamics, PlateObstacle, Steric};
use crate::sim::swimmer::{Pose, Swimmer};

fn shapes(sw: &Swimmer, lanes: usize) -> Vec<(Pose, Vec<f64>, Vec<f64>)> {
    (0..lanes)
        .map(|l| {
            let n = sw.shape_len();
            let theta: Vec<f64> = (0..n).map(|i| 0.3 * (0.7 * i as f64 + l as f64).sin()).collect();
            let theta = match sw.topology() {
                crate::sim::swimmer::Topology::Chain | crate::sim::swimmer::Topology::Star => theta,
                crate::sim::swimmer::Topology::Ring => sw.closed_shape_near(&theta).unwrap(),
            };
            let rates: Vec<f64> = (0..n).map(|i| (1.3 * i as f64 - l as f64).cos()).collect();
            let pose = Pose { x: 0.4 * l as f64, y: 0.1 * l as f64, heading: 0.5 - 0.3 * l as f64 };
            (pose, theta, rates)
        })
        .collect()
}

/// The lanes' assembled systems against each swimmer's scalar assembly, exactly.
fn assembly_is_bitwise<const W: usize>(make: &dyn Fn() -> Solver) {
    let sample = make();
    let sw = *sample.swimmer();
    let cases = shapes(&sw, W);
    let inputs: Vec<SolveInput> = cases
        .iter()
        .map(|(pose, theta, rates)| SolveInput { pose: *pose, theta, rates, flow: None, time: 0.0 })
        .collect();
    let mut solvers: Vec<Solver> = (0..W).map(|_| make()).collect();
    let mut lanes = LaneSolver::new(&solvers[0], LaneKind::Portable(W)).unwrap();
    for (i, (s, input)) in solvers.iter_mut().zip(&inputs).enumerate() {
        s.begin_solve(input).unwrap();
        lanes.images[i] = s.assemble_for_lanes(input);
        lanes.source.push(i);
    }
    lanes.width = W;
    let refs: Vec<&Solver> = solvers.iter().collect();
    assemble_lanes::<W>(&mut lanes, &refs);
    let n = sample.system_size();
    let system = lanes.work.system.view::<W>();
    for (l, input) in inputs.iter().enumerate() {
        let mut scalar = make();
        let (k, b) = scalar.assembled_system(input);
        for r in 0..n {
            for c in 0..n {
                assert_eq!(system[r * (n + 1) + c][l].to_bits(), k[r * n + c].to_bits(), "lane {l} entry ({r}, {c})");
            }
            assert_eq!(system[r * (n + 1) + n][l].to_bits(), b[r].to_bits(), "lane {l} right-hand side {r}");
        }
    }
}

#[test]
fn lane_assembly_is_the_scalar_assembly_bit_for_bit() {
    let cfg = DiscretizationConfig::default();
    let extension = crate::sim::swimmer::Extension { strain: 0.3, rate: 1.0 };
    let stretching =
        [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()].map(|s| s.with_extension(extension).unwrap());
    for sw in [Swimmer::chain(9).unwrap(), Swimmer::ring(20).unwrap()].into_iter().chain(stretching) {
        assembly_is_bitwise::<4>(&|| Solver::new(sw, &cfg, 0.8).unwrap());
        assembly_is_bitwise::<4>(&|| {
            Solver::new(sw, &cfg, 0.8)
                .unwrap()
                .with_medium(crate::sim::stokes::Medium::Brinkman { alpha: 3.0 })
                .unwrap()
        });
        assembly_is_bitwise::<8>(&|| {
            let plate = PlateObstacle {
                height: 4.0,
                half_length: 1e3,
                bump_amplitude: 0.2,
                bump_half_width: 1.0,
                thickness: 1.0,
                bump_period: 0.0,
            };
            Solver::new(sw, &cfg, 1.0)
                .unwrap()
                .with_wall(PlaneWall { y: -3.0 }, Some(Steric::default()))
                .unwrap()
                .with_obstacle(plate, Steric::default(), PlateHydrodynamics::TangentPlane)
                .unwrap()
        });
    }
}

/// A small deterministic generator for the matrices below.
fn next(state: &mut u64) -> f64 {
    *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

#[test]
fn lane_lu_solves_systems_that_need_pivoting_and_flags_singular_ones() {
    const W: usize = 4;
    for n in [1, 2, 5, 13, 85] {
        let s = n + 1;
        let mut state = n as u64;
        let mut a = vec![[0.0; W]; n * s];
        let mut dense: Vec<nalgebra::DMatrix<f64>> = Vec::new();
        let mut rhs: Vec<nalgebra::DVector<f64>> = Vec::new();
        for l in 0..W {
            let mut m = nalgebra::DMatrix::from_fn(n, n, |_, _| next(&mut state));
            if l == 1 && n > 1 {
                // A zero diagonal: elimination without pivoting would divide by zero.
                for i in 0..n {
                    m[(i, i)] = 0.0;
                }
            }
            let b = nalgebra::DVector::from_fn(n, |_, _| next(&mut state));
            for r in 0..n {
                for c in 0..n {
                    a[r * s + c][l] = m[(r, c)];
                }
                a[r * s + n][l] = b[r];
            }
            dense.push(m);
            rhs.push(b);
        }
        if n > 1 {
            // Lane 3 singular: two equal rows.
            for c in 0..s {
                a[s + c][3] = a[c][3];
            }
        }
        let pivots = lu::solve_in_place::<W>(&mut a, n);
        for l in 0..W {
            if l == 3 && n > 1 {
                assert!(pivots[l] < 1e-14, "n = {n}: the singular lane's pivot is {}", pivots[l]);
                continue;
            }
            let x = dense[l].clone().lu().solve(&rhs[l]).unwrap();
            let err = (0..n).map(|i| (a[i * s + n][l] - x[i]).abs()).fold(0.0, f64::max);
            let scale = x.amax().max(1.0);
            assert!(err < 1e-9 * scale, "n = {n}, lane {l}: error {err:e} (pivot {})", pivots[l]);
        }
    }
}
