//! The chemical field in the constriction channel (issue 7; MODEL.md, "Chemical field and
//! ambient flow" and the constriction paragraph), solved by the project itself.
//!
//! # Problem
//! Lengths in units of the swimmer length `L`. One wall is the infinite plane `y = 0`; the other
//! is a plate spanning `|x| <= X`, `|z| <= Zp` whose lower surface is
//! `y = l(x) = H - (a + b cos(pi x / w))` for `|x| <= w` and `H` elsewhere, with `a = b =
//! (H - d) / 2` so that the gap over the floor at `x = 0` is `d` (MODEL.md: `H = 2`, `X = 7`,
//! `Zp = 1`, `w = 1`; chain `a = b = 0.85`, `d = 0.3`; ring `a = b = 0.75`, `d = 0.5`). The plate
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

use crate::error::{Error, Result, invalid};
use crate::sim::field::{CORE_RADIUS, ChemicalField, PointSources, SourcePath};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::time::Instant;

/// The channel's walls (MODEL.md's constriction; lengths in units of `L`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ChannelGeometry {
    /// `H`: height of the plate's flat lower surface above the floor (2).
    pub height: f64,
    /// `X`: the plate spans `|x| <= X` (7).
    pub half_length: f64,
    /// `Zp`: the plate spans `|z| <= Zp` (1).
    pub half_width: f64,
    /// `d`: the narrowest gap, between the floor and the bump's tip at `x = 0`; the bump's
    /// coefficients are `a = b = (H - d) / 2` (0.3, the chain's; the ring's is 0.5).
    pub gap: f64,
    /// `w`: the bump spans `|x| <= w`, lower surface `H - a - b cos(pi x / w)` (1).
    pub bump_half_width: f64,
    /// `t`: the plate is solid from its lower surface up to `y = H + t` (0.1).
    pub thickness: f64,
    /// Whether the plane wall `y = 0` is there (true); without it the domain is all of space
    /// around the plate (a test of the grid solver).
    pub floor: bool,
    /// Whether the plate is there (true); without it the field is the method of images for the
    /// floor alone.
    pub plate: bool,
}

impl Default for ChannelGeometry {
    fn default() -> Self {
        Self::chain()
    }
}

impl ChannelGeometry {
    /// The chain's constriction: gap 0.3 (`a = b = 0.85`).
    pub fn chain() -> Self {
        Self {
            height: 2.0,
            half_length: 7.0,
            half_width: 1.0,
            gap: 0.3,
            bump_half_width: 1.0,
            thickness: 0.1,
            floor: true,
            plate: true,
        }
    }

    /// The ring's constriction: gap 0.5 (`a = b = 0.75`).
    pub fn ring() -> Self {
        Self { gap: 0.5, ..Self::chain() }
    }

    /// `a = b = (H - d) / 2`.
    pub fn bump_amplitude(&self) -> f64 {
        0.5 * (self.height - self.gap)
    }

    /// `y` of the plate's lower surface above `x` (`H` beyond the bump, also beyond the plate).
    pub fn lower_surface(&self, x: f64) -> f64 {
        if x.abs() < self.bump_half_width {
            let a = self.bump_amplitude();
            self.height - a * (1.0 + (PI * x / self.bump_half_width).cos())
        } else {
            self.height
        }
    }

    /// `dl/dx` of [`Self::lower_surface`].
    pub fn lower_slope(&self, x: f64) -> f64 {
        if x.abs() < self.bump_half_width {
            let a = self.bump_amplitude();
            a * PI / self.bump_half_width * (PI * x / self.bump_half_width).sin()
        } else {
            0.0
        }
    }

    /// The plate as a steric obstacle for the swimmers' solver (`None` without a plate).
    pub fn obstacle(&self) -> Option<crate::sim::stokes::wall::PlateObstacle> {
        self.plate.then(|| crate::sim::stokes::wall::PlateObstacle {
            height: self.height,
            half_length: self.half_length,
            bump_amplitude: self.bump_amplitude(),
            bump_half_width: self.bump_half_width,
            thickness: self.thickness,
        })
    }

    /// `y` of the plate's top, `H + t`.
    pub fn top(&self) -> f64 {
        self.height + self.thickness
    }

    /// Whether `(x, y)` (at `|z| <= Zp`) lies in the plate, surface included.
    pub fn in_plate(&self, x: f64, y: f64) -> bool {
        self.plate && x.abs() <= self.half_length && y >= self.lower_surface(x) && y <= self.top()
    }

    /// Whether the point `(x, y, 0)` lies in the fluid (above the floor, outside the plate).
    pub fn in_fluid(&self, p: [f64; 2]) -> bool {
        (!self.floor || p[1] >= 0.0) && !self.in_plate(p[0], p[1])
    }

    /// Checks the values; errors name the key (`channel.geometry.*`).
    pub fn validate(&self) -> Result<()> {
        let positive = crate::error::check_positive;
        positive("channel.geometry.height", self.height)?;
        positive("channel.geometry.half_length", self.half_length)?;
        positive("channel.geometry.half_width", self.half_width)?;
        positive("channel.geometry.thickness", self.thickness)?;
        positive("channel.geometry.bump_half_width", self.bump_half_width)?;
        if !(self.gap.is_finite() && self.gap > 0.0 && self.gap <= self.height) {
            return Err(invalid(
                "channel.geometry.gap",
                self.gap,
                format!("must lie in (0, height = {}]: a gap <= 0 closes the channel", self.height),
            ));
        }
        if self.bump_half_width > self.half_length {
            return Err(invalid(
                "channel.geometry.bump_half_width",
                self.bump_half_width,
                format!("must not exceed half_length = {}", self.half_length),
            ));
        }
        Ok(())
    }

    /// `|x|` on the bump where the lower surface passes height `y` (0 below the tip, `w` at or
    /// above `H`).
    fn x_star(&self, y: f64) -> f64 {
        let a = self.bump_amplitude();
        if a <= 0.0 || y >= self.height {
            return self.bump_half_width;
        }
        let c = ((self.height - y) / a - 1.0).clamp(-1.0, 1.0);
        self.bump_half_width / PI * c.acos()
    }

    /// The interval of `|x|` (within the plate) where `y0 < l(x) <= y1`: the lower surface's
    /// part in the horizontal band.
    fn lower_band(&self, y0: f64, y1: f64) -> Option<(f64, f64)> {
        let tip = self.height - 2.0 * self.bump_amplitude();
        if y1 < tip || y0 >= self.height {
            return None;
        }
        let u0 = if y0 < tip { 0.0 } else { self.x_star(y0) };
        let u1 = if y1 >= self.height { self.half_length } else { self.x_star(y1) };
        if u1 > u0 { Some((u0, u1)) } else { None }
    }

