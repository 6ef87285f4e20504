// Shared by every kernel (prepended on load): parameters, buffer layout, helpers.
// All per-swimmer arrays are flat; the offset functions below are the one definition of the
// layout on the device. src/gpu/layout.rs mirrors Params, the named constants and the offset
// functions, and tests/gpu_layout.rs checks the two against each other.

struct Params {
    batch: u32, hinges: u32, links: u32, ring: u32,
    nf: u32, nq: u32, n: u32, vertices: u32,
    restart: u32, stage: u32, substeps: u32, nm: u32,
    no: u32, min_dist_on: u32, matrix_free: u32, wall: u32,
    link_length: f32, eps2: f32, inv_mu: f32, dt: f32,
    omega_hat: f32, tol: f32, lower: f32, upper: f32,
    // alpha: the Brinkman medium's resistance (0: Newtonian, the Stokeslet).
    min_dist: f32, length: f32, wall_y: f32, alpha: f32,
    // Steric contact at the vertices (used when wall == 1 and steric == 1).
    alpha1: f32, alpha2: f32, cutoff: f32, steric: u32,
    // The plate obstacle (plate == 1; plate.wgsl): image plane on (plate_images == 1), its
    // outline (PlateObstacle's height, half_length, bump_amplitude, bump_half_width,
    // thickness) and its own steric law (always on). cgs2 == 1: GMRES orthogonalizes by two
    // passes of classical Gram-Schmidt instead of modified Gram-Schmidt; local_matrix == 1: a
    // GMRES cycle copies the stored system into workgroup memory once and multiplies from there
    // (gmres.wgsl; LOCAL_MATRIX_CAPACITY, prepended by the host, is then at least n^2).
    plate: u32, plate_images: u32, plate_height: f32, plate_half_length: f32,
    plate_amplitude: f32, plate_half_width: f32, plate_thickness: f32, plate_alpha1: f32,
    plate_alpha2: f32, plate_cutoff: f32, cgs2: u32, local_matrix: u32,
    // A star's arms and links per arm (arms == 1: a chain or ring, no branch at the hub).
    // shape: the shape variables, the angles then (extensible links, shape > hinges) one
    // strain per link, bounded by |strain| <= strain, each strain rate by strain_rate.
    // hard_contact == 1: the `constrain` contact rule (contact.wgsl), vertices within
    // contact_reach of the floor or the plate held out of it by normal forces of at most
    // contact_force each.
    arms: u32, arm_links: u32, shape: u32, strain: f32,
    strain_rate: f32, hard_contact: u32, contact_reach: f32, contact_force: f32,
    // Swimmers in one fluid: consecutive groups of `group` swimmers (1: each alone) move in
    // each other's flow (couple.wgsl); force points of two members closer than
    // sqrt(touch_reach2) count as touching.
    group: u32, touch_reach2: f32, spare0: u32, spare1: u32,
};

@group(0) @binding(0) var<uniform> P: Params;
// Per swimmer, f32: y0 | ytmp | k1 | ystart | rates | flow(4) | pressure(V) |
// residual of the last solve | largest residual of the step. y = (x, y, heading, shape), the
// shape's angles then any strains; rates: the shape's.
@group(0) @binding(1) var<storage, read_write> sw: array<f32>;
// Per swimmer, FLAGS_LEN u32 at off_flags(b) + FLAG_*: null, iterations, failed, contact (a
// vertex at or below the wall, or on or inside the plate, in some solve of the step; the
// swimmer is failed with it), planned (the host wrote the step's rates into the stroke plan:
// the `stop` rule), the substeps done so far in the step, and (hard contact) the system GMRES
// solves now: 0 the stage's own, 1..3 the mobility's unit load j - 1, 4 and above none (the
// contact kernel steps it on, see contact.wgsl), and (hard contact) pushed: contacts closed in
// on a wall in some stage.
@group(0) @binding(2) var<storage, read_write> swu: array<u32>;
// Per swimmer geometry: links (8 each: direction, start, psi, deformation velocity of the
// start, stretch l / l_0) | xf (2 nf) | xq (2 nq) | fq (2 nq) | vdef (2 nf) |
// plate (8: the image plane as (height of vertex 0 above it, body-frame normal), 1 when there
// is one, the plate's steric force and torque (body frame), 1 for a vertex on or inside it) |
// with P.group > 1: cross (2 nf: the flow the group's other members drive at the force points,
// body frame, as the right-hand side holds it) and the coupling's relative change in the last
// sweep, and a spare.
@group(0) @binding(3) var<storage, read_write> geo: array<f32>;
// Per swimmer: the n x n matrix, row-major; matrix-free, only the 3 balance rows and the
// diagonal (4 n values), the no-slip rows being recomputed in every product.
@group(0) @binding(4) var<storage, read_write> mat: array<f32>;
// Per swimmer rhs (n) | x (n) | Krylov basis ((restart + 1) n); with hard contact then the
// mobility's unit load (n) | its three responses (3 n) | their residuals (3) and a spare.
@group(0) @binding(5) var<storage, read_write> vecs: array<f32>;
// Discretization, u32: force_link | quad_link | member_start | member_q | owner_start | owner_j | vertex_point.
@group(0) @binding(6) var<storage, read> tab_u: array<u32>;
// Discretization, f32: force_s | quad_s | member_w | owner_w.
@group(0) @binding(7) var<storage, read> tab_f: array<f32>;
// Per swimmer scaled action (Omega_hat a), N values; then, when the host plans strokes, per
// swimmer the stroke plan: the hinge rates of each RK stage of each substep, then the held
// mask's PLAN_HELD_WORDS words as f32 bits (plan_base, plan_held).
@group(0) @binding(8) var<storage, read> act: array<f32>;

