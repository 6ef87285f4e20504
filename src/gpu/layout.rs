//! Host mirrors of what the kernels and the host must agree on: the WGSL structs, the named
//! constants of `shaders/common.wgsl` and the per-swimmer buffer layout. `tests/gpu_layout.rs`
//! checks every item here against the WGSL, so a change on one side alone fails there.

use bytemuck::{Pod, Zeroable};

/// The members of a host mirror of a WGSL struct: name, byte offset and scalar type, in
/// declaration order.
pub type Members = &'static [(&'static str, usize, &'static str)];

/// Declares a `#[repr(C)]` host mirror of a WGSL struct and lists its members as `MEMBERS`,
/// taken from the declaration itself so that the list cannot miss a field.
macro_rules! wgsl_mirror {
    ($(#[$meta:meta])* pub struct $name:ident { $(pub $field:ident: $ty:ident,)* }) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Debug, Clone, Copy, Pod, Zeroable)]
        pub struct $name {
            $(pub $field: $ty,)*
        }

        impl $name {
            /// The members in declaration order: name, byte offset and scalar type.
            pub const MEMBERS: Members =
                &[$((stringify!($field), std::mem::offset_of!($name, $field), stringify!($ty)),)*];
        }
    };
}

wgsl_mirror! {
    /// Mirrors `struct Params` of `shaders/common.wgsl`, field for field (the fields are the
    /// sizes and constants described there).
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
        pub alpha: f32,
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
        pub cgs2: u32,
        pub local_matrix: u32,
        pub arms: u32,
        pub arm_links: u32,
        pub shape: u32,
        pub strain: f32,
        pub strain_rate: f32,
        pub hard_contact: u32,
        pub contact_reach: f32,
        pub contact_force: f32,
        pub group: u32,
        pub touch_reach2: f32,
        pub spare0: u32,
        pub spare1: u32,
    }
}

/// u32 per swimmer in `swu`: the flags below.
pub const FLAGS_LEN: u32 = 8;
/// Flag: the step is null (the shape path leaves the bounds or crosses links).
pub const FLAG_NULL: u32 = 0;
/// Flag: GMRES iterations of the step.
pub const FLAG_ITERATIONS: u32 = 1;
/// Flag: the swimmer failed in some solve of the step and was put back where it began.
pub const FLAG_FAILED: u32 = 2;
/// Flag: a vertex was at or below the wall, or on or inside the plate, in some solve of the
/// step (the swimmer is failed with it).
pub const FLAG_CONTACT: u32 = 3;
/// Flag: the host planned the step's hinge rates (the `stop` rule held some hinges or vertex
/// distances): `prepare` reads them from the stroke plan after the actions instead of
/// projecting the action.
pub const FLAG_PLANNED: u32 = 4;
/// Flag: substeps of the step done so far (`finish` counts them; the stroke plan's index).
pub const FLAG_SUBSTEP: u32 = 5;
/// Flag (hard contact): the system GMRES solves now, 0 the stage's own, 1..3 the mobility's
/// unit load `j - 1`, 4 and above none; `contact.wgsl` steps it on.
pub const FLAG_SOLVE: u32 = 6;
/// Flag (hard contact): in some stage of the step a vertex within reach closed in on a wall, so
/// the contact kernel computed forces (`constrain`); under `comply` the host steps such a
/// swimmer again on the CPU, whose hinges may yield.
pub const FLAG_PUSHED: u32 = 7;
/// Words after a swimmer's planned stage rates in the stroke plan: the bit mask of the shape
/// variables the plan holds still (bit `j % 32` of word `j / 32`; [`MAX_HINGES`] bits), which
/// `finish`'s ring closure correction leaves where they are.
pub const PLAN_HELD_WORDS: u32 = 2;
/// Kind of the ambient flow (first value of the swimmer's flow block): none.
pub const FLOW_NONE: u32 = 0;
/// Kind of the ambient flow: uniform `(kind, ux, uy, 0)`.
pub const FLOW_UNIFORM: u32 = 1;
/// Kind of the ambient flow: cellular vortices `(kind, speed, cell, 0)`.
pub const FLOW_VORTICES: u32 = 2;
/// Most hinges the kernels support (the size of their per-invocation angle arrays).
pub const MAX_HINGES: u32 = 64;
/// Most unknowns of a swimmer's system (the size of GMRES's workgroup vectors).
pub const MAX_SYSTEM: u32 = 512;
/// Most Krylov vectors per GMRES restart cycle.
pub const MAX_RESTART: u32 = 32;
/// 4-byte values of workgroup memory the GMRES kernel declares besides its copy of the system
/// (reduction scratch, the preconditioned product, the Jacobi diagonal, the Hessenberg matrix
/// and Givens data, the Gram-Schmidt partial sums; checked against the WGSL by
/// `tests/gpu_layout.rs`).
pub const GMRES_WORKGROUP_VALUES: u32 = 4386;
/// Invocations per workgroup of every kernel.
pub const WORKGROUP_SIZE: u32 = 64;
/// Workgroups per row of a dispatch with one workgroup per swimmer (larger batches take more
/// rows; the limit of a dispatch's dimension).
pub const GROUPS_PER_ROW: u32 = 65535;