    /// Where the lower surface's shape changes inside `[x0, x1]` (quadrature breakpoints).
    fn breakpoints(&self, y0: f64, y1: f64) -> Vec<f64> {
        let (w, xl) = (self.bump_half_width, self.half_length);
        let mut b = vec![0.0, w, -w, xl, -xl];
        for y in [y0, y1] {
            let s = self.x_star(y);
            b.push(s);
            b.push(-s);
        }
        b
    }

    /// Length of the plate's cross-section in `[y0, y1]` above `x`.
    fn body_length(&self, x: f64, y0: f64, y1: f64) -> f64 {
        if !self.plate || x.abs() > self.half_length {
            return 0.0;
        }
        (y1.min(self.top()) - y0.max(self.lower_surface(x))).max(0.0)
    }

    /// Area of the plate's cross-section inside the rectangle.
    fn body_area(&self, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
        let xl = self.half_length;
        let tip = self.height - 2.0 * self.bump_amplitude();
        if !self.plate || x1 <= -xl || x0 >= xl || y1 <= tip || y0 >= self.top() {
            return 0.0;
        }
        gauss_split(x0.max(-xl), x1.min(xl), &self.breakpoints(y0, y1), 1, |x| self.body_length(x, y0, y1))
    }

    /// Open (fluid) length of the `x`-face at `xf` over `[y0, y1]`.
    fn open_x(&self, xf: f64, y0: f64, y1: f64) -> f64 {
        (y1 - y0) - self.body_length(xf, y0, y1)
    }

    /// Open (fluid) length of the `y`-face at `yf` over `[x0, x1]`.
    fn open_y(&self, yf: f64, x0: f64, x1: f64) -> f64 {
        let tip = self.height - 2.0 * self.bump_amplitude();
        if !self.plate || yf > self.top() || yf < tip {
            return x1 - x0;
        }
        let u = if yf >= self.height { self.half_length } else { self.x_star(yf) };
        let blocked = (x1.min(u) - x0.max(-u)).max(0.0);
        (x1 - x0) - blocked
    }
}

/// The condition on the grid box's outer faces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FarField {
    /// `w = 0` on the box.
    Dirichlet,
    /// `dw/dn = -2 (n . r) w / |r|^2`, exact for a dipole centred on the plate (and its mirror).
    #[default]
    Decay,
}

/// The preconditioner of the conjugate gradients.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preconditioner {
    /// The inverse of the diagonal (parallel, more iterations).
    Jacobi,
    /// Incomplete Cholesky with no fill, IC(0) (sequential triangular solves, fewer iterations).
    #[default]
    IncompleteCholesky,
}

/// Resolution, box and solver settings (`channel.grid.*`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridSettings {
    /// Cell size along the channel (`x` outside the bump region), in `z` near the plate and in
    /// `y` above it (0.1).
    pub spacing: f64,
    /// Cell size in `x` over the bump region (`|x| <= w + fine_margin`) and in `y` from the floor
    /// to the plate's top (0.05).
    pub gap_spacing: f64,
    /// Cell size around the bump's tip: in `x` over `|x| <= 0.3 w` and in `y` from the floor up
    /// to `d + 0.3 (H - d)` (0.025; at most the gap). The tip's radius of curvature is
    /// `w^2 / (a pi^2)`, 0.12 for the chain's bump.
    pub tip_spacing: f64,
    /// How far beyond the plate (and the bump) the fine spacings reach (0.5).
    pub fine_margin: f64,
    /// Ratio of successive cell sizes outside the fine region (1.25).
    pub growth: f64,
    /// Distance from the plate to the box's outer faces (10).
    pub box_margin: f64,
    /// Condition on the box's faces (decay).
    pub far_field: FarField,
    /// Preconditioner (incomplete-cholesky).
    pub preconditioner: Preconditioner,
    /// Stop when `|b - A w| <= tolerance |b|` (1e-8).
    pub tolerance: f64,
    /// Most conjugate-gradient iterations (20000).
    pub max_iterations: usize,
    /// Refuse grids with more cells than this (20 000 000, about 1.3 GB of work arrays).
    pub max_cells: usize,
}

impl Default for GridSettings {
    fn default() -> Self {
        Self {
            spacing: 0.1,
            gap_spacing: 0.05,
            tip_spacing: 0.025,
            fine_margin: 0.5,
            growth: 1.25,
            box_margin: 10.0,
            far_field: FarField::Decay,
            preconditioner: Preconditioner::IncompleteCholesky,
            tolerance: 1e-8,
            max_iterations: 20_000,
            max_cells: 20_000_000,
        }
    }
}

impl GridSettings {
    /// The grid refined (`factor < 1`) or coarsened uniformly: both spacings times `factor` and
    /// the growth ratio raised to the power `factor`, so that the far-field cells scale too
    /// (refinement studies).
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            spacing: self.spacing * factor,
            gap_spacing: self.gap_spacing * factor,
            tip_spacing: self.tip_spacing * factor,
            growth: self.growth.powf(factor).min(2.0),
            ..self.clone()
        }
    }

    /// Checks the values; errors name the key (`channel.grid.*`).
    pub fn validate(&self) -> Result<()> {
        let positive = crate::error::check_positive;
        positive("channel.grid.spacing", self.spacing)?;
        positive("channel.grid.gap_spacing", self.gap_spacing)?;
        positive("channel.grid.tip_spacing", self.tip_spacing)?;
        if !(self.fine_margin.is_finite() && self.fine_margin >= 0.0) {
            return Err(invalid("channel.grid.fine_margin", self.fine_margin, "must be finite and not negative"));
        }
        if !(self.growth.is_finite() && (1.0..=2.0).contains(&self.growth)) {
            return Err(invalid("channel.grid.growth", self.growth, "must lie in [1, 2]"));
        }
        if !(self.box_margin.is_finite() && self.box_margin > self.fine_margin && self.box_margin <= 1e4) {
            return Err(invalid(
                "channel.grid.box_margin",
                self.box_margin,
                format!("must be finite, at most 1e4 and larger than fine_margin = {}", self.fine_margin),
            ));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0 && self.tolerance < 1.0) {
            return Err(invalid("channel.grid.tolerance", self.tolerance, "must lie in (0, 1)"));
        }
        if self.max_iterations == 0 {
            return Err(invalid("channel.grid.max_iterations", 0, "must be at least 1"));
        }
        if self.max_cells == 0 {
            return Err(invalid("channel.grid.max_cells", 0, "must be at least 1"));
        }
        Ok(())
    }
}

