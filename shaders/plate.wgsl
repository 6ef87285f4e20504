// Per swimmer (one workgroup each), between prepare and assemble, dispatched only with an
// obstacle (P.plate == 1): the constriction's plate (src/stokes/wall.rs, PlateObstacle, and the
// CPU's Solver::with_obstacle). One invocation per vertex finds the nearest point of the plate's
// outline, the signed distance and the normal there; the first then sums the plate's steric
// force and torque (body frame, about vertex 0), notes whether a vertex is on or inside the
// plate, and (P.plate_images == 1) builds the image plane of PlateObstacle::image_plane_of:
// the tangent plane at the plate point nearest the body, moved back so every vertex is at
// least half the nearest distance above it. All of it goes to the plate block of geo, which
// assemble.wgsl and the matrix-free product in gmres.wgsl read.

var<workgroup> vdist: array<f32, 72>;
var<workgroup> vnormal: array<vec2<f32>, 72>;
var<workgroup> vlab: array<vec2<f32>, 72>;
var<workgroup> vinside: array<u32, 72>;

// y of the lower surface above x (the flat height beyond the bump).
fn lower_surface(x: f32) -> f32 {
    if (abs(x) < P.plate_half_width) {
        return P.plate_height - P.plate_amplitude * (1.0 + cos(PI * x / P.plate_half_width));
    }
    return P.plate_height;
}

// Half the derivative of the squared distance from p to the bump's point above x.
fn bump_slope_term(x: f32, p: vec2<f32>) -> f32 {
    let k = PI / P.plate_half_width;
    return (x - p.x) + (lower_surface(x) - p.y) * P.plate_amplitude * k * sin(k * x);
}

fn plate_contains(p: vec2<f32>) -> bool {
    return abs(p.x) <= P.plate_half_length && p.y >= lower_surface(p.x)
        && p.y <= P.plate_height + P.plate_thickness;
}

fn dist2(q: vec2<f32>, p: vec2<f32>) -> f32 {
    let d = q - p;
    return dot(d, d);
}

// q when it is strictly nearer to p than best, as the CPU's `consider`.
fn nearer(best: vec2<f32>, q: vec2<f32>, p: vec2<f32>) -> vec2<f32> {
    return select(best, q, dist2(q, p) < dist2(best, p));
}

// PlateObstacle::nearest: the ends, the flat parts of the lower surface, the top, and on the
// bump the best of 64 samples refined in the bracket around it. The CPU refines by 48 golden
// sections on the squared distance; in f32 those cannot resolve the minimum (the squared
// distance is flat there, so the point found would be off by ~sqrt(1e-7 r) and the normal
// tilted by ~1e-3 at r = 0.05 L), so here the bracket is bisected on the sign of the squared
// distance's derivative, which f32 resolves: the same minimum, to f32 accuracy.
fn plate_nearest(p: vec2<f32>) -> vec2<f32> {
    let xl = P.plate_half_length;
    let w = P.plate_half_width;
    let hgt = P.plate_height;
    let top = hgt + P.plate_thickness;
    var best = vec2<f32>(clamp(p.x, -xl, xl), top);
    best = nearer(best, vec2<f32>(-xl, clamp(p.y, hgt, top)), p);
    best = nearer(best, vec2<f32>(xl, clamp(p.y, hgt, top)), p);
    best = nearer(best, vec2<f32>(clamp(p.x, -xl, -w), hgt), p);
    best = nearer(best, vec2<f32>(clamp(p.x, w, xl), hgt), p);
    // The bump lies in the box |x| <= w, H - 2a <= y <= H: from a point farther from that box
    // than from the best so far the bump's search is skipped (exact, as on the CPU).
    let bx = max(abs(p.x) - w, 0.0);
    let by = max(max(hgt - 2.0 * P.plate_amplitude - p.y, p.y - hgt), 0.0);
    if (P.plate_amplitude > 0.0 && bx * bx + by * by >= dist2(best, p)) {
        return best;
    }
    if (P.plate_amplitude > 0.0) {
        let h = 2.0 * w / 64.0;
        var xb = -w;
        var fb = dist2(vec2<f32>(-w, lower_surface(-w)), p);
        for (var k = 1u; k <= 64u; k++) {
            let x = -w + h * f32(k);
            let v = dist2(vec2<f32>(x, lower_surface(x)), p);
            if (v < fb) {
                xb = x;
                fb = v;
            }
        }
        var lo = max(xb - h, -w);
        var hi = min(xb + h, w);
        if (bump_slope_term(lo, p) >= 0.0) {
            // Rising from the bracket's start: the minimum is at it (or the sample).
            best = nearer(best, vec2<f32>(lo, lower_surface(lo)), p);
            best = nearer(best, vec2<f32>(xb, lower_surface(xb)), p);
        } else if (bump_slope_term(hi, p) <= 0.0) {
            best = nearer(best, vec2<f32>(hi, lower_surface(hi)), p);
            best = nearer(best, vec2<f32>(xb, lower_surface(xb)), p);
        } else {
            for (var it = 0u; it < 40u; it++) {
                let m = 0.5 * (lo + hi);
                if (bump_slope_term(m, p) < 0.0) { lo = m; } else { hi = m; }
            }
            let x = 0.5 * (lo + hi);
            best = nearer(best, vec2<f32>(x, lower_surface(x)), p);
        }
    } else {
        best = nearer(best, vec2<f32>(clamp(p.x, -w, w), hgt), p);
    }
    return best;
}

