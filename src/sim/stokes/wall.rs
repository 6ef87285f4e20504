//! A no-slip plane wall for regularized Stokeslets: the regularized image system of Ainley,
//! Durkin, Embid, Boindala & Cortez (J. Comput. Phys. 227, 2008), in the sign-corrected form
//! of Smith (Proc. R. Soc. A 465, 2009), for the wall `y = 0` with the fluid in `y > 0`.
//!
//! # The image system
//! The paper's wall is `x3 = 0`; ours is `y = 0`, so its wall normal `e3` is our `n = e_y`.
//! A force `f` at `x0` with height `h = x0_y > 0` has its mirror point `x0* = x0 - 2 h n`.
//! With `r = x - x0`, `R = x - x0*`, `D = sqrt(|R|^2 + eps^2)`, the reflected force
//! `g = f - 2 (f.n) n` and `R_n = R.n`, `f_n = f.n`, the velocity is `u = S(r) f + u_img` with
//! `S` the free regularized Stokeslet of [`super::kernel`] and
//!
//! ```text
//! 8 pi mu u_img = - [f (|R|^2 + 2 eps^2) + (f.R) R] / D^3                         image Stokeslet
//!                 + 2 h^2 [g (|R|^2 - 2 eps^2) - 3 (g.R) R] / D^5                 potential dipole
//!                 + 2 h [n (g.R)(|R|^2 + 4 eps^2) / D^5 - (g R_n - f_n R) / D^3
//!                        + 3 (g.R) R_n R / D^5]                                    Stokeslet doublet
//!                 - 6 h eps^2 [n (f.R) - f R_n] / D^5                              rotlet
//! ```
//!
//! This is Smith's regularized Blakelet, in the paper's axes with `Q = diag(1, 1, -1)`,
//! `8 pi mu B_ij = S_ij(r) - S_ij(R) + 2h Q_jk d/dR_k [h R_i / D^3 - S_i3(R)]
//! - 2h^2 Q_ij 3 eps^2 / D^5 - 6 h eps^2 (d_i3 R_j - d_ij R_3) / D^5`, written out; each term
//! is a regularized singularity at `x0*`:
//! - the Stokeslet and its image use our blob `phi = 15 eps^4 / (8 pi D^7)`, whose Stokeslet
//!   is `u = f H1 + (f.x) x H2` with `H1 = (r^2 + 2 eps^2) / (8 pi D^3)`, `H2 = 1 / (8 pi D^3)`;
//! - the doublet is `-2 h (g.grad_R)` of the image Stokeslet's normal column, so it uses
//!   `H1' / r = -(r^2 + 4 eps^2) / (8 pi D^5)` and `H2' / r = -3 / (8 pi D^5)`;
//! - the potential dipole (strength `h^2 g`) is `grad(g.grad G) - g psi` for the blob
//!   `psi = 3 eps^2 / (4 pi D^5)` (`G = -1 / (4 pi D)`), i.e. `D1 = (|R|^2 - 2 eps^2) / (4 pi D^5)`
//!   and `D2 = -3 / (4 pi D^5)`; this blob (not `phi`) is what makes the cancellation exact;
//! - the last term is an `eps^2` rotlet, `6 h eps^2 (n x f) x R / D^5`, which vanishes as
//!   `eps -> 0`.
//!
//! Smith's form corrects a sign in the expression printed by Ainley et al. The terms that
//! vanish as `eps -> 0` (the rotlet and the `eps^2` part of the dipole) have signs Blake's limit
//! cannot fix; only no slip does, and with these signs every component of `u` is exactly 0 on
//! `y = 0` (the tests check it, and that flipping the rotlet breaks it).
//!
//! Every term is divergence-free, and as `eps -> 0` the sum is Blake's (1971) singular image
//! system. The image blobs are centred outside the fluid but their algebraic tails reach into
//! it: an `O(eps^2)` regularization effect like the free blob's own.
//!
//! # The in-plane reduction with the wall
//! The swimmer lies in `z = 0` and the wall normal `e_y` is in that plane, so the mirror point
//! is in the plane too. Reflecting `z -> -z` maps the wall, the fluid and the mirror point to
//! themselves and leaves an in-plane force at `z = 0` unchanged; the image system is built
//! only from `f`, `r`, `R`, `n` and `g`, which transform as vectors under it, so `u_z` is odd
//! in `z` and vanishes on `z = 0` (term by term: for in-plane `f` at `z = 0`, all five have a
//! zero `z` component). Likewise `f_z` drives only `u_z` there, so the 3x3 kernel splits into
//! the in-plane 2x2 block and a `zz` entry, and the 2-unknowns-per-point problem stays exact
//! with the wall, as without it.

