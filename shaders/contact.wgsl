// Per swimmer (one workgroup each), with hard contact only (P.hard_contact == 1, the
// `constrain` contact rule; the CPU's Solver::constrain_contacts): the vertices within
// contact_reach of the floor or the plate get frictionless normal forces lambda >= 0 that keep
// them from moving into it, acting on the body through its 3x3 mobility. The host dispatches
// this kernel four times per stage, after the stage's GMRES cycles and after each of three more
// rounds of them, and each dispatch steps the swimmer's FLAG_SOLVE on:
//   0    after the stage's solve: the contacts that close in (w0 < 0, see gather); with none
//        (or a null or failed swimmer) 5, else 1 with the unit load e_0 on the balance rows;
//   1, 2 the response to the last unit load is in; the next unit load, and 2, 3;
//   3    the mobility from the three responses, the contact forces (contact_forces: the
//        CPU's active sets of size 1, 2, 3 in the CPU's order), the stage's solution
//        corrected by them, then 0; no forces keep the contacts out (the stroke wedges the
//        body) or one exceeds contact_force: FLAG_CONTACT, so finish fails the swimmer and the
//        host reports the stroke refused at a wall, as the CPU does;
//   5, 6, 7  nothing to do: 6, 7, 0.
// A swimmer with contacts that close in gets FLAG_PUSHED for the step (the host steps it again
// on the CPU under `comply`).
// GMRES solves the system FLAG_SOLVE names (0 the stage's, 1..3 a unit load, 4 and above none),
// so a swimmer out of reach costs one flag read per extra round. The responses stay in their
// slots as the next stage's warm starts.

// Candidates: vertex, G = (body-frame normal, torque of a unit normal force about vertex 0) and
// w0 (the vertex's normal velocity without contact forces), then M G.
var<workgroup> cvertex: array<u32, 144>;
var<workgroup> cg: array<vec4<f32>, 144>;
var<workgroup> cmg: array<vec3<f32>, 144>;
var<workgroup> clambda: array<f32, 144>;
// Per vertex: the plate's signed distance and normal when it is within reach (w = 1).
var<workgroup> vnear: array<vec4<f32>, 72>;
var<workgroup> phase: u32;
var<workgroup> cload: vec3<f32>;
var<workgroup> verdict: u32;

// f32 counterparts of the CPU's tolerances (1e-9 there): the feasibility of a set and the sign
// of its forces, relative to the largest |w0| and the largest force; a set is degenerate when
// its determinant is below this of its diagonal's product (1e-10 there).
const LCP_TOL: f32 = 1e-5;
const LCP_DEGENERATE: f32 = 1e-5;

// Body-frame deformation velocity of vertex k (the CPU's vstart[k]): 0 at vertex 0, else the
// end of link k - 1 (read from the link after it where the links form a path, as vertex_body).
fn vertex_velocity_body(b: u32, k: u32) -> vec2<f32> {
    if (k == 0u) { return vec2<f32>(0.0); }
    if (P.arms == 1u && k < P.links) {
        let o = off_links(b) + 8u * k;
        return vec2<f32>(geo[o + 5u], geo[o + 6u]);
    }
    let link = k - 1u;
    let o = off_links(b) + 8u * link;
    let d = vec2<f32>(geo[o], geo[o + 1u]);
    var v = vec2<f32>(geo[o + 5u], geo[o + 6u]);
    if (extensible()) {
        v += (P.link_length * geo[o + 7u]) * geo[o + 4u] * vec2<f32>(-d.y, d.x)
            + (P.link_length * sw[off_rates(b) + P.hinges + link]) * d;
    } else {
        v += P.link_length * geo[o + 4u] * vec2<f32>(-d.y, d.x);
    }
    return v;
}

// Distance from p to the plate's bounding box (the CPU's PlateObstacle::box_distance).
fn plate_box_distance(p: vec2<f32>) -> f32 {
    let dx = max(abs(p.x) - P.plate_half_length, 0.0);
    let bottom = P.plate_height - 2.0 * P.plate_amplitude;
    let dy = max(max(bottom - p.y, p.y - (P.plate_height + P.plate_thickness)), 0.0);
    return sqrt(dx * dx + dy * dy);
}

// The stage state's lab position of body-frame point v.
fn lab_point(b: u32, v: vec2<f32>) -> vec2<f32> {
    let y = stage_y(b);
    let c = cos(sw[y + 2u]);
    let s = sin(sw[y + 2u]);
    return vec2<f32>(sw[y], sw[y + 1u]) + vec2<f32>(c * v.x - s * v.y, s * v.x + c * v.y);
}

