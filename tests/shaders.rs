//! Every WGSL kernel in shaders/ parses and validates with naga (no adapter needed), as the
//! host loads it: the prelude alone, and each kernel with the prelude and the constants the
//! host prepends (GMRES also with room for the paper's chain's system in workgroup memory;
//! the plate and contact kernels with the plate's outline).

use chemoswim::gpu::{COMMON_WGSL, Kernel, KernelOptions, PLATE_GEOMETRY_WGSL, REDUCE_SUBGROUP_WGSL, REDUCE_TREE_WGSL};

fn validate(what: &str, source: &str) {
    let module =
        naga::front::wgsl::parse_str(source).unwrap_or_else(|e| panic!("{what}: {}", e.emit_to_string(source)));
    // Subgroup operations are allowed in compute shaders, as a device with the feature does.
    naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::SUBGROUP)
        .subgroup_stages(naga::valid::ShaderStages::COMPUTE)
        .subgroup_operations(naga::valid::SubgroupOperationSet::all())
        .validate(&module)
        .unwrap_or_else(|e| panic!("{what}: {}", e.emit_to_string(source)));
}

#[test]
fn every_shader_parses_and_validates() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    assert_eq!(std::fs::read_to_string(dir.join("common.wgsl")).unwrap(), COMMON_WGSL, "the host's prelude is stale");
    validate("common.wgsl", COMMON_WGSL);
    let mut checked = 1;
    for kernel in Kernel::ALL {
        validate(&format!("{}.wgsl", kernel.name()), &kernel.wgsl());
        checked += 1;
    }
    for (local_matrix_capacity, subgroup_reductions) in [(85 * 85, false), (1, true), (85 * 85, true)] {
        let options = KernelOptions { local_matrix_capacity, subgroup_reductions };
        validate(&format!("gmres.wgsl with {options:?}"), &Kernel::Gmres.wgsl_with(options));
    }
    for (name, text) in [
        ("reduce_tree", REDUCE_TREE_WGSL),
        ("reduce_subgroup", REDUCE_SUBGROUP_WGSL),
        ("plate_geometry", PLATE_GEOMETRY_WGSL),
    ] {
        assert_eq!(std::fs::read_to_string(dir.join(format!("{name}.wgsl"))).unwrap(), text, "{name}: stale");
        checked += 1;
    }
    let files = std::fs::read_dir(&dir)
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "wgsl"));
    assert_eq!(
        checked,
        files.count(),
        "every file in shaders/ is the prelude, a kernel, a GMRES reduction or the plate's outline"
    );
}