use super::kernel::{INV_8PI, plane_velocity_block, velocity_3d};
use crate::error::{Result, invalid};
use serde::{Deserialize, Serialize};

/// Velocity at `x` (`x[1] >= 0`) from a regularized point force `f` at `x0` (`x0[1] > 0`) above
/// the no-slip wall `y = 0`: the free regularized Stokeslet plus its regularized images at
/// `(x0[0], -x0[1], x0[2])`. Viscosity `mu`, regularization `eps`.
pub fn wall_velocity_3d(f: [f64; 3], x0: [f64; 3], x: [f64; 3], eps: f64, mu: f64) -> [f64; 3] {
    debug_assert!(x0[1] > 0.0, "the force point must be above the wall y = 0");
    let h = x0[1];
    let e2 = eps * eps;
    let mut u = velocity_3d(f, [x[0] - x0[0], x[1] - x0[1], x[2] - x0[2]], eps, mu);

    let rv = [x[0] - x0[0], x[1] + h, x[2] - x0[2]];
    let r2 = rv[0] * rv[0] + rv[1] * rv[1] + rv[2] * rv[2];
    let d2 = r2 + e2;
    let inv3 = 1.0 / (d2 * d2.sqrt());
    let inv5 = inv3 / d2;
    let g = [f[0], -f[1], f[2]];
    let (rn, f_n) = (rv[1], f[1]);
    let fr = f[0] * rv[0] + f[1] * rv[1] + f[2] * rv[2];
    let gr = g[0] * rv[0] + g[1] * rv[1] + g[2] * rv[2];
    let scale = INV_8PI / mu;
    for i in 0..3 {
        let n_i = if i == 1 { 1.0 } else { 0.0 };
        let stokeslet = -(f[i] * (r2 + 2.0 * e2) + fr * rv[i]) * inv3;
        let dipole = 2.0 * h * h * (g[i] * (r2 - 2.0 * e2) - 3.0 * gr * rv[i]) * inv5;
        let doublet = 2.0
            * h
            * (n_i * gr * (r2 + 4.0 * e2) * inv5 - (g[i] * rn - f_n * rv[i]) * inv3 + 3.0 * gr * rn * rv[i] * inv5);
        let rotlet = -6.0 * h * e2 * (n_i * fr - f[i] * rn) * inv5;
        u[i] += (stokeslet + dipole + doublet + rotlet) * scale;
    }
    u
}

/// The in-plane 2x2 velocity block with the wall `y = 0`, for an evaluation point `x` and a
/// force point `x0` (`x0[1] > 0`) in the swimmer's plane, `eps2 = eps^2`:
/// `(u_x from f_x, u_x from f_y, u_y from f_x, u_y from f_y)`, including `1 / (8 pi)` but not
/// `1 / mu`, like [`plane_velocity_block`]. The wall breaks the symmetry `x <-> y` of the
/// free block, so all four entries are returned.
#[inline(always)]
pub fn plane_wall_velocity_block(x: [f64; 2], x0: [f64; 2], eps2: f64) -> (f64, f64, f64, f64) {
    let (sxx, sxy, syy) = plane_velocity_block(x[0] - x0[0], x[1] - x0[1], eps2);
    let (bxx, bxy, byx, byy) = plane_wall_image_block(x[0] - x0[0], x[1], x0[1], eps2);
    (sxx + bxx, sxy + bxy, sxy + byx, syy + byy)
}