/// Everything the channel field needs (`channel.*`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ChannelSettings {
    /// The walls.
    pub geometry: ChannelGeometry,
    /// The grid and the solver.
    pub grid: GridSettings,
    /// How the swimmers' flow sees the plate (`channel.plate_hydrodynamics`): `tangent-plane`
    /// (default, the image system of its tangent plane nearest each swimmer) or `none`
    /// (contact only). Not used by the field.
    pub plate_hydrodynamics: crate::sim::stokes::wall::PlateHydrodynamics,
}

impl ChannelSettings {
    /// Checks both parts and their combination.
    pub fn validate(&self) -> Result<()> {
        self.geometry.validate()?;
        self.grid.validate()?;
        if self.geometry.plate && self.grid.tip_spacing > self.geometry.gap {
            return Err(invalid(
                "channel.grid.tip_spacing",
                self.grid.tip_spacing,
                format!("must not exceed the gap = {} (at least one cell across it)", self.geometry.gap),
            ));
        }
        Ok(())
    }
}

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
                return Err(invalid("source", format!("({x}, {y})"), "lies inside the plate"));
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
        let (w, iterations, residual) = pcg(&op, &rhs, gs)?;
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

// ---------------------------------------------------------------------------------------------
// Quadrature.

const GL_X: [f64; 5] =
    [-0.906_179_845_938_664, -0.538_469_310_105_683_1, 0.0, 0.538_469_310_105_683_1, 0.906_179_845_938_664];
const GL_W: [f64; 5] = [
    0.236_926_885_056_189_1,
    0.478_628_670_499_366_5,
    0.568_888_888_888_888_9,
    0.478_628_670_499_366_5,
    0.236_926_885_056_189_1,
];

/// Composite 5-point Gauss-Legendre over `[a, b]` with `n` equal pieces.
fn gauss(a: f64, b: f64, n: usize, mut f: impl FnMut(f64) -> f64) -> f64 {
    if b <= a {
        return 0.0;
    }
    let h = (b - a) / n as f64;
    let mut s = 0.0;
    for m in 0..n {
        let c = a + (m as f64 + 0.5) * h;
        for (x, w) in GL_X.iter().zip(&GL_W) {
            s += w * f(c + 0.5 * h * x);
        }
    }
    0.5 * h * s
}

/// [`gauss`] split at the `breaks` inside `(a, b)`.
fn gauss_split(a: f64, b: f64, breaks: &[f64], n: usize, mut f: impl FnMut(f64) -> f64) -> f64 {
    if b <= a {
        return 0.0;
    }
    let mut pts: Vec<f64> = breaks.iter().copied().filter(|&t| t > a && t < b).collect();
    pts.push(a);
    pts.push(b);
    pts.sort_by(f64::total_cmp);
    pts.windows(2).map(|p| gauss(p[0], p[1], n, &mut f)).sum()
}

/// Point charges `q = Q / (4 pi)` in 3D.
#[derive(Debug, Clone)]
struct Charges {
    list: Vec<(f64, [f64; 3])>,
}

impl Charges {
    fn grad(&self, p: [f64; 3]) -> [f64; 3] {
        let mut g = [0.0; 3];
        for &(q, s) in &self.list {
            let d = [p[0] - s[0], p[1] - s[1], p[2] - s[2]];
            let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            let k = -q / (r2 * r2.sqrt());
            g[0] += k * d[0];
            g[1] += k * d[1];
            g[2] += k * d[2];
        }
        g
    }

    fn distance(&self, p: [f64; 3]) -> f64 {
        self.list
            .iter()
            .map(|(_, s)| ((p[0] - s[0]).powi(2) + (p[1] - s[1]).powi(2) + (p[2] - s[2]).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min)
    }

    /// `int_ya^yb dG/dz (x, y, z) dy` in closed form.
    fn int_gz_dy(&self, x: f64, z: f64, ya: f64, yb: f64) -> f64 {
        let mut s = 0.0;
        for &(q, c) in &self.list {
            let dz = z - c[2];
            let rho2 = (x - c[0]).powi(2) + dz * dz;
            let f = |y: f64| {
                let u = y - c[1];
                u / (rho2 * (rho2 + u * u).sqrt())
            };
            s += -q * dz * (f(yb) - f(ya));
        }
        s
    }
}

/// Pieces per direction for a patch of size `size` centred at `c`: more near a source.
fn pieces(ch: &Charges, c: [f64; 3], size: f64) -> usize {
    let d = ch.distance(c) - 0.75 * size;
    ((2.0 * size / d.max(0.05 * size)).ceil() as usize).clamp(1, 16)
}

// ---------------------------------------------------------------------------------------------
// The grid.

#[derive(Debug, Clone)]
struct Axis {
    faces: Vec<f64>,
    centers: Vec<f64>,
}

impl Axis {
    fn new(faces: Vec<f64>) -> Self {
        let centers = faces.windows(2).map(|f| 0.5 * (f[0] + f[1])).collect();
        Self { faces, centers }
    }

    fn len(&self) -> usize {
        self.centers.len()
    }

    fn width(&self, i: usize) -> f64 {
        self.faces[i + 1] - self.faces[i]
    }

