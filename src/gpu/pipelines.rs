//! The WGSL kernels by name, their compute pipelines and the order they are dispatched in
//! within an RL step.

use super::layout::{GROUPS_PER_ROW, WORKGROUP_SIZE};

/// The WGSL prelude every kernel is loaded with (parameters, buffer layout, helpers).
pub const COMMON_WGSL: &str = include_str!("../../shaders/common.wgsl");
/// GMRES's workgroup sum by a tree of halvings (the default).
pub const REDUCE_TREE_WGSL: &str = include_str!("../../shaders/reduce_tree.wgsl");
/// GMRES's workgroup sum by subgroup additions (needs the device's subgroup feature).
pub const REDUCE_SUBGROUP_WGSL: &str = include_str!("../../shaders/reduce_subgroup.wgsl");
/// The plate's outline (nearest point, signed distance), for the kernels that meet it.
pub const PLATE_GEOMETRY_WGSL: &str = include_str!("../../shaders/plate_geometry.wgsl");

/// What the host chooses when it compiles the kernels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KernelOptions {
    /// Values of workgroup memory for GMRES's copy of the stored system (1: the copy is off).
    pub local_matrix_capacity: u32,
    /// GMRES's workgroup sums by subgroup additions instead of a tree.
    pub subgroup_reductions: bool,
}

impl Default for KernelOptions {
    fn default() -> Self {
        Self { local_matrix_capacity: 1, subgroup_reductions: false }
    }
}

/// One WGSL compute kernel (a file of `shaders/`, entry point [`Kernel::ENTRY_POINT`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// The null-action check of the step's shape path, once per RL step; one invocation per
    /// swimmer.
    Shape,
    /// The stage's hinge rates and link geometry; one invocation per swimmer.
    Prepare,
    /// The plate's nearest points, steric load, contact and image plane (only with an
    /// obstacle); one workgroup per swimmer.
    Plate,
    /// Force and quadrature points and the bordered system; one workgroup per swimmer.
    Assemble,
    /// One GMRES restart cycle; one workgroup per swimmer.
    Gmres,
    /// The hard contact's rounds between GMRES's solves (only with `constrain`); one
    /// workgroup per swimmer.
    Contact,
    /// Swimmers in one fluid: the solved densities onto the quadrature points before a
    /// coupling sweep; one workgroup per swimmer.
    Spread,
    /// Swimmers in one fluid: a block-Jacobi sweep, the group's other members' flow into the
    /// no-slip rows' right-hand side; one workgroup per swimmer.
    Couple,
    /// Densities, pressures, the rigid motion and the RK2 stage; one workgroup per swimmer.
    Finish,
}

impl Kernel {
    /// Every kernel, in the order of a stage (`Shape` runs once per step before the first).
    pub const ALL: [Kernel; 9] = [
        Kernel::Shape,
        Kernel::Prepare,
        Kernel::Plate,
        Kernel::Assemble,
        Kernel::Gmres,
        Kernel::Contact,
        Kernel::Spread,
        Kernel::Couple,
        Kernel::Finish,
    ];

    /// The entry point of every kernel.
    pub const ENTRY_POINT: &str = "main";

