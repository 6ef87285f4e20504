//! The channel's walls: the floor, the plate with its bump, and the exact pieces of the plate
//! inside a grid cell or on a grid face that the cut cells are built from.

use super::quadrature::gauss_split;
use crate::error::{Result, invalid};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The channel's walls: the floor and the plate with the constriction's bump (lengths in units
/// of `L`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ChannelGeometry {
    /// `H`: height of the plate's flat lower surface above the floor (2).
    pub height: f64,
    /// `X`: the plate spans `|x| <= X` (7).
    pub half_length: f64,
    /// `Zp`: the plate spans `|z| <= Zp` (1).
    pub half_width: f64,
    /// `d`: the narrowest gap, between the floor and the bump's tip at `x = 0`; the bump's
    /// coefficients are `a = b = (H - d) / 2` (0.3, the chain's; the ring's is 0.5).
    pub gap: f64,
    /// `w`: the bump spans `|x| <= w`, lower surface `H - a - b cos(pi x / w)` (1).
    pub bump_half_width: f64,
    /// `t`: the plate is solid from its lower surface up to `y = H + t` (0.1).
    pub thickness: f64,
    /// `P`: the bump repeats every `P` along an endless plate (bumps centred on the multiples
    /// of `P`, at least `2 w`), a corrugated channel in which a swimmer meets a constriction
    /// again every period, for training a squeezing skill without resets; 0 (the default): the
    /// one bump at `x = 0` of the plate `|x| <= X`. The flow and the contact see it on the CPU
    /// backend; it has no solved field (a skill's scenario without sources) and the GPU
    /// backend refuses it.
    #[serde(skip_serializing_if = "crate::sim::stokes::wall::is_zero")]
    pub bump_period: f64,
    /// Whether the plane wall `y = 0` is there (true); without it the domain is all of space
    /// around the plate (a test of the grid solver).
    pub floor: bool,
    /// Whether the plate is there (true); without it the field is the method of images for the
    /// floor alone.
    pub plate: bool,
}

impl Default for ChannelGeometry {
    fn default() -> Self {
        Self::chain()
    }
}

/// The largest length of a channel's geometry (units of L).
pub const MAX_EXTENT: f64 = 1000.0;

impl ChannelGeometry {
    /// The chain's constriction: gap 0.3 (`a = b = 0.85`).
    pub fn chain() -> Self {
        Self {
            height: 2.0,
            half_length: 7.0,
            half_width: 1.0,
            gap: 0.3,
            bump_half_width: 1.0,
            thickness: 0.1,
            bump_period: 0.0,
            floor: true,
            plate: true,
        }
    }

    /// The ring's constriction: gap 0.5 (`a = b = 0.75`).
    pub fn ring() -> Self {
        Self { gap: 0.5, ..Self::chain() }
    }

    /// `a = b = (H - d) / 2`.
    pub fn bump_amplitude(&self) -> f64 {
        0.5 * (self.height - self.gap)
    }

    /// `y` of the plate's lower surface above `x` (`H` beyond the bump, also beyond the plate).
    pub fn lower_surface(&self, x: f64) -> f64 {
        let x = self.from_bump(x);
        if x.abs() < self.bump_half_width {
            let a = self.bump_amplitude();
            self.height - a * (1.0 + (PI * x / self.bump_half_width).cos())
        } else {
            self.height
        }
    }

    /// `dl/dx` of [`Self::lower_surface`].
    pub fn lower_slope(&self, x: f64) -> f64 {
        let x = self.from_bump(x);
        if x.abs() < self.bump_half_width {
            let a = self.bump_amplitude();
            a * PI / self.bump_half_width * (PI * x / self.bump_half_width).sin()
        } else {
            0.0
        }
    }

    /// The lower surface sampled at `n + 1` evenly spaced points over `[x0, x1]` (pictures).
    pub fn lower_surface_points(&self, x0: f64, x1: f64, n: usize) -> Vec<(f64, f64)> {
        let n = n.max(1);
        (0..=n)
            .map(|k| {
                let x = x0 + (x1 - x0) * k as f64 / n as f64;
                (x, self.lower_surface(x))
            })
            .collect()
    }

    /// `x` relative to the centre of the nearest bump (`x` itself for one bump).
    pub fn from_bump(&self, x: f64) -> f64 {
        crate::sim::stokes::wall::from_bump(self.bump_period, x)
    }

    /// The plate as a steric obstacle for the swimmers' solver (`None` without a plate).
    pub fn obstacle(&self) -> Option<crate::sim::stokes::wall::PlateObstacle> {
        self.plate.then(|| crate::sim::stokes::wall::PlateObstacle {
            height: self.height,
            half_length: self.half_length,
            bump_amplitude: self.bump_amplitude(),
            bump_half_width: self.bump_half_width,
            thickness: self.thickness,
            bump_period: self.bump_period,
        })
    }

    /// `y` of the plate's top, `H + t`.
    pub fn top(&self) -> f64 {
        self.height + self.thickness
    }

    /// Whether `(x, y)` (at `|z| <= Zp`) lies in the plate, surface included.
    pub fn in_plate(&self, x: f64, y: f64) -> bool {
        self.plate
            && (self.bump_period > 0.0 || x.abs() <= self.half_length)
            && y >= self.lower_surface(x)
            && y <= self.top()
    }