/// The image part of [`plane_wall_velocity_block`] alone (the block minus the free
/// Stokeslet's), from `dx = x[0] - x0[0]` and the two heights above the wall `y = x[1]`,
/// `h = x0[1] > 0`: only the offset along the wall and the heights enter, never a difference
/// of heights, so it is accurate however far above the wall the pair is. The solver adds it to
/// the free block computed from body-frame offsets.
#[inline(always)]
pub fn plane_wall_image_block(dx: f64, y: f64, h: f64, eps2: f64) -> (f64, f64, f64, f64) {
    // The module's formula written out for n = e_y, f = e_x or e_y: (X, Y) = R, Y = R_n.
    let dy = y + h;
    let r2 = dx * dx + dy * dy;
    let d2 = r2 + eps2;
    let inv3 = 1.0 / (d2 * d2.sqrt());
    let inv5 = inv3 / d2;
    let (hh, he2) = (2.0 * h * h, 6.0 * h * eps2);
    let xy = dx * dy;
    let bxx = -(r2 + 2.0 * eps2 + dx * dx) * inv3
        + hh * (r2 - 2.0 * eps2 - 3.0 * dx * dx) * inv5
        + 2.0 * h * dy * (3.0 * dx * dx * inv5 - inv3)
        + he2 * dy * inv5;
    let bxy = -xy * inv3 + 3.0 * hh * xy * inv5 + 2.0 * h * dx * (inv3 - 3.0 * dy * dy * inv5);
    let byx =
        -xy * inv3 - 3.0 * hh * xy * inv5 + 2.0 * h * dx * (r2 + 4.0 * eps2 + 3.0 * dy * dy) * inv5 - he2 * dx * inv5;
    let byy = -(r2 + 2.0 * eps2 + dy * dy) * inv3
        + hh * (3.0 * dy * dy - r2 + 2.0 * eps2) * inv5
        + 2.0 * h * dy * (2.0 * inv3 - (r2 + 4.0 * eps2 + 3.0 * dy * dy) * inv5);
    (bxx * INV_8PI, bxy * INV_8PI, byx * INV_8PI, byy * INV_8PI)
}

/// A no-slip plane wall below the swimmer: the line `y = wall.y` of the swimmer's plane (the
/// plane `y = wall.y` of 3D space), fluid above it, wall normal `+e_y`. The hydrodynamics
/// is the image system above, shifted by `y`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlaneWall {
    /// Height of the wall (units of L); default 0, the channel's lower wall.
    #[serde(default)]
    pub y: f64,
}

impl PlaneWall {
    /// Checks the setting.
    pub fn validate(&self) -> Result<()> {
        if !self.y.is_finite() {
            return Err(invalid("wall.y", self.y, "must be a finite number"));
        }
        Ok(())
    }

    /// Whether the lab-frame point `x` is on or below the wall (or not a number): a contact.
    pub fn reached(&self, x: [f64; 2]) -> bool {
        let d = self.distance(x);
        d.is_nan() || d <= 0.0
    }

    /// Signed distance of the lab-frame point `x` from the wall, positive in the fluid.
    pub fn distance(&self, x: [f64; 2]) -> f64 {
        x[1] - self.y
    }

    /// The unit normal pointing into the fluid, `+e_y`.
    pub fn normal(&self) -> [f64; 2] {
        [0.0, 1.0]
    }

    /// Fluid velocity at the 3D point `x` (in the fluid) from a regularized force `f` at the
    /// 3D point `x0` (in the fluid): [`wall_velocity_3d`] for this wall.
    pub fn velocity_3d(&self, f: [f64; 3], x0: [f64; 3], x: [f64; 3], eps: f64, mu: f64) -> [f64; 3] {
        wall_velocity_3d(f, [x0[0], x0[1] - self.y, x0[2]], [x[0], x[1] - self.y, x[2]], eps, mu)
    }
}