/// Every named constant above with its WGSL name (the same), for the layout test.
pub const SHARED_CONSTANTS: [(&str, u32); 18] = [
    ("FLAGS_LEN", FLAGS_LEN),
    ("FLAG_NULL", FLAG_NULL),
    ("FLAG_ITERATIONS", FLAG_ITERATIONS),
    ("FLAG_FAILED", FLAG_FAILED),
    ("FLAG_CONTACT", FLAG_CONTACT),
    ("FLAG_PLANNED", FLAG_PLANNED),
    ("FLAG_SUBSTEP", FLAG_SUBSTEP),
    ("FLAG_SOLVE", FLAG_SOLVE),
    ("FLAG_PUSHED", FLAG_PUSHED),
    ("PLAN_HELD_WORDS", PLAN_HELD_WORDS),
    ("FLOW_NONE", FLOW_NONE),
    ("FLOW_UNIFORM", FLOW_UNIFORM),
    ("FLOW_VORTICES", FLOW_VORTICES),
    ("MAX_HINGES", MAX_HINGES),
    ("MAX_SYSTEM", MAX_SYSTEM),
    ("MAX_RESTART", MAX_RESTART),
    ("WORKGROUP_SIZE", WORKGROUP_SIZE),
    ("GROUPS_PER_ROW", GROUPS_PER_ROW),
];

/// Offsets (in elements) of the per-swimmer blocks and of the discretization tables, as the
/// offset functions of `shaders/common.wgsl` compute them. Offsets are within a swimmer's
/// block; swimmer `b`'s block starts at `b` times the buffer's stride.
#[derive(Debug, Clone, Copy)]
pub struct Layout {
    /// Hinges (the angles of the shape).
    pub hinges: usize,
    /// Shape variables: the angles, then with extensible links one strain per link.
    pub shape: usize,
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
    /// Quadrature members of the force points (entries of `member_q`).
    pub members: usize,
    /// Force-point owners of the quadrature points (entries of `owner_j`).
    pub owners: usize,
    /// Whether the hard contact's mobility solves have their vectors (`constrain`).
    pub hard_contact: bool,
    /// Swimmers per fluid (1: each alone); above 1 `geo` holds the coupling's block.
    pub group: usize,
}

impl Layout {
    /// Sets the size fields of `params` (those the offset functions read) from this layout:
    /// the one place they are filled.
    pub fn write_sizes(&self, params: &mut Params) {
        params.hinges = self.hinges as u32;
        params.shape = self.shape as u32;
        params.vertices = self.vertices as u32;
        params.links = self.links as u32;
        params.nf = self.nf as u32;
        params.nq = self.nq as u32;
        params.n = self.n as u32;
        params.restart = self.restart as u32;
        params.nm = self.members as u32;
        params.no = self.owners as u32;
        params.matrix_free = u32::from(self.matrix_free);
        params.hard_contact = u32::from(self.hard_contact);
        params.group = self.group as u32;
    }