const PI: f32 = 3.14159265358979;
const INV_8PI: f32 = 0.0397887357729738;

// ---- Named constants shared with the host (src/gpu/layout.rs, same names) ----

// Invocations per workgroup of every kernel.
const WORKGROUP_SIZE: u32 = 64u;
// Workgroups per row of a dispatch with one workgroup per swimmer.
const GROUPS_PER_ROW: u32 = 65535u;
// The per-swimmer flags in swu.
const FLAGS_LEN: u32 = 8u;
const FLAG_NULL: u32 = 0u;
const FLAG_ITERATIONS: u32 = 1u;
const FLAG_FAILED: u32 = 2u;
const FLAG_CONTACT: u32 = 3u;
const FLAG_PLANNED: u32 = 4u;
const FLAG_SUBSTEP: u32 = 5u;
const FLAG_SOLVE: u32 = 6u;
const FLAG_PUSHED: u32 = 7u;
// Words of the held mask after a swimmer's planned stage rates in the stroke plan.
const PLAN_HELD_WORDS: u32 = 2u;
// Kinds of the ambient flow, the first value of a swimmer's flow block (stored as f32).
const FLOW_NONE: u32 = 0u;
const FLOW_UNIFORM: u32 = 1u;
const FLOW_VORTICES: u32 = 2u;
// Most hinges (per-invocation angle arrays), unknowns of a system and Krylov vectors per
// restart cycle (GMRES's workgroup arrays).
const MAX_HINGES: u32 = 64u;
const MAX_SYSTEM: u32 = 512u;
const MAX_RESTART: u32 = 32u;

fn state_len() -> u32 { return 3u + P.shape; }
fn sw_stride() -> u32 { return 4u * state_len() + P.shape + 4u + P.vertices + 2u; }
fn off_y0(b: u32) -> u32 { return b * sw_stride(); }
fn off_ytmp(b: u32) -> u32 { return b * sw_stride() + state_len(); }
fn off_k1(b: u32) -> u32 { return b * sw_stride() + 2u * state_len(); }
fn off_ystart(b: u32) -> u32 { return b * sw_stride() + 3u * state_len(); }
fn off_rates(b: u32) -> u32 { return b * sw_stride() + 4u * state_len(); }
fn off_flow(b: u32) -> u32 { return off_rates(b) + P.shape; }
fn off_pressure(b: u32) -> u32 { return off_flow(b) + 4u; }
fn off_residual(b: u32) -> u32 { return off_pressure(b) + P.vertices; }
fn off_residual_max(b: u32) -> u32 { return off_residual(b) + 1u; }
// Swimmer b's stage state in sw: y0 at stage 0, the midpoint ytmp at stage 1.
fn stage_y(b: u32) -> u32 { return select(off_ytmp(b), off_y0(b), P.stage == 0u); }

// Swimmer index of a workgroup: larger batches are dispatched in rows of GROUPS_PER_ROW.
fn swimmer_of(wid: vec3<u32>) -> u32 { return wid.x + wid.y * GROUPS_PER_ROW; }

fn off_flags(b: u32) -> u32 { return b * FLAGS_LEN; }

fn geo_stride() -> u32 { return 8u * P.links + 4u * P.nf + 4u * P.nq + 8u + select(2u * P.nf + 2u, 0u, P.group == 1u); }
fn off_links(b: u32) -> u32 { return b * geo_stride(); }
fn off_xf(b: u32) -> u32 { return off_links(b) + 8u * P.links; }
fn off_xq(b: u32) -> u32 { return off_xf(b) + 2u * P.nf; }
fn off_fq(b: u32) -> u32 { return off_xq(b) + 2u * P.nq; }
fn off_vdef(b: u32) -> u32 { return off_fq(b) + 2u * P.nq; }
fn off_plate(b: u32) -> u32 { return off_vdef(b) + 2u * P.nf; }
fn off_cross(b: u32) -> u32 { return off_plate(b) + 8u; }
fn off_coupling(b: u32) -> u32 { return off_cross(b) + 2u * P.nf; }

fn mat_stride() -> u32 { return select(P.n * P.n, 4u * P.n, P.matrix_free == 1u); }
fn off_mat(b: u32) -> u32 { return b * mat_stride(); }
// First balance row (zero force in x); the other two follow, n apart.
fn off_balance(b: u32) -> u32 { return off_mat(b) + select(2u * P.nf * P.n, 0u, P.matrix_free == 1u); }
fn diagonal(b: u32, i: u32) -> f32 {
    if (P.matrix_free == 1u) { return mat[off_mat(b) + 3u * P.n + i]; }
    return mat[off_mat(b) + i * P.n + i];
}
fn vec_stride() -> u32 { return (P.restart + 3u) * P.n + select(0u, 4u * P.n + 4u, P.hard_contact == 1u); }
fn off_rhs(b: u32) -> u32 { return b * vec_stride(); }
fn off_x(b: u32) -> u32 { return off_rhs(b) + P.n; }
fn off_v(b: u32, j: u32) -> u32 { return off_rhs(b) + (2u + j) * P.n; }
fn off_unit_rhs(b: u32) -> u32 { return off_rhs(b) + (P.restart + 3u) * P.n; }
fn off_unit_x(b: u32, j: u32) -> u32 { return off_unit_rhs(b) + (1u + j) * P.n; }
fn off_unit_residual(b: u32, j: u32) -> u32 { return off_unit_rhs(b) + 4u * P.n + j; }

