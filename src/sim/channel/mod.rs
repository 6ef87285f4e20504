//! The chemical field in the constriction channel, solved on a grid by the project itself.
//!
//! # Problem
//! Lengths in units of the swimmer length `L`. One wall is the infinite plane `y = 0`; the other
//! is a plate spanning `|x| <= X`, `|z| <= Zp` whose lower surface is
//! `y = l(x) = H - (a + b cos(pi x / w))` for `|x| <= w` and `H` elsewhere, with `a = b =
//! (H - d) / 2` so that the gap over the floor at `x = 0` is `d` (the defaults, the chain's
//! constriction [`ChannelGeometry::chain`]: `H = 2`, `X = 7`, `Zp = 1`, `w = 1`, `a = b = 0.85`,
//! `d = 0.3`; the ring's [`ChannelGeometry::ring`]: `a = b = 0.75`, `d = 0.5`). The plate
//! is a solid no-flux body from `l(x)` up to `H + t` (`t` the thickness): the bump is filled,
//! the top is flat. Point sources of strength `Q` sit in the swimmers' plane `z = 0`. The
//! concentration solves the 3D Laplace equation outside the sources with `dC/dn = 0` on the
//! floor and on every face of the plate and `C -> 0` far away.
//!
//! # Method
//! `C = G + w` with `G = sum Q / (4 pi |r - r_s|) + Q / (4 pi |r - r_s'|)`, the sources and
//! their mirror images `r_s'` about `y = 0` (exact, and already without flux through the
//! floor). The correction `w` is smooth: harmonic in the fluid, `dw/dy = 0` on `y = 0`,
//! `dw/dn = -dG/dn` on the plate, `w -> 0` far away. It is solved by finite volumes on a graded
//! Cartesian grid over `y >= 0`, `z >= 0` (both symmetry planes are grid faces with zero flux;
//! the sources lie in `z = 0`, so `w` is even in `z`):
//! - spacing [`GridSettings::tip_spacing`] around the bump's tip, [`GridSettings::gap_spacing`]
//!   in `x` over the bump region and in `y` from the floor up to the plate's top,
//!   [`GridSettings::spacing`] elsewhere inside the box that holds the plate plus
//!   [`GridSettings::fine_margin`], then cells growing geometrically (ratio
//!   [`GridSettings::growth`]) out to [`GridSettings::box_margin`] beyond the plate; the planes
//!   `y = H`, `y = H + t`, `x = +-X` and `z = Zp` are grid faces;
//! - the plate is an embedded boundary (cut cells): every face carries its exact open fraction
//!   (aperture) and each cell the exact flux of `-dG/dn` through the pieces of the plate's
//!   surface inside it (Gauss quadrature, subdivided near a source; the `z` flux through the
//!   plate's sides is integrated in `y` in closed form). Fluxes are two-point
//!   `aperture * area * (w_nb - w) / distance`. Cells with less than 1e-4 of their volume in
//!   the fluid are dropped;
//! - on the box, `w = 0` ([`FarField::Dirichlet`]) or the dipole decay condition
//!   `dw/dn = -2 (n . r) w / |r|^2` ([`FarField::Decay`], the default; `w` has no monopole, the
//!   plate's net flux of `dG/dn` being zero);
//! - the symmetric positive definite system is solved by preconditioned conjugate gradients
//!   (Jacobi or incomplete Cholesky IC(0)), the matrix-vector product on rayon's pool; a solve
//!   that misses [`GridSettings::tolerance`] within [`GridSettings::max_iterations`] returns
//!   [`Error::SolveFailed`].
//!
//! # Evaluation at `z = 0`
//! `w(x, y, 0)` comes from the first two cell layers by the even fit `w = w0 + c z^2`. On the
//! `(x, y)` nodes of that slice a bicubic Hermite interpolant, with node derivatives from
//! three-point (non-uniform) differences, gives `w` and its gradient: `C1` everywhere, third
//! order in the value and second in the gradient where the field is smooth. Rows are mirrored
//! about `y = 0`, so `dC/dy = 0` on the floor exactly. Nodes inside the plate (and cut cells
//! whose centre lies inside it) get values extrapolated from the fluid by a weighted
//! least-squares cubic that also fits the Neumann condition `dw/dn = -dG/dn` along the plate's
//! outline, separately for the side below the plate's mid-plane `y = H + t / 2` and the side
//! above it, so a thin plate does not mix the two sides. Near the
//! plate's ends (within about three cells of `x = +-X`) the two sides meet at `y = H + t / 2`
//! with a small jump; the rim's edges are singular anyway. `w` is taken as 0 outside the
//! nodes (the box is far). `G` is evaluated exactly (the direct term capped at
//! [`CORE_RADIUS`] like [`PointSources`]).
//!
//! # Accuracy (tests/channel.rs)
//! The default grid (470 000 cells) solves in about 4 s on two busy cores. Against a grid with
//! spacings x 0.7, `C` in the channel differs by about 0.1-0.2%; the normal derivative of the
//! interpolated `C` on the plate's lower surface is within 1.2% of the largest `|dG/dn|` there
//! (worst at the bump's tip). The cut cells (first order in the cells they cut) and the
//! plate's rims (edge singularities) make the global order about 1.3; where the plate is
//! grid-aligned the wall flux converges at order about 2. With the decay condition the box
//! 10 beyond the plate changes `C` by 6e-5 (relative) against a box 40 beyond it.
//!
//! # Stages
//! `geometry` holds the walls and the exact pieces of the plate in a cell, `settings` the
//! `channel.*` settings; `grid` builds the graded axes and the cut cells, `flux` the plate's
//! flux of `dG/dn` per cell (the right-hand side), `operator` the finite-volume matrix and its
//! preconditioners, `pcg` the conjugate gradients; `ghost` fills the slice's nodes inside the
//! plate and `interpolate` interpolates the slice.

