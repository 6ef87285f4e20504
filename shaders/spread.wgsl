// Per swimmer (one workgroup each), swimmers in one fluid (P.group > 1): spreads the densities
// of the last solve onto the quadrature points, so that couple.wgsl (and finish.wgsl's
// neighbour pressures) read every member's current forces.

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) tid: u32) {
    let b = swimmer_of(wid);
    if (b >= P.batch) { return; }
    spread_forces(b, tid);
}
