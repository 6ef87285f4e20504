//! The fluid the swimmers move in: Newtonian (Stokes flow) or a Brinkman medium (a porous,
//! gel-like network), and the regularized point-force kernels of each.
//!
//! # The Brinkman medium
//! The fluid obeys `mu Lap u - grad p - mu alpha^2 u + f phi = 0`, `div u = 0`: the Stokes
//! equations plus the drag `mu alpha^2 u` of a fixed network of permeability `K = 1 / alpha^2`.
//! `alpha` (units of 1 / length) is the medium's resistance; `alpha -> 0` is Stokes flow.
//!
//! Every radial solution can be written `u = [(f.grad) grad - f Lap] Psi / mu`, with
//! `(Lap - alpha^2) Psi = G` and `Lap G = phi`; the pressure is then `p = f.grad G`. The
//! singular point force (the Brinkmanlet) has `Psi(s) = (1 - e^(-alpha s)) / (4 pi alpha^2 s)`
//! and `G = -1 / (4 pi s)`.
//!
//! The regularized Brinkmanlet used here (the construction of Cortez, Cummins, Leiderman &
//! Varela 2010) evaluates that singular `Psi` at `R = sqrt(r^2 + eps^2)` instead of `r`:
//! `Psi_eps(r) = Psi(R)`. For Stokes flow the same substitution in `Psi = -s / (8 pi)` gives
//! exactly the regularized Stokeslet of [`super::kernel`], so the Brinkman kernel tends to it
//! as `alpha -> 0`. The pair (velocity, pressure) below solves the Brinkman equations exactly
//! for a blob of its own, `phi_B = Lap (Lap - alpha^2) Psi_eps`, which is the Stokeslet's blob at
//! `alpha = 0` and stays close to it while `alpha eps` is small (it integrates to 1 for every
//! `alpha`).
//!
//! The pressure is that pair's own, `p = f.grad G_B` with `G_B = (Lap - alpha^2) Psi_eps`: the
//! one that balances the velocity field in the Brinkman equations. (For a given blob the
//! Brinkman pressure equals the Stokes pressure of that same blob; here the blob is the
//! Brinkmanlet's own, so the pressure differs from the Stokeslet's by terms of order
//! `eps^2 alpha^2`, and agrees with it far from the force, where both are the singular
//! pressure `f.x / (4 pi r^3)`, which the medium does not change.)
//!
//! # Numerics
//! With `z = alpha R`, `A(z) = (1 - (1 + z) e^(-z)) / z^3` and `E(z) = e^(-z) / z`, the velocity
//! `u = H1 f + H2 (f.x) x` has
//! `H1 = -alpha [(A - E) - (3A - E) eps^2 / R^2] / (4 pi mu)` and
//! `H2 = alpha (3A - E) / (4 pi mu R^2)`. Both terms hold a pole `1 / (2z)` that is the
//! Stokeslet; the code splits it off and keeps the regular rests
//! `C(z) = 3A - E - 1/(2z)` and `D(z) = A - E + 1/(2z)`:
//!
//! - `H1 = H1_stokes - alpha (D - C eps^2 / R^2) / (4 pi mu)`,
//! - `H2 = H2_stokes + alpha C / (4 pi mu R^2)`,
//! - pressure coefficient `P = P_stokes - eps^2 alpha (z C'(z) - 2 C) / (4 pi R^4)`, `p = P (f.x)`.
//!
//! The closed forms of `A` and `C` cancel catastrophically at small `z` (`1 - (1 + z) e^(-z)`
//! loses all digits as `z -> 0`), so below [`SERIES_BELOW`] the rests are summed from their
//! Taylor series (alternating, terms falling like `z^j / j!`: 18 terms reach the last digit at
//! `z = 1`), and above it from the closed forms, where they lose at most a digit and a half.
//! The two agree to about `1e-15` at the switch, so the kernel is continuous to rounding there.
//! (The GPU, in f32, switches at `z = 2` with 16 terms, where its closed forms lose less.)

use super::kernel::{INV_8PI, plane_pressure_row, plane_velocity_block, pressure_3d, velocity_3d};
use crate::error::{Result, invalid};
use serde::{Deserialize, Serialize};

/// Where the Brinkman rests switch from their Taylor series to their closed forms (`z = alpha R`).
pub const SERIES_BELOW: f64 = 1.0;

/// Number of Taylor terms summed below [`SERIES_BELOW`].
const SERIES_TERMS: usize = 18;

