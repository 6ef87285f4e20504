// Per swimmer (one workgroup each): one restart cycle of right-Jacobi-preconditioned GMRES on
// K x = rhs, warm-started from the x already there (the previous solve's). A cycle that finds
// the residual already below tolerance returns at once, so the host can dispatch a fixed
// number of cycles per solve. Loop counts per invocation stay far below lavapipe's 65,535.
// With hard contact the swimmer's FLAG_SOLVE names the system: the stage's own (0), the
// mobility's unit load into response j - 1 (j = 1..3, contact.wgsl), or none (4 and above).

var<workgroup> red: array<f32, WORKGROUP_SIZE>;
var<workgroup> w: array<f32, MAX_SYSTEM>;
var<workgroup> dinv: array<f32, MAX_SYSTEM>;
// The Hessenberg matrix ((restart + 1) x restart, row stride restart) and the Givens data.
var<workgroup> h: array<f32, (MAX_RESTART + 1u) * MAX_RESTART>;
var<workgroup> g: array<f32, MAX_RESTART + 1u>;
var<workgroup> cs: array<f32, MAX_RESTART>;
var<workgroup> sn: array<f32, MAX_RESTART>;
var<workgroup> yv: array<f32, MAX_RESTART>;
var<workgroup> stop_flag: u32;
// Per basis vector, the invocations' partial dot products of a classical Gram-Schmidt pass.
var<workgroup> dots: array<f32, (MAX_RESTART + 1u) * WORKGROUP_SIZE>;
// The stored system, copied in once per cycle when P.local_matrix == 1 (the host sizes it:
// one value when the variant is off).
var<workgroup> kmat: array<f32, LOCAL_MATRIX_CAPACITY>;

// reduce_sum(tid, v), the workgroup sum of v over `red`, comes before this kernel: a tree
// (reduce_tree.wgsl) or subgroup additions (reduce_subgroup.wgsl), as the host chooses.

// One classical Gram-Schmidt pass of w against v_0..v_j: every <w, v_i> in one multi-valued
// tree reduction, then w -= sum_i <w, v_i> v_i; the projections are written to (first pass)
// or added to (second pass) column j of the Hessenberg matrix.
fn cgs_pass(b: u32, tid: u32, j: u32, m: u32, first: bool) {
    let n = P.n;
    for (var i = 0u; i <= j; i++) {
        var p = 0.0;
        for (var e = tid; e < n; e += WORKGROUP_SIZE) { p += w[e] * vecs[off_v(b, i) + e]; }
        dots[i * WORKGROUP_SIZE + tid] = p;
    }
    workgroupBarrier();
    for (var s = WORKGROUP_SIZE / 2u; s > 0u; s >>= 1u) {
        if (tid < s) {
            for (var i = 0u; i <= j; i++) { dots[i * WORKGROUP_SIZE + tid] += dots[i * WORKGROUP_SIZE + tid + s]; }
        }
        workgroupBarrier();
    }
    for (var e = tid; e < n; e += WORKGROUP_SIZE) {
        var acc = w[e];
        for (var i = 0u; i <= j; i++) { acc -= dots[i * WORKGROUP_SIZE] * vecs[off_v(b, i) + e]; }
        w[e] = acc;
    }
    if (tid == 0u) {
        for (var i = 0u; i <= j; i++) {
            h[i * m + j] = select(h[i * m + j], 0.0, first) + dots[i * WORKGROUP_SIZE];
        }
    }
    workgroupBarrier();
}

// Entry k of the vector at `src`, times the preconditioner when `pre`.
fn z(src: u32, k: u32, pre: bool) -> f32 {
    return vecs[src + k] * select(1.0, dinv[k], pre);
}