    fn find_face(&self, v: f64) -> Option<usize> {
        self.faces.iter().position(|f| (f - v).abs() <= 1e-12 * (1.0 + v.abs()))
    }
}

/// Faces after `from` up to `to`, sizes growing from `h` by `growth`.
fn stretch(from: f64, to: f64, h: f64, growth: f64, key: &str) -> Result<Vec<f64>> {
    let mut out = Vec::new();
    let (mut pos, mut h) = (from, h);
    if to <= from + 1e-12 {
        return Ok(out);
    }
    loop {
        h *= growth;
        if to - pos <= 1.5 * h {
            out.push(to);
            return Ok(out);
        }
        pos += h;
        out.push(pos);
        if out.len() > 1_000_000 {
            return Err(invalid(key, h, "the far-field grid would need more than 1e6 cells along one axis"));
        }
    }
}

/// Faces through the increasing `points` with `spacing[s]` in `[points[s], points[s + 1]]`,
/// stretched out to `lo` (when given) and `hi`.
fn build_faces(points: &[f64], spacing: &[(f64, &str)], lo: Option<f64>, hi: f64, growth: f64) -> Result<Vec<f64>> {
    let mut f = vec![points[0]];
    for s in 0..points.len() - 1 {
        let (a, b) = (points[s], points[s + 1]);
        if b - a <= 1e-12 {
            continue;
        }
        let (h, key) = spacing[s];
        let n = ((b - a) / h - 1e-9).ceil().max(1.0);
        if n > 1e6 {
            return Err(invalid(key, h, "needs more than 1e6 cells along one axis"));
        }
        let n = n as usize;
        for m in 1..n {
            f.push(a + (b - a) * m as f64 / n as f64);
        }
        f.push(b);
    }
    let last = f[f.len() - 1] - f[f.len() - 2];
    f.extend(stretch(*f.last().unwrap(), hi, last, growth, "channel.grid.growth")?);
    if let Some(lo) = lo {
        let first = f[1] - f[0];
        let low = stretch(-f[0], -lo, first, growth, "channel.grid.growth")?;
        let mut all: Vec<f64> = low.iter().rev().map(|v| -v).collect();
        all.extend(f);
        f = all;
    }
    Ok(f)
}

fn build_axes(settings: &ChannelSettings) -> Result<(Axis, Axis, Axis)> {
    let g = &settings.geometry;
    let gs = &settings.grid;
    let (xl, m) = (g.half_length, gs.fine_margin);
    let h = (gs.spacing, "channel.grid.spacing");
    let hg = (gs.gap_spacing, "channel.grid.gap_spacing");
    let ht = (gs.tip_spacing, "channel.grid.tip_spacing");
    let xg = (g.bump_half_width + m).min(xl);
    let xt = 0.3 * g.bump_half_width;
    let x = build_faces(
        &[-xl - m, -xl, -xg, -xt, xt, xg, xl, xl + m],
        &[h, h, hg, ht, hg, h, h],
        Some(-xl - gs.box_margin),
        xl + gs.box_margin,
        gs.growth,
    )?;
    let (hh, top) = (g.height, g.top());
    let yt = g.gap + 0.3 * (hh - g.gap);
    let y = if g.floor {
        build_faces(&[0.0, yt, hh, top, top + m], &[ht, hg, hg, h], None, top + gs.box_margin, gs.growth)?
    } else {
        build_faces(
            &[-m, 0.0, yt, hh, top, top + m],
            &[h, ht, hg, hg, h],
            Some(-gs.box_margin),
            top + gs.box_margin,
            gs.growth,
        )?
    };
    let zp = g.half_width;
    let z = build_faces(&[0.0, zp, zp + m], &[h, h], None, zp + gs.box_margin, gs.growth)?;
    Ok((Axis::new(x), Axis::new(y), Axis::new(z)))
}

/// Open fractions of the faces and cells in a layer inside the plate's span.
struct Cut2d {
    ny: usize,
    /// Fluid fraction of cell `(i, j)`, `i * ny + j`.
    frac: Vec<f64>,
    /// Open fraction of the `x`-face `f` (between cells `f - 1` and `f`) in row `j`, `f * ny + j`.
    apx: Vec<f64>,
    /// Open fraction of the `y`-face `f` in column `i`, `i * (ny + 1) + f`.
    apy: Vec<f64>,
}

impl Cut2d {
    fn new(g: &ChannelGeometry, xa: &Axis, ya: &Axis) -> Self {
        let (nx, ny) = (xa.len(), ya.len());
        let mut frac = vec![1.0; nx * ny];
        let mut apx = vec![1.0; (nx + 1) * ny];
        let mut apy = vec![1.0; nx * (ny + 1)];
        for i in 0..nx {
            let (x0, x1) = (xa.faces[i], xa.faces[i + 1]);
            for j in 0..ny {
                let (y0, y1) = (ya.faces[j], ya.faces[j + 1]);
                frac[i * ny + j] = 1.0 - g.body_area(x0, x1, y0, y1) / ((x1 - x0) * (y1 - y0));
            }
            for (f, &yf) in ya.faces.iter().enumerate() {
                apy[i * (ny + 1) + f] = g.open_y(yf, x0, x1) / (x1 - x0);
            }
        }
        for (f, &xf) in xa.faces.iter().enumerate() {
            for j in 0..ny {
                let (y0, y1) = (ya.faces[j], ya.faces[j + 1]);
                apx[f * ny + j] = g.open_x(xf, y0, y1) / (y1 - y0);
            }
        }
        // Round-off near 0 and 1.
        for v in frac.iter_mut().chain(apx.iter_mut()).chain(apy.iter_mut()) {
            if *v < 1e-12 {
                *v = 0.0;
            } else if *v > 1.0 - 1e-12 {
                *v = 1.0;
            }
        }
        Self { ny, frac, apx, apy }
    }

