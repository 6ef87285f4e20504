//! The solves of several swimmers at once, one swimmer per SIMD lane: the no-slip and balance
//! rows and the LU of `W` systems side by side (`W = 4` with AVX2, `8` with AVX-512, f64).
//!
//! One 85 x 85 LU cannot fill a core's vector units; `W` of them, stored `[row][column][lane]`,
//! can: every operation of the elimination is the same in all lanes, on lane vectors. The
//! algorithm is the scalar path's (the same kernel values, bit for bit, and Gaussian elimination
//! with partial pivoting, each lane choosing its own pivot rows), so the two agree to round-off.
//! What is cheap and differs per swimmer (placing the body, the contact check, the right-hand
//! side with the ambient flow and the external load, the image planes' blocks, reading forces
//! and pressures off the solution) stays with each swimmer's own [`Solver`]; the lanes do the
//! kernel rows and the factorization, which are `O(M nq)` and `O(n^3)`.
//!
//! The kernels are generic over `W` and compiled once per instruction set
//! (`#[target_feature]`), chosen at run time by CPU feature detection ([`LaneKind::detect`]).

// The kernels index several arrays by one lane or tile index; iterators would hide that.
#![allow(clippy::needless_range_loop)]

mod lu;
mod rows;

use super::{RigidMotion, SolveInput, SolveMode, Solver};
use crate::error::{Error, Result};
use crate::sim::stokes::medium::Medium;

/// Which lane kernel a [`LaneSolver`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LaneKind {
    /// x86-64 with AVX2 and FMA: 4 lanes of f64 in 256-bit registers.
    Avx2,
    /// x86-64 with AVX-512F: 8 lanes of f64 in 512-bit registers.
    Avx512,
    /// The same kernels compiled for the baseline instruction set, 4 or 8 lanes (for other
    /// CPUs and for testing either width anywhere; slower, as fused multiply-adds then go
    /// through the library).
    Portable(usize),
}

impl LaneKind {
    /// The widest kind this CPU supports, or `None` when it has neither AVX2 with FMA nor
    /// AVX-512 (the scalar path is then faster than the portable lanes).
    pub fn detect() -> Option<Self> {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("fma") {
                return Some(Self::Avx512);
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                return Some(Self::Avx2);
            }
        }
        None
    }

    /// Whether this CPU runs this kind.
    pub fn supported(self) -> bool {
        match self {
            Self::Portable(w) => w == 4 || w == 8,
            #[cfg(target_arch = "x86_64")]
            Self::Avx2 => std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            Self::Avx512 => {
                std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// Swimmers per solve.
    pub fn lanes(self) -> usize {
        match self {
            Self::Avx2 => 4,
            Self::Avx512 => 8,
            Self::Portable(w) => w,
        }
    }

    /// A short name for reports (`avx2x4`, `avx512x8`, `portablex4`).
    pub fn name(self) -> String {
        match self {
            Self::Avx2 => "avx2x4".into(),
            Self::Avx512 => "avx512x8".into(),
            Self::Portable(w) => format!("portablex{w}"),
        }
    }
}

/// 64 bytes of f64, aligned to 64: the storage unit of the lane buffers, so that every lane
/// vector starts on its natural boundary (a buffer 16 bytes off loses most of the gain).
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C, align(64))]
struct Block([f64; 8]);

/// A buffer of lane vectors `[f64; W]`.
struct LaneBuf {
    blocks: Vec<Block>,
}

impl LaneBuf {
    /// Room for `len` lane vectors of `w` lanes.
    fn new(len: usize, w: usize) -> Self {
        Self { blocks: vec![Block([0.0; 8]); (len * w).div_ceil(8)] }
    }

    fn view<const W: usize>(&mut self) -> &mut [[f64; W]] {
        bytemuck::cast_slice_mut(&mut self.blocks)
    }
}