/// A no-slip plane of any orientation about the z axis: the line through `origin` with unit
/// normal `normal` (into the fluid) in the swimmer's plane, i.e. that 3D plane; its
/// hydrodynamics is the image system above in the wall frame `(t, n)` with the tangent
/// `t = (n_y, -n_x)` (a rotation of the lab axes, so `PlaneWall { y }` is the origin `(0, y)`
/// with the normal `e_y`, exactly). The constriction's plate uses it as the tangent plane
/// nearest the swimmer ([`PlateObstacle::image_plane`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltedWall {
    /// A point of the plane (lab frame).
    pub origin: [f64; 2],
    /// Unit normal into the fluid (lab frame).
    pub normal: [f64; 2],
}

impl TiltedWall {
    /// The tangent `t = (n_y, -n_x)`: `(t, n)` is a rotation of `(e_x, e_y)`.
    pub fn tangent(&self) -> [f64; 2] {
        [self.normal[1], -self.normal[0]]
    }

    /// Wall-frame coordinates of the lab point `p`: along `t`, and the height along `n`.
    #[inline(always)]
    pub fn to_frame(&self, p: [f64; 2]) -> [f64; 2] {
        let (n, d) = (self.normal, [p[0] - self.origin[0], p[1] - self.origin[1]]);
        [n[1] * d[0] - n[0] * d[1], n[0] * d[0] + n[1] * d[1]]
    }

    /// A wall-frame 2x2 block `(xx, xy, yx, yy)` in the lab frame: `Q B Q^T`, `Q = [t n]`.
    #[inline(always)]
    pub fn block_to_lab(&self, b: (f64, f64, f64, f64)) -> (f64, f64, f64, f64) {
        let ([tx, ty], [nx, ny]) = (self.tangent(), self.normal);
        let (bxx, bxy, byx, byy) = b;
        // M = Q B, then M Q^T.
        let (m00, m01) = (tx * bxx + nx * byx, tx * bxy + nx * byy);
        let (m10, m11) = (ty * bxx + ny * byx, ty * bxy + ny * byy);
        (m00 * tx + m01 * nx, m00 * ty + m01 * ny, m10 * tx + m11 * nx, m10 * ty + m11 * ny)
    }

    /// The image velocity alone (the wall's velocity minus the free Stokeslet's) at the 3D
    /// point `x` from a regularized force `f` at `x0`, both in the fluid.
    pub fn image_velocity_3d(&self, f: [f64; 3], x0: [f64; 3], x: [f64; 3], eps: f64, mu: f64) -> [f64; 3] {
        let t = self.tangent();
        let (a0, a) = (self.to_frame([x0[0], x0[1]]), self.to_frame([x[0], x[1]]));
        let fw = [t[0] * f[0] + t[1] * f[1], self.normal[0] * f[0] + self.normal[1] * f[1], f[2]];
        let (x0w, xw) = ([a0[0], a0[1], x0[2]], [a[0], a[1], x[2]]);
        let total = wall_velocity_3d(fw, x0w, xw, eps, mu);
        let free = velocity_3d(fw, [xw[0] - x0w[0], xw[1] - x0w[1], xw[2] - x0w[2]], eps, mu);
        let w = [total[0] - free[0], total[1] - free[1]];
        [t[0] * w[0] + self.normal[0] * w[1], t[1] * w[0] + self.normal[1] * w[1], total[2] - free[2]]
    }
}

/// How a plate obstacle enters the hydrodynamics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlateHydrodynamics {
    /// No-slip on the plate by the image system of its tangent plane nearest the swimmer
    /// ([`PlateObstacle::image_plane`]), superposed on the floor's.
    #[default]
    TangentPlane,
    /// Contact only: the plate is not seen by the flow.
    None,
}