    fn frac(&self, i: usize, j: usize) -> f64 {
        self.frac[i * self.ny + j]
    }
}

/// Cells with less of their volume in the fluid are dropped.
const MIN_FRACTION: f64 = 1e-4;

/// The finite-volume operator `A` (minus the Laplacian, integrated over cells): symmetric
/// positive definite, 7-point.
struct Operator {
    n: [usize; 3],
    diag: Vec<f64>,
    /// Coupling to the `+x` neighbour (`-A[c][c + ny nz]`), 0 on the last cell.
    tx: Vec<f64>,
    ty: Vec<f64>,
    tz: Vec<f64>,
    active: Vec<bool>,
}

impl Operator {
    fn assemble(
        g: &ChannelGeometry,
        gs: &GridSettings,
        xa: &Axis,
        ya: &Axis,
        za: &Axis,
        ks: usize,
        cut: &Cut2d,
    ) -> Self {
        let (nx, ny, nz) = (xa.len(), ya.len(), za.len());
        let n = nx * ny * nz;
        let id = |i: usize, j: usize, k: usize| (i * ny + j) * nz + k;
        let mut active = vec![true; n];
        for i in 0..nx {
            for j in 0..ny {
                if cut.frac(i, j) < MIN_FRACTION {
                    for k in 0..ks {
                        active[id(i, j, k)] = false;
                    }
                }
            }
        }
        let mut tx = vec![0.0; n];
        let mut ty = vec![0.0; n];
        let mut tz = vec![0.0; n];
        let mut diag = vec![0.0; n];
        let origin = if g.floor { [0.0; 3] } else { [0.0, g.height, 0.0] };
        let outer = |area: f64, half: f64, normal: [f64; 3], at: [f64; 3]| -> f64 {
            match gs.far_field {
                FarField::Dirichlet => area / half,
                FarField::Decay => {
                    let r = [at[0] - origin[0], at[1] - origin[1], at[2] - origin[2]];
                    let r2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
                    let beta = (2.0 * (normal[0] * r[0] + normal[1] * r[1] + normal[2] * r[2]) / r2).max(0.0);
                    area * beta / (1.0 + beta * half)
                }
            }
        };
        for i in 0..nx {
            let dx = xa.width(i);
            for j in 0..ny {
                let dy = ya.width(j);
                for k in 0..nz {
                    let dz = za.width(k);
                    let c = id(i, j, k);
                    if !active[c] {
                        continue;
                    }
                    let span = k < ks;
                    if i + 1 < nx && active[id(i + 1, j, k)] {
                        let ap = if span { cut.apx[(i + 1) * ny + j] } else { 1.0 };
                        tx[c] = ap * dy * dz / (xa.centers[i + 1] - xa.centers[i]);
                    }
                    if j + 1 < ny && active[id(i, j + 1, k)] {
                        let ap = if span { cut.apy[i * (ny + 1) + j + 1] } else { 1.0 };
                        ty[c] = ap * dx * dz / (ya.centers[j + 1] - ya.centers[j]);
                    }
                    if k + 1 < nz && active[id(i, j, k + 1)] {
                        let ap = if k < ks { cut.frac(i, j) } else { 1.0 };
                        tz[c] = ap * dx * dy / (za.centers[k + 1] - za.centers[k]);
                    }
                    let (xc, yc, zc) = (xa.centers[i], ya.centers[j], za.centers[k]);
                    let mut b = 0.0;
                    if i == 0 {
                        b += outer(dy * dz, 0.5 * dx, [-1.0, 0.0, 0.0], [xa.faces[0], yc, zc]);
                    }
                    if i + 1 == nx {
                        b += outer(dy * dz, 0.5 * dx, [1.0, 0.0, 0.0], [xa.faces[nx], yc, zc]);
                    }
                    if j == 0 && !g.floor {
                        b += outer(dx * dz, 0.5 * dy, [0.0, -1.0, 0.0], [xc, ya.faces[0], zc]);
                    }
                    if j + 1 == ny {
                        b += outer(dx * dz, 0.5 * dy, [0.0, 1.0, 0.0], [xc, ya.faces[ny], zc]);
                    }
                    if k + 1 == nz {
                        b += outer(dx * dy, 0.5 * dz, [0.0, 0.0, 1.0], [xc, yc, za.faces[nz]]);
                    }
                    diag[c] = b;
                }
            }
        }
        // Diagonal: the sum of the couplings (zero-flux symmetry planes add nothing).
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    let c = id(i, j, k);
                    if !active[c] {
                        diag[c] = 1.0;
                        continue;
                    }
                    let mut d = diag[c] + tx[c] + ty[c] + tz[c];
                    if i > 0 {
                        d += tx[id(i - 1, j, k)];
                    }
                    if j > 0 {
                        d += ty[id(i, j - 1, k)];
                    }
                    if k > 0 {
                        d += tz[id(i, j, k - 1)];
                    }
                    if d <= 0.0 {
                        // A fluid sliver with no open face: leave it out.
                        active[c] = false;
                        d = 1.0;
                    }
                    diag[c] = d;
                }
            }
        }
        Self { n: [nx, ny, nz], diag, tx, ty, tz, active }
    }

    fn apply(&self, x: &[f64], y: &mut [f64]) {
        let [nx, ny, nz] = self.n;
        let s = ny * nz;
        y.par_chunks_mut(s).enumerate().for_each(|(i, yi)| {
            for j in 0..ny {
                for k in 0..nz {
                    let c = (i * ny + j) * nz + k;
                    let mut v = self.diag[c] * x[c];
                    if i > 0 {
                        v -= self.tx[c - s] * x[c - s];
                    }
                    if i + 1 < nx {
                        v -= self.tx[c] * x[c + s];
                    }
                    if j > 0 {
                        v -= self.ty[c - nz] * x[c - nz];
                    }
                    if j + 1 < ny {
                        v -= self.ty[c] * x[c + nz];
                    }
                    if k > 0 {
                        v -= self.tz[c - 1] * x[c - 1];
                    }
                    if k + 1 < nz {
                        v -= self.tz[c] * x[c + 1];
                    }
                    yi[j * nz + k] = v;
                }
            }
        });
    }

    /// The pivots of IC(0) in the natural order.
    fn ic_pivots(&self) -> Vec<f64> {
        let [nx, ny, nz] = self.n;
        let s = ny * nz;
        let mut d = vec![0.0; self.diag.len()];
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    let c = (i * ny + j) * nz + k;
                    let mut v = self.diag[c];
                    if i > 0 {
                        v -= self.tx[c - s].powi(2) / d[c - s];
                    }
                    if j > 0 {
                        v -= self.ty[c - nz].powi(2) / d[c - nz];
                    }
                    if k > 0 {
                        v -= self.tz[c - 1].powi(2) / d[c - 1];
                    }
                    d[c] = if v > 1e-12 * self.diag[c] { v } else { self.diag[c] };
                }
            }
        }
        d
    }

    /// `z = M^-1 r` for `M = (D + L) D^-1 (D + L^T)`.
    fn ic_apply(&self, d: &[f64], r: &[f64], z: &mut [f64]) {
        let [nx, ny, nz] = self.n;
        let s = ny * nz;
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    let c = (i * ny + j) * nz + k;
                    let mut v = r[c];
                    if i > 0 {
                        v += self.tx[c - s] * z[c - s];
                    }
                    if j > 0 {
                        v += self.ty[c - nz] * z[c - nz];
                    }
                    if k > 0 {
                        v += self.tz[c - 1] * z[c - 1];
                    }
                    z[c] = v / d[c];
                }
            }
        }
        for i in (0..nx).rev() {
            for j in (0..ny).rev() {
                for k in (0..nz).rev() {
                    let c = (i * ny + j) * nz + k;
                    let mut v = 0.0;
                    if i + 1 < nx {
                        v += self.tx[c] * z[c + s];
                    }
                    if j + 1 < ny {
                        v += self.ty[c] * z[c + nz];
                    }
                    if k + 1 < nz {
                        v += self.tz[c] * z[c + 1];
                    }
                    z[c] += v / d[c];
                }
            }
        }
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.par_iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Preconditioned conjugate gradients from zero: `(w, iterations, relative residual)`.
fn pcg(op: &Operator, b: &[f64], gs: &GridSettings) -> Result<(Vec<f64>, usize, f64)> {
    let n = b.len();
    let mut x = vec![0.0; n];
    let bnorm = dot(b, b).sqrt();
    if bnorm == 0.0 {
        return Ok((x, 0, 0.0));
    }
    let pivots = match gs.preconditioner {
        Preconditioner::IncompleteCholesky => Some(op.ic_pivots()),
        Preconditioner::Jacobi => None,
    };
    let precondition = |r: &[f64], z: &mut [f64]| match &pivots {
        Some(d) => op.ic_apply(d, r, z),
        None => z.par_iter_mut().zip(r).zip(&op.diag).for_each(|((z, r), d)| *z = r / d),
    };
    let mut r = b.to_vec();
    let mut z = vec![0.0; n];
    precondition(&r, &mut z);
    let mut p = z.clone();
    let mut q = vec![0.0; n];
    let mut rz = dot(&r, &z);
    let mut res = 1.0;
    for it in 1..=gs.max_iterations {
        op.apply(&p, &mut q);
        let pq = dot(&p, &q);
        if !(pq.is_finite() && pq > 0.0) {
            return Err(Error::SolveFailed(format!(
                "channel concentration field (Laplace, conjugate gradients): breakdown at iteration {it} (p.Ap = {pq:e})"
            )));
        }
        let alpha = rz / pq;
        x.par_iter_mut().zip(&p).for_each(|(x, p)| *x += alpha * p);
        r.par_iter_mut().zip(&q).for_each(|(r, q)| *r -= alpha * q);
        res = dot(&r, &r).sqrt() / bnorm;
        if !res.is_finite() {
            return Err(Error::SolveFailed(format!(
                "channel concentration field (Laplace, conjugate gradients): the residual is {res} at iteration {it}"
            )));
        }
        if res <= gs.tolerance {
            return Ok((x, it, res));
        }
        precondition(&r, &mut z);
        let rz_new = dot(&r, &z);
        let beta = rz_new / rz;
        rz = rz_new;
        p.par_iter_mut().zip(&z).for_each(|(p, z)| *p = z + beta * *p);
    }
    Err(Error::SolveFailed(format!(
        "channel concentration field (Laplace, conjugate gradients): relative residual {res:.3e} after \
         channel.grid.max_iterations = {} iterations, above channel.grid.tolerance = {:e}",
        gs.max_iterations, gs.tolerance
    )))
}