/// Sizes and the discretization's sums shared by all lanes (one body plan).
pub(super) struct LaneShape<'a> {
    /// Force points.
    pub(super) m: usize,
    /// Quadrature points.
    pub(super) nq: usize,
    /// `eps^2`.
    pub(super) e2: f64,
    /// `1 / mu`.
    pub(super) inv_mu: f64,
    /// The medium (the kernel of the no-slip rows).
    pub(super) medium: Medium,
    pub(super) member_start: &'a [usize],
    pub(super) members: &'a [(usize, f64)],
    pub(super) owner_start: &'a [usize],
    pub(super) owners: &'a [(usize, f64)],
}

/// The lane buffers of one solve.
struct LaneWork {
    /// The augmented systems, `n` rows of `n + 1` lane vectors (the right-hand side last).
    system: LaneBuf,
    /// One row of kernel values: `xx, xy, yy`, `nq` lane vectors each.
    kernel: LaneBuf,
    /// With extensible links, each lane's own quadrature weights (they stretch with the
    /// links): the members' then the owners'.
    weights: LaneBuf,
    /// The force points' `x` then `y` (`m` each), then the quadrature points' (`nq` each).
    points: LaneBuf,
}

/// Solves the systems of up to [`Self::lanes`] swimmers of one body plan at once (see the
/// module doc).
pub struct LaneSolver {
    kind: LaneKind,
    medium: Medium,
    m: usize,
    nq: usize,
    work: LaneWork,
    /// Which swimmer each lane holds in the current solve (lanes past the swimmers whose solve
    /// reached the lanes repeat the first of them).
    source: Vec<usize>,
    /// Lanes of the current solve: the narrowest power of two up to [`Self::lanes`] that holds
    /// its swimmers.
    width: usize,
    /// Which lanes carry image planes' blocks.
    images: Vec<bool>,
}

impl LaneSolver {
    /// Lane solves for swimmers of `solver`'s body plan and discretization, with the lane kernel
    /// `kind`; an error when this CPU does not run it.
    pub fn new(solver: &Solver, kind: LaneKind) -> Result<Self> {
        if !kind.supported() {
            return Err(crate::error::invalid("lane kernel", kind.name(), "is not supported by this CPU"));
        }
        let w = kind.lanes();
        let (m, nq) = (solver.disc.force.len(), solver.disc.quad.len());
        let n = 2 * m + 3;
        Ok(Self {
            kind,
            medium: solver.medium,
            m,
            nq,
            work: LaneWork {
                system: LaneBuf::new(n * (n + 1), w),
                kernel: LaneBuf::new(3 * nq, w),
                weights: LaneBuf::new(
                    if solver.swimmer.extension().is_some() {
                        solver.disc.members.len() + solver.disc.owners.len()
                    } else {
                        0
                    },
                    w,
                ),
                points: LaneBuf::new(2 * (m + nq), w),
            },
            source: Vec::with_capacity(w),
            width: w,
            images: vec![false; w],
        })
    }

    /// Swimmers per solve.
    pub fn lanes(&self) -> usize {
        self.kind.lanes()
    }

    /// The lane kernel.
    pub fn kind(&self) -> LaneKind {
        self.kind
    }

    /// Whether `solver` can be solved in lanes: the direct solve without hard contact (hard
    /// contact needs further solves with each swimmer's own factors), same discretization and
    /// medium.
    pub fn accepts(&self, solver: &Solver) -> bool {
        Self::solves(solver)
            && solver.disc.force.len() == self.m
            && solver.disc.quad.len() == self.nq
            && solver.medium == self.medium
    }

    /// Whether `solver`'s settings can be solved in lanes at all: the direct solve without hard
    /// contact.
    pub fn solves(solver: &Solver) -> bool {
        matches!(solver.mode, SolveMode::Fast) && solver.hard_contact.rule.is_none()
    }

