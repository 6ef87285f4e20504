// Per swimmer (one workgroup each), at the end of an RK stage: spreads the solved densities
// onto the quadrature points, accumulates the vertex pressures (first stage), turns the body
// frame rigid motion into the lab-frame rate of the state, and takes the RK2 stage:
// stage 0 writes k1 and the midpoint state, stage 1 advances y0 (unless the step is null or
// the swimmer failed) and pulls ring angles back onto the closure manifold.

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) tid: u32) {
    let b = swimmer_of(wid);
    if (b >= P.batch) { return; }
    let xo = off_x(b);
    // In one fluid spread.wgsl has spread every member's forces already (the neighbours'
    // pressures below read them).
    if (P.group == 1u) { spread_forces(b, tid); }
    storageBarrier();
    if (P.stage == 0u) {
        for (var v = tid; v < P.vertices; v += WORKGROUP_SIZE) {
            let i = tab_u[t_vertex_point() + v];
            let xi = vec2<f32>(geo[off_xf(b) + 2u * i], geo[off_xf(b) + 2u * i + 1u]);
            var p = 0.0;
            for (var q = 0u; q < P.nq; q++) {
                let d = xi - vec2<f32>(geo[off_xq(b) + 2u * q], geo[off_xq(b) + 2u * q + 1u]);
                p += dot(pressure_row(d), vec2<f32>(geo[off_fq(b) + 2u * q], geo[off_fq(b) + 2u * q + 1u]));
            }
            if (P.group > 1u) {
                // The other members' forces press on it too (lab frame: the pressure is a scalar).
                let fa = stage_pose(b);
                let x = to_lab(fa, xi);
                let g = group_members(b);
                for (var m = g.x; m < g.y; m++) {
                    if (m == b) { continue; }
                    let fm = stage_pose(m);
                    for (var q = 0u; q < P.nq; q++) {
                        let xq = to_lab(fm, vec2<f32>(geo[off_xq(m) + 2u * q], geo[off_xq(m) + 2u * q + 1u]));
                        let f = turn_to_lab(fm, vec2<f32>(geo[off_fq(m) + 2u * q], geo[off_fq(m) + 2u * q + 1u]));
                        p += dot(pressure_row(x - xq), f);
                    }
                }
            }
            sw[off_pressure(b) + v] += p / f32(P.substeps);
        }
    }
    if (tid != 0u) { return; }
    if (P.stage == 1u) { swu[off_flags(b) + FLAG_SUBSTEP] += 1u; }
    let nf = P.nf;
    let ys = stage_y(b);
    let body = vec3<f32>(vecs[xo + 2u * nf], vecs[xo + 2u * nf + 1u], vecs[xo + 2u * nf + 2u]);
    let c = cos(sw[ys + 2u]);
    let s = sin(sw[ys + 2u]);
    // In one fluid the last sweep's change of the coupling adds to GMRES's own residual.
    let res = sw[off_residual(b)] + select(0.0, geo[off_coupling(b)], P.group > 1u);
    sw[off_residual_max(b)] = max(sw[off_residual_max(b)], res);
    // Failed: a non-finite motion, a missed tolerance, or a vertex at or below the wall.
    let bad = !(abs(body.x) < 1e30 && abs(body.y) < 1e30 && abs(body.z) < 1e30) || !(res <= 10.0 * P.tol)
        || swu[off_flags(b) + FLAG_CONTACT] == 1u;
    if (bad && swu[off_flags(b) + FLAG_FAILED] == 0u) {
        swu[off_flags(b) + FLAG_FAILED] = 1u;
        // Back to the state at the start of the step; the swimmer stays there.
        for (var k = 0u; k < state_len(); k++) { sw[off_y0(b) + k] = sw[off_ystart(b) + k]; }
    }
    if (swu[off_flags(b) + FLAG_FAILED] == 1u) {
        for (var k = 0u; k < state_len(); k++) { sw[off_ytmp(b) + k] = sw[off_y0(b) + k]; }
        return;
    }
    var dy: array<f32, 3u + MAX_HINGES>;
    dy[0] = c * body.x - s * body.y;
    dy[1] = s * body.x + c * body.y;
    dy[2] = body.z;
    for (var j = 0u; j < P.shape; j++) { dy[3u + j] = sw[off_rates(b) + j]; }
    let len = state_len();
    if (P.stage == 0u) {
        for (var k = 0u; k < len; k++) {
            sw[off_k1(b) + k] = dy[k];
            sw[off_ytmp(b) + k] = sw[off_y0(b) + k] + 0.5 * P.dt * dy[k];
        }
    } else if (swu[off_flags(b) + FLAG_NULL] == 0u || P.group > 1u) {
        // (In one fluid a null swimmer holds its shape but drifts in the others' flow.)
        for (var k = 0u; k < len; k++) { sw[off_y0(b) + k] += P.dt * dy[k]; }
        var th: array<f32, MAX_HINGES>;
        load_theta(off_y0(b), &th);
        // A planned stroke's held variables (the host's mask): the closure correction
        // leaves them still.
        var held = vec2<u32>(0u);
        if (swu[off_flags(b) + FLAG_PLANNED] == 1u) { held = plan_held(b); }
        project_closed_holding(&th, held);
        for (var j = 0u; j < P.shape; j++) { sw[off_y0(b) + 3u + j] = th[j]; }
    }
}
