// The null-action check of one RL step, one invocation per swimmer: integrates the shape
// alone over the step with the same RK2 and rate law as the hydrodynamics, checks every
// substep, writes the null flag and resets the step's accumulators.

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if (b >= P.batch) { return; }
    var th: array<f32, MAX_HINGES>;
    var a: array<f32, MAX_HINGES>;
    var r: array<f32, MAX_HINGES>;
    var mid: array<f32, MAX_HINGES>;
    load_theta(off_y0(b), &th);
    load_action(b, &a);
    var ok = true;
    for (var s = 0u; s < P.substeps; s++) {
        admissible_rates(&th, &a, &r);
        for (var j = 0u; j < P.shape; j++) { mid[j] = th[j] + 0.5 * P.dt * r[j]; }
        admissible_rates(&mid, &a, &r);
        for (var j = 0u; j < P.shape; j++) { th[j] += P.dt * r[j]; }
        project_closed(&th);
        if (!shape_admissible(&th)) { ok = false; break; }
    }
    swu[off_flags(b) + FLAG_NULL] = select(1u, 0u, ok);
    swu[off_flags(b) + FLAG_ITERATIONS] = 0u;
    swu[off_flags(b) + FLAG_FAILED] = 0u;
    swu[off_flags(b) + FLAG_CONTACT] = 0u;
    swu[off_flags(b) + FLAG_PLANNED] = 0u;
    swu[off_flags(b) + FLAG_SUBSTEP] = 0u;
    swu[off_flags(b) + FLAG_PUSHED] = 0u;
    for (var v = 0u; v < P.vertices; v++) { sw[off_pressure(b) + v] = 0.0; }
    sw[off_residual(b)] = 0.0;
    sw[off_residual_max(b)] = 0.0;
    for (var k = 0u; k < state_len(); k++) { sw[off_ystart(b) + k] = sw[off_y0(b) + k]; }
}
