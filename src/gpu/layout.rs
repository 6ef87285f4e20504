//! Host mirrors of the WGSL structs and of the per-swimmer buffer layout of
//! `shaders/common.wgsl` (the one definition of it on the host side).

use bytemuck::{Pod, Zeroable};

/// Mirrors `struct Params` of `shaders/common.wgsl`, field for field (the fields are the
/// sizes and constants described there).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
#[allow(missing_docs)]
pub struct Params {
    pub batch: u32,
    pub hinges: u32,
    pub links: u32,
    pub ring: u32,
    pub nf: u32,
    pub nq: u32,
    pub n: u32,
    pub vertices: u32,
    pub restart: u32,
    pub stage: u32,
    pub substeps: u32,
    pub nm: u32,
    pub no: u32,
    pub min_dist_on: u32,
    pub matrix_free: u32,
    pub wall: u32,
    pub link_length: f32,
    pub eps2: f32,
    pub inv_mu: f32,
    pub dt: f32,
    pub omega_hat: f32,
    pub tol: f32,
    pub lower: f32,
    pub upper: f32,
    pub min_dist: f32,
    pub length: f32,
    pub wall_y: f32,
    pub pad2: f32,
    pub alpha1: f32,
    pub alpha2: f32,
    pub cutoff: f32,
    pub steric: u32,
    pub plate: u32,
    pub plate_images: u32,
    pub plate_height: f32,
    pub plate_half_length: f32,
    pub plate_amplitude: f32,
    pub plate_half_width: f32,
    pub plate_thickness: f32,
    pub plate_alpha1: f32,
    pub plate_alpha2: f32,
    pub plate_cutoff: f32,
    pub pad3: f32,
    pub pad4: f32,
}

const _: () = assert!(std::mem::size_of::<Params>() == 176);

/// Offsets (in f32 elements) of the per-swimmer blocks, as in `shaders/common.wgsl`.
#[derive(Debug, Clone, Copy)]
pub struct Layout {
    /// Hinges.
    pub hinges: usize,
    /// Vertices.
    pub vertices: usize,
    /// Links.
    pub links: usize,
    /// Force points.
    pub nf: usize,
    /// Quadrature points.
    pub nq: usize,
    /// System size `2 nf + 3`.
    pub n: usize,
    /// GMRES restart length.
    pub restart: usize,
    /// Whether the no-slip rows are recomputed in every product instead of stored.
    pub matrix_free: bool,
}

impl Layout {
    /// `3 + N`.
    pub fn state_len(&self) -> usize {
        3 + self.hinges
    }
    /// f32 per swimmer in `sw`.
    pub fn sw_stride(&self) -> usize {
        4 * self.state_len() + self.hinges + 4 + self.vertices + 2
    }
    /// State at the start of a substep.
    pub fn y0(&self) -> usize {
        0
    }
    /// Ambient flow `(kind, a, b, 0)`.
    pub fn flow(&self) -> usize {
        4 * self.state_len() + self.hinges
    }
    /// Mean vertex pressures of the step.
    pub fn pressure(&self) -> usize {
        self.flow() + 4
    }
    /// Residual of the last solve.
    pub fn residual(&self) -> usize {
        self.pressure() + self.vertices
    }
    /// Largest residual of the step.
    pub fn residual_max(&self) -> usize {
        self.residual() + 1
    }
    /// f32 per swimmer in `geo`.
    pub fn geo_stride(&self) -> usize {
        8 * self.links + 4 * self.nf + 4 * self.nq + 8
    }
    /// Force points in `geo`.
    pub fn xf(&self) -> usize {
        8 * self.links
    }
    /// Quadrature points in `geo`.
    pub fn xq(&self) -> usize {
        self.xf() + 2 * self.nf
    }
    /// The plate's block in `geo` (8 values, written by `plate.wgsl` when there is an
    /// obstacle): the image plane as the height of vertex 0 above it and its body-frame normal
    /// `(h0, nx, ny)`, whether there is one, the plate's steric force (body frame) and torque
    /// about vertex 0, and whether a vertex is on or inside the plate.
    pub fn plate(&self) -> usize {
        self.xq() + 4 * self.nq + 2 * self.nf
    }
    /// f32 per swimmer in `mat`: the whole system, or (matrix-free) the balance rows and the
    /// diagonal.
    pub fn mat_stride(&self) -> usize {
        if self.matrix_free { 4 * self.n } else { self.n * self.n }
    }
    /// f32 per swimmer in `vecs`.
    pub fn vec_stride(&self) -> usize {
        (self.restart + 3) * self.n
    }
    /// Solution in `vecs`.
    pub fn x(&self) -> usize {
        self.n
    }
}
