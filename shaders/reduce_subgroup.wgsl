// GMRES's workgroup sum of v (every invocation gets it) with subgroup additions: each
// subgroup's first active invocation writes its subgroup's sum into `red`, the others zero,
// and every invocation adds the 64 entries in the same order: 2 barriers instead of the tree's
// 7, whatever the subgroup width and however invocations map to subgroups. The host loads it
// before gmres.wgsl where the device offers subgroups.

fn reduce_sum(tid: u32, v: f32) -> f32 {
    let s = subgroupAdd(v);
    let first = subgroupExclusiveAdd(1u) == 0u;
    red[tid] = select(0.0, s, first);
    workgroupBarrier();
    var total = 0.0;
    for (var k = 0u; k < WORKGROUP_SIZE; k++) { total += red[k]; }
    workgroupBarrier();
    return total;
}
