// Per swimmer (one workgroup each), swimmers in one fluid (P.group > 1): one block-Jacobi
// sweep of the group's coupled system. The flow the group's other members drive at this
// swimmer's force points (their quadrature forces of the last solve, spread.wgsl; the
// medium's Stokeslet and the floor's images of the source, as the CPU's cross blocks) enters
// its no-slip rows as an ambient flow does: the right-hand side holds the last sweep's flow
// (off_cross), so a sweep adds the change, and GMRES then solves the swimmer's own system
// again, warm-started. The change's norm relative to the right-hand side's (off_coupling) is
// what the coupled system's residual has beyond GMRES's after the last sweep; finish adds it.
// Force points of two members closer than sqrt(P.touch_reach2) flag contact, which fails the
// swimmer, as the CPU refuses the solve of touching bodies (the host then steps the group on
// the CPU).

var<workgroup> change: array<f32, WORKGROUP_SIZE>;
var<workgroup> size: array<f32, WORKGROUP_SIZE>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) tid: u32) {
    let b = swimmer_of(wid);
    if (b >= P.batch) { return; }
    let fa = stage_pose(b);
    let g = group_members(b);
    var dc = 0.0;
    var rs = 0.0;
    var touching = false;
    for (var i = tid; i < P.nf; i += WORKGROUP_SIZE) {
        let x = to_lab(fa, vec2<f32>(geo[off_xf(b) + 2u * i], geo[off_xf(b) + 2u * i + 1u]));
        var u = vec2<f32>(0.0);
        for (var m = g.x; m < g.y; m++) {
            if (m == b) { continue; }
            u += member_flow(m, x);
            let fm = stage_pose(m);
            for (var j = 0u; j < P.nf; j++) {
                let d = x - to_lab(fm, vec2<f32>(geo[off_xf(m) + 2u * j], geo[off_xf(m) + 2u * j + 1u]));
                if (dot(d, d) < P.touch_reach2) { touching = true; }
            }
        }
        let ub = turn_to_body(fa, u * P.inv_mu);
        let c = off_cross(b) + 2u * i;
        let old = vec2<f32>(geo[c], geo[c + 1u]);
        geo[c] = ub.x;
        geo[c + 1u] = ub.y;
        let r = off_rhs(b) + 2u * i;
        let rhs = vec2<f32>(vecs[r], vecs[r + 1u]) + old - ub;
        vecs[r] = rhs.x;
        vecs[r + 1u] = rhs.y;
        dc += dot(ub - old, ub - old);
        rs += dot(rhs, rhs);
    }
    if (touching) { swu[off_flags(b) + FLAG_CONTACT] = 1u; }
    change[tid] = dc;
    size[tid] = rs;
    workgroupBarrier();
    for (var s = WORKGROUP_SIZE / 2u; s > 0u; s >>= 1u) {
        if (tid < s) {
            change[tid] += change[tid + s];
            size[tid] += size[tid + s];
        }
        workgroupBarrier();
    }
    if (tid == 0u) {
        // The balance rows' right-hand side (the external load) counts in the norm too.
        var load = 0.0;
        for (var k = 0u; k < 3u; k++) { load += vecs[off_rhs(b) + 2u * P.nf + k] * vecs[off_rhs(b) + 2u * P.nf + k]; }
        geo[off_coupling(b)] = sqrt(change[0]) / max(sqrt(size[0] + load), 1e-30);
    }
}