    /// `3 + shape`: pose `(x, y, heading)` and the shape (angles, then any strains).
    pub fn state_len(&self) -> usize {
        3 + self.shape
    }
    /// f32 per swimmer in `sw`.
    pub fn sw_stride(&self) -> usize {
        4 * self.state_len() + self.shape + 4 + self.vertices + 2
    }
    /// State at the start of a substep.
    pub fn y0(&self) -> usize {
        0
    }
    /// Midpoint state of a substep (the stage-1 state).
    pub fn ytmp(&self) -> usize {
        self.state_len()
    }
    /// Rate of the state at stage 0.
    pub fn k1(&self) -> usize {
        2 * self.state_len()
    }
    /// State at the start of the step (where a refused or failed swimmer is put back).
    pub fn ystart(&self) -> usize {
        3 * self.state_len()
    }
    /// Shape rates of the stage (hinge rates, then any strain rates).
    pub fn rates(&self) -> usize {
        4 * self.state_len()
    }
    /// Ambient flow `(kind, a, b, 0)`, `kind` one of the `FLOW_` constants.
    pub fn flow(&self) -> usize {
        self.rates() + self.shape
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
        8 * self.links + 4 * self.nf + 4 * self.nq + 8 + if self.group > 1 { 2 * self.nf + 2 } else { 0 }
    }
    /// Links in `geo` (8 values each: direction, start, psi, deformation velocity of the start,
    /// stretch `l / l_0`, 1 for a rigid link).
    pub fn links(&self) -> usize {
        0
    }
    /// Force points in `geo`.
    pub fn xf(&self) -> usize {
        self.links() + 8 * self.links
    }
    /// Quadrature points in `geo`.
    pub fn xq(&self) -> usize {
        self.xf() + 2 * self.nf
    }
    /// Densities at the quadrature points in `geo`.
    pub fn fq(&self) -> usize {
        self.xq() + 2 * self.nq
    }
    /// Deformation velocities of the force points in `geo`.
    pub fn vdef(&self) -> usize {
        self.fq() + 2 * self.nq
    }
    /// The plate's block in `geo` (8 values, written by `plate.wgsl` when there is an
    /// obstacle): the image plane as the height of vertex 0 above it and its body-frame normal
    /// `(h0, nx, ny)`, whether there is one, the plate's steric force (body frame) and torque
    /// about vertex 0, and whether a vertex is on or inside the plate.
    pub fn plate(&self) -> usize {
        self.vdef() + 2 * self.nf
    }
    /// In one fluid: the flow the group's other members drive at the force points (body frame,
    /// `2 nf` values) as the no-slip rows' right-hand side holds it after the last coupling
    /// sweep (`couple.wgsl`).
    pub fn cross(&self) -> usize {
        self.plate() + 8
    }
    /// In one fluid: the coupling's relative change in the last sweep (then a spare value).
    pub fn coupling(&self) -> usize {
        self.cross() + 2 * self.nf
    }
    /// f32 per swimmer in `mat`: the whole system, or (matrix-free) the balance rows and the
    /// diagonal.
    pub fn mat_stride(&self) -> usize {
        if self.matrix_free { 4 * self.n } else { self.n * self.n }
    }
    /// First balance row in `mat` (zero force in x); the other two follow, `n` apart.
    pub fn balance(&self) -> usize {
        if self.matrix_free { 0 } else { 2 * self.nf * self.n }
    }
    /// f32 per swimmer in `vecs`.
    pub fn vec_stride(&self) -> usize {
        (self.restart + 3) * self.n + if self.hard_contact { 4 * self.n + 4 } else { 0 }
    }
    /// Right-hand side in `vecs`.
    pub fn rhs(&self) -> usize {
        0
    }
    /// Solution in `vecs`.
    pub fn x(&self) -> usize {
        self.rhs() + self.n
    }
    /// Krylov basis vector `j` in `vecs`.
    pub fn v(&self, j: usize) -> usize {
        self.rhs() + (2 + j) * self.n
    }
    /// With hard contact: the mobility's unit load in `vecs` (`e_j` on balance row `j`).
    pub fn unit_rhs(&self) -> usize {
        self.rhs() + (self.restart + 3) * self.n
    }
    /// With hard contact: the response to the unit load on balance row `j` in `vecs`.
    pub fn unit_x(&self, j: usize) -> usize {
        self.unit_rhs() + (1 + j) * self.n
    }
    /// With hard contact: the relative residual of response `j` in `vecs`.
    pub fn unit_residual(&self, j: usize) -> usize {
        self.unit_rhs() + 4 * self.n + j
    }
    /// Link of every force point in `tab_u`.
    pub fn force_link(&self) -> usize {
        0
    }
    /// Link of every quadrature point in `tab_u`.
    pub fn quad_link(&self) -> usize {
        self.nf
    }
    /// Start of every force point's members in `tab_u` (`nf + 1` values).
    pub fn member_start(&self) -> usize {
        self.nf + self.nq
    }
    /// Quadrature point of every member in `tab_u`.
    pub fn member_q(&self) -> usize {
        self.member_start() + self.nf + 1
    }
    /// Start of every quadrature point's owners in `tab_u` (`nq + 1` values).
    pub fn owner_start(&self) -> usize {
        self.member_q() + self.members
    }
    /// Force point of every owner in `tab_u`.
    pub fn owner_j(&self) -> usize {
        self.owner_start() + self.nq + 1
    }
    /// Force point at every vertex in `tab_u`.
    pub fn vertex_point(&self) -> usize {
        self.owner_j() + self.owners
    }
    /// u32 in `tab_u`.
    pub fn tab_u_len(&self) -> usize {
        self.vertex_point() + self.vertices
    }
    /// Arc length of every force point in `tab_f`.
    pub fn force_s(&self) -> usize {
        0
    }
    /// Arc length of every quadrature point in `tab_f`.
    pub fn quad_s(&self) -> usize {
        self.nf
    }
    /// Weight of every member in `tab_f`.
    pub fn member_w(&self) -> usize {
        self.nf + self.nq
    }
    /// Weight of every owner in `tab_f`.
    pub fn owner_w(&self) -> usize {
        self.member_w() + self.members
    }
    /// f32 in `tab_f`.
    pub fn tab_f_len(&self) -> usize {
        self.owner_w() + self.owners
    }
}
