//! The right-hand side of the correction's system: the sources and their mirror images as
//! point charges, and the flux of their field through the plate's surface in each cell.

use super::geometry::ChannelGeometry;
use super::grid::Axis;
use super::quadrature::{gauss, gauss_split};

/// Point charges `q = Q / (4 pi)` in 3D.
#[derive(Debug, Clone)]
pub(super) struct Charges {
    /// `(q, position)` of each source and each mirror image.
    pub(super) list: Vec<(f64, [f64; 3])>,
}

impl Charges {
    /// The gradient of `G = sum q / |r - r_s|` at `p`.
    pub(super) fn grad(&self, p: [f64; 3]) -> [f64; 3] {
        let mut g = [0.0; 3];
        for &(q, s) in &self.list {
            let d = [p[0] - s[0], p[1] - s[1], p[2] - s[2]];
            let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            let k = -q / (r2 * r2.sqrt());
            g[0] += k * d[0];
            g[1] += k * d[1];
            g[2] += k * d[2];
        }
        g
    }

    /// Distance from `p` to the nearest charge.
    fn distance(&self, p: [f64; 3]) -> f64 {
        self.list
            .iter()
            .map(|(_, s)| ((p[0] - s[0]).powi(2) + (p[1] - s[1]).powi(2) + (p[2] - s[2]).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min)
    }

    /// `int_ya^yb dG/dz (x, y, z) dy` in closed form.
    fn int_gz_dy(&self, x: f64, z: f64, ya: f64, yb: f64) -> f64 {
        let mut s = 0.0;
        for &(q, c) in &self.list {
            let dz = z - c[2];
            let rho2 = (x - c[0]).powi(2) + dz * dz;
            let f = |y: f64| {
                let u = y - c[1];
                u / (rho2 * (rho2 + u * u).sqrt())
            };
            s += -q * dz * (f(yb) - f(ya));
        }
        s
    }
}

/// Pieces per direction for a patch of size `size` centred at `c`: more near a source.
fn pieces(ch: &Charges, c: [f64; 3], size: f64) -> usize {
    let d = ch.distance(c) - 0.75 * size;
    ((2.0 * size / d.max(0.05 * size)).ceil() as usize).clamp(1, 16)
}

/// `int dG/dn_out dA` over the plate's surface inside each cell (`n_out` from the fluid into
/// the plate), cell-indexed.
pub(super) fn boundary_flux(g: &ChannelGeometry, ch: &Charges, xa: &Axis, ya: &Axis, za: &Axis, ks: usize) -> Vec<f64> {
    let (nx, ny, nz) = (xa.len(), ya.len(), za.len());
    let id = |i: usize, j: usize, k: usize| (i * ny + j) * nz + k;
    let mut b = vec![0.0; nx * ny * nz];
    let (xl, top, hh) = (g.half_length, g.top(), g.height);
    let w = g.bump_half_width;
    let j_top = ya.find_face(top);
    let i_east = xa.find_face(xl);
    let i_west = xa.find_face(-xl);
    let zp = g.half_width;
    for i in 0..nx {
        let (x0, x1) = (xa.faces[i], xa.faces[i + 1]);
        for j in 0..ny {
            let (y0, y1) = (ya.faces[j], ya.faces[j + 1]);
            // (a) The lower surface: dG/dn_out dA = (G_y - l' G_x) dx dz.
            if let Some((u0, u1)) = g.lower_band(y0, y1) {
                for (a, c) in [(-u1, -u0), (u0, u1)] {
                    let (a, c) = (a.max(x0), c.min(x1));
                    if c <= a {
                        continue;
                    }
                    let mut pts: Vec<f64> = [0.0, w, -w].into_iter().filter(|&t| t > a && t < c).collect();
                    pts.push(a);
                    pts.push(c);
                    pts.sort_by(f64::total_cmp);
                    for p in pts.windows(2) {
                        for k in 0..ks {
                            let (z0, z1) = (za.faces[k], za.faces[k + 1]);
                            let xm = 0.5 * (p[0] + p[1]);
                            let m = pieces(ch, [xm, g.lower_surface(xm), 0.5 * (z0 + z1)], (p[1] - p[0]).max(z1 - z0));
                            b[id(i, j, k)] += gauss(p[0], p[1], m, |x| {
                                let (l, s) = (g.lower_surface(x), g.lower_slope(x));
                                gauss(z0, z1, m, |z| {
                                    let gr = ch.grad([x, l, z]);
                                    gr[1] - s * gr[0]
                                })
                            });
                        }
                    }
                }
            }
            // (b) The top y = H + t, fluid above: -G_y.
            if j_top == Some(j) {
                let (a, c) = (x0.max(-xl), x1.min(xl));
                for k in 0..ks {
                    let (z0, z1) = (za.faces[k], za.faces[k + 1]);
                    let m = pieces(ch, [0.5 * (a + c), top, 0.5 * (z0 + z1)], (c - a).max(z1 - z0));
                    b[id(i, j, k)] += gauss(a, c, m, |x| gauss(z0, z1, m, |z| -ch.grad([x, top, z])[1]));
                }
            }
            // (c) The ends x = +-X over [H, H + t].
            let (a, c) = (y0.max(hh), y1.min(top));
            if c > a {
                for (end, sign, hit) in [(xl, -1.0, i_east == Some(i)), (-xl, 1.0, i_west == Some(i + 1))] {
                    if !hit {
                        continue;
                    }
                    for k in 0..ks {
                        let (z0, z1) = (za.faces[k], za.faces[k + 1]);
                        let m = pieces(ch, [end, 0.5 * (a + c), 0.5 * (z0 + z1)], (c - a).max(z1 - z0));
                        b[id(i, j, k)] += gauss(a, c, m, |y| gauss(z0, z1, m, |z| sign * ch.grad([end, y, z])[0]));
                    }
                }
            }
            // (d) The side z = Zp, fluid beyond: -G_z over the cross-section.
            if ks < nz {
                let (a, c) = (x0.max(-xl), x1.min(xl));
                if c > a && g.body_area(x0, x1, y0, y1) > 0.0 {
                    let m = pieces(ch, [0.5 * (a + c), 0.5 * (y0 + y1), zp], (c - a).max(y1 - y0));
                    b[id(i, j, ks)] += gauss_split(a, c, &g.breakpoints(y0, y1), m, |x| {
                        let (ya_, yb_) = (y0.max(g.lower_surface(x)), y1.min(top));
                        if yb_ > ya_ { -ch.int_gz_dy(x, zp, ya_, yb_) } else { 0.0 }
                    });
                }
            }
        }
    }
    b
}