/// The medium of a run (`[medium]` in configs).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Medium {
    /// A Newtonian fluid: Stokes flow, the regularized Stokeslet (the default).
    #[default]
    Newtonian,
    /// A Brinkman medium of resistance `alpha` (1 / length; permeability `1 / alpha^2`).
    Brinkman {
        /// The resistance `alpha >= 0`; `0` is Stokes flow through the Brinkman kernel.
        alpha: f64,
    },
}

impl Medium {
    /// Refuses a negative, NaN or infinite `alpha`.
    pub fn validate(&self) -> Result<()> {
        match *self {
            Self::Newtonian => Ok(()),
            Self::Brinkman { alpha } if alpha.is_finite() && alpha >= 0.0 => Ok(()),
            Self::Brinkman { alpha } => {
                Err(invalid("medium.alpha", alpha, "must be a finite number >= 0 (the resistance, 1 / length)"))
            }
        }
    }

    /// Whether this is the Newtonian fluid (serde's `skip_serializing_if`).
    pub fn is_newtonian(&self) -> bool {
        matches!(self, Self::Newtonian)
    }

    /// The Brinkman resistance, `None` for the Newtonian fluid.
    pub fn alpha(&self) -> Option<f64> {
        match *self {
            Self::Newtonian => None,
            Self::Brinkman { alpha } => Some(alpha),
        }
    }

    /// A name for tables and logs: `newtonian` or `brinkman (alpha = A)`.
    pub fn describe(&self) -> String {
        match *self {
            Self::Newtonian => "newtonian".into(),
            Self::Brinkman { alpha } => format!("brinkman (alpha = {alpha})"),
        }
    }

    /// The in-plane velocity block `(S_xx, S_xy, S_yy)` for an in-plane offset, with
    /// `eps2 = eps^2`; includes `1 / (8 pi)` but not `1 / mu` (as
    /// [`plane_velocity_block`]).
    #[inline(always)]
    pub fn plane_velocity_block(&self, dx: f64, dy: f64, eps2: f64) -> (f64, f64, f64) {
        match *self {
            Self::Newtonian => plane_velocity_block(dx, dy, eps2),
            Self::Brinkman { alpha } => brinkman_plane_velocity_block(dx, dy, eps2, alpha),
        }
    }

    /// The in-plane pressure row `(P_x, P_y)` for an in-plane offset (as [`plane_pressure_row`]).
    #[inline(always)]
    pub fn plane_pressure_row(&self, dx: f64, dy: f64, eps2: f64) -> (f64, f64) {
        match *self {
            Self::Newtonian => plane_pressure_row(dx, dy, eps2),
            Self::Brinkman { alpha } => {
                let c = brinkman_pressure_coefficient(dx * dx + dy * dy, eps2, alpha);
                (dx * c, dy * c)
            }
        }
    }

    /// Fluid velocity at offset `x` (evaluation point minus force point) from a regularized
    /// point force `f` in 3D.
    pub fn velocity_3d(&self, f: [f64; 3], x: [f64; 3], eps: f64, mu: f64) -> [f64; 3] {
        match *self {
            Self::Newtonian => velocity_3d(f, x, eps, mu),
            Self::Brinkman { alpha } => brinkman_velocity_3d(f, x, eps, mu, alpha),
        }
    }

    /// Pressure at offset `x` from a regularized point force `f` in 3D.
    pub fn pressure_3d(&self, f: [f64; 3], x: [f64; 3], eps: f64) -> f64 {
        match *self {
            Self::Newtonian => pressure_3d(f, x, eps),
            Self::Brinkman { alpha } => {
                let r2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
                brinkman_pressure_coefficient(r2, eps * eps, alpha) * (f[0] * x[0] + f[1] * x[1] + f[2] * x[2])
            }
        }
    }
}

/// The regular rests of the Brinkmanlet at `z = alpha R` (module doc): `(C, z C', D)`.
#[inline(always)]
pub fn brinkman_rests(z: f64) -> (f64, f64, f64) {
    if z < SERIES_BELOW {
        // Coefficients of z^j (module doc): C_j = -s_j j (j+2) / (j+3)!, D_j = -s_j (j+2)^2 / (j+3)!
        // with s_j = (-1)^(j+1); C_0 = 0 exactly. Horner from the top.
        let (mut c, mut zc, mut d) = (0.0, 0.0, 0.0);
        for j in (0..SERIES_TERMS).rev() {
            let (cj, dj) = SERIES[j];
            c = c * z + cj;
            zc = zc * z + j as f64 * cj;
            d = d * z + dj;
        }
        (c, zc, d)
    } else {
        let ez = (-z).exp();
        let a = (1.0 - (1.0 + z) * ez) / (z * z * z);
        let e = ez / z;
        let c = 3.0 * a - e - 0.5 / z;
        let d = a - e + 0.5 / z;
        // z A' = e^(-z) / z - 3 A, z E' = -e^(-z) (1 + 1/z), so z C' = 3 z A' - z E' + 1 / (2z).
        let zc = 3.0 * (ez / z - 3.0 * a) + ez * (1.0 + 1.0 / z) + 0.5 / z;
        (c, zc, d)
    }
}

