//! The settings of the channel field (`channel.*`): the far-field condition, the
//! preconditioner, the grid's resolution and box, and their checks.

use super::geometry::ChannelGeometry;
use crate::error::{Result, invalid};
use serde::{Deserialize, Serialize};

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
