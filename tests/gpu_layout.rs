//! The GPU layout, checked without an adapter: the WGSL the host loads (the prelude
//! `shaders/common.wgsl` and every kernel, parsed with naga) against the host's mirror of it in
//! `src/gpu/layout.rs`. The structs member by member (name, offset, type) and in size; the
//! buffer offset functions of the prelude, evaluated from naga's IR for several layouts,
//! against the host's offsets; the named constants; and the kernels' entry points and
//! workgroup sizes. A change on one side alone fails here.

use chemoswim::gpu::layout::{FLAGS_LEN, Layout, Members, Params, SHARED_CONSTANTS, WORKGROUP_SIZE};
use chemoswim::gpu::{COMMON_WGSL, Kernel};
use naga::{BinaryOperator, Expression, Handle, Literal, Module, ScalarKind, Statement, TypeInner};
use std::collections::HashMap;

fn parse(source: &str) -> Module {
    naga::front::wgsl::parse_str(source).unwrap_or_else(|e| panic!("{}", e.emit_to_string(source)))
}

/// The prelude alone and every kernel as the host compiles it.
fn modules() -> Vec<(&'static str, Module)> {
    let mut all = vec![("common", parse(COMMON_WGSL))];
    all.extend(Kernel::ALL.iter().map(|k| (k.name(), parse(&k.wgsl()))));
    all
}

/// The scalar type of a struct member as Rust spells it (`u32`, `f32`), or naga's description.
fn scalar_name(module: &Module, ty: Handle<naga::Type>) -> String {
    match module.types[ty].inner {
        TypeInner::Scalar(s) if s.width == 4 => match s.kind {
            ScalarKind::Uint => "u32".into(),
            ScalarKind::Sint => "i32".into(),
            ScalarKind::Float => "f32".into(),
            other => format!("{other:?}"),
        },
        ref other => format!("{other:?}"),
    }
}

/// Host mirrors of the WGSL structs: name, members (name, offset, type) and size.
fn mirrors() -> Vec<(&'static str, Members, usize)> {
    vec![("Params", Params::MEMBERS, std::mem::size_of::<Params>())]
}

#[test]
fn every_wgsl_struct_matches_its_host_mirror() {
    let mirrors = mirrors();
    let mut matched = std::collections::BTreeSet::new();
    for (file, module) in modules() {
        for (_, ty) in module.types.iter() {
            let TypeInner::Struct { members, span } = &ty.inner else { continue };
            let name = ty.name.as_deref().unwrap_or("(unnamed)");
            let Some(&(_, host, size)) = mirrors.iter().find(|m| m.0 == name) else {
                panic!("{file}: WGSL struct {name} has no host mirror in src/gpu/layout.rs")
            };
            let wgsl: Vec<(String, usize, String)> = members
                .iter()
                .map(|m| (m.name.clone().unwrap_or_default(), m.offset as usize, scalar_name(&module, m.ty)))
                .collect();
            for i in 0..wgsl.len().max(host.len()) {
                let w = wgsl.get(i).map(|(n, o, t)| (n.as_str(), *o, t.as_str()));
                let h = host.get(i).copied();
                assert_eq!(h, w, "{file}: member {i} of {name}: host (name, offset, type) vs WGSL");
            }
            assert_eq!(size, *span as usize, "{file}: size of {name}, host vs WGSL");
            matched.insert(name.to_string());
        }
    }
    for (name, _, _) in &mirrors {
        assert!(matched.contains(*name), "host mirror {name} has no WGSL struct");
    }
}

/// A host offset: of swimmer `b`'s block (or a table section) for Krylov vector `j`.
type HostOffset = fn(&Layout, usize, usize) -> usize;

