//! The force- and torque-free solve: given a swimmer's pose, shape, hinge rates and an ambient
//! flow, find its rigid motion and the regularized forces along its body.
//!
//! # Formulation
//! Everything is assembled in the body frame (vertex 0 at the origin, link 1 along x), where
//! the system depends on the shape only; results are rotated to the lab frame. This makes the
//! solve exactly frame invariant. Unknowns: the in-plane force densities `g_j` at the `M`
//! force points and the rigid motion `(U, V, Omega)` of link 1's frame (velocity of vertex 0
//! and rotation rate). Equations, `2M + 3` of them:
//!
//! - no slip at each force point `x_i`:
//!   `sum_q S(x_i - X_q) w_q g_{n(q)} / mu - (U - Omega y_i, V + Omega x_i) = u_def(x_i) - u_inf(x_i)`;
//! - zero total force `sum_q w_q g_{n(q)} = 0` and zero torque about vertex 0
//!   `sum_q w_q X_q x g_{n(q)} = 0`,
//!
//! where `u_def` is the velocity of a body point from the hinge rates alone (link 1 fixed).
//! Pressure at a body point is the pressure kernel summed over the quadrature forces (the
//! self term vanishes).
//!
//! # With a plane wall ([`Solver::with_wall`])
//! The wall breaks the frame invariance, so the no-slip rows use the wall kernel evaluated at
//! the lab positions, rotated into the body frame: with `R` the heading rotation and
//! `B_lab = S + I_lab` (free Stokeslet plus the wall's images, [`super::wall`]), the block of
//! the body-frame system is `R^T B_lab R = S(x_i - X_q) + R^T I_lab R`. The free part is
//! computed from body-frame offsets exactly as without a wall (so the near-singular part keeps
//! its accuracy however far the swimmer is from the origin or the wall), and only the smooth
//! image part is rotated, after the nearest-neighbour sums (the rotation is linear). The rest
//! of the formulation is unchanged; without a wall or plate images the code path is the one
//! above, bit for bit.
//!
//! # External forces: steric contact and a load
//! The Stokeslet strengths are the forces the body exerts on the fluid. A body without inertia
//! feels the fluid's reaction `-sum f` and the external forces `F_ext`, so
//! `sum_q w_q g_{n(q)} = F_ext` and `sum_q w_q X_q x g_{n(q)} = T_ext` (torque about vertex 0):
//! only the right-hand sides of the balance rows change. A body pushed away from the wall
//! (`F_ext` along `+n`) therefore pushes the fluid along `+n` and moves along `+n`.
//! `F_ext` is the steric force ([`Steric`]) at the vertices near the wall plus an optional
//! constant load ([`Solver::set_load`]). The steric force acts at the vertices (chain: tips
//! and hinges; ring: its corners), not the quadrature points: a link is straight, so its
//! closest point to a plane is one of its ends, and keeping every vertex in the fluid keeps
//! every link there; and the force per vertex does not change with the discretization, so
//! refining the quadrature leaves the contact physics as it was.
//!
//! # A steric obstacle ([`Solver::with_obstacle`])
//! A solid plate above the swimmer ([`PlateObstacle`], the constriction's upper wall) adds
//! the same steric law at the vertices, along the unit normal at the nearest point of the
//! plate's outline, to `F_ext` and `T_ext` exactly like the plane wall's; a vertex on or inside
//! the plate fails the solve. With [`PlateHydrodynamics::TangentPlane`] the plate's no-slip
//! enters by the image system of one plane per solve, its tangent plane at the plate point
//! nearest the body ([`PlateObstacle::image_plane`], moved back where needed so that the whole
//! body lies in its fluid half-space), superposed on the wall's images: the image planes are
//! general lines `(origin, normal)` ([`TiltedWall`](super::wall::TiltedWall)) whose image
//! blocks are computed in each plane's frame and turned into the lab frame before the rotation
//! into the body frame above (for the wall `y = y_w` that turn is the identity). The
//! superposition is the method of reflections to first order (each plane's own images cancel
//! the body's flow on it, not the other plane's images), and the tangent plane is exact for
//! the plate's flat part and first order in the bump's curvature. With `none` the plate is
//! seen by the contact only.
//! Unlike a plane, a curved obstacle can reach a link's middle while both its ends stay out
//! (by the sagitta `l^2 / (8 R)`, 0.01 L for a chain link under the bump's tip of radius 0.12 L);
//! the steric force at that distance (about 0.2 per vertex with the default law) keeps vertices
//! far enough off in practice.
//!
//! # Hard contact ([`Solver::set_hard_contact`])
//! Optionally (the `constrain` contact rule, [`crate::sim::dynamics::AtContact::Constrain`]), after
//! the solve the vertices within a reach of the wall or the obstacle whose velocity points
//! into it get frictionless normal contact forces `lambda_i >= 0`, with the complementarity
//! conditions of rigid contact: each such vertex's normal velocity `w_i >= 0`, and
//! `lambda_i w_i = 0` (a force only where the vertex then slides along the wall). The forces
//! act on the body through its 3x3 mobility (the rigid motion's response to unit external
//! loads, three more solves with the factored matrix), so `w = w0 + G^T M G lambda`: a linear
//! complementarity problem of the size of the vertices in reach, solved exactly by trying
//! its active sets (at most 3 contacts carry force on a body with 3 rigid degrees of
//! freedom). The contact forces join the external load, so the regularized forces balance
//! them as they balance the steric force. When no `lambda >= 0` gives `w >= 0` (a stroke that
//! wedges the body between the walls: two opposite contacts whose stroke closes in on both),
//! or when a contact force would exceed [`HardContact::max_force`] (in a nearly parallel gap
//! the forces grow without bound and would shoot the body out sideways), the solve is an
//! [`Error::Contact`], and the stepper refuses the stroke.
//!
//! With [`HardContact::compliance`] `c` (the `comply` rule) the forces also act on the joints:
//! the shape rates become `r + c P J^T lambda`, `J` the contacts' normal velocities by the
//! shape rates (each rate's solve, one more back-substitution, gives the rigid motion's part;
//! the vertex's own deformation velocity the rest) and `P` the projection keeping a ring
//! closed. Everything is linear in the rates, so `w = w0 + (G^T M G + c J P J^T) lambda`, a
//! complementarity problem in which more than 3 contacts may carry force: solved by projected
//! Gauss-Seidel. The solution takes the yield (`sum_j delta_j` times rate j's solution) and the
//! stepper the complied rates ([`Solver::take_complied_rates`]).
//!
//! # Stages
//! A solve runs, one private submodule each: `geometry` (the body-frame points and
//! deformation velocities), `assembly` (the bordered system and its right-hand side) with
//! `images` (the image planes' blocks in its no-slip rows), `linear` (the LU or GMRES solve),
//! `contact` (the contact check, the steric load and the hard contact) and `solution` (what
//! is read off the solved system). Beside them, `lanes` solves several swimmers' systems at
//! once in SIMD lanes, and `shared` couples several swimmers' systems in one fluid
//! ([`SharedFluid`]).

