// Per swimmer (one invocation each), at the start of an RK stage: the shape rates of the
// stage state (zero for a null step, the host's for a planned one) and the body-frame link
// geometry: direction, start, accumulated rate psi, deformation velocity of the start and
// stretch l / l_0 of every link.

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if (b >= P.batch) { return; }
    let y = stage_y(b);
    var th: array<f32, MAX_HINGES>;
    var a: array<f32, MAX_HINGES>;
    var r: array<f32, MAX_HINGES>;
    load_theta(y, &th);
    load_action(b, &a);
    if (swu[off_flags(b) + FLAG_NULL] == 1u || swu[off_flags(b) + FLAG_FAILED] == 1u) {
        for (var j = 0u; j < P.shape; j++) { r[j] = 0.0; }
    } else if (swu[off_flags(b) + FLAG_PLANNED] == 1u) {
        // The host's rates for this stage (the `stop` rule's held stroke).
        let at = plan_base(b) + (2u * swu[off_flags(b) + FLAG_SUBSTEP] + P.stage) * P.shape;
        for (var j = 0u; j < P.shape; j++) { r[j] = act[at + j]; }
    } else {
        admissible_rates(&th, &a, &r);
    }
    for (var j = 0u; j < P.shape; j++) { sw[off_rates(b) + j] = r[j]; }
    let l = P.link_length;
    var start = vec2<f32>(0.0);
    var vstart = vec2<f32>(0.0);
    var phi = 0.0;
    var psi = 0.0;
    for (var k = 0u; k < P.links; k++) {
        if (starts_arm(k)) {
            // A star's arm starts again at the hub, turned from link 1 (whose own rate is 0).
            phi = arm_rest(k) + th[k - 1u];
            psi = r[k - 1u];
            start = vec2<f32>(0.0);
            vstart = vec2<f32>(0.0);
        }
        let d = vec2<f32>(cos(phi), sin(phi));
        let o = off_links(b) + 8u * k;
        geo[o] = d.x;
        geo[o + 1u] = d.y;
        geo[o + 2u] = start.x;
        geo[o + 3u] = start.y;
        geo[o + 4u] = psi;
        geo[o + 5u] = vstart.x;
        geo[o + 6u] = vstart.y;
        if (extensible()) {
            // The link at its current length, stretching at l_0 times its strain rate.
            let stretch = 1.0 + th[P.hinges + k];
            geo[o + 7u] = stretch;
            start += (l * stretch) * d;
            vstart += (l * stretch) * psi * vec2<f32>(-d.y, d.x) + (l * r[P.hinges + k]) * d;
        } else {
            geo[o + 7u] = 1.0;
            start += l * d;
            vstart += l * psi * vec2<f32>(-d.y, d.x);
        }
        if (k < P.hinges && !starts_arm(k + 1u)) {
            phi += th[k];
            psi += r[k];
        }
    }
}