    /// The kernel's name (its file in `shaders/` without `.wgsl`).
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Shape => "shape",
            Kernel::Prepare => "prepare",
            Kernel::Plate => "plate",
            Kernel::Assemble => "assemble",
            Kernel::Gmres => "gmres",
            Kernel::Contact => "contact",
            Kernel::Spread => "spread",
            Kernel::Couple => "couple",
            Kernel::Finish => "finish",
        }
    }

    /// The kernel's own WGSL, without the prelude.
    pub fn own_wgsl(self) -> &'static str {
        match self {
            Kernel::Shape => include_str!("../../shaders/shape.wgsl"),
            Kernel::Prepare => include_str!("../../shaders/prepare.wgsl"),
            Kernel::Plate => include_str!("../../shaders/plate.wgsl"),
            Kernel::Assemble => include_str!("../../shaders/assemble.wgsl"),
            Kernel::Gmres => include_str!("../../shaders/gmres.wgsl"),
            Kernel::Contact => include_str!("../../shaders/contact.wgsl"),
            Kernel::Spread => include_str!("../../shaders/spread.wgsl"),
            Kernel::Couple => include_str!("../../shaders/couple.wgsl"),
            Kernel::Finish => include_str!("../../shaders/finish.wgsl"),
        }
    }

    /// The WGSL the device compiles with the default [`KernelOptions`].
    pub fn wgsl(self) -> String {
        self.wgsl_with(KernelOptions::default())
    }

    /// The WGSL the device compiles with `options`: the capacity of GMRES's copy of the system
    /// in workgroup memory (`LOCAL_MATRIX_CAPACITY`), the prelude, GMRES's reduction
    /// (`reduce_tree.wgsl` or `reduce_subgroup.wgsl`; naga 30 takes subgroup operations on
    /// the device's feature alone, without WGSL's `enable subgroups;`) or the plate's outline
    /// (`plate_geometry.wgsl`, for the plate and contact kernels), and the kernel.
    pub fn wgsl_with(self, options: KernelOptions) -> String {
        let reduction = match (self, options.subgroup_reductions) {
            (Kernel::Gmres, true) => REDUCE_SUBGROUP_WGSL,
            (Kernel::Gmres, false) => REDUCE_TREE_WGSL,
            (Kernel::Plate | Kernel::Contact, _) => PLATE_GEOMETRY_WGSL,
            _ => "",
        };
        format!(
            "const LOCAL_MATRIX_CAPACITY: u32 = {}u;\n{COMMON_WGSL}\n{reduction}\n{}",
            options.local_matrix_capacity.max(1),
            self.own_wgsl()
        )
    }

    /// Workgroups `(x, y)` of a dispatch over `batch` swimmers: one invocation per swimmer
    /// for the per-swimmer kernels, otherwise one workgroup per swimmer in rows of
    /// [`GROUPS_PER_ROW`].
    pub fn workgroups(self, batch: usize) -> (u32, u32) {
        let b = batch as u32;
        match self {
            Kernel::Shape | Kernel::Prepare => (b.div_ceil(WORKGROUP_SIZE), 1),
            Kernel::Plate
            | Kernel::Assemble
            | Kernel::Gmres
            | Kernel::Contact
            | Kernel::Spread
            | Kernel::Couple
            | Kernel::Finish => (b.min(GROUPS_PER_ROW), b.div_ceil(GROUPS_PER_ROW)),
        }
    }
}

/// A compute pipeline for every kernel.
pub(super) struct Pipelines {
    shape: wgpu::ComputePipeline,
    prepare: wgpu::ComputePipeline,
    plate: wgpu::ComputePipeline,
    assemble: wgpu::ComputePipeline,
    gmres: wgpu::ComputePipeline,
    contact: wgpu::ComputePipeline,
    spread: wgpu::ComputePipeline,
    couple: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
}

/// What one RL step dispatches.
pub(super) struct StepPlan {
    /// Swimmers.
    pub batch: usize,
    /// RK2 substeps.
    pub substeps: usize,
    /// GMRES restart cycles per solve.
    pub cycles: usize,
    /// Whether the plate kernel runs (there is an obstacle).
    pub plate: bool,
    /// Whether the hard contact's rounds run after each stage's solve (`constrain`).
    pub hard_contact: bool,
    /// Swimmers in one fluid: coupling sweeps after each stage's first solve (0: alone).
    pub sweeps: usize,
    /// Whether the shape check runs first (it starts the step).
    pub shape: bool,
    /// The solves recorded after it.
    pub solves: Solves,
}

/// The solves of an RL step that [`Pipelines::record_step`] records.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Solves {
    /// None (the host plans the strokes the `stop` rule holds before they run).
    None,
    /// Every stage of every substep.
    All,
    /// The first stage of the first substep (what the kernel parity tests inspect).
    First,
}