fn t_force_link() -> u32 { return 0u; }
fn t_quad_link() -> u32 { return P.nf; }
fn t_member_start() -> u32 { return P.nf + P.nq; }
fn t_member_q() -> u32 { return 2u * P.nf + P.nq + 1u; }
fn t_owner_start() -> u32 { return t_member_q() + P.nm; }
fn t_owner_j() -> u32 { return t_owner_start() + P.nq + 1u; }
fn t_vertex_point() -> u32 { return t_owner_j() + P.no; }
fn tf_force_s() -> u32 { return 0u; }
fn tf_quad_s() -> u32 { return P.nf; }
fn tf_member_w() -> u32 { return P.nf + P.nq; }
fn tf_owner_w() -> u32 { return P.nf + P.nq + P.nm; }

// ---- Extensible links (P.shape > P.hinges: a strain per link after the angles) ----

fn extensible() -> bool { return P.shape > P.hinges; }

// The stretch l / l_0 of link k as prepare.wgsl placed it (1 for a rigid link).
fn link_stretch(b: u32, k: u32) -> f32 { return geo[off_links(b) + 8u * k + 7u]; }

// What quadrature point q's weights are multiplied by: its link's stretch (the weights are
// arc lengths, which stretch with the link; the tables hold the rest weights).
fn quad_stretch(b: u32, q: u32) -> f32 {
    if (!extensible()) { return 1.0; }
    return link_stretch(b, tab_u[t_quad_link() + q]);
}

// The regular rests (C, z C', D) of the regularized Brinkmanlet at z = alpha R
// (src/sim/stokes/medium.rs): their Taylor series below z = 2, where the closed forms cancel,
// the closed forms above. 16 terms reach f32's last digit at z = 2.
fn brinkman_rests(z: f32) -> vec3<f32> {
    if (z < 2.0) {
        // C_j = m_j j (j+2) / (j+3)!, D_j = m_j (j+2)^2 / (j+3)!, m_j = (-1)^j.
        var t = 1.0 / 6.0;
        var m = 1.0;
        var acc = vec3<f32>(0.0);
        for (var j = 0u; j < 16u; j++) {
            let fj = f32(j);
            let cj = m * fj * (fj + 2.0) * t;
            acc += vec3<f32>(cj, fj * cj, m * (fj + 2.0) * (fj + 2.0) * t);
            t *= z / (fj + 4.0);
            m = -m;
        }
        return acc;
    }
    let ez = exp(-z);
    let a = (1.0 - (1.0 + z) * ez) / (z * z * z);
    let e = ez / z;
    let c = 3.0 * a - e - 0.5 / z;
    let zc = 3.0 * (ez / z - 3.0 * a) + ez * (1.0 + 1.0 / z) + 0.5 / z;
    return vec3<f32>(c, zc, a - e + 0.5 / z);
}

// In-plane regularized Stokeslet block (S_xx, S_xy, S_yy), including 1 / (8 pi); in a Brinkman
// medium (P.alpha > 0) the regularized Brinkmanlet's.
fn stokeslet(d: vec2<f32>) -> vec3<f32> {
    let r2 = dot(d, d);
    let q = r2 + P.eps2;
    let inv = INV_8PI / (q * sqrt(q));
    var a = (r2 + 2.0 * P.eps2) * inv;
    var h2 = inv;
    if (P.alpha > 0.0) {
        let rs = brinkman_rests(P.alpha * sqrt(q));
        let k = 2.0 * P.alpha * INV_8PI;
        a -= k * (rs.z - rs.x * P.eps2 / q);
        h2 += k * rs.x / q;
    }
    return vec3<f32>(a + d.x * d.x * h2, d.x * d.y * h2, a + d.y * d.y * h2);
}

// Sum of w_q S(x - X_q) over the quadrature points that carry force point j's density (the
// 2x2 block of column j at evaluation point x, without 1 / mu).
fn carried_block(b: u32, x: vec2<f32>, j: u32) -> vec3<f32> {
    var acc = vec3<f32>(0.0);
    for (var m = tab_u[t_member_start() + j]; m < tab_u[t_member_start() + j + 1u]; m++) {
        let q = tab_u[t_member_q() + m];
        let xq = vec2<f32>(geo[off_xq(b) + 2u * q], geo[off_xq(b) + 2u * q + 1u]);
        acc += stokeslet(x - xq) * (tab_f[tf_member_w() + m] * quad_stretch(b, q));
    }
    return acc;
}

// ---- The no-slip plane wall y = P.wall_y (src/stokes/wall.rs, the CPU's Solver::with_wall) ----

// The frame of the stage state: (x, height of vertex 0 above the wall, cos, sin of the heading).
fn wall_frame(b: u32) -> vec4<f32> {
    let fr = stage_pose(b);
    return vec4<f32>(fr.x, fr.y - P.wall_y, fr.z, fr.w);
}

// Height above the wall of the body-frame point x.
fn wall_height(x: vec2<f32>, fr: vec4<f32>) -> f32 {
    return fr.y + fr.w * x.x + fr.z * x.y;
}