    /// Whether the point `(x, y, 0)` lies in the fluid (above the floor, outside the plate).
    pub fn in_fluid(&self, p: [f64; 2]) -> bool {
        (!self.floor || p[1] >= 0.0) && !self.in_plate(p[0], p[1])
    }

    /// Checks the values; errors name the key (`channel.geometry.*`).
    pub fn validate(&self) -> Result<()> {
        // Positive and at most MAX_EXTENT: a channel of 1e300 L (a typo) is refused here, by
        // its key, not later by the grid it would need.
        let extent = |key: &str, v: f64| {
            crate::error::check_positive(key, v)?;
            if v > MAX_EXTENT {
                return Err(invalid(key, v, format!("must be at most {MAX_EXTENT} (units of L)")));
            }
            Ok(())
        };
        extent("channel.geometry.height", self.height)?;
        extent("channel.geometry.half_length", self.half_length)?;
        extent("channel.geometry.half_width", self.half_width)?;
        extent("channel.geometry.thickness", self.thickness)?;
        extent("channel.geometry.bump_half_width", self.bump_half_width)?;
        if !(self.gap.is_finite() && self.gap > 0.0 && self.gap <= self.height) {
            return Err(invalid(
                "channel.geometry.gap",
                self.gap,
                format!("must lie in (0, height = {}]: a gap <= 0 closes the channel", self.height),
            ));
        }
        if self.bump_half_width > self.half_length {
            return Err(invalid(
                "channel.geometry.bump_half_width",
                self.bump_half_width,
                format!("must not exceed half_length = {}", self.half_length),
            ));
        }
        let p = self.bump_period;
        if !(p.is_finite() && (p == 0.0 || (p >= 2.0 * self.bump_half_width && p <= MAX_EXTENT))) {
            return Err(invalid(
                "channel.geometry.bump_period",
                p,
                format!(
                    "must be 0 (one bump) or in [2 bump_half_width = {}, {MAX_EXTENT}]",
                    2.0 * self.bump_half_width
                ),
            ));
        }
        Ok(())
    }

    /// `|x|` on the bump where the lower surface passes height `y` (0 below the tip, `w` at or
    /// above `H`).
    fn x_star(&self, y: f64) -> f64 {
        let a = self.bump_amplitude();
        if a <= 0.0 || y >= self.height {
            return self.bump_half_width;
        }
        let c = ((self.height - y) / a - 1.0).clamp(-1.0, 1.0);
        self.bump_half_width / PI * c.acos()
    }

    /// The interval of `|x|` (within the plate) where `y0 < l(x) <= y1`: the lower surface's
    /// part in the horizontal band.
    pub(super) fn lower_band(&self, y0: f64, y1: f64) -> Option<(f64, f64)> {
        let tip = self.height - 2.0 * self.bump_amplitude();
        if y1 < tip || y0 >= self.height {
            return None;
        }
        let u0 = if y0 < tip { 0.0 } else { self.x_star(y0) };
        let u1 = if y1 >= self.height { self.half_length } else { self.x_star(y1) };
        if u1 > u0 { Some((u0, u1)) } else { None }
    }

    /// Where the lower surface's shape changes inside `[x0, x1]` (quadrature breakpoints).
    pub(super) fn breakpoints(&self, y0: f64, y1: f64) -> Vec<f64> {
        let (w, xl) = (self.bump_half_width, self.half_length);
        let mut b = vec![0.0, w, -w, xl, -xl];
        for y in [y0, y1] {
            let s = self.x_star(y);
            b.push(s);
            b.push(-s);
        }
        b
    }

    /// Length of the plate's cross-section in `[y0, y1]` above `x`.
    fn body_length(&self, x: f64, y0: f64, y1: f64) -> f64 {
        if !self.plate || x.abs() > self.half_length {
            return 0.0;
        }
        (y1.min(self.top()) - y0.max(self.lower_surface(x))).max(0.0)
    }

    /// Area of the plate's cross-section inside the rectangle.
    pub(super) fn body_area(&self, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
        let xl = self.half_length;
        let tip = self.height - 2.0 * self.bump_amplitude();
        if !self.plate || x1 <= -xl || x0 >= xl || y1 <= tip || y0 >= self.top() {
            return 0.0;
        }
        gauss_split(x0.max(-xl), x1.min(xl), &self.breakpoints(y0, y1), 1, |x| self.body_length(x, y0, y1))
    }

    /// Open (fluid) length of the `x`-face at `xf` over `[y0, y1]`.
    pub(super) fn open_x(&self, xf: f64, y0: f64, y1: f64) -> f64 {
        (y1 - y0) - self.body_length(xf, y0, y1)
    }

    /// Open (fluid) length of the `y`-face at `yf` over `[x0, x1]`.
    pub(super) fn open_y(&self, yf: f64, x0: f64, x1: f64) -> f64 {
        let tip = self.height - 2.0 * self.bump_amplitude();
        if !self.plate || yf > self.top() || yf < tip {
            return x1 - x0;
        }
        let u = if yf >= self.height { self.half_length } else { self.x_star(yf) };
        let blocked = (x1.min(u) - x0.max(-u)).max(0.0);
        (x1 - x0) - blocked
    }
}