// w = K z for the vector z at `src` (preconditioned when `pre`): a stored row-major product,
// or matrix-free, recomputing the no-slip rows point by point from the quadrature points.
fn apply(b: u32, tid: u32, src: u32, pre: bool) {
    let n = P.n;
    let nf = P.nf;
    if (P.local_matrix == 1u) {
        for (var i = tid; i < n; i += WORKGROUP_SIZE) {
            var s = 0.0;
            for (var k = 0u; k < n; k++) { s += kmat[i * n + k] * z(src, k, pre); }
            w[i] = s;
        }
    } else if (P.matrix_free == 0u) {
        let km = off_mat(b);
        for (var i = tid; i < n; i += WORKGROUP_SIZE) {
            var s = 0.0;
            for (var k = 0u; k < n; k++) { s += mat[km + i * n + k] * z(src, k, pre); }
            w[i] = s;
        }
    } else {
        let rigid = vec3<f32>(z(src, 2u * nf, pre), z(src, 2u * nf + 1u, pre), z(src, 2u * nf + 2u, pre));
        let fr = wall_frame(b);
        for (var p = tid; p < nf; p += WORKGROUP_SIZE) {
            let xp = vec2<f32>(geo[off_xf(b) + 2u * p], geo[off_xf(b) + 2u * p + 1u]);
            var u = vec2<f32>(0.0);
            if (P.plate_images == 1u) {
                // With the floor's and the plate plane's images (as assemble.wgsl stores them).
                let pl = plate_plane(b);
                for (var j = 0u; j < nf; j++) {
                    let g = vec2<f32>(z(src, 2u * j, pre), z(src, 2u * j + 1u, pre));
                    let acc = carried_block_images(b, xp, j, fr, pl);
                    u += vec2<f32>(acc.x * g.x + acc.y * g.y, acc.z * g.x + acc.w * g.y);
                }
            } else if (P.wall == 1u) {
                // With the wall's images (the same blocks as assemble.wgsl stores).
                for (var j = 0u; j < nf; j++) {
                    let g = vec2<f32>(z(src, 2u * j, pre), z(src, 2u * j + 1u, pre));
                    let acc = carried_block_wall(b, xp, j, fr);
                    u += vec2<f32>(acc.x * g.x + acc.y * g.y, acc.z * g.x + acc.w * g.y);
                }
            } else {
                for (var j = 0u; j < nf; j++) {
                    let g = vec2<f32>(z(src, 2u * j, pre), z(src, 2u * j + 1u, pre));
                    let acc = carried_block(b, xp, j);
                    u += vec2<f32>(acc.x * g.x + acc.y * g.y, acc.y * g.x + acc.z * g.y);
                }
            }
            u *= P.inv_mu;
            w[2u * p] = u.x - rigid.x + xp.y * rigid.z;
            w[2u * p + 1u] = u.y - rigid.y - xp.x * rigid.z;
        }
        let bo = off_balance(b);
        for (var r = tid; r < 3u; r += WORKGROUP_SIZE) {
            var s = 0.0;
            for (var k = 0u; k < n; k++) { s += mat[bo + r * n + k] * z(src, k, pre); }
            w[2u * nf + r] = s;
        }
    }
    workgroupBarrier();
}

// Writes r = rhs - K x (x at xo, rhs at ro) into basis vector 0 and returns (|r|^2, |rhs|^2)
// summed over the group.
fn residual(b: u32, tid: u32, xo: u32, ro: u32) -> vec2<f32> {
    let n = P.n;
    apply(b, tid, xo, false);
    var pr = 0.0;
    var pb = 0.0;
    for (var i = tid; i < n; i += WORKGROUP_SIZE) {
        let bi = vecs[ro + i];
        pb += bi * bi;
        let s = bi - w[i];
        vecs[off_v(b, 0u) + i] = s;
        pr += s * s;
    }
    return vec2<f32>(reduce_sum(tid, pr), reduce_sum(tid, pb));
}