// The image part of the in-plane wall block, lab frame, (xx, xy, yx, yy), including 1 / (8 pi)
// but not 1 / mu: `plane_wall_image_block(dx, y, h, eps2)` of src/stokes/wall.rs, with `dx` the
// lab offset along the wall from the force point to the evaluation point and `y`, `h` their
// heights above the wall.
fn wall_image(dx: f32, y: f32, h: f32) -> vec4<f32> {
    let e2 = P.eps2;
    let dy = y + h;
    let r2 = dx * dx + dy * dy;
    let d2 = r2 + e2;
    let inv3 = 1.0 / (d2 * sqrt(d2));
    let inv5 = inv3 / d2;
    let hh = 2.0 * h * h;
    let he2 = 6.0 * h * e2;
    let xy = dx * dy;
    let bxx = -(r2 + 2.0 * e2 + dx * dx) * inv3 + hh * (r2 - 2.0 * e2 - 3.0 * dx * dx) * inv5
        + 2.0 * h * dy * (3.0 * dx * dx * inv5 - inv3) + he2 * dy * inv5;
    let bxy = -xy * inv3 + 3.0 * hh * xy * inv5 + 2.0 * h * dx * (inv3 - 3.0 * dy * dy * inv5);
    let byx = -xy * inv3 - 3.0 * hh * xy * inv5 + 2.0 * h * dx * (r2 + 4.0 * e2 + 3.0 * dy * dy) * inv5
        - he2 * dx * inv5;
    let byy = -(r2 + 2.0 * e2 + dy * dy) * inv3 + hh * (3.0 * dy * dy - r2 + 2.0 * e2) * inv5
        + 2.0 * h * dy * (2.0 * inv3 - (r2 + 4.0 * e2 + 3.0 * dy * dy) * inv5);
    return vec4<f32>(bxx, bxy, byx, byy) * INV_8PI;
}

// carried_block with the wall: the free block from body-frame offsets exactly as there, plus
// the image block at the lab positions summed over the same members and rotated into the
// body frame (R^T I R), in one loop; (xx, xy, yx, yy), without 1 / mu. The lab offset along
// the wall is the rotated body-frame offset, so neither part depends on how far the swimmer
// is from the origin.
fn carried_block_wall(b: u32, x: vec2<f32>, j: u32, fr: vec4<f32>) -> vec4<f32> {
    let c = fr.z;
    let s = fr.w;
    let y = wall_height(x, fr);
    var acc = vec3<f32>(0.0);
    var img = vec4<f32>(0.0);
    for (var m = tab_u[t_member_start() + j]; m < tab_u[t_member_start() + j + 1u]; m++) {
        let q = tab_u[t_member_q() + m];
        let xq = vec2<f32>(geo[off_xq(b) + 2u * q], geo[off_xq(b) + 2u * q + 1u]);
        let wm = tab_f[tf_member_w() + m] * quad_stretch(b, q);
        let d = x - xq;
        acc += stokeslet(d) * wm;
        img += wall_image(c * d.x - s * d.y, y, wall_height(xq, fr)) * wm;
    }
    // R^T B R with R = [[c, -s], [s, c]]: first B R, then R^T (as the CPU).
    let m00 = img.x * c + img.y * s;
    let m01 = img.y * c - img.x * s;
    let m10 = img.z * c + img.w * s;
    let m11 = img.w * c - img.z * s;
    return vec4<f32>(acc.x + (c * m00 + s * m10), acc.y + (c * m01 + s * m11), acc.y + (c * m10 - s * m00),
        acc.z + (c * m11 - s * m01));
}

// Body-frame position of vertex k: the start of link k, or for a chain's last vertex the end
// of the last link (at its current length).
fn vertex_body(b: u32, k: u32) -> vec2<f32> {
    if (P.arms > 1u && k > 0u) {
        // A star's vertex k > 0 ends link k - 1 (an arm's first link starts at the hub).
        let o = off_links(b) + 8u * (k - 1u);
        return vec2<f32>(geo[o + 2u], geo[o + 3u]) + P.link_length * geo[o + 7u] * vec2<f32>(geo[o], geo[o + 1u]);
    }
    if (k < P.links) {
        let o = off_links(b) + 8u * k;
        return vec2<f32>(geo[o + 2u], geo[o + 3u]);
    }
    let o = off_links(b) + 8u * (P.links - 1u);
    return vec2<f32>(geo[o + 2u], geo[o + 3u]) + P.link_length * geo[o + 7u] * vec2<f32>(geo[o], geo[o + 1u]);
}

// ---- The plate's image plane (P.plate_images == 1; written by plate.wgsl) ----

// (height of vertex 0 above the plane, body-frame normal, 1 when there is a plane).
fn plate_plane(b: u32) -> vec4<f32> {
    let o = off_plate(b);
    return vec4<f32>(geo[o], geo[o + 1u], geo[o + 2u], geo[o + 3u]);
}

