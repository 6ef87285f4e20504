// Per swimmer (one workgroup each): places the force and quadrature points from the link
// geometry, then assembles the bordered regularized-Stokeslet system K x = rhs in the body
// frame (no slip at the force points, zero force, zero torque about vertex 0).
// With the wall (P.wall == 1) the no-slip blocks gain the wall's images, rotated into the
// body frame (carried_block_wall), and the balance rows' right-hand side is the external
// force and torque on the body: the steric force at the vertices (P.steric == 1). A vertex at
// or below the wall sets the swimmer's contact flag, which fails it in finish.wgsl, as the
// CPU's solve fails.
// With the plate (P.plate == 1) its steric force and torque and its contact, which plate.wgsl
// wrote to geo, join the wall's, and with its image plane (P.plate_images == 1) the no-slip
// blocks gain that plane's images too (carried_block_images).
// In one fluid (P.group > 1) the no-slip rows' right-hand side also takes off the flow the
// group's other members drove there in the last coupling sweep (couple.wgsl).

// The body point at rest arc length s along `link`: a point keeps its fraction of its link,
// so its arc stretches with the link.
fn point(b: u32, link: u32, s: f32) -> vec2<f32> {
    let o = off_links(b) + 8u * link;
    return vec2<f32>(geo[o + 2u], geo[o + 3u]) + (s * geo[o + 7u]) * vec2<f32>(geo[o], geo[o + 1u]);
}

// Its deformation velocity: turning with the link and, stretching, sliding along it.
fn deformation(b: u32, link: u32, s: f32) -> vec2<f32> {
    let o = off_links(b) + 8u * link;
    let d = vec2<f32>(geo[o], geo[o + 1u]);
    var v = vec2<f32>(geo[o + 5u], geo[o + 6u]) + (s * geo[o + 7u]) * geo[o + 4u] * vec2<f32>(-d.y, d.x);
    if (extensible()) { v += s * sw[off_rates(b) + P.hinges + link] * d; }
    return v;
}

// The external force (body frame) and torque about vertex 0 on the body from the steric
// contact at the vertices, as the CPU's `external_load_body`; w = 1 when a vertex is at or
// below the wall (or its height is not a number).
fn wall_external(b: u32, fr: vec4<f32>) -> vec4<f32> {
    var out = vec3<f32>(0.0);
    var contact = 0.0;
    for (var k = 0u; k < P.vertices; k++) {
        let v = vertex_body(b, k);
        let d = wall_height(v, fr);
        if (!(d > 0.0)) {
            contact = 1.0;
            continue;
        }
        if (P.steric == 1u && d < P.cutoff) {
            // Held below d = 0.05 / alpha2, as Steric::force on the CPU.
            let f = P.alpha1 / expm1_f32(P.alpha2 * max(d, 0.05 / P.alpha2));
            // (0, f) in the lab is R^T (0, f) = (s f, c f) in the body frame.
            let fb = vec2<f32>(fr.w * f, fr.z * f);
            out += vec3<f32>(fb, v.x * fb.y - v.y * fb.x);
        }
    }
    return vec4<f32>(out, contact);
}