/// The series coefficients `(C_j, D_j)` of the rests, `j = 0..SERIES_TERMS`: from those of
/// `A`'s rest, `s_j (j+2) / (j+3)!`, and `E`'s, `s_j / (j+1)!` (`s_j = (-1)^(j+1)`), combined
/// exactly (`3 a_j - e_j` and `a_j - e_j` over the common denominator).
const SERIES: [(f64, f64); SERIES_TERMS] = series_coefficients();

const fn series_coefficients() -> [(f64, f64); SERIES_TERMS] {
    let mut out = [(0.0, 0.0); SERIES_TERMS];
    let mut j = 0;
    while j < SERIES_TERMS {
        // (j + 3)! as f64 (exact up to 22!, rounded once per factor beyond).
        let mut fact = 1.0;
        let mut k = 2;
        while k <= j + 3 {
            fact *= k as f64;
            k += 1;
        }
        let minus_s = if j % 2 == 0 { 1.0 } else { -1.0 };
        let jj = j as f64;
        out[j] = (minus_s * jj * (jj + 2.0) / fact, minus_s * (jj + 2.0) * (jj + 2.0) / fact);
        j += 1;
    }
    out
}

/// The Brinkmanlet's `(H1, H2)` times `mu`, at `r^2` and `eps^2` (module doc).
#[inline(always)]
pub fn brinkman_h(r2: f64, eps2: f64, alpha: f64) -> (f64, f64) {
    let d = r2 + eps2;
    let big_r = d.sqrt();
    let inv = INV_8PI / (d * big_r);
    let (c, _, dd) = brinkman_rests(alpha * big_r);
    // alpha / (4 pi) = 2 alpha / (8 pi).
    let k = 2.0 * alpha * INV_8PI;
    let h1 = (r2 + 2.0 * eps2) * inv - k * (dd - c * eps2 / d);
    let h2 = inv + k * c / d;
    (h1, h2)
}

/// The Brinkman kernel's in-plane velocity block (`1 / (8 pi)` included, `1 / mu` not).
#[inline(always)]
pub fn brinkman_plane_velocity_block(dx: f64, dy: f64, eps2: f64, alpha: f64) -> (f64, f64, f64) {
    let (h1, h2) = brinkman_h(dx * dx + dy * dy, eps2, alpha);
    (h1 + h2 * dx * dx, h2 * dx * dy, h1 + h2 * dy * dy)
}

/// Velocity of a regularized Brinkmanlet of strength `f` at offset `x`.
pub fn brinkman_velocity_3d(f: [f64; 3], x: [f64; 3], eps: f64, mu: f64, alpha: f64) -> [f64; 3] {
    let r2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
    let (h1, h2) = brinkman_h(r2, eps * eps, alpha);
    let fx = (f[0] * x[0] + f[1] * x[1] + f[2] * x[2]) * h2;
    [(h1 * f[0] + fx * x[0]) / mu, (h1 * f[1] + fx * x[1]) / mu, (h1 * f[2] + fx * x[2]) / mu]
}

/// The pressure coefficient `P` of a regularized Brinkmanlet (`p = P (f.x)`), its own pressure.
#[inline(always)]
pub fn brinkman_pressure_coefficient(r2: f64, eps2: f64, alpha: f64) -> f64 {
    let d = r2 + eps2;
    let big_r = d.sqrt();
    let stokes = (2.0 * r2 + 5.0 * eps2) * INV_8PI / (d * d * big_r);
    let (c, zc, _) = brinkman_rests(alpha * big_r);
    stokes - 2.0 * INV_8PI * eps2 * alpha * (zc - 2.0 * c) / (d * d)
}

/// The potential `G_B = (Lap - alpha^2) Psi_eps` whose gradient gives the pressure
/// (`p = f.grad G_B`) and whose Laplacian is the blob; for tests of the blob.
pub fn brinkman_pressure_potential(r2: f64, eps2: f64, alpha: f64) -> f64 {
    let d = r2 + eps2;
    let big_r = d.sqrt();
    let (c, _, _) = brinkman_rests(alpha * big_r);
    // -1/(4 pi R) - eps^2 alpha (1/(2 alpha R) + C) / (4 pi R^2).
    -2.0 * INV_8PI / big_r - eps2 * INV_8PI / (d * big_r) - 2.0 * INV_8PI * eps2 * alpha * c / d
}