mod assembly;
mod contact;
mod geometry;
mod images;
mod lanes;
mod linear;
mod shared;
mod solution;

pub use contact::HardContact;
pub use lanes::{LaneKind, LaneSolver};
pub use shared::{AUTO_DIRECT_UP_TO, SharedFluid, SharedSolve};
pub use solution::Solution;

use super::discretization::{Discretization, DiscretizationConfig};
use super::flow::AmbientFlow;
use super::krylov::{GmresConfig, GmresReport};
use super::medium::Medium;
use super::wall::{PlaneWall, PlateHydrodynamics, PlateObstacle, Steric};
use crate::error::{Error, Result, check_finite, check_len};
use crate::sim::swimmer::{Pose, Swimmer};
use assembly::BorderedSystem;
use contact::HardContactState;
use geometry::BodyGeometry;
use images::ImageScratch;
use linear::{GmresWarmStart, LuScratch};

/// How the dense system is solved.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum SolveMode {
    /// Partial-pivoting LU from `faer` (the fast path).
    #[default]
    Fast,
    /// Partial-pivoting LU from `nalgebra` on a freshly built matrix (the reference).
    Reference,
    /// Jacobi-preconditioned restarted GMRES warm-started from the previous solve: the
    /// algorithm of the GPU backend, in f64, so that iteration counts and residuals compare.
    /// A solve that misses the tolerance is an error naming the residual.
    Gmres(GmresConfig),
}

/// What a solve needs: pose, shape, hinge rates, optionally an ambient flow and the time.
#[derive(Clone, Copy)]
pub struct SolveInput<'a> {
    /// Lab-frame pose.
    pub pose: Pose,
    /// Shape angles, length `N`.
    pub theta: &'a [f64],
    /// Hinge rates `d theta / dt`, length `N`.
    pub rates: &'a [f64],
    /// Ambient flow, if any.
    pub flow: Option<&'a dyn AmbientFlow>,
    /// Time at which the flow is evaluated.
    pub time: f64,
}