/// Every offset function of the prelude with the host's offset it must equal.
const OFFSETS: [(&str, HostOffset); 42] = [
    ("state_len", |l, _, _| l.state_len()),
    ("sw_stride", |l, _, _| l.sw_stride()),
    ("off_y0", |l, b, _| b * l.sw_stride() + l.y0()),
    ("off_ytmp", |l, b, _| b * l.sw_stride() + l.ytmp()),
    ("off_k1", |l, b, _| b * l.sw_stride() + l.k1()),
    ("off_ystart", |l, b, _| b * l.sw_stride() + l.ystart()),
    ("off_rates", |l, b, _| b * l.sw_stride() + l.rates()),
    ("off_flow", |l, b, _| b * l.sw_stride() + l.flow()),
    ("off_pressure", |l, b, _| b * l.sw_stride() + l.pressure()),
    ("off_residual", |l, b, _| b * l.sw_stride() + l.residual()),
    ("off_residual_max", |l, b, _| b * l.sw_stride() + l.residual_max()),
    ("off_flags", |_, b, _| b * FLAGS_LEN as usize),
    ("geo_stride", |l, _, _| l.geo_stride()),
    ("off_links", |l, b, _| b * l.geo_stride() + l.links()),
    ("off_xf", |l, b, _| b * l.geo_stride() + l.xf()),
    ("off_xq", |l, b, _| b * l.geo_stride() + l.xq()),
    ("off_fq", |l, b, _| b * l.geo_stride() + l.fq()),
    ("off_vdef", |l, b, _| b * l.geo_stride() + l.vdef()),
    ("off_plate", |l, b, _| b * l.geo_stride() + l.plate()),
    ("off_cross", |l, b, _| b * l.geo_stride() + l.cross()),
    ("off_coupling", |l, b, _| b * l.geo_stride() + l.coupling()),
    ("mat_stride", |l, _, _| l.mat_stride()),
    ("off_mat", |l, b, _| b * l.mat_stride()),
    ("off_balance", |l, b, _| b * l.mat_stride() + l.balance()),
    ("vec_stride", |l, _, _| l.vec_stride()),
    ("off_rhs", |l, b, _| b * l.vec_stride() + l.rhs()),
    ("off_x", |l, b, _| b * l.vec_stride() + l.x()),
    ("off_v", |l, b, j| b * l.vec_stride() + l.v(j)),
    ("off_unit_rhs", |l, b, _| b * l.vec_stride() + l.unit_rhs()),
    ("off_unit_x", |l, b, j| b * l.vec_stride() + l.unit_x(j)),
    ("off_unit_residual", |l, b, j| b * l.vec_stride() + l.unit_residual(j)),
    ("t_force_link", |l, _, _| l.force_link()),
    ("t_quad_link", |l, _, _| l.quad_link()),
    ("t_member_start", |l, _, _| l.member_start()),
    ("t_member_q", |l, _, _| l.member_q()),
    ("t_owner_start", |l, _, _| l.owner_start()),
    ("t_owner_j", |l, _, _| l.owner_j()),
    ("t_vertex_point", |l, _, _| l.vertex_point()),
    ("tf_force_s", |l, _, _| l.force_s()),
    ("tf_quad_s", |l, _, _| l.quad_s()),
    ("tf_member_w", |l, _, _| l.member_w()),
    ("tf_owner_w", |l, _, _| l.owner_w()),
];

/// Whether a WGSL function of the prelude is a layout offset (and so must have a host twin).
fn is_offset_function(name: &str) -> bool {
    name.starts_with("off_")
        || name.starts_with("t_")
        || name.starts_with("tf_")
        || name.ends_with("_stride")
        || name == "state_len"
}

/// Evaluates the straight-line integer functions of a module (the offset functions): calls,
/// returns, literals, constants, arguments, members of the uniform `P`, arithmetic and
/// `select`. `params` holds the uniform's u32 members by name.
struct Evaluator<'a> {
    module: &'a Module,
    params: &'a HashMap<String, i64>,
}