// The candidates of the stage (every thread takes part; tid 0 returns their count): per vertex
// the floor's contact, then the plate's, in the CPU's order, with w0 from the stage's solution.
fn gather(b: u32, tid: u32) -> u32 {
    let reach = P.contact_reach;
    if (P.plate == 1u) {
        for (var k = tid; k < P.vertices; k += WORKGROUP_SIZE) {
            let p = lab_point(b, vertex_body(b, k));
            var near = vec4<f32>(0.0);
            if (plate_box_distance(p) < reach) {
                let dn = plate_distance(p);
                near = vec4<f32>(dn, select(0.0, 1.0, dn.x < reach));
            }
            vnear[k] = near;
        }
    }
    workgroupBarrier();
    if (tid != 0u) { return 0u; }
    let y = stage_y(b);
    let c = cos(sw[y + 2u]);
    let s = sin(sw[y + 2u]);
    let xo = off_x(b) + 2u * P.nf;
    let motion = vec3<f32>(vecs[xo], vecs[xo + 1u], vecs[xo + 2u]);
    var count = 0u;
    for (var k = 0u; k < P.vertices; k++) {
        let v = vertex_body(b, k);
        let p = lab_point(b, v);
        let vs = vertex_velocity_body(b, k);
        for (var side = 0u; side < 2u; side++) {
            var nl = vec2<f32>(0.0, 1.0);
            if (side == 0u) {
                if (P.wall == 0u || !(p.y - P.wall_y < reach)) { continue; }
            } else {
                if (P.plate == 0u || vnear[k].w == 0.0) { continue; }
                nl = vnear[k].yz;
            }
            let nb = vec2<f32>(c * nl.x + s * nl.y, c * nl.y - s * nl.x);
            let g = vec3<f32>(nb, v.x * nb.y - v.y * nb.x);
            cvertex[count] = k;
            cg[count] = vec4<f32>(g, dot(g, motion) + dot(nb, vs));
            count += 1u;
        }
    }
    return count;
}

// A_ij = G_i . M G_j.
fn a_entry(i: u32, j: u32) -> f32 {
    return dot(cg[i].xyz, cmg[j]);
}

// The set `chosen` (its first n entries) solved for its forces; true when they are
// non-negative and keep every one of the k contacts from closing in (the CPU's try_set), the
// forces then in clambda.
fn try_set(chosen: vec3<u32>, n: u32, k: u32, tol: f32) -> bool {
    var x = vec3<f32>(0.0);
    if (n == 1u) {
        let a = a_entry(chosen.x, chosen.x);
        if (!(a > 0.0)) { return false; }
        x.x = -cg[chosen.x].w / a;
    } else if (n == 2u) {
        let a00 = a_entry(chosen.x, chosen.x);
        let a01 = a_entry(chosen.x, chosen.y);
        let a10 = a_entry(chosen.y, chosen.x);
        let a11 = a_entry(chosen.y, chosen.y);
        let diag = a00 * a11;
        let det = a00 * a11 - a01 * a10;
        if (!(diag > 0.0) || abs(det) <= LCP_DEGENERATE * diag) { return false; }
        let r0 = -cg[chosen.x].w;
        let r1 = -cg[chosen.y].w;
        x = vec3<f32>((a11 * r0 - a01 * r1) / det, (a00 * r1 - a10 * r0) / det, 0.0);
    } else {
        // Columns of the 3 x 3 block (WGSL matrices are column-major).
        let m = mat3x3<f32>(
            vec3<f32>(a_entry(chosen.x, chosen.x), a_entry(chosen.y, chosen.x), a_entry(chosen.z, chosen.x)),
            vec3<f32>(a_entry(chosen.x, chosen.y), a_entry(chosen.y, chosen.y), a_entry(chosen.z, chosen.y)),
            vec3<f32>(a_entry(chosen.x, chosen.z), a_entry(chosen.y, chosen.z), a_entry(chosen.z, chosen.z)),
        );
        let diag = m[0][0] * m[1][1] * m[2][2];
        if (!(diag > 0.0) || abs(determinant(m)) <= LCP_DEGENERATE * diag) { return false; }
        x = inverse3(m) * vec3<f32>(-cg[chosen.x].w, -cg[chosen.y].w, -cg[chosen.z].w);
    }
    let big = max(max(abs(x.x), abs(x.y)), abs(x.z));
    for (var i = 0u; i < n; i++) {
        if (x[i] < -LCP_TOL * big) { return false; }
    }
    let l = max(x, vec3<f32>(0.0));
    for (var i = 0u; i < k; i++) {
        var w = cg[i].w;
        for (var j = 0u; j < n; j++) { w += a_entry(i, chosen[j]) * l[j]; }
        if (w < -tol) { return false; }
    }
    for (var i = 0u; i < k; i++) { clambda[i] = 0.0; }
    for (var j = 0u; j < n; j++) { clambda[chosen[j]] = l[j]; }
    return true;
}