// PlateObstacle::distance: (signed distance, positive in the fluid; unit normal into the fluid).
fn plate_distance(p: vec2<f32>) -> vec3<f32> {
    let v = p - plate_nearest(p);
    let r = length(v);
    if (r > 0.0) {
        let s = select(1.0, -1.0, plate_contains(p));
        return vec3<f32>(s * r, s * v / r);
    }
    return vec3<f32>(0.0, 0.0, -1.0);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) tid: u32) {
    let b = swimmer_of(wid);
    if (b >= P.batch) { return; }
    let y = select(off_ytmp(b), off_y0(b), P.stage == 0u);
    let pos = vec2<f32>(sw[y], sw[y + 1u]);
    let c = cos(sw[y + 2u]);
    let s = sin(sw[y + 2u]);
    for (var k = tid; k < P.vertices; k += WORKGROUP_SIZE) {
        let v = vertex_body(b, k);
        let p = pos + vec2<f32>(c * v.x - s * v.y, s * v.x + c * v.y);
        let finite = abs(p.x) < 1e30 && abs(p.y) < 1e30;
        let dn = plate_distance(p);
        vlab[k] = p;
        vdist[k] = select(1e30, dn.x, finite);
        vnormal[k] = dn.yz;
        vinside[k] = select(1u, 0u, finite && !plate_contains(p));
    }
    workgroupBarrier();
    if (tid != 0u) { return; }
    var ext = vec3<f32>(0.0);
    var contact = 0.0;
    var best = 1e30;
    var kb = P.vertices;
    for (var k = 0u; k < P.vertices; k++) {
        let d = vdist[k];
        if (vinside[k] == 1u) { contact = 1.0; }
        if (d < best) {
            best = d;
            kb = k;
        }
        if (d > 0.0 && d < P.plate_cutoff) {
            // Steric::force, held below d = 0.05 / alpha2, along the lab normal n: R^T (f n) in
            // the body frame.
            let f = P.plate_alpha1 / expm1_f32(P.plate_alpha2 * max(d, 0.05 / P.plate_alpha2));
            let n = vnormal[k];
            let fb = vec2<f32>(c * n.x + s * n.y, c * n.y - s * n.x) * f;
            let v = vertex_body(b, k);
            ext += vec3<f32>(fb, v.x * fb.y - v.y * fb.x);
        }
    }
    // The image plane as the height of vertex 0 above it and its body-frame normal.
    var plane = vec4<f32>(1.0, 0.0, 1.0, 0.0);
    if (P.plate_images == 1u && kb < P.vertices) {
        let n = vnormal[kb];
        var origin = vlab[kb] - best * n;
        var lowest = 1e30;
        for (var k = 0u; k < P.vertices; k++) { lowest = min(lowest, dot(n, vlab[k] - origin)); }
        let keep = 0.5 * max(best, 0.0);
        if (lowest < keep) { origin -= (keep - lowest) * n; }
        plane = vec4<f32>(dot(n, pos - origin), c * n.x + s * n.y, c * n.y - s * n.x, 1.0);
    }
    let o = off_plate(b);
    geo[o] = plane.x;
    geo[o + 1u] = plane.y;
    geo[o + 2u] = plane.z;
    geo[o + 3u] = plane.w;
    geo[o + 4u] = ext.x;
    geo[o + 5u] = ext.y;
    geo[o + 6u] = ext.z;
    geo[o + 7u] = contact;
}