fn ambient(b: u32, x: vec2<f32>) -> vec2<f32> {
    let f = off_flow(b);
    let kind = u32(sw[f]);
    if (kind == FLOW_UNIFORM) { return vec2<f32>(sw[f + 1u], sw[f + 2u]); }
    if (kind == FLOW_VORTICES) {
        let u = sw[f + 1u];
        let c = PI / sw[f + 2u];
        return u * vec2<f32>(sin(c * x.x) * cos(c * x.y), -cos(c * x.x) * sin(c * x.y));
    }
    return vec2<f32>(0.0);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) tid: u32) {
    let b = swimmer_of(wid);
    if (b >= P.batch) { return; }
    let nf = P.nf;
    let n = P.n;
    for (var p = tid; p < nf; p += WORKGROUP_SIZE) {
        let link = tab_u[t_force_link() + p];
        let s = tab_f[tf_force_s() + p];
        let x = point(b, link, s);
        geo[off_xf(b) + 2u * p] = x.x;
        geo[off_xf(b) + 2u * p + 1u] = x.y;
        let v = deformation(b, link, s);
        geo[off_vdef(b) + 2u * p] = v.x;
        geo[off_vdef(b) + 2u * p + 1u] = v.y;
    }
    for (var q = tid; q < P.nq; q += WORKGROUP_SIZE) {
        let x = point(b, tab_u[t_quad_link() + q], tab_f[tf_quad_s() + q]);
        geo[off_xq(b) + 2u * q] = x.x;
        geo[off_xq(b) + 2u * q + 1u] = x.y;
    }
    storageBarrier();
    let y = stage_y(b);
    let pos = vec2<f32>(sw[y], sw[y + 1u]);
    let c = cos(sw[y + 2u]);
    let sn = sin(sw[y + 2u]);
    let km = off_mat(b);
    let fr = wall_frame(b);
    for (var i = tid; i < nf; i += WORKGROUP_SIZE) {
        let xi = vec2<f32>(geo[off_xf(b) + 2u * i], geo[off_xf(b) + 2u * i + 1u]);
        if (P.matrix_free == 1u) {
            // Only the diagonal is kept: the self block of force point i.
            if (P.plate_images == 1u) {
                let acc = carried_block_images(b, xi, i, fr, plate_plane(b));
                mat[km + 3u * n + 2u * i] = acc.x * P.inv_mu;
                mat[km + 3u * n + 2u * i + 1u] = acc.w * P.inv_mu;
            } else if (P.wall == 1u) {
                let acc = carried_block_wall(b, xi, i, fr);
                mat[km + 3u * n + 2u * i] = acc.x * P.inv_mu;
                mat[km + 3u * n + 2u * i + 1u] = acc.w * P.inv_mu;
            } else {
                let acc = carried_block(b, xi, i);
                mat[km + 3u * n + 2u * i] = acc.x * P.inv_mu;
                mat[km + 3u * n + 2u * i + 1u] = acc.z * P.inv_mu;
            }
        } else {
            let rx = km + (2u * i) * n;
            let ry = rx + n;
            if (P.plate_images == 1u) {
                let pl = plate_plane(b);
                for (var j = 0u; j < nf; j++) {
                    let acc = carried_block_images(b, xi, j, fr, pl) * P.inv_mu;
                    mat[rx + 2u * j] = acc.x;
                    mat[rx + 2u * j + 1u] = acc.y;
                    mat[ry + 2u * j] = acc.z;
                    mat[ry + 2u * j + 1u] = acc.w;
                }
            } else if (P.wall == 1u) {
                for (var j = 0u; j < nf; j++) {
                    let acc = carried_block_wall(b, xi, j, fr) * P.inv_mu;
                    mat[rx + 2u * j] = acc.x;
                    mat[rx + 2u * j + 1u] = acc.y;
                    mat[ry + 2u * j] = acc.z;
                    mat[ry + 2u * j + 1u] = acc.w;
                }
            } else {
                for (var j = 0u; j < nf; j++) {
                    let acc = carried_block(b, xi, j) * P.inv_mu;
                    mat[rx + 2u * j] = acc.x;
                    mat[rx + 2u * j + 1u] = acc.y;
                    mat[ry + 2u * j] = acc.y;
                    mat[ry + 2u * j + 1u] = acc.z;
                }
            }
            mat[rx + 2u * nf] = -1.0;
            mat[rx + 2u * nf + 1u] = 0.0;
            mat[rx + 2u * nf + 2u] = xi.y;
            mat[ry + 2u * nf] = 0.0;
            mat[ry + 2u * nf + 1u] = -1.0;
            mat[ry + 2u * nf + 2u] = -xi.x;
        }
        // Right-hand side: deformation velocity minus the ambient flow, both in the body frame.
        let lab = pos + vec2<f32>(c * xi.x - sn * xi.y, sn * xi.x + c * xi.y);
        let f = ambient(b, lab);
        let fb = vec2<f32>(c * f.x + sn * f.y, -sn * f.x + c * f.y);
        var v = vec2<f32>(geo[off_vdef(b) + 2u * i], geo[off_vdef(b) + 2u * i + 1u]) - fb;
        // In one fluid the other members' flow of the last sweep, the next sweep's start
        // (couple.wgsl updates it).
        if (P.group > 1u) { v -= vec2<f32>(geo[off_cross(b) + 2u * i], geo[off_cross(b) + 2u * i + 1u]); }
        vecs[off_rhs(b) + 2u * i] = v.x;
        vecs[off_rhs(b) + 2u * i + 1u] = v.y;
    }
    // Force and torque balance rows.
    let r0 = off_balance(b);
    for (var j = tid; j < nf; j += WORKGROUP_SIZE) {
        var w = 0.0;
        var t = vec2<f32>(0.0);
        for (var m = tab_u[t_member_start() + j]; m < tab_u[t_member_start() + j + 1u]; m++) {
            let q = tab_u[t_member_q() + m];
            let wm = tab_f[tf_member_w() + m] * quad_stretch(b, q);
            w += wm;
            t += wm * vec2<f32>(geo[off_xq(b) + 2u * q], geo[off_xq(b) + 2u * q + 1u]);
        }
        mat[r0 + 2u * j] = w;
        mat[r0 + 2u * j + 1u] = 0.0;
        mat[r0 + n + 2u * j] = 0.0;
        mat[r0 + n + 2u * j + 1u] = w;
        mat[r0 + 2u * n + 2u * j] = -t.y;
        mat[r0 + 2u * n + 2u * j + 1u] = t.x;
    }
    if (tid < 9u) {
        mat[r0 + (tid / 3u) * n + 2u * nf + tid % 3u] = 0.0;
    }
    if (P.matrix_free == 1u && tid < 3u) {
        mat[km + 3u * n + 2u * nf + tid] = 0.0;
    }
    if (P.wall == 0u && P.plate == 0u) {
        if (tid < 3u) {
            vecs[off_rhs(b) + 2u * nf + tid] = 0.0;
        }
    } else if (tid == 0u) {
        // Forces on the fluid sum to the external force on the body. On contact the system is
        // left force-free (finite, so the warm start stays a number) and the swimmer is failed.
        var e = vec4<f32>(0.0);
        if (P.wall == 1u) { e = wall_external(b, fr); }
        if (P.plate == 1u) {
            let o = off_plate(b);
            e += vec4<f32>(geo[o + 4u], geo[o + 5u], geo[o + 6u], geo[o + 7u]);
        }
        let ok = e.w == 0.0;
        vecs[off_rhs(b) + 2u * nf] = select(0.0, e.x, ok);
        vecs[off_rhs(b) + 2u * nf + 1u] = select(0.0, e.y, ok);
        vecs[off_rhs(b) + 2u * nf + 2u] = select(0.0, e.z, ok);
        if (!ok) { swu[off_flags(b) + FLAG_CONTACT] = 1u; }
    }
}