impl Pipelines {
    /// Compiles every kernel with the prelude for bindings laid out as `bind_group_layout`,
    /// with `options`.
    pub fn new(device: &wgpu::Device, bind_group_layout: &wgpu::BindGroupLayout, options: KernelOptions) -> Self {
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("chemoswim"),
            bind_group_layouts: &[Some(bind_group_layout)],
            immediate_size: 0,
        });
        let compile = |kernel: Kernel| {
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(kernel.name()),
                source: wgpu::ShaderSource::Wgsl(kernel.wgsl_with(options).into()),
            });
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(kernel.name()),
                layout: Some(&layout),
                module: &module,
                entry_point: Some(Kernel::ENTRY_POINT),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        Self {
            shape: compile(Kernel::Shape),
            prepare: compile(Kernel::Prepare),
            plate: compile(Kernel::Plate),
            assemble: compile(Kernel::Assemble),
            gmres: compile(Kernel::Gmres),
            contact: compile(Kernel::Contact),
            spread: compile(Kernel::Spread),
            couple: compile(Kernel::Couple),
            finish: compile(Kernel::Finish),
        }
    }

    /// The pipeline of `kernel`.
    pub fn get(&self, kernel: Kernel) -> &wgpu::ComputePipeline {
        match kernel {
            Kernel::Shape => &self.shape,
            Kernel::Prepare => &self.prepare,
            Kernel::Plate => &self.plate,
            Kernel::Assemble => &self.assemble,
            Kernel::Gmres => &self.gmres,
            Kernel::Contact => &self.contact,
            Kernel::Spread => &self.spread,
            Kernel::Couple => &self.couple,
            Kernel::Finish => &self.finish,
        }
    }

    /// Records (the part `plan` names of) an RL step into `pass`: `Shape` once, then for every
    /// substep and RK stage (bound to that stage's uniform) `Prepare`, `Plate` (with an
    /// obstacle only), `Assemble`, `cycles` of `Gmres`, with hard contact three rounds of
    /// `Contact` and `cycles` of `Gmres` (the mobility's unit loads) and a last `Contact`, in
    /// one fluid `sweeps` rounds of `Spread`, `Couple` and `cycles` of `Gmres` and a last
    /// `Spread` and `Couple`, and `Finish`.
    pub fn record_step(&self, pass: &mut wgpu::ComputePass<'_>, bind_groups: &[wgpu::BindGroup; 2], plan: &StepPlan) {
        let dispatch = |pass: &mut wgpu::ComputePass<'_>, kernel: Kernel, times: usize| {
            let (x, y) = kernel.workgroups(plan.batch);
            pass.set_pipeline(self.get(kernel));
            for _ in 0..times {
                pass.dispatch_workgroups(x, y, 1);
            }
        };
        pass.set_bind_group(0, &bind_groups[0], &[]);
        if plan.shape {
            dispatch(pass, Kernel::Shape, 1);
        }
        let (substeps, stages) = match plan.solves {
            Solves::None => (0, 0),
            Solves::All => (plan.substeps, 2),
            Solves::First => (1, 1),
        };
        for _ in 0..substeps {
            for bind_group in &bind_groups[..stages] {
                pass.set_bind_group(0, bind_group, &[]);
                dispatch(pass, Kernel::Prepare, 1);
                if plan.plate {
                    dispatch(pass, Kernel::Plate, 1);
                }
                dispatch(pass, Kernel::Assemble, 1);
                dispatch(pass, Kernel::Gmres, plan.cycles);
                if plan.hard_contact {
                    for _ in 0..3 {
                        dispatch(pass, Kernel::Contact, 1);
                        dispatch(pass, Kernel::Gmres, plan.cycles);
                    }
                    dispatch(pass, Kernel::Contact, 1);
                }
                if plan.sweeps > 0 {
                    // Block-Jacobi sweeps of the coupled system, and a last coupling that
                    // measures what is left (and spreads the forces finish's pressures read).
                    for _ in 0..plan.sweeps {
                        dispatch(pass, Kernel::Spread, 1);
                        dispatch(pass, Kernel::Couple, 1);
                        dispatch(pass, Kernel::Gmres, plan.cycles);
                    }
                    dispatch(pass, Kernel::Spread, 1);
                    dispatch(pass, Kernel::Couple, 1);
                }
                dispatch(pass, Kernel::Finish, 1);
            }
        }
    }
}