// The relative residual of the system `slot` (the stage's own in sw, a unit response's beside it).
fn write_residual(b: u32, slot: u32, r: f32) {
    if (slot == 0u) { sw[off_residual(b)] = r; } else { vecs[off_unit_residual(b, slot - 1u)] = r; }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) tid: u32) {
    let b = swimmer_of(wid);
    if (b >= P.batch) { return; }
    let n = P.n;
    let m = P.restart;
    // Without hard contact the stage's own system, with no barrier to read the flag.
    var slot = 0u;
    if (P.hard_contact == 1u) {
        if (tid == 0u) { stop_flag = swu[off_flags(b) + FLAG_SOLVE]; }
        slot = workgroupUniformLoad(&stop_flag);
    }
    if (slot >= 4u) { return; }
    // The stage's system, or the unit load into response slot - 1.
    let xo = select(off_x(b), off_unit_x(b, slot - 1u), slot > 0u);
    let ro = select(off_rhs(b), off_unit_rhs(b), slot > 0u);
    for (var i = tid; i < n; i += WORKGROUP_SIZE) {
        let d = diagonal(b, i);
        dinv[i] = select(1.0, 1.0 / d, abs(d) > 1e-30);
    }
    if (P.local_matrix == 1u) {
        let km = off_mat(b);
        for (var e = tid; e < n * n; e += WORKGROUP_SIZE) { kmat[e] = mat[km + e]; }
    }
    workgroupBarrier();
    let r0 = residual(b, tid, xo, ro);
    var beta = sqrt(r0.x);
    let bnorm = max(sqrt(r0.y), 1e-30);
    // A zero right-hand side (a null step without flow) has the solution zero, whatever the
    // warm start was.
    if (sqrt(r0.y) < 1e-30) {
        for (var i = tid; i < n; i += WORKGROUP_SIZE) { vecs[xo + i] = 0.0; }
        beta = 0.0;
    }
    if (tid == 0u) {
        stop_flag = select(0u, 1u, beta <= P.tol * bnorm);
        write_residual(b, slot, beta / bnorm);
    }
    if (workgroupUniformLoad(&stop_flag) == 1u) { return; }
    for (var i = tid; i < n; i += WORKGROUP_SIZE) { vecs[off_v(b, 0u) + i] /= beta; }
    if (tid < MAX_RESTART + 1u) { g[tid] = 0.0; }
    workgroupBarrier();
    if (tid == 0u) { g[0] = beta; }
    storageBarrier();
    var done = 0u;
    for (var j = 0u; j < m; j++) {
        // w = K D^-1 v_j
        apply(b, tid, off_v(b, j), true);
        if (P.cgs2 == 1u) {
            // Classical Gram-Schmidt twice against the basis so far.
            cgs_pass(b, tid, j, m, true);
            cgs_pass(b, tid, j, m, false);
        } else {
            // Modified Gram-Schmidt against the basis so far.
            for (var i2 = 0u; i2 <= j; i2++) {
                var p = 0.0;
                for (var e = tid; e < n; e += WORKGROUP_SIZE) { p += w[e] * vecs[off_v(b, i2) + e]; }
                let hij = reduce_sum(tid, p);
                for (var e = tid; e < n; e += WORKGROUP_SIZE) { w[e] -= hij * vecs[off_v(b, i2) + e]; }
                if (tid == 0u) { h[i2 * m + j] = hij; }
                workgroupBarrier();
            }
        }
        var p2 = 0.0;
        for (var e = tid; e < n; e += WORKGROUP_SIZE) { p2 += w[e] * w[e]; }
        let hn = sqrt(reduce_sum(tid, p2));
        if (hn > 0.0) {
            for (var e = tid; e < n; e += WORKGROUP_SIZE) { vecs[off_v(b, j + 1u) + e] = w[e] / hn; }
        }
        if (tid == 0u) {
            h[(j + 1u) * m + j] = hn;
            for (var i3 = 0u; i3 < j; i3++) {
                let a = h[i3 * m + j];
                let c = h[(i3 + 1u) * m + j];
                h[i3 * m + j] = cs[i3] * a + sn[i3] * c;
                h[(i3 + 1u) * m + j] = -sn[i3] * a + cs[i3] * c;
            }
            let a = h[j * m + j];
            let c = h[(j + 1u) * m + j];
            let d = sqrt(a * a + c * c);
            if (d > 0.0) { cs[j] = a / d; sn[j] = c / d; } else { cs[j] = 1.0; sn[j] = 0.0; }
            h[j * m + j] = d;
            h[(j + 1u) * m + j] = 0.0;
            g[j + 1u] = -sn[j] * g[j];
            g[j] = cs[j] * g[j];
            stop_flag = select(0u, 1u, abs(g[j + 1u]) <= P.tol * bnorm || hn == 0.0);
        }
        storageBarrier();
        done = j + 1u;
        if (workgroupUniformLoad(&stop_flag) == 1u) { break; }
    }
    // Back substitution for the cycle's coefficients, then x += D^-1 V y.
    if (tid == 0u) {
        for (var ii = 0u; ii < done; ii++) {
            let i = done - 1u - ii;
            var s = g[i];
            for (var l = i + 1u; l < done; l++) { s -= h[i * m + l] * yv[l]; }
            yv[i] = s / h[i * m + i];
        }
    }
    workgroupBarrier();
    for (var e = tid; e < n; e += WORKGROUP_SIZE) {
        var s = 0.0;
        for (var i = 0u; i < done; i++) { s += yv[i] * vecs[off_v(b, i) + e]; }
        vecs[xo + e] += dinv[e] * s;
    }
    storageBarrier();
    let r1 = residual(b, tid, xo, ro);
    if (tid == 0u) {
        swu[off_flags(b) + FLAG_ITERATIONS] += done;
        write_residual(b, slot, sqrt(r1.x) / bnorm);
    }
}
