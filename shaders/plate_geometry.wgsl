// The constriction plate's outline (src/sim/stokes/wall.rs, PlateObstacle): the lower surface,
// the nearest point of the outline and the signed distance with its normal. Prepended to the
// kernels that need them (plate.wgsl, contact.wgsl) after the prelude.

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
