// Per swimmer (one workgroup each), between prepare and assemble, dispatched only with an
// obstacle (P.plate == 1): the constriction's plate (src/stokes/wall.rs, PlateObstacle, and the
// CPU's Solver::with_obstacle). One invocation per vertex finds the nearest point of the plate's
// outline, the signed distance and the normal there; the first then sums the plate's steric
// force and torque (body frame, about vertex 0), notes whether a vertex is on or inside the
// plate, and (P.plate_images == 1) builds the image plane of PlateObstacle::image_plane_of:
// the tangent plane at the plate point nearest the body, moved back so every vertex is at
// least half the nearest distance above it. All of it goes to the plate block of geo, which
// assemble.wgsl and the matrix-free product in gmres.wgsl read. The outline's geometry
// (plate_nearest, plate_distance) comes from plate_geometry.wgsl.

var<workgroup> vdist: array<f32, 72>;
var<workgroup> vnormal: array<vec2<f32>, 72>;
var<workgroup> vlab: array<vec2<f32>, 72>;
var<workgroup> vinside: array<u32, 72>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) tid: u32) {
    let b = swimmer_of(wid);
    if (b >= P.batch) { return; }
    let y = stage_y(b);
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