/// `int dG/dn_out dA` over the plate's surface inside each cell (`n_out` from the fluid into
/// the plate), cell-indexed.
fn boundary_flux(g: &ChannelGeometry, ch: &Charges, xa: &Axis, ya: &Axis, za: &Axis, ks: usize) -> Vec<f64> {
    let (nx, ny, nz) = (xa.len(), ya.len(), za.len());
    let id = |i: usize, j: usize, k: usize| (i * ny + j) * nz + k;
    let mut b = vec![0.0; nx * ny * nz];
    let (xl, top, hh) = (g.half_length, g.top(), g.height);
    let w = g.bump_half_width;
    let j_top = ya.find_face(top);
    let i_east = xa.find_face(xl);
    let i_west = xa.find_face(-xl);
    let zp = g.half_width;
    for i in 0..nx {
        let (x0, x1) = (xa.faces[i], xa.faces[i + 1]);
        for j in 0..ny {
            let (y0, y1) = (ya.faces[j], ya.faces[j + 1]);
            // (a) The lower surface: dG/dn_out dA = (G_y - l' G_x) dx dz.
            if let Some((u0, u1)) = g.lower_band(y0, y1) {
                for (a, c) in [(-u1, -u0), (u0, u1)] {
                    let (a, c) = (a.max(x0), c.min(x1));
                    if c <= a {
                        continue;
                    }
                    let mut pts: Vec<f64> = [0.0, w, -w].into_iter().filter(|&t| t > a && t < c).collect();
                    pts.push(a);
                    pts.push(c);
                    pts.sort_by(f64::total_cmp);
                    for p in pts.windows(2) {
                        for k in 0..ks {
                            let (z0, z1) = (za.faces[k], za.faces[k + 1]);
                            let xm = 0.5 * (p[0] + p[1]);
                            let m = pieces(ch, [xm, g.lower_surface(xm), 0.5 * (z0 + z1)], (p[1] - p[0]).max(z1 - z0));
                            b[id(i, j, k)] += gauss(p[0], p[1], m, |x| {
                                let (l, s) = (g.lower_surface(x), g.lower_slope(x));
                                gauss(z0, z1, m, |z| {
                                    let gr = ch.grad([x, l, z]);
                                    gr[1] - s * gr[0]
                                })
                            });
                        }
                    }
                }
            }
            // (b) The top y = H + t, fluid above: -G_y.
            if j_top == Some(j) {
                let (a, c) = (x0.max(-xl), x1.min(xl));
                for k in 0..ks {
                    let (z0, z1) = (za.faces[k], za.faces[k + 1]);
                    let m = pieces(ch, [0.5 * (a + c), top, 0.5 * (z0 + z1)], (c - a).max(z1 - z0));
                    b[id(i, j, k)] += gauss(a, c, m, |x| gauss(z0, z1, m, |z| -ch.grad([x, top, z])[1]));
                }
            }
            // (c) The ends x = +-X over [H, H + t].
            let (a, c) = (y0.max(hh), y1.min(top));
            if c > a {
                for (end, sign, hit) in [(xl, -1.0, i_east == Some(i)), (-xl, 1.0, i_west == Some(i + 1))] {
                    if !hit {
                        continue;
                    }
                    for k in 0..ks {
                        let (z0, z1) = (za.faces[k], za.faces[k + 1]);
                        let m = pieces(ch, [end, 0.5 * (a + c), 0.5 * (z0 + z1)], (c - a).max(z1 - z0));
                        b[id(i, j, k)] += gauss(a, c, m, |y| gauss(z0, z1, m, |z| sign * ch.grad([end, y, z])[0]));
                    }
                }
            }
            // (d) The side z = Zp, fluid beyond: -G_z over the cross-section.
            if ks < nz {
                let (a, c) = (x0.max(-xl), x1.min(xl));
                if c > a && g.body_area(x0, x1, y0, y1) > 0.0 {
                    let m = pieces(ch, [0.5 * (a + c), 0.5 * (y0 + y1), zp], (c - a).max(y1 - y0));
                    b[id(i, j, ks)] += gauss_split(a, c, &g.breakpoints(y0, y1), m, |x| {
                        let (ya_, yb_) = (y0.max(g.lower_surface(x)), y1.min(top));
                        if yb_ > ya_ { -ch.int_gz_dy(x, zp, ya_, yb_) } else { 0.0 }
                    });
                }
            }
        }
    }
    b
}

// ---------------------------------------------------------------------------------------------
// Interpolation in the plane z = 0.

/// Weight of the Neumann rows (per grid spacing of outline) against a value row in the ghost
/// fits.
const NEUMANN_WEIGHT: f64 = 4.0;