mod flux;
mod geometry;
mod ghost;
mod grid;
mod interpolate;
mod operator;
mod pcg;
mod quadrature;
mod settings;

pub use geometry::ChannelGeometry;
pub use settings::{ChannelSettings, FarField, GridSettings, Preconditioner};

use crate::error::{Error, Result, invalid};
use crate::sim::field::{CORE_RADIUS, ChemicalField, PointSources, SourcePath};
use flux::{Charges, boundary_flux};
use ghost::{Sample, fill_side, surface_samples};
use grid::{Cut2d, build_axes};
use interpolate::Interp;
use operator::Operator;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::time::Instant;

/// What the solve did.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SolveStats {
    /// Cells along `x`, `y` (from the floor, or the box's bottom without it) and `z` (from 0).
    pub shape: [usize; 3],
    /// All cells.
    pub cells: usize,
    /// Cells with unknowns (in the fluid).
    pub active_cells: usize,
    /// Cells cut by the plate's surface.
    pub cut_cells: usize,
    /// Conjugate-gradient iterations.
    pub iterations: usize,
    /// Final relative residual `|b - A w| / |b|`.
    pub residual: f64,
    /// Seconds spent building the grid, the cut cells and the system.
    pub assembly_seconds: f64,
    /// Seconds spent in the conjugate gradients.
    pub solve_seconds: f64,
    /// Seconds from start to a ready field (interpolation tables included).
    pub total_seconds: f64,
    /// Largest `|w|` at the `z = 0` slice's fluid nodes.
    pub max_correction: f64,
}

/// The concentration in the channel: exact sources plus mirror images in the floor, plus the
/// grid-solved correction `w` for the plate, interpolated in the plane `z = 0`.
#[derive(Debug, Clone)]
pub struct ChannelField {
    settings: ChannelSettings,
    sources: Vec<(f64, [f64; 2])>,
    below: Option<Interp>,
    above: Option<Interp>,
    stats: SolveStats,
}