impl Evaluator<'_> {
    fn call(&self, function: Handle<naga::Function>, args: &[i64]) -> i64 {
        let f = &self.module.functions[function];
        let name = f.name.as_deref().unwrap_or("?");
        assert_eq!(f.arguments.len(), args.len(), "{name}: arguments");
        let mut results: HashMap<Handle<Expression>, i64> = HashMap::new();
        for statement in f.body.iter() {
            match statement {
                Statement::Emit(_) => {}
                Statement::Call { function, arguments, result } => {
                    let values: Vec<i64> = arguments.iter().map(|&a| self.expr(f, a, args, &results)).collect();
                    let value = self.call(*function, &values);
                    if let Some(r) = result {
                        results.insert(*r, value);
                    }
                }
                Statement::Return { value: Some(v) } => return self.expr(f, *v, args, &results),
                other => panic!("{name}: an offset function must be straight-line, found {other:?}"),
            }
        }
        panic!("{name}: no return")
    }

    fn expr(
        &self,
        f: &naga::Function,
        e: Handle<Expression>,
        args: &[i64],
        results: &HashMap<Handle<Expression>, i64>,
    ) -> i64 {
        let name = f.name.as_deref().unwrap_or("?");
        let value = |h| self.expr(f, h, args, results);
        match &f.expressions[e] {
            Expression::Literal(l) => literal(l),
            Expression::Constant(c) => self.global(self.module.constants[*c].init),
            Expression::FunctionArgument(i) => args[*i as usize],
            Expression::CallResult(_) => results[&e],
            Expression::Load { pointer } => match &f.expressions[*pointer] {
                Expression::AccessIndex { base, index } => match f.expressions[*base] {
                    Expression::GlobalVariable(g) if self.module.global_variables[g].name.as_deref() == Some("P") => {
                        let member = self.uniform_member(g, *index);
                        *self.params.get(&member).unwrap_or_else(|| panic!("{name}: P.{member} is not a u32 size"))
                    }
                    ref other => panic!("{name}: load from {other:?}"),
                },
                other => panic!("{name}: load through {other:?}"),
            },
            Expression::Binary { op, left, right } => {
                let (a, b) = (value(*left), value(*right));
                match op {
                    BinaryOperator::Add => a + b,
                    BinaryOperator::Subtract => a - b,
                    BinaryOperator::Multiply => a * b,
                    BinaryOperator::Divide => a / b,
                    BinaryOperator::Equal => i64::from(a == b),
                    BinaryOperator::NotEqual => i64::from(a != b),
                    other => panic!("{name}: operator {other:?}"),
                }
            }
            Expression::Select { condition, accept, reject } => {
                if value(*condition) != 0 {
                    value(*accept)
                } else {
                    value(*reject)
                }
            }
            other => panic!("{name}: expression {other:?}"),
        }
    }

    fn global(&self, e: Handle<Expression>) -> i64 {
        match &self.module.global_expressions[e] {
            Expression::Literal(l) => literal(l),
            other => panic!("constant {other:?}"),
        }
    }

    fn uniform_member(&self, g: Handle<naga::GlobalVariable>, index: u32) -> String {
        match &self.module.types[self.module.global_variables[g].ty].inner {
            TypeInner::Struct { members, .. } => members[index as usize].name.clone().unwrap(),
            other => panic!("P is {other:?}"),
        }
    }
}

fn literal(l: &Literal) -> i64 {
    match *l {
        Literal::U32(v) => i64::from(v),
        Literal::I32(v) => i64::from(v),
        Literal::Bool(v) => i64::from(v),
        Literal::AbstractInt(v) => v,
        other => panic!("literal {other:?}"),
    }
}

/// The uniform's u32 members by name as the host fills them for `layout`.
fn sizes(layout: &Layout) -> HashMap<String, i64> {
    let mut p: Params = bytemuck::Zeroable::zeroed();
    layout.write_sizes(&mut p);
    let words: &[u32] = bytemuck::cast_slice(std::slice::from_ref(&p));
    Params::MEMBERS
        .iter()
        .filter(|m| m.2 == "u32")
        .map(|&(name, offset, _)| (name.to_string(), i64::from(words[offset / 4])))
        .collect()
}

/// Layouts with sizes distinct from one another, so that an offset reading the wrong size
/// shows; stored and matrix-free, rigid and extensible (a strain per link after the angles),
/// with and without the hard contact's mobility vectors, alone and in one fluid (the coupling's block).
fn sample_layouts() -> [Layout; 4] {
    let chain = Layout {
        hinges: 7,
        shape: 7,
        vertices: 9,
        links: 8,
        nf: 13,
        nq: 29,
        n: 31,
        restart: 5,
        matrix_free: false,
        members: 41,
        owners: 43,
        hard_contact: false,
        group: 1,
    };
    let ring = Layout {
        hinges: 20,
        shape: 40,
        vertices: 20,
        links: 20,
        nf: 61,
        nq: 121,
        n: 125,
        restart: 30,
        matrix_free: true,
        members: 243,
        owners: 247,
        hard_contact: true,
        group: 1,
    };
    [
        chain,
        ring,
        Layout { matrix_free: true, group: 4, ..chain },
        Layout { shape: 15, hard_contact: true, group: 3, ..chain },
    ]
}