/// Rigid motion of link 1's frame in the lab: velocity of vertex 0 and rotation rate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RigidMotion {
    /// Velocity of vertex 0 (chain: rear tip).
    pub velocity: [f64; 2],
    /// Rotation rate of link 1 (counter-clockwise).
    pub rotation_rate: f64,
}

/// A wall and its contact force.
struct WallSetup {
    wall: PlaneWall,
    steric: Option<Steric>,
}

/// What the body meets besides the fluid (settings, not the state of one solve).
struct Surroundings {
    /// The wall, if any.
    wall: Option<WallSetup>,
    /// A plate obstacle, its contact law and how the flow sees it.
    obstacle: Option<(PlateObstacle, Steric, PlateHydrodynamics)>,
    /// A constant external load (lab force, torque about vertex 0).
    load: Option<([f64; 2], f64)>,
}

/// The solver of one swimmer: its discretization plus reusable work buffers, one group per
/// stage of a solve.
pub struct Solver {
    // Settings.
    swimmer: Swimmer,
    disc: Discretization,
    mu: f64,
    medium: Medium,
    mode: SolveMode,
    surroundings: Surroundings,
    /// Body-frame geometry of the current solve (the `geometry` stage).
    geometry: BodyGeometry,
    /// The bordered system, its right-hand side and solution (the `assembly` stage).
    system: BorderedSystem,
    /// The image planes of the current solve (the `images` stage).
    images: ImageScratch,
    /// The fast path's LU work (the `linear` stage).
    lu: LuScratch,
    /// The iterative path's warm start (the `linear` stage).
    gmres: GmresWarmStart,
    /// The hard contact's setting and work (the `contact` stage).
    hard_contact: HardContactState,
}

impl Solver {
    /// A solver for `swimmer` with the given discretization and viscosity.
    pub fn new(swimmer: Swimmer, config: &DiscretizationConfig, mu: f64) -> Result<Self> {
        if !(mu.is_finite() && mu > 0.0) {
            return Err(crate::error::invalid("mu", mu, "must be a positive finite number"));
        }
        let disc = Discretization::new(&swimmer, config)?;
        let links = swimmer.links();
        let (m, nq) = (disc.force.len(), disc.quad.len());
        let n = 2 * m + 3;
        let mut geometry = BodyGeometry::new(links, m, nq);
        if swimmer.extension().is_some() {
            geometry.rest_weights =
                Some((disc.members.iter().map(|m| m.1).collect(), disc.owners.iter().map(|o| o.1).collect()));
        }
        Ok(Self {
            swimmer,
            mu,
            medium: Medium::Newtonian,
            mode: SolveMode::Fast,
            surroundings: Surroundings { wall: None, obstacle: None, load: None },
            geometry,
            system: BorderedSystem::new(m, nq),
            images: ImageScratch::new(links, nq),
            lu: LuScratch::new(n),
            gmres: GmresWarmStart::new(n),
            hard_contact: HardContactState::new(),
            disc,
        })
    }

    /// Adds the no-slip plane wall `wall` (fluid above it) and, when `steric` is given, the
    /// steric contact force at the vertices (see the module doc). Every solve then needs all
    /// vertices strictly above the wall and fails, naming the vertex, when one is not.
    pub fn with_wall(mut self, wall: PlaneWall, steric: Option<Steric>) -> Result<Self> {
        wall.validate()?;
        self.refuse_images_in_a_medium("wall")?;
        if let Some(st) = &steric {
            st.validate()?;
        }
        self.surroundings.wall = Some(WallSetup { wall, steric });
        Ok(self)
    }

    /// Adds the plate obstacle `plate` with the contact law `steric` (see the module doc): the
    /// steric force at the vertices near it enters the force and torque balance, and with
    /// [`PlateHydrodynamics::TangentPlane`] the image system of its tangent plane nearest the
    /// swimmer enters the no-slip rows. Every solve then needs all vertices strictly outside
    /// the plate and fails, naming the vertex, when one is not.
    pub fn with_obstacle(mut self, plate: PlateObstacle, steric: Steric, flow: PlateHydrodynamics) -> Result<Self> {
        plate.validate()?;
        steric.validate()?;
        if flow == PlateHydrodynamics::TangentPlane {
            self.refuse_images_in_a_medium("obstacle (plate_hydrodynamics = \"tangent-plane\")")?;
        }
        self.surroundings.obstacle = Some((plate, steric, flow));
        Ok(self)
    }