/// Steric wall contact (docs/model.md, the constriction): a body point at distance `d` from a wall,
/// `0 < d < cutoff`, feels the external force `alpha1 e^(-alpha2 d) / (1 - e^(-alpha2 d))
/// = alpha1 / (e^(alpha2 d) - 1)` along the wall normal, into the fluid. Units: `alpha1` is a
/// force (`mu Omega_hat L^2`), `alpha2` an inverse length (`1 / L`), `cutoff` a length (`L`).
///
/// The paper gives the form and `d0 = 0.5`, not the constants (the authors' values are not
/// available). The defaults, `alpha1 = 0.05`, `alpha2 = 20`:
/// - range `1 / alpha2 = 0.05 L` (20 eps), well inside the narrowest gap of the constriction
///   scenarios (0.2 L): the force is short-ranged, and at the cutoff it has fallen to
///   `alpha1 / (e^10 - 1) = 2.3e-6`, so the jump there (the model's form is cut, not shifted)
///   is negligible against the swimmer's hydrodynamic forces (~1e-2);
/// - strength: `F(0.05 L) = 0.029` per point, the scale of the forces a link exerts when it
///   moves at a hinge-driven speed `~0.1 Omega_hat L` (about `2 mu` per length times a link
///   of 0.1 L), so a swimmer's own stroke or a drift of that size is stopped a few hundredths of
///   L from the wall, while `F ~ alpha1 / (alpha2 d)` would grow without bound as `d -> 0`.
///
/// Below `d = 0.05 / alpha2` (0.0025 L, about one regularization length, where the regularized
/// hydrodynamics no longer resolves the gap anyway) the force is held at its value there,
/// `alpha1 / (e^0.05 - 1) = 19.5 alpha1`: the divergence is stiffer than any explicit substep
/// (a vertex that came within ~1e-5 L of the plate launched its ring across the channel in one
/// step), and what keeps bodies out of the walls is the refusal of strokes that would reach
/// them ([`crate::sim::dynamics::AtContact`]), not the force.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Steric {
    /// Strength `alpha1` (units of `mu Omega_hat L^2`); default 0.05.
    #[serde(default = "default_alpha1")]
    pub alpha1: f64,
    /// Inverse range `alpha2` (units of `1 / L`); default 20.
    #[serde(default = "default_alpha2")]
    pub alpha2: f64,
    /// Distance `d0` below which the force acts (units of L); default 0.5 (docs/model.md).
    #[serde(default = "default_cutoff")]
    pub cutoff: f64,
}

fn default_alpha1() -> f64 {
    0.05
}

fn default_alpha2() -> f64 {
    20.0
}

fn default_cutoff() -> f64 {
    0.5
}

impl Default for Steric {
    fn default() -> Self {
        Self { alpha1: default_alpha1(), alpha2: default_alpha2(), cutoff: default_cutoff() }
    }
}

impl Steric {
    /// The distance `0.05 / alpha2` below which the force no longer grows.
    pub fn saturation(&self) -> f64 {
        0.05 / self.alpha2
    }

    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        if !(self.alpha1.is_finite() && self.alpha1 >= 0.0) {
            return Err(invalid("steric.alpha1", self.alpha1, "must be a finite number >= 0"));
        }
        if !(self.alpha2.is_finite() && self.alpha2 > 0.0) {
            return Err(invalid("steric.alpha2", self.alpha2, "must be a positive finite number"));
        }
        if !(self.cutoff.is_finite() && self.cutoff > 0.0) {
            return Err(invalid("steric.cutoff", self.cutoff, "must be a positive finite number"));
        }
        Ok(())
    }

    /// The force's size at distance `d`: 0 at and beyond the cutoff, `alpha1 / (e^(alpha2 d) - 1)`
    /// inside it, held at its value at [`Self::saturation`] below that (infinite at `d <= 0`,
    /// where a body point has reached the wall).
    pub fn force(&self, d: f64) -> f64 {
        if d >= self.cutoff {
            0.0
        } else if d > 0.0 {
            self.alpha1 / (self.alpha2 * d.max(self.saturation())).exp_m1()
        } else {
            f64::INFINITY
        }
    }
}