// carried_block_wall with the plate's image plane too (and the floor's images only when
// P.wall == 1): the plate plane's image block is computed in its wall frame, whose axes in
// the body frame are tb = (nb.y, -nb.x) and nb, and turned into the body frame with
// Qb = [tb nb] (Qb B Qb^T = R^T Q B Q^T R, the CPU's turn into the lab frame followed by the
// rotation into the body frame); the floor's part is carried_block_wall's. The images of the
// two planes are superposed, as on the CPU.
fn carried_block_images(b: u32, x: vec2<f32>, j: u32, fr: vec4<f32>, pl: vec4<f32>) -> vec4<f32> {
    let c = fr.z;
    let s = fr.w;
    let y = wall_height(x, fr);
    let nb = pl.yz;
    let tb = vec2<f32>(nb.y, -nb.x);
    let yp = pl.x + dot(nb, x);
    var acc = vec3<f32>(0.0);
    var img = vec4<f32>(0.0);
    var imp = vec4<f32>(0.0);
    for (var m = tab_u[t_member_start() + j]; m < tab_u[t_member_start() + j + 1u]; m++) {
        let q = tab_u[t_member_q() + m];
        let xq = vec2<f32>(geo[off_xq(b) + 2u * q], geo[off_xq(b) + 2u * q + 1u]);
        let wm = tab_f[tf_member_w() + m] * quad_stretch(b, q);
        let d = x - xq;
        acc += stokeslet(d) * wm;
        if (P.wall == 1u) {
            img += wall_image(c * d.x - s * d.y, y, wall_height(xq, fr)) * wm;
        }
        imp += wall_image(dot(tb, d), yp, pl.x + dot(nb, xq)) * wm;
    }
    // The floor: R^T B R with R = [[c, -s], [s, c]] (zero without the floor).
    let m00 = img.x * c + img.y * s;
    let m01 = img.y * c - img.x * s;
    let m10 = img.z * c + img.w * s;
    let m11 = img.w * c - img.z * s;
    // The plate's plane: M = Qb B, then M Qb^T.
    let p00 = tb.x * imp.x + nb.x * imp.z;
    let p01 = tb.x * imp.y + nb.x * imp.w;
    let p10 = tb.y * imp.x + nb.y * imp.z;
    let p11 = tb.y * imp.y + nb.y * imp.w;
    return vec4<f32>(acc.x + (c * m00 + s * m10) + (p00 * tb.x + p01 * nb.x),
        acc.y + (c * m01 + s * m11) + (p00 * tb.y + p01 * nb.y),
        acc.y + (c * m10 - s * m00) + (p10 * tb.x + p11 * nb.x),
        acc.z + (c * m11 - s * m01) + (p10 * tb.y + p11 * nb.y));
}

// expm1 in f32: a Taylor polynomial below 0.5 (where exp(x) - 1 would cancel), exp(x) - 1 above.
fn expm1_f32(x: f32) -> f32 {
    if (x < 0.5) {
        return x * (1.0 + x * (0.5 + x * (1.0 / 6.0 + x * (1.0 / 24.0 + x * (1.0 / 120.0 + x * (1.0 / 720.0
            + x * (1.0 / 5040.0 + x / 40320.0)))))));
    }
    return exp(x) - 1.0;
}

// In-plane pressure row (P_x, P_y).
fn pressure_row(d: vec2<f32>) -> vec2<f32> {
    let r2 = dot(d, d);
    let q = r2 + P.eps2;
    var c = (2.0 * r2 + 5.0 * P.eps2) * INV_8PI / (q * q * sqrt(q));
    if (P.alpha > 0.0) {
        let rs = brinkman_rests(P.alpha * sqrt(q));
        c -= 2.0 * INV_8PI * P.eps2 * P.alpha * (rs.y - 2.0 * rs.x) / (q * q);
    }
    return d * c;
}

// ---- Swimmer kinematics on one invocation (shape path, rates, closure) ----

// Current length of link k in the shape th.
fn link_len(th: ptr<function, array<f32, MAX_HINGES>>, k: u32) -> f32 {
    if (extensible()) { return P.link_length * (1.0 + (*th)[P.hinges + k]); }
    return P.link_length;
}

// Ring closure Jacobian rows (gap x, gap y) over the shape: d gap / d theta_j =
// sum_{k > j} l_k (-sin phi_k, cos phi_k) for an angle, d gap / d e_k = l_0 (cos phi_k,
// sin phi_k) for link k's strain; the angle sum's row is 1 for an angle and 0 for a strain.
fn ring_jacobian(th: ptr<function, array<f32, MAX_HINGES>>, j0: ptr<function, array<f32, MAX_HINGES>>, j1: ptr<function, array<f32, MAX_HINGES>>) {
    let n = P.hinges;
    var phi: array<f32, MAX_HINGES>;
    var acc = 0.0;
    for (var k = 0u; k < n; k++) {
        phi[k] = acc;
        acc += (*th)[k];
    }
    var sx = 0.0;
    var sy = 0.0;
    if (extensible()) {
        for (var jj = 0u; jj < n; jj++) {
            let j = n - 1u - jj;
            (*j0)[j] = -sx;
            (*j1)[j] = sy;
            let lj = link_len(th, j);
            sx += lj * sin(phi[j]);
            sy += lj * cos(phi[j]);
            (*j0)[n + j] = P.link_length * cos(phi[j]);
            (*j1)[n + j] = P.link_length * sin(phi[j]);
        }
        return;
    }
    for (var jj = 0u; jj < n; jj++) {
        let j = n - 1u - jj;
        (*j0)[j] = -P.link_length * sx;
        (*j1)[j] = P.link_length * sy;
        sx += sin(phi[j]);
        sy += cos(phi[j]);
    }
}

// The angle sum's row of the closure Jacobian at shape variable j.
fn angle_row(j: u32) -> f32 { return select(0.0, 1.0, j < P.hinges); }

fn det3(a: mat3x3<f32>) -> f32 { return determinant(a); }

// Whether shape variable j is in the held set `held` (bit j of the pair of words).
fn is_held(held: vec2<u32>, j: u32) -> bool {
    return ((held[j / 32u] >> (j % 32u)) & 1u) == 1u;
}

