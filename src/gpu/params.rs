//! The settings of the GPU's solve and the `Params` uniform of the kernels, built from the
//! batch's config: what the GPU supports is checked here, and the wall and the plate enter
//! the uniform here.

use super::layout::{Layout, MAX_HINGES, MAX_RESTART, MAX_SYSTEM, Params};
use crate::batch::{BatchConfig, BatchObstacle, BatchWall};
use crate::error::{Result, invalid};
use crate::sim::dynamics::Integrator;
use crate::sim::stokes::Discretization;
use crate::sim::stokes::wall::PlateHydrodynamics;
use crate::sim::swimmer::Topology;
use bytemuck::Zeroable;

/// Settings of the GPU's iterative solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpuSolve {
    /// Relative residual to reach (f32 reaches 1e-6 on the paper's systems).
    pub tolerance: f64,
    /// Krylov vectors per restart cycle (at most 32).
    pub restart: usize,
    /// Restart cycles dispatched per solve.
    pub cycles: usize,
    /// Recompute the no-slip rows in every matrix-vector product instead of storing the
    /// system: 7x the arithmetic, but 4n instead of n^2 values per swimmer.
    pub matrix_free: bool,
    /// Most swimmers per shard (a set of buffers the kernels bind at once); `None`: as many
    /// as one storage binding of the adapter holds. A larger batch is split into shards of
    /// nearly equal size, stepped in one go.
    pub shard: Option<usize>,
    /// How GMRES orthogonalizes each new Krylov vector against the basis.
    pub orthogonalization: Orthogonalization,
    /// Copy the stored system into workgroup memory once per GMRES cycle and multiply from
    /// there, instead of reading it from device memory at every iteration (n^2 values: the
    /// paper's chain needs 29 KB beside GMRES's own 17.5 KB, within an NVIDIA GPU's 48 KB but
    /// not lavapipe's 32 KB). An error where it does not fit, or with `matrix_free`.
    pub local_matrix: bool,
    /// GMRES's workgroup sums by subgroup additions (2 barriers each instead of a tree's 7);
    /// an error where the device offers no subgroups.
    pub subgroup_reductions: bool,
    /// Swimmers in one fluid: block-Jacobi sweeps of the group's coupled system per RK stage
    /// (each swimmer's own solve again in the others' new flow, `couple.wgsl`), after the first
    /// solve; the coupling left after the last counts in the solve's residual.
    pub sweeps: usize,
}

/// How the GPU's GMRES orthogonalizes a new Krylov vector against the basis so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Orthogonalization {
    /// Modified Gram-Schmidt: one projection after the other, a workgroup reduction (and its
    /// barriers) for each basis vector: j + 1 reductions at Arnoldi step j.
    #[default]
    Mgs,
    /// Classical Gram-Schmidt twice ("twice is enough"): every projection of a pass in one
    /// multi-valued reduction, two per Arnoldi step whatever j, for twice the dot products;
    /// as accurate as MGS in practice.
    Cgs2,
}

impl Default for GpuSolve {
    fn default() -> Self {
        Self {
            tolerance: 1e-6,
            restart: 20,
            cycles: 3,
            matrix_free: false,
            shard: None,
            orthogonalization: Orthogonalization::Mgs,
            local_matrix: false,
            subgroup_reductions: false,
            sweeps: 6,
        }
    }
}