#[test]
fn the_kernels_offsets_are_the_hosts() {
    let module = parse(COMMON_WGSL);
    let host: HashMap<&str, HostOffset> = OFFSETS.iter().copied().collect();
    let wgsl: HashMap<&str, Handle<naga::Function>> =
        module.functions.iter().filter_map(|(h, f)| Some((f.name.as_deref()?, h))).collect();
    for name in wgsl.keys().filter(|n| is_offset_function(n)) {
        assert!(host.contains_key(name), "WGSL offset function {name} has no host offset in this test");
    }
    let mut checked = 0;
    for layout in sample_layouts() {
        let params = sizes(&layout);
        let eval = Evaluator { module: &module, params: &params };
        for (name, offset) in &host {
            let function = *wgsl.get(name).unwrap_or_else(|| panic!("host offset {name} has no WGSL function"));
            let arity = module.functions[function].arguments.len();
            for b in [0, 1, 6] {
                for j in [0, 2] {
                    let args = [b as i64, j as i64];
                    let device = eval.call(function, &args[..arity]);
                    let expected = offset(&layout, b, j) as i64;
                    assert_eq!(device, expected, "{name}(b = {b}, j = {j}) for {layout:?}: WGSL vs src/gpu/layout.rs");
                    checked += 1;
                }
            }
        }
    }
    assert!(checked > 100, "only {checked} offsets checked");
}

/// The u32 constants of a module by name.
fn u32_constants(module: &Module) -> HashMap<String, u32> {
    module
        .constants
        .iter()
        .filter_map(|(_, c)| match module.global_expressions[c.init] {
            Expression::Literal(Literal::U32(v)) => Some((c.name.clone()?, v)),
            _ => None,
        })
        .collect()
}

#[test]
fn the_named_constants_agree() {
    let common = u32_constants(&parse(COMMON_WGSL));
    for (name, value) in SHARED_CONSTANTS {
        assert_eq!(common.get(name), Some(&value), "{name}: WGSL (shaders/common.wgsl) vs src/gpu/layout.rs");
    }
    // Every u32 constant the kernels see is one of them (none of its own in a kernel), but the
    // capacity of GMRES's copy of the system, which the host writes itself (`wgsl_with`).
    for (file, module) in modules() {
        for (name, value) in u32_constants(&module).into_iter().filter(|(n, _)| n != "LOCAL_MATRIX_CAPACITY") {
            assert!(
                SHARED_CONSTANTS.contains(&(name.as_str(), value)),
                "{file}: WGSL constant {name} = {value} is not among layout::SHARED_CONSTANTS"
            );
        }
    }
}

#[test]
fn every_kernel_has_its_entry_point_and_workgroup_size() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| {
            let path = e.unwrap().path();
            let stem = path.file_stem()?.to_str()?.to_string();
            // The prelude, GMRES's two reductions and the plate's outline are loaded with the
            // kernels, not alone.
            (path.extension()? == "wgsl"
                && stem != "common"
                && stem != "plate_geometry"
                && !stem.starts_with("reduce_"))
            .then_some(stem)
        })
        .collect();
    files.sort();
    let mut kernels: Vec<String> = Kernel::ALL.iter().map(|k| k.name().to_string()).collect();
    kernels.sort();
    assert_eq!(kernels, files, "Kernel::ALL vs the kernels in shaders/");
    for kernel in Kernel::ALL {
        let own = std::fs::read_to_string(dir.join(format!("{}.wgsl", kernel.name()))).unwrap();
        assert_eq!(kernel.own_wgsl(), own, "{kernel:?}: the host's copy of its WGSL is stale");
        let module = parse(&kernel.wgsl());
        let entry = module.entry_points.iter().find(|e| e.name == Kernel::ENTRY_POINT);
        let entry = entry.unwrap_or_else(|| panic!("{kernel:?} has no entry point {}", Kernel::ENTRY_POINT));
        assert_eq!(entry.stage, naga::ShaderStage::Compute, "{kernel:?}");
        assert_eq!(entry.workgroup_size, [WORKGROUP_SIZE, 1, 1], "{kernel:?}: workgroup size");
    }
}

/// GMRES's workgroup memory: everything but the copy of the system is
/// `GMRES_WORKGROUP_VALUES` 4-byte values (what the host leaves room for), and the copy takes
/// exactly the capacity the host asks for.
#[test]
fn gmres_workgroup_memory_is_what_the_host_budgets() {
    use chemoswim::gpu::layout::GMRES_WORKGROUP_VALUES;
    let values = |capacity: u32| -> u32 {
        let options = chemoswim::gpu::KernelOptions { local_matrix_capacity: capacity, subgroup_reductions: false };
        let module = parse(&Kernel::Gmres.wgsl_with(options));
        let ctx = module.to_ctx();
        module
            .global_variables
            .iter()
            .filter(|(_, g)| g.space == naga::AddressSpace::WorkGroup)
            .map(|(_, g)| module.types[g.ty].inner.size(ctx) / 4)
            .sum()
    };
    assert_eq!(values(1), GMRES_WORKGROUP_VALUES + 1);
    assert_eq!(values(7225), GMRES_WORKGROUP_VALUES + 7225, "the paper's chain: 85 x 85");
}