/// A body point with its [`PlateObstacle::distance`]: `(point, (distance, normal))`.
pub type VertexNear = ([f64; 2], (f64, [f64; 2]));

/// A solid plate above the swimmers as a steric obstacle (the constriction's upper wall): in
/// the swimmers' plane the plate's cross-section `{|x| <= half_length, l(x) <= y <= height +
/// thickness}` with the lower surface `l(x) = height - bump_amplitude (1 + cos(pi x /
/// bump_half_width))` for `|x| < bump_half_width` and `height` elsewhere (the bump is filled,
/// the top flat), [`crate::sim::channel::ChannelGeometry`]'s plate. With a `bump_period` the
/// bump repeats every period along the whole plate, which then has no ends (a corrugated
/// channel without resets: a swimmer meets a constriction again every period).
///
/// It acts on a swimmer through the steric force ([`Steric`], along the normal at the nearest
/// point of the plate's outline) and, with [`PlateHydrodynamics::TangentPlane`], in the flow
/// through the image system of its tangent plane nearest the swimmer ([`Self::image_plane`]):
/// exact for the flat lower surface, approximate under the bump. A vertex on or inside the
/// plate is a contact, like one on or below the plane wall.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlateObstacle {
    /// `H`: height of the flat lower surface.
    pub height: f64,
    /// `X`: the plate spans `|x| <= X`.
    pub half_length: f64,
    /// `a = b`: the bump's coefficients (the tip is at `H - 2 a`).
    pub bump_amplitude: f64,
    /// `w`: the bump spans `|x| <= w`.
    pub bump_half_width: f64,
    /// `t`: the plate is solid up to `H + t`.
    pub thickness: f64,
    /// `P`: the bumps' period along `x` (centred on the multiples of `P`, `P >= 2 w`), the
    /// plate endless; 0: one bump at `x = 0`, the plate spanning `|x| <= X`.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub bump_period: f64,
}

/// `x` relative to the centre of the nearest of the bumps every `period` (`x` itself for
/// `period` 0, one bump at 0).
pub(crate) fn from_bump(period: f64, x: f64) -> f64 {
    if period > 0.0 { x - period * (x / period).round() } else { x }
}