impl ChannelField {
    /// Solves for the field of the (static) `sources` in the channel.
    pub fn solve(settings: &ChannelSettings, sources: &PointSources) -> Result<Self> {
        let start = Instant::now();
        settings.validate()?;
        sources.validate()?;
        let g = &settings.geometry;
        if g.bump_period > 0.0 {
            return Err(invalid(
                "channel.geometry.bump_period",
                g.bump_period,
                "a corrugated channel has no solved field (for a skill's scenario, without sources)",
            ));
        }
        let gs = &settings.grid;
        let mut list = Vec::with_capacity(sources.sources.len());
        for s in &sources.sources {
            let SourcePath::Static { x, y } = s.path else {
                return Err(invalid(
                    "source.path",
                    format!("{:?}", s.path),
                    "the channel field is solved for static sources only",
                ));
            };
            if g.floor && y <= 0.0 {
                return Err(invalid("source.y", y, "must be above the floor y = 0"));
            }
            if g.in_plate(x, y) {
                return Err(invalid("source.path", format!("(x, y) = ({x}, {y})"), "lies inside the plate"));
            }
            list.push((s.strength, [x, y]));
        }
        let mut charges = Charges { list: Vec::new() };
        for &(q, [x, y]) in &list {
            charges.list.push((q / (4.0 * PI), [x, y, 0.0]));
            if g.floor {
                charges.list.push((q / (4.0 * PI), [x, -y, 0.0]));
            }
        }

        let (xa, ya, za) = build_axes(settings)?;
        let (nx, ny, nz) = (xa.len(), ya.len(), za.len());
        let cells = nx.saturating_mul(ny).saturating_mul(nz);
        if cells > gs.max_cells {
            return Err(invalid(
                "channel.grid.max_cells",
                gs.max_cells,
                format!(
                    "the grid {nx} x {ny} x {nz} has {cells} cells; coarsen channel.grid.spacing or raise the limit"
                ),
            ));
        }
        let mut stats = SolveStats { shape: [nx, ny, nz], cells, ..SolveStats::default() };
        if !g.plate || charges.list.is_empty() {
            stats.active_cells = cells;
            stats.total_seconds = start.elapsed().as_secs_f64();
            return Ok(Self { settings: settings.clone(), sources: list, below: None, above: None, stats });
        }

        // Cut cells: the plate's cross-section is the same in every layer of its span.
        let ks = za
            .find_face(g.half_width)
            .ok_or_else(|| Error::SolveFailed("channel grid: the plate's side z = Zp is not a grid face".into()))?;
        let cut = Cut2d::new(g, &xa, &ya);
        for &(_, [x, y]) in &list {
            let i = xa.faces.partition_point(|f| *f <= x).saturating_sub(1).min(nx - 1);
            let j = ya.faces.partition_point(|f| *f <= y).saturating_sub(1).min(ny - 1);
            let near = (i.saturating_sub(1)..=(i + 1).min(nx - 1))
                .any(|i| (j.saturating_sub(1)..=(j + 1).min(ny - 1)).any(|j| cut.frac[i * ny + j] < 1.0));
            if near {
                return Err(invalid(
                    "source",
                    format!("({x}, {y})"),
                    "lies within one grid cell of the plate; move it or refine channel.grid",
                ));
            }
        }
        stats.cut_cells = cut.frac.iter().filter(|&&f| f > 0.0 && f < 1.0).count() * ks;
        let op = Operator::assemble(g, gs, &xa, &ya, &za, ks, &cut);
        stats.active_cells = op.active.iter().filter(|&&a| a).count();
        let flux = boundary_flux(g, &charges, &xa, &ya, &za, ks);
        let rhs: Vec<f64> = flux.iter().zip(&op.active).map(|(b, &a)| if a { -b } else { 0.0 }).collect();
        stats.assembly_seconds = start.elapsed().as_secs_f64();

        let t = Instant::now();
        let (w, iterations, residual) = op.solve(&rhs, gs)?;
        stats.solve_seconds = t.elapsed().as_secs_f64();
        stats.iterations = iterations;
        stats.residual = residual;

        // The z = 0 slice from the first two layers (w even in z).
        let (c0, c1) = (za.centers[0], za.centers[1]);
        let (e0, e1) = (c1 * c1 / (c1 * c1 - c0 * c0), -c0 * c0 / (c1 * c1 - c0 * c0));
        let mut slice = vec![0.0; nx * ny];
        let mut reliable = vec![false; nx * ny];
        let mut below = vec![false; nx * ny];
        let mid = g.height + 0.5 * g.thickness;
        for i in 0..nx {
            for j in 0..ny {
                let c = (i * ny + j) * nz;
                slice[i * ny + j] = e0 * w[c] + e1 * w[c + 1];
                reliable[i * ny + j] = op.active[c] && op.active[c + 1] && !g.in_plate(xa.centers[i], ya.centers[j]);
                below[i * ny + j] = ya.centers[j] < mid;
            }
        }
        stats.max_correction =
            slice.iter().zip(&reliable).filter(|(_, r)| **r).map(|(v, _)| v.abs()).fold(0.0, f64::max);
        let mirror = if g.floor { 3.min(ny) } else { 0 };
        let samples = surface_samples(g, &charges, 0.5 * gs.tip_spacing.min(gs.gap_spacing));
        let (lo, hi): (Vec<Sample>, Vec<Sample>) = samples.into_iter().partition(|s| s.p[1] < mid);
        let lower = fill_side(&xa.centers, &ya.centers, &slice, &reliable, &below, true, &lo);
        let upper = fill_side(&xa.centers, &ya.centers, &slice, &reliable, &below, false, &hi);
        let below = Some(Interp::new(&xa.centers, &ya.centers, &lower, mirror));
        let above = Some(Interp::new(&xa.centers, &ya.centers, &upper, mirror));
        stats.total_seconds = start.elapsed().as_secs_f64();
        Ok(Self { settings: settings.clone(), sources: list, below, above, stats })
    }