// lambda = (J J^T)^-1 r for the 3-row Jacobian (j0, j1, angle_row) over the shape, with the
// columns of the held variables left out.
fn normal_solve(j0: ptr<function, array<f32, MAX_HINGES>>, j1: ptr<function, array<f32, MAX_HINGES>>, held: vec2<u32>, r: vec3<f32>) -> vec3<f32> {
    var g00 = 0.0; var g01 = 0.0; var g02 = 0.0; var g11 = 0.0; var g12 = 0.0; var g22 = 0.0;
    for (var j = 0u; j < P.shape; j++) {
        if (is_held(held, j)) { continue; }
        g00 += (*j0)[j] * (*j0)[j];
        g01 += (*j0)[j] * (*j1)[j];
        g11 += (*j1)[j] * (*j1)[j];
        if (j < P.hinges) {
            g02 += (*j0)[j];
            g12 += (*j1)[j];
            g22 += 1.0;
        }
    }
    let g = mat3x3<f32>(vec3<f32>(g00, g01, g02), vec3<f32>(g01, g11, g12), vec3<f32>(g02, g12, g22));
    return inverse3(g) * r;
}

fn inverse3(m: mat3x3<f32>) -> mat3x3<f32> {
    let a = m[0]; let b = m[1]; let c = m[2];
    let r0 = cross(b, c); let r1 = cross(c, a); let r2 = cross(a, b);
    let d = dot(a, r0);
    return transpose(mat3x3<f32>(r0, r1, r2)) * (1.0 / d);
}

// Admissible shape rates for the scaled action `a`: chain and star unchanged; ring projected
// onto the closure-preserving rates and rescaled, keeping their direction, so that none
// exceeds its bound (omega_hat for a hinge, strain_rate for a strain).
fn admissible_rates(th: ptr<function, array<f32, MAX_HINGES>>, a: ptr<function, array<f32, MAX_HINGES>>, out: ptr<function, array<f32, MAX_HINGES>>) {
    let n = P.shape;
    for (var j = 0u; j < n; j++) { (*out)[j] = (*a)[j]; }
    if (P.ring == 0u) { return; }
    var j0: array<f32, MAX_HINGES>;
    var j1: array<f32, MAX_HINGES>;
    ring_jacobian(th, &j0, &j1);
    var r = vec3<f32>(0.0);
    for (var j = 0u; j < n; j++) { r += vec3<f32>(j0[j], j1[j], angle_row(j)) * (*a)[j]; }
    let lam = normal_solve(&j0, &j1, vec2<u32>(0u), r);
    var s = 1.0;
    for (var j = 0u; j < n; j++) {
        let v = (*a)[j] - (j0[j] * lam.x + j1[j] * lam.y + angle_row(j) * lam.z);
        (*out)[j] = v;
        let limit = select(P.strain_rate, P.omega_hat, j < P.hinges);
        if (abs(v) > limit) { s = min(s, limit / abs(v)); }
    }
    if (s < 1.0) {
        for (var j = 0u; j < n; j++) { (*out)[j] *= s; }
    }
}

fn closure_residual(th: ptr<function, array<f32, MAX_HINGES>>) -> vec3<f32> {
    var g = vec2<f32>(0.0);
    var dir = 0.0;
    for (var k = 0u; k < P.hinges; k++) {
        g += link_len(th, k) * vec2<f32>(cos(dir), sin(dir));
        dir += (*th)[k];
    }
    return vec3<f32>(g, dir - 2.0 * PI);
}

// Pulls ring angles back onto the closure manifold (minimal-norm Gauss-Newton steps).
fn project_closed(th: ptr<function, array<f32, MAX_HINGES>>) {
    project_closed_holding(th, vec2<u32>(0u));
}

// The same, moving only the variables not in `held` (the `stop` rule's held hinges stay
// where they are, as on the CPU).
fn project_closed_holding(th: ptr<function, array<f32, MAX_HINGES>>, held: vec2<u32>) {
    if (P.ring == 0u) { return; }
    var j0: array<f32, MAX_HINGES>;
    var j1: array<f32, MAX_HINGES>;
    for (var it = 0u; it < 3u; it++) {
        let g = closure_residual(th);
        if (length(g) < 1e-7 * P.length) { break; }
        ring_jacobian(th, &j0, &j1);
        let lam = normal_solve(&j0, &j1, held, g);
        for (var j = 0u; j < P.shape; j++) {
            if (is_held(held, j)) { continue; }
            (*th)[j] -= j0[j] * lam.x + j1[j] * lam.y + angle_row(j) * lam.z;
        }
    }
}

// ---- A star's arms (P.arms > 1; Swimmer's link_parent, link_start, link_direction) ----

// Whether link k > 0 is the first link of a star's arm: it hangs from the hub (vertex 0) and
// link 1, its angle measured from its rest direction 2 pi a / K.
fn starts_arm(k: u32) -> bool {
    return P.arms > 1u && k > 0u && k % P.arm_links == 0u;
}

// Arm a's hub angle (a taken mod K; arm 0's is zero).
fn hub_angle(th: ptr<function, array<f32, MAX_HINGES>>, a: u32) -> f32 {
    let arm = a % P.arms;
    if (arm == 0u) { return 0.0; }
    return (*th)[arm * P.arm_links - 1u];
}

fn arm_rest(k: u32) -> f32 {
    return 2.0 * PI * f32(k / P.arm_links) / f32(P.arms);
}

// The vertex where link k starts: k, or the hub for an arm's first link.
fn link_start(k: u32) -> u32 { return select(k, 0u, starts_arm(k)); }