/// Whether a setting is 0 (left out of a written config).
pub(crate) fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl PlateObstacle {
    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        let positive = crate::error::check_positive;
        positive("obstacle.height", self.height)?;
        positive("obstacle.half_length", self.half_length)?;
        positive("obstacle.bump_half_width", self.bump_half_width)?;
        positive("obstacle.thickness", self.thickness)?;
        if !(self.bump_amplitude.is_finite() && self.bump_amplitude >= 0.0 && 2.0 * self.bump_amplitude < self.height) {
            return Err(invalid("obstacle.bump_amplitude", self.bump_amplitude, "must lie in [0, height / 2)"));
        }
        if self.bump_half_width > self.half_length {
            return Err(invalid("obstacle.bump_half_width", self.bump_half_width, "must not exceed half_length"));
        }
        let p = self.bump_period;
        if !(p.is_finite() && (p == 0.0 || p >= 2.0 * self.bump_half_width)) {
            return Err(invalid("obstacle.bump_period", p, "must be 0 (one bump) or at least 2 bump_half_width"));
        }
        Ok(())
    }

    /// `x` relative to the centre of the nearest bump (`x` itself for one bump).
    pub fn from_bump(&self, x: f64) -> f64 {
        from_bump(self.bump_period, x)
    }

    /// `y` of the lower surface above `x` (`height` beyond the bump).
    pub fn lower_surface(&self, x: f64) -> f64 {
        let x = self.from_bump(x);
        if x.abs() < self.bump_half_width {
            self.height - self.bump_amplitude * (1.0 + (std::f64::consts::PI * x / self.bump_half_width).cos())
        } else {
            self.height
        }
    }

    /// Whether `p` lies in the plate (outline included).
    pub fn contains(&self, p: [f64; 2]) -> bool {
        let within = self.bump_period > 0.0 || p[0].abs() <= self.half_length;
        within && p[1] >= self.lower_surface(p[0]) && p[1] <= self.height + self.thickness
    }

    /// Whether a body point at `p` has reached the plate: on or inside it, or not a number
    /// (the contact test, as [`PlaneWall::reached`] is the wall's).
    pub fn reached(&self, p: [f64; 2]) -> bool {
        !(p[0].is_finite() && p[1].is_finite()) || self.contains(p)
    }

    /// Distance from `p` to the plate's bounding box (`|x| <= X`, from the bump's tip to the
    /// top): a lower bound of [`Self::distance`] outside the plate, for cheap rejections.
    pub fn box_distance(&self, p: [f64; 2]) -> f64 {
        let bx = if self.bump_period > 0.0 { 0.0 } else { (p[0].abs() - self.half_length).max(0.0) };
        let lo = self.height - 2.0 * self.bump_amplitude;
        let by = (lo - p[1]).max(p[1] - self.height - self.thickness).max(0.0);
        bx.hypot(by)
    }

    /// The nearest point of the plate's outline to `p`.
    pub fn nearest(&self, p: [f64; 2]) -> [f64; 2] {
        let period = self.bump_period;
        if period <= 0.0 {
            return self.nearest_of_one(p);
        }
        // Endless bumps: the nearest of the outlines of the bump's period around `p` and its
        // two neighbours (each a plate of one period whose ends, at the lower surface's height
        // H between two bumps, are points of the endless outline too).
        let cell = Self { half_length: 0.5 * period, bump_period: 0.0, ..*self };
        let centre = period * (p[0] / period).round();
        let mut best = [f64::NAN; 2];
        let mut best_d2 = f64::INFINITY;
        for c in [centre - period, centre, centre + period] {
            let q = cell.nearest_of_one([p[0] - c, p[1]]);
            let d2 = (q[0] + c - p[0]).powi(2) + (q[1] - p[1]).powi(2);
            if d2 < best_d2 {
                (best, best_d2) = ([q[0] + c, q[1]], d2);
            }
        }
        best
    }

    /// [`Self::nearest`] for one bump and the plate's ends.
    fn nearest_of_one(&self, p: [f64; 2]) -> [f64; 2] {
        let (xl, w, top) = (self.half_length, self.bump_half_width, self.height + self.thickness);
        let d2 = |q: [f64; 2]| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
        let mut best = [p[0].clamp(-xl, xl), top];
        let consider = |best: &mut [f64; 2], q: [f64; 2]| {
            if d2(q) < d2(*best) {
                *best = q;
            }
        };
        // The ends x = +-X between the lower surface and the top.
        for x in [-xl, xl] {
            consider(&mut best, [x, p[1].clamp(self.height, top)]);
        }
        // The flat parts of the lower surface.
        for (a, b) in [(-xl, -w), (w, xl)] {
            consider(&mut best, [p[0].clamp(a, b), self.height]);
        }
        // The bump lies in the box |x| <= w, H - 2a <= y <= H: a point farther from that box
        // than from the best so far cannot be nearer the bump, so its search is skipped (exact,
        // and most vertices of a channel run are such points).
        let bump_box = {
            let dx = (p[0].abs() - w).max(0.0);
            let dy = (self.height - 2.0 * self.bump_amplitude - p[1]).max(p[1] - self.height).max(0.0);
            dx * dx + dy * dy
        };
        if self.bump_amplitude > 0.0 && bump_box >= d2(best) {
            // The flat parts and ends above already hold the nearest point.
        } else if self.bump_amplitude > 0.0 {
            // The bump: the best of a fine sampling, refined by golden sections around it.
            const SAMPLES: usize = 64;
            let f = |x: f64| d2([x, self.lower_surface(x)]);
            let h = 2.0 * w / SAMPLES as f64;
            let (mut xb, mut fb) = (-w, f(-w));
            for k in 1..=SAMPLES {
                let x = -w + h * k as f64;
                let v = f(x);
                if v < fb {
                    (xb, fb) = (x, v);
                }
            }
            let (mut lo, mut hi) = ((xb - h).max(-w), (xb + h).min(w));
            let g = 0.5 * (5f64.sqrt() - 1.0);
            let (mut x1, mut x2) = (hi - g * (hi - lo), lo + g * (hi - lo));
            let (mut f1, mut f2) = (f(x1), f(x2));
            for _ in 0..48 {
                if f1 < f2 {
                    hi = x2;
                    (x2, f2) = (x1, f1);
                    x1 = hi - g * (hi - lo);
                    f1 = f(x1);
                } else {
                    lo = x1;
                    (x1, f1) = (x2, f2);
                    x2 = lo + g * (hi - lo);
                    f2 = f(x2);
                }
            }
            let x = 0.5 * (lo + hi);
            consider(&mut best, [x, self.lower_surface(x)]);
            consider(&mut best, [xb, self.lower_surface(xb)]);
        } else {
            // No bump: the lower surface is flat over |x| <= w too.
            consider(&mut best, [p[0].clamp(-w, w), self.height]);
        }
        best
    }

    /// The plate's no-slip plane for a body with vertices `vertices` (lab frame, all in the
    /// fluid): the tangent plane at the plate point nearest to the body, moved back along its
    /// normal where needed so that every vertex lies at least half the nearest distance above
    /// it (the image system holds in the fluid half-space only, and a curved bump can reach
    /// around its own tangent). `None` without vertices.
    ///
    /// An approximation: exact for the flat lower surface, first order in the bump's
    /// curvature times the distance; the floor's images and these are superposed, as the
    /// method of reflections does to first order.
    pub fn image_plane(&self, vertices: impl Iterator<Item = [f64; 2]> + Clone) -> Option<TiltedWall> {
        let near: Vec<VertexNear> = vertices.map(|v| (v, self.distance(v))).collect();
        Self::image_plane_of(&near)
    }

    /// [`Self::image_plane`] from the vertices with their [`Self::distance`]s, for a caller
    /// that needs those distances too (the solver's steric force).
    pub fn image_plane_of(near: &[VertexNear]) -> Option<TiltedWall> {
        let (mut best, mut nearest) = (f64::INFINITY, None);
        for &(v, (d, n)) in near {
            if d < best {
                (best, nearest) = (d, Some((v, n)));
            }
        }
        let (v, normal) = nearest?;
        let origin = [v[0] - best * normal[0], v[1] - best * normal[1]];
        let mut plane = TiltedWall { origin, normal };
        let lowest = near.iter().map(|&(p, _)| plane.to_frame(p)[1]).fold(f64::INFINITY, f64::min);
        let keep = 0.5 * best.max(0.0);
        if lowest < keep {
            let back = keep - lowest;
            plane.origin = [origin[0] - back * normal[0], origin[1] - back * normal[1]];
        }
        Some(plane)
    }

    /// Signed distance of `p` from the plate (positive in the fluid, negative inside) and the
    /// unit normal into the fluid at the nearest point of the outline.
    pub fn distance(&self, p: [f64; 2]) -> (f64, [f64; 2]) {
        let q = self.nearest(p);
        let v = [p[0] - q[0], p[1] - q[1]];
        let r = v[0].hypot(v[1]);
        let inside = self.contains(p);
        if r > 0.0 {
            let s = if inside { -1.0 } else { 1.0 };
            (s * r, [s * v[0] / r, s * v[1] / r])
        } else {
            (0.0, [0.0, -1.0])
        }
    }
}