/// Degree of the ghost fits.
const GHOST_DEGREE: usize = 3;

/// Half-width (in nodes) of the ghost fits' window.
const GHOST_WINDOW: usize = 4;

/// `f` at the nodes, with the other nodes within this many of a node of the side filled in.
const GHOST_REACH: usize = 3;

/// A point of the plate's outline in `z = 0` with the normal into the fluid and the normal
/// derivative `w` must have there (`-dG/dn`).
#[derive(Debug, Clone, Copy)]
struct Sample {
    p: [f64; 2],
    n: [f64; 2],
    dn: f64,
    /// Arc length it stands for.
    ds: f64,
}

/// The plate's outline in `z = 0` (lower surface, top, ends) every `ds` of arc length.
fn surface_samples(g: &ChannelGeometry, ch: &Charges, ds: f64) -> Vec<Sample> {
    let mut out = Vec::new();
    let mut push = |p: [f64; 2], n: [f64; 2]| {
        let gr = ch.grad([p[0], p[1], 0.0]);
        out.push(Sample { p, n, dn: -(gr[0] * n[0] + gr[1] * n[1]), ds });
    };
    let (xl, top, hh) = (g.half_length, g.top(), g.height);
    let mut x = -xl;
    while x <= xl {
        let s = g.lower_slope(x);
        let norm = (1.0 + s * s).sqrt();
        push([x, g.lower_surface(x)], [s / norm, -1.0 / norm]);
        x += ds / norm;
    }
    let m = ((2.0 * xl) / ds).ceil() as usize;
    for a in 0..=m {
        push([-xl + 2.0 * xl * a as f64 / m as f64, top], [0.0, 1.0]);
    }
    let m = ((top - hh) / ds).ceil().max(1.0) as usize;
    for a in 0..=m {
        let y = hh + (top - hh) * a as f64 / m as f64;
        push([xl, y], [1.0, 0.0]);
        push([-xl, y], [-1.0, 0.0]);
    }
    out
}

/// The slice's values for one side of the plate: the solution at that side's fluid nodes, and
/// least-squares extrapolations from them and from the Neumann condition at that side's
/// `samples` at the plate's nodes (and the other side's nodes next to the plate) within
/// [`GHOST_REACH`].
#[allow(clippy::too_many_arguments)]
fn fill_side(
    xs: &[f64],
    ys: &[f64],
    s: &[f64],
    reliable: &[bool],
    below: &[bool],
    want_below: bool,
    samples: &[Sample],
) -> Vec<f64> {
    let (nx, ny) = (xs.len(), ys.len());
    let same: Vec<bool> = (0..nx * ny).map(|n| reliable[n] && below[n] == want_below).collect();
    let body: Vec<bool> = reliable.iter().map(|r| !r).collect();
    let near = |mask: &[bool], i: usize, j: usize, r: usize| {
        (i.saturating_sub(r)..=(i + r).min(nx - 1))
            .any(|a| (j.saturating_sub(r)..=(j + r).min(ny - 1)).any(|b| mask[a * ny + b]))
    };
    let mut out = vec![f64::NAN; nx * ny];
    for i in 0..nx {
        for j in 0..ny {
            let n = i * ny + j;
            if same[n] {
                out[n] = s[n];
                continue;
            }
            let keep = reliable[n] && !near(&body, i, j, GHOST_REACH);
            if keep || (reliable[n] && !near(&same, i, j, GHOST_REACH)) {
                out[n] = s[n];
                continue;
            }
            if near(&same, i, j, GHOST_REACH)
                && let Some(v) = extrapolate(xs, ys, s, &same, i, j, samples)
            {
                out[n] = v;
            }
        }
    }
    // Deeper inside the plate: averages of the neighbours, so that every value is finite.
    loop {
        let mut changed = false;
        let mut any_nan = false;
        let prev = out.clone();
        for i in 0..nx {
            for j in 0..ny {
                let n = i * ny + j;
                if !prev[n].is_nan() {
                    continue;
                }
                any_nan = true;
                let mut sum = 0.0;
                let mut cnt = 0;
                for (a, b) in [(i.wrapping_sub(1), j), (i + 1, j), (i, j.wrapping_sub(1)), (i, j + 1)] {
                    if a < nx && b < ny && !prev[a * ny + b].is_nan() {
                        sum += prev[a * ny + b];
                        cnt += 1;
                    }
                }
                if cnt > 0 {
                    out[n] = sum / cnt as f64;
                    changed = true;
                }
            }
        }
        if !any_nan {
            break;
        }
        if !changed {
            out.iter_mut().filter(|v| v.is_nan()).for_each(|v| *v = 0.0);
            break;
        }
    }
    out
}

/// Weighted least-squares polynomial (complete, of degree [`GHOST_DEGREE`]) through the `mask`
/// nodes around `(i, j)` and the Neumann condition at the `samples` among them, evaluated at
/// the node.
fn extrapolate(
    xs: &[f64],
    ys: &[f64],
    s: &[f64],
    mask: &[bool],
    i: usize,
    j: usize,
    samples: &[Sample],
) -> Option<f64> {
    const N: usize = (GHOST_DEGREE + 1) * (GHOST_DEGREE + 2) / 2;
    type Mat = nalgebra::SMatrix<f64, N, N>;
    type Vect = nalgebra::SVector<f64, N>;
    // Monomials X^p Y^q (p + q <= degree) and their X- and Y-derivatives.
    let basis = |x: f64, y: f64| {
        let (mut v, mut dx, mut dy) = (Vect::zeros(), Vect::zeros(), Vect::zeros());
        let mut m = 0;
        for d in 0..=GHOST_DEGREE {
            for q in 0..=d {
                let p = d - q;
                v[m] = x.powi(p as i32) * y.powi(q as i32);
                dx[m] = if p > 0 { p as f64 * x.powi(p as i32 - 1) * y.powi(q as i32) } else { 0.0 };
                dy[m] = if q > 0 { q as f64 * x.powi(p as i32) * y.powi(q as i32 - 1) } else { 0.0 };
                m += 1;
            }
        }
        (v, dx, dy)
    };
    let (nx, ny) = (xs.len(), ys.len());
    let hx = xs[(i + 1).min(nx - 1)] - xs[i.saturating_sub(1)];
    let hy = ys[(j + 1).min(ny - 1)] - ys[j.saturating_sub(1)];
    let h = 0.5 * hx.max(hy);
    for r in [GHOST_WINDOW, GHOST_WINDOW + 2] {
        let mut m = Mat::zeros();
        let mut v = Vect::zeros();
        let mut count = 0;
        for a in i.saturating_sub(r)..=(i + r).min(nx - 1) {
            for b in j.saturating_sub(r)..=(j + r).min(ny - 1) {
                if !mask[a * ny + b] {
                    continue;
                }
                let (dx, dy) = ((xs[a] - xs[i]) / h, (ys[b] - ys[j]) / h);
                let wt = 1.0 / (1.0 + dx * dx + dy * dy).powi(2);
                let (p, _, _) = basis(dx, dy);
                m += wt * p * p.transpose();
                v += wt * s[a * ny + b] * p;
                count += 1;
            }
        }
        if count < N + 2 {
            continue;
        }
        let (xa, xb) = (xs[i.saturating_sub(r)], xs[(i + r).min(nx - 1)]);
        let (ya, yb) = (ys[j.saturating_sub(r)], ys[(j + r).min(ny - 1)]);
        for q in samples.iter().filter(|q| q.p[0] >= xa && q.p[0] <= xb && q.p[1] >= ya && q.p[1] <= yb) {
            let (dx, dy) = ((q.p[0] - xs[i]) / h, (q.p[1] - ys[j]) / h);
            let wt = NEUMANN_WEIGHT * (q.ds / h) / (1.0 + dx * dx + dy * dy).powi(2);
            let (_, px, py) = basis(dx, dy);
            let p = q.n[0] * px + q.n[1] * py;
            m += wt * p * p.transpose();
            v += wt * h * q.dn * p;
        }
        m += Mat::identity() * (1e-10 * m.trace());
        if let Some(ch) = m.cholesky() {
            let c = ch.solve(&v);
            if c[0].is_finite() {
                return Some(c[0]);
            }
        }
    }
    None
}