// Vertex k of the shape in the body frame (vertex 0 at the origin, link 1 along x).
fn vertices(th: ptr<function, array<f32, MAX_HINGES>>, v: ptr<function, array<vec2<f32>, 72>>) -> u32 {
    if (P.arms > 1u) {
        (*v)[0] = vec2<f32>(0.0);
        var dir = 0.0;
        for (var k = 0u; k < P.links; k++) {
            if (starts_arm(k)) { dir = arm_rest(k) + (*th)[k - 1u]; } else if (k > 0u) { dir += (*th)[k - 1u]; }
            (*v)[k + 1u] = (*v)[link_start(k)] + link_len(th, k) * vec2<f32>(cos(dir), sin(dir));
        }
        return P.links + 1u;
    }
    let count = select(P.hinges + 2u, P.hinges, P.ring == 1u);
    var p = vec2<f32>(0.0);
    var dir = 0.0;
    (*v)[0] = p;
    for (var k = 0u; k + 1u < count; k++) {
        p += link_len(th, k) * vec2<f32>(cos(dir), sin(dir));
        (*v)[k + 1u] = p;
        if (k < P.hinges) { dir += (*th)[k]; }
    }
    return count;
}

fn orient(a: vec2<f32>, b: vec2<f32>, c: vec2<f32>) -> f32 {
    return (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
}

// Whether c lies in the box spanned by a and b (within tol).
fn on_segment_box(a: vec2<f32>, b: vec2<f32>, c: vec2<f32>, tol: f32) -> bool {
    return all(c >= min(a, b) - vec2<f32>(tol)) && all(c <= max(a, b) + vec2<f32>(tol));
}

// The CPU's segments_intersect (src/sim/swimmer.rs) in f32: a proper crossing (both pairs of
// orientations strictly of opposite signs), or an end point on the other segment. The
// tolerances are f32's counterparts of the CPU's, scaled by the contour length: a plain sign
// test would take the round-off orientations of collinear links (a chain passing through its
// straight shape) for a crossing.
fn segments_cross(p1: vec2<f32>, p2: vec2<f32>, q1: vec2<f32>, q2: vec2<f32>) -> bool {
    let tol = 1e-6 * P.length * P.length;
    let near = 1e-6 * P.length;
    let d1 = orient(q1, q2, p1);
    let d2 = orient(q1, q2, p2);
    let d3 = orient(p1, p2, q1);
    let d4 = orient(p1, p2, q2);
    if (((d1 > tol && d2 < -tol) || (d1 < -tol && d2 > tol)) && ((d3 > tol && d4 < -tol) || (d3 < -tol && d4 > tol))) {
        return true;
    }
    return (abs(d1) <= tol && on_segment_box(q1, q2, p1, near)) || (abs(d2) <= tol && on_segment_box(q1, q2, p2, near))
        || (abs(d3) <= tol && on_segment_box(p1, p2, q1, near)) || (abs(d4) <= tol && on_segment_box(p1, p2, q2, near));
}

// The null-action test of a shape: bounds, link crossing, optional smallest vertex distance.
fn shape_admissible(th: ptr<function, array<f32, MAX_HINGES>>) -> bool {
    for (var j = 0u; j < P.hinges; j++) {
        // A star's hub angle (measured from arm 0) has no bound of its own: the separations
        // of neighbouring arms are bounded below.
        let hub = starts_arm(j + 1u);
        if ((!hub && ((*th)[j] < P.lower || (*th)[j] > P.upper)) || abs((*th)[j]) > PI - 1e-6) { return false; }
    }
    if (P.arms > 1u) {
        for (var a = 0u; a < P.arms; a++) {
            let d = hub_angle(th, a + 1u) - hub_angle(th, a);
            if (d < P.lower || d > P.upper) { return false; }
        }
    }
    for (var j = P.hinges; j < P.shape; j++) {
        if (abs((*th)[j]) > P.strain) { return false; }
    }
    var v: array<vec2<f32>, 72>;
    let count = vertices(th, &v);
    let links = P.links;
    if (P.arms > 1u) { return star_admissible(&v); }
    for (var a = 0u; a < links; a++) {
        for (var b = a + 2u; b < links; b++) {
            if (P.ring == 1u && a == 0u && b == links - 1u) { continue; }
            if (segments_cross(v[a], v[(a + 1u) % count], v[b], v[(b + 1u) % count])) { return false; }
        }
    }
    if (P.min_dist_on == 1u) {
        for (var i = 0u; i < count; i++) {
            for (var j = i + 2u; j < count; j++) {
                if (P.ring == 1u && i == 0u && j == count - 1u) { continue; }
                if (distance(v[i], v[j]) < P.min_dist * P.length) { return false; }
            }
        }
    }
    return true;
}

// shape_admissible's crossing and distance rules for a star: links that share a vertex
// fold when their directions away from it agree, others cross when their segments meet;
// vertices not joined by a link keep the smallest distance.
fn star_admissible(v: ptr<function, array<vec2<f32>, 72>>) -> bool {
    let links = P.links;
    for (var a = 0u; a < links; a++) {
        for (var b = a + 1u; b < links; b++) {
            let a0 = link_start(a);
            let b0 = link_start(b);
            let a1 = a + 1u;
            let b1 = b + 1u;
            // Only the hub (a0 == b0 == 0) or a hinge (a1 == b0) can be shared, a < b.
            if (a0 == b0) {
                let da = normalize((*v)[a1] - (*v)[a0]);
                let db = normalize((*v)[b1] - (*v)[b0]);
                if (dot(da, db) > 1.0 - 1e-6) { return false; }
                continue;
            }
            if (a1 == b0) { continue; }
            if (segments_cross((*v)[a0], (*v)[a1], (*v)[b0], (*v)[b1])) { return false; }
        }
    }
    if (P.min_dist_on == 1u) {
        for (var i = 0u; i < links + 1u; i++) {
            for (var j = i + 1u; j < links + 1u; j++) {
                if (link_start(j - 1u) == i) { continue; }
                if (distance((*v)[i], (*v)[j]) < P.min_dist * P.length) { return false; }
            }
        }
    }
    return true;
}

fn load_theta(off: u32, th: ptr<function, array<f32, MAX_HINGES>>) {
    for (var j = 0u; j < P.shape; j++) { (*th)[j] = sw[off + 3u + j]; }
}

// Where swimmer b's stroke plan starts in act: after every action, per substep 2 stages of
// the shape's rates, then the held mask.
fn plan_base(b: u32) -> u32 { return P.batch * P.shape + b * (2u * P.substeps * P.shape + PLAN_HELD_WORDS); }

// The shape variables swimmer b's stroke plan holds still (bit j % 32 of word j / 32), which
// the host writes as the bits of two f32 values after the rates.
fn plan_held(b: u32) -> vec2<u32> {
    let at = plan_base(b) + 2u * P.substeps * P.shape;
    return vec2<u32>(bitcast<u32>(act[at]), bitcast<u32>(act[at + 1u]));
}

fn load_action(b: u32, a: ptr<function, array<f32, MAX_HINGES>>) {
    for (var j = 0u; j < P.shape; j++) { (*a)[j] = act[b * P.shape + j]; }
}

// ---- Swimmers in one fluid (P.group > 1; couple.wgsl) ----

// Spreads swimmer b's solved densities (x in vecs) onto its quadrature points: the force
// each carries, body frame (finish.wgsl, and spread.wgsl before each coupling sweep).
fn spread_forces(b: u32, tid: u32) {
    let xo = off_x(b);
    for (var q = tid; q < P.nq; q += WORKGROUP_SIZE) {
        var f = vec2<f32>(0.0);
        for (var o = tab_u[t_owner_start() + q]; o < tab_u[t_owner_start() + q + 1u]; o++) {
            let j = tab_u[t_owner_j() + o];
            f += tab_f[tf_owner_w() + o] * quad_stretch(b, q) * vec2<f32>(vecs[xo + 2u * j], vecs[xo + 2u * j + 1u]);
        }
        geo[off_fq(b) + 2u * q] = f.x;
        geo[off_fq(b) + 2u * q + 1u] = f.y;
    }
}

// The stage pose of swimmer b as (x, y, cos, sin of the heading).
fn stage_pose(b: u32) -> vec4<f32> {
    let y = stage_y(b);
    return vec4<f32>(sw[y], sw[y + 1u], cos(sw[y + 2u]), sin(sw[y + 2u]));
}

// The lab position of the body-frame point p of a swimmer at pose `fr`.
fn to_lab(fr: vec4<f32>, p: vec2<f32>) -> vec2<f32> {
    return fr.xy + vec2<f32>(fr.z * p.x - fr.w * p.y, fr.w * p.x + fr.z * p.y);
}

// A body-frame vector of a swimmer at pose `fr` turned into the lab frame, and back.
fn turn_to_lab(fr: vec4<f32>, v: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(fr.z * v.x - fr.w * v.y, fr.w * v.x + fr.z * v.y);
}
fn turn_to_body(fr: vec4<f32>, v: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(fr.z * v.x + fr.w * v.y, -fr.w * v.x + fr.z * v.y);
}

// The first member of swimmer b's group and the one past its last.
fn group_members(b: u32) -> vec2<u32> {
    let first = (b / P.group) * P.group;
    return vec2<u32>(first, min(first + P.group, P.batch));
}

// The flow (lab frame, times mu) that swimmer m's quadrature forces drive at the lab point
// x: the medium's Stokeslet and m's images in its planes (the floor, and with
// P.plate_images == 1 the plate's tangent plane nearest m, its normal n and tangent
// t = (n.y, -n.x) in the lab: Q B Q^T with Q = [t n]), as the CPU's coupled blocks carry the
// source swimmer's images.
fn member_flow(m: u32, x: vec2<f32>) -> vec2<f32> {
    let fr = stage_pose(m);
    let pl = plate_plane(m);
    let n = turn_to_lab(fr, pl.yz);
    let t = vec2<f32>(n.y, -n.x);
    let yp = pl.x + dot(n, x - fr.xy);
    var u = vec2<f32>(0.0);
    for (var q = 0u; q < P.nq; q++) {
        let xq = to_lab(fr, vec2<f32>(geo[off_xq(m) + 2u * q], geo[off_xq(m) + 2u * q + 1u]));
        let f = turn_to_lab(fr, vec2<f32>(geo[off_fq(m) + 2u * q], geo[off_fq(m) + 2u * q + 1u]));
        let s = stokeslet(x - xq);
        u += vec2<f32>(s.x * f.x + s.y * f.y, s.y * f.x + s.z * f.y);
        if (P.wall == 1u) {
            let i = wall_image(x.x - xq.x, x.y - P.wall_y, xq.y - P.wall_y);
            u += vec2<f32>(i.x * f.x + i.y * f.y, i.z * f.x + i.w * f.y);
        }
        if (P.plate_images == 1u) {
            let i = wall_image(dot(t, x - xq), yp, pl.x + dot(n, xq - fr.xy));
            let fw = vec2<f32>(dot(t, f), dot(n, f));
            let uw = vec2<f32>(i.x * fw.x + i.y * fw.y, i.z * fw.x + i.w * fw.y);
            u += t * uw.x + n * uw.y;
        }
    }
    return u;
}
