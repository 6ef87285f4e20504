// Per swimmer (one workgroup each): places the force and quadrature points from the link
// geometry, then assembles the bordered regularized-Stokeslet system K x = rhs in the body
// frame (no slip at the force points, zero force, zero torque about vertex 0).

fn point(b: u32, link: u32, s: f32) -> vec2<f32> {
    let o = off_links(b) + 8u * link;
    return vec2<f32>(geo[o + 2u], geo[o + 3u]) + s * vec2<f32>(geo[o], geo[o + 1u]);
}

fn deformation(b: u32, link: u32, s: f32) -> vec2<f32> {
    let o = off_links(b) + 8u * link;
    let d = vec2<f32>(geo[o], geo[o + 1u]);
    return vec2<f32>(geo[o + 5u], geo[o + 6u]) + s * geo[o + 4u] * vec2<f32>(-d.y, d.x);
}

fn ambient(b: u32, x: vec2<f32>) -> vec2<f32> {
    let f = off_flow(b);
    let kind = u32(sw[f]);
    if (kind == 1u) { return vec2<f32>(sw[f + 1u], sw[f + 2u]); }
    if (kind == 2u) {
        let u = sw[f + 1u];
        let c = PI / sw[f + 2u];
        return u * vec2<f32>(sin(c * x.x) * cos(c * x.y), -cos(c * x.x) * sin(c * x.y));
    }
    return vec2<f32>(0.0);
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) tid: u32) {
    let b = swimmer_of(wid);
    if (b >= P.batch) { return; }
    let nf = P.nf;
    let n = P.n;
    for (var p = tid; p < nf; p += WG) {
        let link = tab_u[t_force_link() + p];
        let s = tab_f[tf_force_s() + p];
        let x = point(b, link, s);
        geo[off_xf(b) + 2u * p] = x.x;
        geo[off_xf(b) + 2u * p + 1u] = x.y;
        let v = deformation(b, link, s);
        geo[off_vdef(b) + 2u * p] = v.x;
        geo[off_vdef(b) + 2u * p + 1u] = v.y;
    }
    for (var q = tid; q < P.nq; q += WG) {
        let x = point(b, tab_u[t_quad_link() + q], tab_f[tf_quad_s() + q]);
        geo[off_xq(b) + 2u * q] = x.x;
        geo[off_xq(b) + 2u * q + 1u] = x.y;
    }
    storageBarrier();
    let y = select(off_ytmp(b), off_y0(b), P.stage == 0u);
    let pos = vec2<f32>(sw[y], sw[y + 1u]);
    let c = cos(sw[y + 2u]);
    let sn = sin(sw[y + 2u]);
    let km = off_mat(b);
    for (var i = tid; i < nf; i += WG) {
        let xi = vec2<f32>(geo[off_xf(b) + 2u * i], geo[off_xf(b) + 2u * i + 1u]);
        if (P.matrix_free == 1u) {
            // Only the diagonal is kept: the self block of force point i.
            let acc = carried_block(b, xi, i);
            mat[km + 3u * n + 2u * i] = acc.x * P.inv_mu;
            mat[km + 3u * n + 2u * i + 1u] = acc.z * P.inv_mu;
        } else {
            let rx = km + (2u * i) * n;
            let ry = rx + n;
            for (var j = 0u; j < nf; j++) {
                let acc = carried_block(b, xi, j) * P.inv_mu;
                mat[rx + 2u * j] = acc.x;
                mat[rx + 2u * j + 1u] = acc.y;
                mat[ry + 2u * j] = acc.y;
                mat[ry + 2u * j + 1u] = acc.z;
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
        let v = vec2<f32>(geo[off_vdef(b) + 2u * i], geo[off_vdef(b) + 2u * i + 1u]) - fb;
        vecs[off_rhs(b) + 2u * i] = v.x;
        vecs[off_rhs(b) + 2u * i + 1u] = v.y;
    }
    // Force and torque balance rows.
    let r0 = off_balance(b);
    for (var j = tid; j < nf; j += WG) {
        var w = 0.0;
        var t = vec2<f32>(0.0);
        for (var m = tab_u[t_member_start() + j]; m < tab_u[t_member_start() + j + 1u]; m++) {
            let q = tab_u[t_member_q() + m];
            let wm = tab_f[tf_member_w() + m];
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
    if (tid < 3u) {
        vecs[off_rhs(b) + 2u * nf + tid] = 0.0;
    }
}