/// Three-point (non-uniform) derivative at node `i`.
fn node_derivative(xs: &[f64], f: impl Fn(usize) -> f64, i: usize) -> f64 {
    let n = xs.len();
    if n < 2 {
        return 0.0;
    }
    if i == 0 {
        return (f(1) - f(0)) / (xs[1] - xs[0]);
    }
    if i == n - 1 {
        return (f(n - 1) - f(n - 2)) / (xs[n - 1] - xs[n - 2]);
    }
    let (h1, h2) = (xs[i] - xs[i - 1], xs[i + 1] - xs[i]);
    -h2 / (h1 * (h1 + h2)) * f(i - 1) + (h2 - h1) / (h1 * h2) * f(i) + h1 / (h2 * (h1 + h2)) * f(i + 1)
}

/// Bicubic Hermite interpolation on a tensor grid.
#[derive(Debug, Clone)]
struct Interp {
    xs: Vec<f64>,
    ys: Vec<f64>,
    f: Vec<f64>,
    fx: Vec<f64>,
    fy: Vec<f64>,
    fxy: Vec<f64>,
}

impl Interp {
    /// From node values `v[i * ny + j]`; the first `mirror` rows are mirrored about `y = 0`.
    fn new(xs: &[f64], ys0: &[f64], v: &[f64], mirror: usize) -> Self {
        let ny0 = ys0.len();
        let mut ys: Vec<f64> = ys0[..mirror].iter().rev().map(|y| -y).collect();
        ys.extend_from_slice(ys0);
        let ny = ys.len();
        let nx = xs.len();
        let src = |j: usize| if j < mirror { mirror - 1 - j } else { j - mirror };
        let f: Vec<f64> = (0..nx * ny).map(|n| v[(n / ny) * ny0 + src(n % ny)]).collect();
        let mut fx = vec![0.0; nx * ny];
        let mut fy = vec![0.0; nx * ny];
        let mut fxy = vec![0.0; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                fx[i * ny + j] = node_derivative(xs, |a| f[a * ny + j], i);
            }
        }
        for i in 0..nx {
            for j in 0..ny {
                fy[i * ny + j] = node_derivative(&ys, |b| f[i * ny + b], j);
                fxy[i * ny + j] = node_derivative(&ys, |b| fx[i * ny + b], j);
            }
        }
        Self { xs: xs.to_vec(), ys, f, fx, fy, fxy }
    }

    /// Value and gradient; zero outside the nodes.
    fn eval(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let (nx, ny) = (self.xs.len(), self.ys.len());
        if nx < 2 || ny < 2 || !(x >= self.xs[0] && x <= self.xs[nx - 1] && y >= self.ys[0] && y <= self.ys[ny - 1]) {
            return (0.0, 0.0, 0.0);
        }
        let i = self.xs.partition_point(|v| *v <= x).saturating_sub(1).min(nx - 2);
        let j = self.ys.partition_point(|v| *v <= y).saturating_sub(1).min(ny - 2);
        let (hx, hy) = (self.xs[i + 1] - self.xs[i], self.ys[j + 1] - self.ys[j]);
        let (tx, ty) = ((x - self.xs[i]) / hx, (y - self.ys[j]) / hy);
        let basis = |t: f64, h: f64| {
            let (t2, t3) = (t * t, t * t * t);
            // Values [h00, h * h10, h01, h * h11] and their x-derivatives.
            (
                [2.0 * t3 - 3.0 * t2 + 1.0, h * (t3 - 2.0 * t2 + t), -2.0 * t3 + 3.0 * t2, h * (t3 - t2)],
                [(6.0 * t2 - 6.0 * t) / h, 3.0 * t2 - 4.0 * t + 1.0, (-6.0 * t2 + 6.0 * t) / h, 3.0 * t2 - 2.0 * t],
            )
        };
        let (bx, dbx) = basis(tx, hx);
        let (by, dby) = basis(ty, hy);
        let (mut v, mut gx, mut gy) = (0.0, 0.0, 0.0);
        for a in 0..2 {
            for b in 0..2 {
                let n = (i + a) * ny + j + b;
                // Corner data against [value basis, derivative basis] in each direction.
                let (fa, fxa, fya, fxya) = (self.f[n], self.fx[n], self.fy[n], self.fxy[n]);
                let (px, qx, dpx, dqx) = (bx[2 * a], bx[2 * a + 1], dbx[2 * a], dbx[2 * a + 1]);
                let (py, qy, dpy, dqy) = (by[2 * b], by[2 * b + 1], dby[2 * b], dby[2 * b + 1]);
                v += px * py * fa + qx * py * fxa + px * qy * fya + qx * qy * fxya;
                gx += dpx * py * fa + dqx * py * fxa + dpx * qy * fya + dqx * qy * fxya;
                gy += px * dpy * fa + qx * dpy * fxa + px * dqy * fya + qx * dqy * fxya;
            }
        }
        (v, gx, gy)
    }
}