    /// Puts the swimmer in `medium` (default [`Medium::Newtonian`]). The image systems of the
    /// wall and the plate are those of Stokes flow, so a Brinkman medium refuses them.
    pub fn with_medium(mut self, medium: Medium) -> Result<Self> {
        medium.validate()?;
        let had = std::mem::replace(&mut self.medium, medium);
        let images = self.surroundings.wall.is_some()
            || self.surroundings.obstacle.is_some_and(|o| o.2 == PlateHydrodynamics::TangentPlane);
        if images && !medium.is_newtonian() {
            self.medium = had;
            return Err(crate::error::invalid(
                "medium",
                medium.describe(),
                "a wall or a plate's image system holds for Stokes flow only: a Brinkman medium needs free space",
            ));
        }
        Ok(self)
    }

    /// The medium.
    pub fn medium(&self) -> Medium {
        self.medium
    }

    fn refuse_images_in_a_medium(&self, what: &str) -> Result<()> {
        if self.medium.is_newtonian() {
            return Ok(());
        }
        Err(crate::error::invalid(
            what,
            self.medium.describe(),
            "its image system holds for Stokes flow only: a Brinkman medium needs free space",
        ))
    }

    /// Hard contact with the wall and the obstacle (`None`: off, the default; see the module
    /// doc): a vertex closer than `reach` to either may not move into it, the body's rigid
    /// motion taking the contact forces that stop it, up to `max_force` per vertex.
    pub fn set_hard_contact(&mut self, contact: Option<HardContact>) -> Result<()> {
        if let Some(c) = &contact {
            c.validate()?;
        }
        self.hard_contact.rule = contact;
        Ok(())
    }

    /// The hard contact setting, if any.
    pub fn hard_contact(&self) -> Option<HardContact> {
        self.hard_contact.rule
    }

    /// The obstacle and its contact law, if any.
    pub fn obstacle(&self) -> Option<(PlateObstacle, Steric)> {
        self.surroundings.obstacle.map(|(p, s, _)| (p, s))
    }

    /// How the obstacle enters the hydrodynamics, if there is one.
    pub fn plate_hydrodynamics(&self) -> Option<PlateHydrodynamics> {
        self.surroundings.obstacle.map(|o| o.2)
    }

    /// The wall, if any.
    pub fn wall(&self) -> Option<PlaneWall> {
        self.surroundings.wall.as_ref().map(|w| w.wall)
    }

    /// The steric contact settings, if any.
    pub fn steric(&self) -> Option<Steric> {
        self.surroundings.wall.as_ref().and_then(|w| w.steric)
    }

    /// Sets a constant external load on the body: a lab-frame force `force` and a torque
    /// `torque` about vertex 0 (counter-clockwise), added to the steric force; zeros remove it.
    /// With the steric force, what the wall tests drag a rigid body with.
    pub fn set_load(&mut self, force: [f64; 2], torque: f64) -> Result<()> {
        check_finite("load", &[force[0], force[1], torque])?;
        self.surroundings.load = if force == [0.0; 2] && torque == 0.0 { None } else { Some((force, torque)) };
        Ok(())
    }

    /// Chooses the dense solver.
    pub fn with_mode(mut self, mode: SolveMode) -> Self {
        self.mode = mode;
        self
    }

    /// The swimmer.
    pub fn swimmer(&self) -> &Swimmer {
        &self.swimmer
    }

    /// The iteration count and residual of the last iterative solve, if any.
    pub fn last_gmres(&self) -> Option<GmresReport> {
        self.gmres.last_report
    }

    /// The discretization.
    pub fn discretization(&self) -> &Discretization {
        &self.disc
    }

    /// Size of the bordered system, `2M + 3`.
    pub fn system_size(&self) -> usize {
        2 * self.disc.force.len() + 3
    }

    /// Checks the input's lengths and values (not bounds: the solve is defined for any shape),
    /// a ring's closure included.
    pub fn check_input(&self, input: &SolveInput) -> Result<()> {
        self.check_numbers(input)?;
        self.swimmer.check_shape(input.theta)
    }

    /// The input's lengths and finite values only: what a stepper's stage input must meet (a
    /// ring's RK midpoint is closed only to O(dt^2), short of [`Self::check_input`]'s test;
    /// every substep's end is projected back onto closure).
    pub fn check_numbers(&self, input: &SolveInput) -> Result<()> {
        let n = self.swimmer.shape_len();
        check_len("rates", input.rates, n)?;
        check_finite("rates", input.rates)?;
        check_len("theta", input.theta, n)?;
        check_finite("theta", input.theta)?;
        check_finite("pose", &[input.pose.x, input.pose.y, input.pose.heading])
    }