/// Refuses what the kernels do not implement or cannot hold: the CPU's other integrators,
/// too many hinges, what the CPU refuses in one fluid, and solve settings out of range.
pub(super) fn check_supported(cfg: &BatchConfig, solve: &GpuSolve) -> Result<()> {
    if let Some(k) = cfg.shared_fluid {
        if k == 0 {
            return Err(invalid("shared_fluid.group", k, "a fluid holds at least one swimmer"));
        }
        if cfg.swimmer.extension().is_some() {
            return Err(invalid(
                "shared_fluid",
                k,
                "swimmers with extensible links swim alone (their coupled solve is not built)",
            ));
        }
        if cfg.null_rule.hard_contact().is_some() {
            return Err(invalid(
                "shared_fluid",
                k,
                "swimmers in one fluid meet walls by refused strokes (\"refuse\"), not by hard contact",
            ));
        }
        if !(1..=64).contains(&solve.sweeps) {
            return Err(invalid("gpu.sweeps", solve.sweeps, "must lie in 1..=64"));
        }
    }
    if cfg.time.integrator != Integrator::Rk2 {
        return Err(invalid(
            "time.integrator",
            format!("{:?}", cfg.time.integrator).to_lowercase(),
            "the GPU kernels integrate with RK2 (the authors' midpoint rule); use the CPU backend",
        ));
    }
    let hinges = cfg.swimmer.hinges();
    if hinges > MAX_HINGES as usize {
        return Err(invalid("hinges", hinges, format!("the GPU kernels support at most {MAX_HINGES}")));
    }
    // The kernels hold the whole shape (angles and strains) in arrays of MAX_HINGES.
    let shape = cfg.swimmer.shape_len();
    if shape > MAX_HINGES as usize {
        return Err(invalid(
            "swimmer.extension",
            format!("{hinges} angles and {} strains", shape - hinges),
            format!("the GPU kernels hold at most {MAX_HINGES} shape variables"),
        ));
    }
    if !(solve.tolerance.is_finite() && solve.tolerance > 0.0) {
        return Err(invalid("gpu.tolerance", solve.tolerance, "must be positive"));
    }
    if !(1..=MAX_RESTART as usize).contains(&solve.restart) {
        return Err(invalid("gpu.restart", solve.restart, format!("must lie in 1..={MAX_RESTART}")));
    }
    if !(1..=64).contains(&solve.cycles) {
        return Err(invalid("gpu.cycles", solve.cycles, "must lie in 1..=64"));
    }
    if solve.local_matrix && solve.matrix_free {
        return Err(invalid("gpu.local_matrix", true, "needs the stored system: matrix-free has none to copy"));
    }
    if solve.shard == Some(0) {
        return Err(invalid("gpu.shard", 0, "a shard holds at least one swimmer"));
    }
    Ok(())
}

/// The buffer layout of `cfg`'s swimmer under `disc`, or an error when its system is larger
/// than the kernels hold.
pub(super) fn layout_of(cfg: &BatchConfig, solve: &GpuSolve, disc: &Discretization) -> Result<Layout> {
    let sw = cfg.swimmer;
    let (nf, nq) = (disc.force.len(), disc.quad.len());
    let n = 2 * nf + 3;
    let max_system = MAX_SYSTEM as usize;
    if n > max_system {
        return Err(invalid(
            "discretization",
            format!("{nf} force points"),
            format!(
                "the GPU kernels support systems up to {max_system} unknowns ({} force points)",
                (max_system - 3) / 2
            ),
        ));
    }
    Ok(Layout {
        hinges: sw.hinges(),
        shape: sw.shape_len(),
        vertices: sw.vertices_count(),
        links: sw.links(),
        nf,
        nq,
        n,
        restart: solve.restart,
        matrix_free: solve.matrix_free,
        members: disc.members.len(),
        owners: disc.owners.len(),
        hard_contact: cfg.null_rule.hard_contact().is_some(),
        group: cfg.shared_fluid.unwrap_or(1),
    })
}

/// Substeps per RL step and their length: the topology's substep, rounded so that a whole
/// number of them fills the step.
pub(super) fn substeps_of(cfg: &BatchConfig) -> (usize, f64) {
    cfg.time.substeps(cfg.swimmer.topology(), cfg.time.rl_step)
}

impl Params {
    /// The uniform of stage 0 for `batch` swimmers of `cfg` without a wall or an obstacle
    /// ([`Params::set_wall`] and [`Params::set_obstacle`] add them).
    pub(super) fn for_batch(
        cfg: &BatchConfig,
        solve: &GpuSolve,
        disc: &Discretization,
        layout: &Layout,
        batch: usize,
    ) -> Result<Self> {
        let sw = cfg.swimmer;
        let (substeps, dt) = substeps_of(cfg);
        let bounds = cfg.bounds()?;
        let mut p = Self::zeroed();
        layout.write_sizes(&mut p);
        p.batch = batch as u32;
        p.ring = u32::from(sw.topology() == Topology::Ring);
        p.arms = sw.arms() as u32;
        p.arm_links = sw.arm_links() as u32;
        p.stage = 0;
        p.substeps = substeps as u32;
        p.min_dist_on = u32::from(cfg.null_rule.min_vertex_distance.is_some());
        p.link_length = sw.link_length() as f32;
        p.eps2 = (disc.eps * disc.eps) as f32;
        p.inv_mu = (1.0 / cfg.mu) as f32;
        p.alpha = cfg.medium.alpha().unwrap_or(0.0) as f32;
        p.dt = dt as f32;
        p.omega_hat = cfg.omega_hat as f32;
        p.tol = solve.tolerance as f32;
        p.cgs2 = u32::from(solve.orthogonalization == Orthogonalization::Cgs2);
        p.local_matrix = u32::from(solve.local_matrix);
        p.lower = bounds.lower as f32;
        p.upper = bounds.upper as f32;
        p.min_dist = cfg.null_rule.min_vertex_distance.unwrap_or(0.0) as f32;
        p.length = sw.length() as f32;
        if let Some(e) = sw.extension() {
            p.strain = e.strain as f32;
            p.strain_rate = (e.rate * cfg.omega_hat) as f32;
        }
        if let Some(h) = cfg.null_rule.hard_contact() {
            h.validate()?;
            (p.contact_reach, p.contact_force) = (h.reach as f32, h.max_force as f32);
        }
        // Bodies in one fluid touch within two force-point spacings (the CPU's SharedFluid).
        let spacing = sw.link_length() / disc.force_per_link as f64;
        p.touch_reach2 = (4.0 * spacing * spacing) as f32;
        Ok(p)
    }

