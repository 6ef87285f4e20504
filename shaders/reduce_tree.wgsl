// GMRES's workgroup sum of v (every invocation gets it): a tree over `red`, log2(64) = 6
// halvings, 7 barriers. Loaded before gmres.wgsl unless the host takes subgroup additions.

fn reduce_sum(tid: u32, v: f32) -> f32 {
    red[tid] = v;
    workgroupBarrier();
    for (var s = WORKGROUP_SIZE / 2u; s > 0u; s >>= 1u) {
        if (tid < s) { red[tid] += red[tid + s]; }
        workgroupBarrier();
    }
    let r = red[0];
    workgroupBarrier();
    return r;
}