    /// What [`Solver::solve_motion`] gives, for up to [`Self::lanes`] swimmers at once:
    /// swimmer `i`'s rigid motion (lab frame) for `inputs[i]` with `solvers[i]`, or its error (a
    /// vertex in contact, a singular or non-finite solve). Each solver then holds its own
    /// forces for [`Solver::vertex_pressures`]. All solvers must share the body plan and
    /// discretization this lane solver was made for ([`Self::accepts`]).
    pub fn solve_motions(&mut self, solvers: &mut [&mut Solver], inputs: &[SolveInput]) -> Vec<Result<RigidMotion>> {
        let w = self.lanes();
        assert!(solvers.len() == inputs.len() && solvers.len() <= w, "at most {w} swimmers per lane solve");
        let mut results: Vec<Result<RigidMotion>> = Vec::with_capacity(solvers.len());
        for (solver, input) in solvers.iter_mut().zip(inputs) {
            results.push(if self.accepts(solver) {
                solver.begin_solve(input).map(|()| RigidMotion::default())
            } else {
                Err(Error::SolveFailed(
                    "a lane solve needs the direct solve without hard contact, in the lanes' medium".into(),
                ))
            });
        }
        // The healthy swimmers fill the first lanes of the narrowest width that holds them; the
        // lanes past them repeat the first. Each lane's arithmetic is the same at any width, so
        // a swimmer's result does not depend on how many share its solve.
        let healthy: Vec<usize> = (0..solvers.len()).filter(|&i| results[i].is_ok()).collect();
        let Some(&first) = healthy.first() else { return results };
        self.width = (0..).map(|k| 1 << k).find(|&w| w >= healthy.len()).expect("a power of two").min(w);
        self.source.clear();
        self.source.extend(&healthy);
        self.source.resize(self.width, first);
        for &i in &healthy {
            self.images[i] = solvers[i].assemble_for_lanes(&inputs[i]);
        }
        let shared: Vec<&Solver> = solvers.iter().map(|s| &**s).collect();
        let pivots = self.run(&shared);
        let n = 2 * self.m + 3;
        for (lane, &i) in healthy.iter().enumerate() {
            if !(pivots[lane] > 0.0 && pivots[lane].is_finite()) {
                results[i] =
                    Err(Error::SolveFailed(format!("the Stokeslet matrix is singular (pivot {:e})", pivots[lane])));
                continue;
            }
            self.read_solution(lane, &mut solvers[i].system.rhs[..n]);
            results[i] = solvers[i].end_solve(&inputs[i]);
        }
        results
    }

    /// Assembles, factors and solves the lanes of the current width; returns each lane's
    /// smallest pivot.
    fn run(&mut self, solvers: &[&Solver]) -> Vec<f64> {
        match (self.kind, self.width) {
            #[cfg(target_arch = "x86_64")]
            // SAFETY (this arm and the next seven): `new` admits these kinds only where the CPU
            // has their features.
            (LaneKind::Avx2, 1) => unsafe { run_avx2::<1>(self, solvers) }.to_vec(),
            #[cfg(target_arch = "x86_64")]
            (LaneKind::Avx2, 2) => unsafe { run_avx2::<2>(self, solvers) }.to_vec(),
            #[cfg(target_arch = "x86_64")]
            (LaneKind::Avx2, _) => unsafe { run_avx2::<4>(self, solvers) }.to_vec(),
            #[cfg(target_arch = "x86_64")]
            (LaneKind::Avx512, 1) => unsafe { run_avx512::<1>(self, solvers) }.to_vec(),
            #[cfg(target_arch = "x86_64")]
            (LaneKind::Avx512, 2) => unsafe { run_avx512::<2>(self, solvers) }.to_vec(),
            #[cfg(target_arch = "x86_64")]
            (LaneKind::Avx512, 4) => unsafe { run_avx512::<4>(self, solvers) }.to_vec(),
            #[cfg(target_arch = "x86_64")]
            (LaneKind::Avx512, _) => unsafe { run_avx512::<8>(self, solvers) }.to_vec(),
            (_, 1) => run_lanes::<1>(self, solvers).to_vec(),
            (_, 2) => run_lanes::<2>(self, solvers).to_vec(),
            (_, 4) => run_lanes::<4>(self, solvers).to_vec(),
            _ => run_lanes::<8>(self, solvers).to_vec(),
        }
    }