    /// Full solve with everything [`Solution`] holds.
    pub fn solve(&mut self, input: &SolveInput) -> Result<Solution> {
        self.check_input(input)?;
        let motion = self.solve_motion(input)?;
        let mut pressure = vec![0.0; self.disc.vertex_points.len()];
        self.vertex_pressures(&mut pressure);
        let (c, s) = (input.pose.heading.cos(), input.pose.heading.sin());
        let to_lab = |v: [f64; 2]| [c * v[0] - s * v[1], s * v[0] + c * v[1]];
        let cb = self.centroid_velocity_body();
        let (fr, tr) = self.residuals();
        let ext = self.system.external;
        let quad_points = self.geometry.xq.iter().map(|&p| {
            let r = to_lab(p);
            [r[0] + input.pose.x, r[1] + input.pose.y]
        });
        Ok(Solution {
            motion,
            centroid_velocity: to_lab(cb),
            pressure,
            force_residual: fr,
            torque_residual: tr,
            quad_points: quad_points.collect(),
            quad_forces: self.system.quad_force.iter().map(|&f| to_lab(f)).collect(),
            eps: self.disc.eps,
            mu: self.mu,
            medium: self.medium,
            external_force: to_lab([ext[0], ext[1]]),
            external_torque: ext[2],
            wall: self.wall(),
            plate_plane: self.images.planes.get(usize::from(self.surroundings.wall.is_some())).copied(),
        })
    }

    /// Assembles the bordered system for `input` and returns it, row-major `n x n` with its
    /// right-hand side (`n = 2M + 3`, unknowns ordered `g_0x, g_0y, .., U, V, Omega`, body
    /// frame). For diagnostics and for checking other implementations of the assembly.
    pub fn assembled_system(&mut self, input: &SolveInput) -> (&[f64], &[f64]) {
        self.place(input.theta, input.rates);
        self.assemble(input);
        (&self.system.matrix, &self.system.rhs)
    }

    /// The hot path: assembles and solves, returns the lab-frame rigid motion. Inputs are not
    /// checked; call [`Self::check_input`] first where they come from outside. With a wall or an
    /// obstacle, a vertex on or below the wall or inside the obstacle is an [`Error::Contact`].
    pub fn solve_motion(&mut self, input: &SolveInput) -> Result<RigidMotion> {
        self.begin_solve(input)?;
        self.assemble(input);
        self.factor_and_solve()?;
        self.end_solve(input)
    }

    /// The first step of a solve: places the body and refuses a vertex in contact.
    pub(super) fn begin_solve(&mut self, input: &SolveInput) -> Result<()> {
        // Complied rates belong to the solve that made them: none carry over.
        self.hard_contact.complied_rates = None;
        self.place(input.theta, input.rates);
        if self.surroundings.wall.is_some() || self.surroundings.obstacle.is_some() {
            for (k, (_, p)) in self.lab_vertices(input.pose).enumerate() {
                if let Some(why) = self.vertex_contact(k, p) {
                    return Err(Error::Contact(why));
                }
            }
        }
        Ok(())
    }

    /// The last step of a solve, once `self.system.rhs` holds the solution: refuses a solution
    /// that is not finite, applies the hard contact, spreads the forces onto the quadrature
    /// points and returns the lab-frame rigid motion.
    pub(super) fn end_solve(&mut self, input: &SolveInput) -> Result<RigidMotion> {
        let m = self.disc.force.len();
        let (u, v, om) = (self.system.rhs[2 * m], self.system.rhs[2 * m + 1], self.system.rhs[2 * m + 2]);
        if !(u.is_finite() && v.is_finite() && om.is_finite()) {
            return Err(Error::SolveFailed("the Stokeslet solution is not finite".into()));
        }
        if let Some(contact) = self.hard_contact.rule {
            self.constrain_contacts(input, contact)?;
        }
        let (u, v, om) = (self.system.rhs[2 * m], self.system.rhs[2 * m + 1], self.system.rhs[2 * m + 2]);
        self.spread_forces();
        let (c, s) = (input.pose.heading.cos(), input.pose.heading.sin());
        Ok(RigidMotion { velocity: [c * u - s * v, s * u + c * v], rotation_rate: om })
    }
}