    /// The settings it was solved with.
    pub fn settings(&self) -> &ChannelSettings {
        &self.settings
    }

    /// What the solve did (grid, iterations, residual, times).
    pub fn stats(&self) -> &SolveStats {
        &self.stats
    }

    /// The exact part `G` (sources plus their mirror images in the floor) and its gradient at
    /// `(x, y, 0)`.
    pub fn images(&self, p: [f64; 2]) -> (f64, [f64; 2]) {
        let mut c = 0.0;
        let mut gr = [0.0; 2];
        for &(q, s) in &self.sources {
            let mut add = |sy: f64, cap: f64| {
                let d = [p[0] - s[0], p[1] - sy];
                let r = (d[0] * d[0] + d[1] * d[1]).sqrt().max(cap);
                c += q / (4.0 * PI * r);
                let k = -q / (4.0 * PI * r * r * r);
                gr[0] += k * d[0];
                gr[1] += k * d[1];
            };
            add(s[1], CORE_RADIUS);
            if self.settings.geometry.floor {
                add(-s[1], CORE_RADIUS);
            }
        }
        (c, gr)
    }

    /// The grid-solved correction `w` and its gradient at `(x, y, 0)`.
    pub fn correction(&self, p: [f64; 2]) -> (f64, [f64; 2]) {
        let g = &self.settings.geometry;
        let (y, sign) = if g.floor && p[1] < 0.0 { (-p[1], -1.0) } else { (p[1], 1.0) };
        let side = if y < g.height + 0.5 * g.thickness { &self.below } else { &self.above };
        match side {
            Some(it) => {
                let (v, gx, gy) = it.eval(p[0], y);
                (v, [gx, sign * gy])
            }
            None => (0.0, [0.0, 0.0]),
        }
    }
}

impl ChemicalField for ChannelField {
    fn concentration(&self, x: [f64; 2], _t: f64) -> f64 {
        self.images(x).0 + self.correction(x).0
    }

    fn gradient(&self, x: [f64; 2], _t: f64) -> [f64; 2] {
        let (_, a) = self.images(x);
        let (_, b) = self.correction(x);
        [a[0] + b[0], a[1] + b[1]]
    }

    /// The first source is the target.
    fn target(&self, _t: f64) -> Option<[f64; 2]> {
        self.sources.first().map(|s| s.1)
    }
}