    /// The same uniform for RK stage `stage` (the stages differ in `stage` only).
    pub(super) fn at_stage(&self, stage: u32) -> Self {
        Self { stage, ..*self }
    }

    /// The image systems are those of Stokes flow: refused in a Brinkman medium (as on the CPU).
    fn refuse_images_in_a_medium(&self, what: &str) -> Result<()> {
        if self.alpha > 0.0 {
            return Err(invalid(
                what,
                format!("in a brinkman medium (alpha = {})", self.alpha),
                "its image system holds for Stokes flow only: a Brinkman medium needs free space",
            ));
        }
        Ok(())
    }

    /// Puts the wall's height and its steric law in (or, with `None`, takes them out).
    pub(super) fn set_wall(&mut self, wall: Option<&BatchWall>) -> Result<()> {
        match wall {
            None => {
                (self.wall, self.wall_y, self.steric, self.alpha1, self.alpha2, self.cutoff) =
                    (0, 0.0, 0, 0.0, 0.0, 0.0);
            }
            Some(w) => {
                w.validate()?;
                self.refuse_images_in_a_medium("wall")?;
                (self.wall, self.wall_y) = (1, w.wall.y as f32);
                (self.steric, self.alpha1, self.alpha2, self.cutoff) = match w.steric {
                    None => (0, 0.0, 0.0, 0.0),
                    Some(st) => (1, st.alpha1 as f32, st.alpha2 as f32, st.cutoff as f32),
                };
            }
        }
        Ok(())
    }

    /// Puts the plate's outline, its steric law and whether its image plane is on in (or,
    /// with `None`, takes them out).
    pub(super) fn set_obstacle(&mut self, obstacle: Option<&BatchObstacle>) -> Result<()> {
        match obstacle {
            None => {
                (self.plate, self.plate_images) = (0, 0);
                (
                    self.plate_height,
                    self.plate_half_length,
                    self.plate_amplitude,
                    self.plate_half_width,
                    self.plate_thickness,
                ) = (0.0, 0.0, 0.0, 0.0, 0.0);
                (self.plate_alpha1, self.plate_alpha2, self.plate_cutoff) = (0.0, 0.0, 0.0);
            }
            Some(o) => {
                o.validate()?;
                if o.hydrodynamics == PlateHydrodynamics::TangentPlane {
                    self.refuse_images_in_a_medium("obstacle (plate_hydrodynamics = \"tangent-plane\")")?;
                }
                let pl = &o.plate;
                if pl.bump_period > 0.0 {
                    return Err(invalid(
                        "channel.geometry.bump_period",
                        pl.bump_period,
                        "the GPU backend has one bump only (a corrugated channel runs on --backend cpu)",
                    ));
                }
                self.plate = 1;
                self.plate_images = u32::from(o.hydrodynamics == PlateHydrodynamics::TangentPlane);
                (
                    self.plate_height,
                    self.plate_half_length,
                    self.plate_amplitude,
                    self.plate_half_width,
                    self.plate_thickness,
                ) = (
                    pl.height as f32,
                    pl.half_length as f32,
                    pl.bump_amplitude as f32,
                    pl.bump_half_width as f32,
                    pl.thickness as f32,
                );
                (self.plate_alpha1, self.plate_alpha2, self.plate_cutoff) =
                    (o.steric.alpha1 as f32, o.steric.alpha2 as f32, o.steric.cutoff as f32);
            }
        }
        Ok(())
    }
}