    /// Copies lane `lane`'s solution into `out` (length `n`).
    fn read_solution(&mut self, lane: usize, out: &mut [f64]) {
        let n = out.len();
        let w = self.width;
        let flat: &[f64] = bytemuck::cast_slice(&self.work.system.blocks);
        for (i, o) in out.iter_mut().enumerate() {
            *o = flat[(i * (n + 1) + n) * w + lane];
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn run_avx2<const W: usize>(lanes: &mut LaneSolver, solvers: &[&Solver]) -> [f64; W] {
    run_lanes::<W>(lanes, solvers)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn run_avx512<const W: usize>(lanes: &mut LaneSolver, solvers: &[&Solver]) -> [f64; W] {
    run_lanes::<W>(lanes, solvers)
}

/// Assembles the lanes' systems and solves them; each lane's smallest pivot. Inlined into each
/// instruction set's entry point.
#[inline(always)]
fn run_lanes<const W: usize>(lanes: &mut LaneSolver, solvers: &[&Solver]) -> [f64; W] {
    let n = 2 * lanes.m + 3;
    assemble_lanes::<W>(lanes, solvers);
    lu::solve_in_place::<W>(&mut lanes.work.system.view::<W>()[..n * (n + 1)], n)
}

/// Gathers the lanes' points and fills their augmented systems (`n` rows of `n + 1`).
#[inline(always)]
fn assemble_lanes<const W: usize>(lanes: &mut LaneSolver, solvers: &[&Solver]) {
    let (m, nq) = (lanes.m, lanes.nq);
    let n = 2 * m + 3;
    let src = &lanes.source;
    let disc = &solvers[src[0]].disc;
    let shape = LaneShape {
        m,
        nq,
        e2: disc.eps * disc.eps,
        inv_mu: 1.0 / solvers[src[0]].mu,
        medium: lanes.medium,
        member_start: &disc.member_start,
        members: &disc.members,
        owner_start: &disc.owner_start,
        owners: &disc.owners,
    };
    let points = lanes.work.points.view::<W>();
    for (l, &i) in src.iter().enumerate() {
        let g = &solvers[i].geometry;
        for (j, x) in g.xf.iter().enumerate() {
            points[j][l] = x[0];
            points[m + j][l] = x[1];
        }
        for (q, x) in g.xq.iter().enumerate() {
            points[2 * m + q][l] = x[0];
            points[2 * m + nq + q][l] = x[1];
        }
    }
    // Stretching links: each lane's weights, as its own solver scaled them when it placed the
    // body (the same values, so the same bits as its scalar assembly).
    let stretched = solvers[src[0]].swimmer.extension().is_some();
    let weights = lanes.work.weights.view::<W>();
    if stretched {
        let nm = disc.members.len();
        for (l, &i) in src.iter().enumerate() {
            let own = &solvers[i].disc;
            for (k, &(_, w)) in own.members.iter().enumerate() {
                weights[k][l] = w;
            }
            for (k, &(_, w)) in own.owners.iter().enumerate() {
                weights[nm + k][l] = w;
            }
        }
    }
    let lane_weights = stretched.then(|| weights.split_at(disc.members.len()));
    let system = lanes.work.system.view::<W>();
    rows::assemble::<W>(&shape, lane_weights, points, lanes.work.kernel.view::<W>(), system);
    let s = n + 1;
    for (l, &i) in src.iter().enumerate() {
        let own = &solvers[i].system;
        if lanes.images[i] {
            for r in 0..2 * m {
                for c in 0..2 * m {
                    system[r * s + c][l] += own.matrix[r * n + c];
                }
            }
        }
        for r in 0..n {
            system[r * s + n][l] = own.rhs[r];
        }
    }
}

#[cfg(test)]
mod tests;