// The CPU's contact_forces over the k candidates: true with the forces in clambda, false when
// no chosen set of at most 3 keeps the contacts out.
fn contact_forces(k: u32) -> bool {
    var scale = 0.0;
    for (var i = 0u; i < k; i++) { scale = max(scale, abs(cg[i].w)); }
    let tol = LCP_TOL * scale;
    var open = true;
    for (var i = 0u; i < k; i++) {
        open = open && cg[i].w >= -tol;
        clambda[i] = 0.0;
    }
    if (open) { return true; }
    for (var i = 0u; i < k; i++) {
        if (try_set(vec3<u32>(i, 0u, 0u), 1u, k, tol)) { return true; }
    }
    for (var i = 0u; i < k; i++) {
        for (var j = i + 1u; j < k; j++) {
            if (try_set(vec3<u32>(i, j, 0u), 2u, k, tol)) { return true; }
        }
    }
    for (var i = 0u; i < k; i++) {
        for (var j = i + 1u; j < k; j++) {
            for (var l = j + 1u; l < k; l++) {
                if (try_set(vec3<u32>(i, j, l), 3u, k, tol)) { return true; }
            }
        }
    }
    return false;
}

// Writes the unit load e_j on the balance rows into the mobility's right-hand side.
fn write_unit_load(b: u32, tid: u32, j: u32) {
    for (var i = tid; i < P.n; i += WORKGROUP_SIZE) {
        vecs[off_unit_rhs(b) + i] = select(0.0, 1.0, i == 2u * P.nf + j);
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) tid: u32) {
    let b = swimmer_of(wid);
    if (b >= P.batch) { return; }
    let f = off_flags(b);
    if (tid == 0u) { phase = swu[f + FLAG_SOLVE]; }
    let now = workgroupUniformLoad(&phase);
    if (now >= 5u) {
        if (tid == 0u) { swu[f + FLAG_SOLVE] = select(now + 1u, 0u, now >= 7u); }
        return;
    }
    if (now == 1u || now == 2u) {
        write_unit_load(b, tid, now);
        if (tid == 0u) { swu[f + FLAG_SOLVE] = now + 1u; }
        return;
    }
    if (now == 0u) {
        if (tid == 0u) {
            let still = swu[f + FLAG_NULL] == 1u || swu[f + FLAG_FAILED] == 1u;
            phase = select(1u, 5u, still);
        }
        if (workgroupUniformLoad(&phase) == 5u) {
            if (tid == 0u) { swu[f + FLAG_SOLVE] = 5u; }
            return;
        }
        let k = gather(b, tid);
        if (tid == 0u) {
            var closing = false;
            for (var i = 0u; i < k; i++) { closing = closing || cg[i].w < 0.0; }
            phase = select(5u, 1u, closing);
            swu[f + FLAG_SOLVE] = phase;
            if (closing) { swu[f + FLAG_PUSHED] = 1u; }
        }
        if (workgroupUniformLoad(&phase) == 1u) { write_unit_load(b, tid, 0u); }
        return;
    }
    // now == 3: the three responses are in.
    let k = gather(b, tid);
    if (tid == 0u) {
        var mob: array<vec3<f32>, 3>;
        for (var a = 0u; a < 3u; a++) {
            mob[a] = vec3<f32>(
                vecs[off_unit_x(b, 0u) + 2u * P.nf + a],
                vecs[off_unit_x(b, 1u) + 2u * P.nf + a],
                vecs[off_unit_x(b, 2u) + 2u * P.nf + a],
            );
        }
        for (var i = 0u; i < k; i++) {
            let g = cg[i].xyz;
            cmg[i] = vec3<f32>(dot(mob[0], g), dot(mob[1], g), dot(mob[2], g));
        }
        var ok = contact_forces(k);
        var total = vec3<f32>(0.0);
        if (ok) {
            for (var i = 0u; i < k; i++) {
                ok = ok && clambda[i] <= P.contact_force;
                total += clambda[i] * cg[i].xyz;
            }
        }
        cload = total;
        verdict = select(0u, 1u, ok);
        if (!ok) { swu[f + FLAG_CONTACT] = 1u; }
        // The responses' residuals count as the stage's.
        var res = sw[off_residual(b)];
        for (var j = 0u; j < 3u; j++) { res = max(res, vecs[off_unit_residual(b, j)]); }
        sw[off_residual(b)] = res;
        swu[f + FLAG_SOLVE] = 0u;
    }
    if (workgroupUniformLoad(&verdict) == 1u) {
        let lo = cload;
        for (var i = tid; i < P.n; i += WORKGROUP_SIZE) {
            vecs[off_x(b) + i] += lo.x * vecs[off_unit_x(b, 0u) + i] + lo.y * vecs[off_unit_x(b, 1u) + i]
                + lo.z * vecs[off_unit_x(b, 2u) + i];
        }
    }
}
