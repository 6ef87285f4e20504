//! Evaluation of a trained skill: the deterministic policy from the straight (rest) start,
//! its speed over whole strokes after a warm-up, its rotation rate and reward, and pictures of
//! the stroke (snapshots with the flow as arrows, a GIF).

use crate::error::{Result, invalid};
use crate::hierarchy::train::{Policy, build_env};
use crate::rl::env::RlEnv;
use crate::sim::stokes::Solver;
use crate::sim::stokes::solver::SolveInput;
use crate::sim::swimmer::Pose;
use crate::tools::plot::Frame;
use rand::SeedableRng;
use rand::rngs::StdRng;
use serde::Serialize;

/// What `eval-skill` reports.
#[derive(Debug, Clone, Serialize)]
pub struct SkillReport {
    /// Net centroid speed over the measured whole strokes (units of `Omega_hat L`).
    pub speed: f64,
    /// Direction of the net motion (radians, counter-clockwise from x).
    pub direction: f64,
    /// Speed along the path: the centroid's displacement per stroke, summed over the strokes,
    /// over the time (equals `speed` for a straight swimmer; larger for a turning one, whose
    /// net displacement wraps around its circle).
    pub path_speed: f64,
    /// Mean rotation rate of link 1 over the measured strokes (rad per `1 / Omega_hat`).
    pub rotation_rate: f64,
    /// Mean reward per step over the measured strokes.
    pub mean_reward: f64,
    /// Stroke period in RL steps (autocorrelation of the angles after the warm-up).
    pub period_steps: usize,
    /// Whole strokes measured.
    pub strokes: usize,
    /// Fraction of null steps in the measured window.
    pub null_fraction: f64,
    /// Warm-up steps.
    pub warmup: usize,
    /// The seed of the sampled actions, or none for the deterministic policy.
    pub stochastic: Option<u64>,
    /// The medium the skill swam in.
    pub medium: crate::sim::stokes::Medium,
}

/// A recorded run of one swimmer.
pub struct Recording {
    /// Pose after each step (index 0: the start).
    pub poses: Vec<Pose>,
    /// Angles after each step.
    pub thetas: Vec<Vec<f64>>,
    /// Actions of each step.
    pub actions: Vec<Vec<f64>>,
    /// Rewards of each step.
    pub rewards: Vec<f64>,
    /// Null flag of each step.
    pub nulls: Vec<bool>,
    /// Duration of one step.
    pub rl_step: f64,
}

impl Recording {
    /// The recording as CSV: one row per step (row 0: the start) with the time, the pose, the
    /// shape variables and the step's action, reward and null flag (empty on row 0).
    pub fn to_csv(&self) -> String {
        let d = self.thetas.first().map_or(0, Vec::len);
        let mut out = String::from("step,time,x,y,heading");
        (1..=d).for_each(|j| out.push_str(&format!(",theta_{j}")));
        (1..=d).for_each(|j| out.push_str(&format!(",action_{j}")));
        out.push_str(",reward,null\n");
        for (k, (p, th)) in self.poses.iter().zip(&self.thetas).enumerate() {
            out.push_str(&format!("{k},{},{},{},{}", k as f64 * self.rl_step, p.x, p.y, p.heading));
            th.iter().for_each(|t| out.push_str(&format!(",{t}")));
            match k.checked_sub(1) {
                Some(s) => {
                    self.actions[s].iter().for_each(|a| out.push_str(&format!(",{a}")));
                    out.push_str(&format!(",{},{}\n", self.rewards[s], u8::from(self.nulls[s])));
                }
                // The start has no action, reward or null flag.
                None => out.push_str(&format!("{}\n", ",".repeat(d + 2))),
            }
        }
        out
    }
}

/// Runs `policy` on one swimmer of its training scenario for `steps` steps from the rest start,
/// with its deterministic actions, or sampled ones when `stochastic` is a seed.
pub fn record(policy: &Policy, steps: usize, stochastic: Option<u64>) -> Result<(Recording, crate::env::VecEnv)> {
    let mut cfg = policy.meta.config.clone();
    if let Some(s) = cfg.scenario.as_mut() {
        s.batch = 1;
        s.jitter = Default::default();
    }
    cfg.threads = 1;
    let mut env = build_env(&cfg, &crate::env::EnvBackend::Cpu { threads: 1 })?;
    let pose = |e: &crate::env::VecEnv| {
        let p = &e.state().pose;
        Pose { x: p[0], y: p[1], heading: p[2] }
    };
    let mut rec = Recording {
        poses: vec![pose(&env)],
        thetas: vec![env.state().theta.clone()],
        actions: vec![],
        rewards: vec![],
        nulls: vec![],
        rl_step: env.rl_step(),
    };
    let mut rng: StdRng = SeedableRng::seed_from_u64(stochastic.unwrap_or(0));
    for _ in 0..steps {
        let sampled = policy.sample(&RlEnv::observe(&env), 1, &mut rng, stochastic.is_none());
        let a: Vec<f64> = sampled.iter().map(|&x| f64::from(x).clamp(-1.0, 1.0)).collect();
        let out = crate::env::VecEnv::step(&mut env, &a)?;
        if let Some(f) = out.failures.first() {
            return Err(invalid("eval", "swimmer 0", format!("the solve failed: {}", f.reason)));
        }
        rec.poses.push(pose(&env));
        rec.thetas.push(env.state().theta.clone());
        rec.actions.push(a);
        rec.rewards.push(f64::from(out.rewards[0]));
        rec.nulls.push(out.info[0].null);
    }
    Ok((rec, env))
}

/// The stroke period in steps: the lag in `[4, len / 3]` with the largest autocorrelation of
/// the angles (all hinges) over `thetas`.
pub fn stroke_period(thetas: &[Vec<f64>]) -> usize {
    let n = thetas.len();
    if n < 12 {
        return 1;
    }
    let dim = thetas[0].len();
    let mean: Vec<f64> = (0..dim).map(|j| thetas.iter().map(|t| t[j]).sum::<f64>() / n as f64).collect();
    let corr = |lag: usize| -> f64 {
        let mut s = 0.0;
        for k in 0..n - lag {
            for j in 0..dim {
                s += (thetas[k][j] - mean[j]) * (thetas[k + lag][j] - mean[j]);
            }
        }
        s / (n - lag) as f64
    };
    // The first local maximum after the correlation has gone negative (the first full period),
    // else the overall best lag.
    let lags: Vec<(usize, f64)> = (1..=n / 3).map(|l| (l, corr(l))).collect();
    let mut seen_negative = false;
    for w in lags.windows(3) {
        if w[0].1 < 0.0 {
            seen_negative = true;
        }
        if seen_negative && w[1].1 > w[0].1 && w[1].1 >= w[2].1 && w[1].1 > 0.0 && w[1].0 >= 4 {
            return w[1].0;
        }
    }
    lags.iter().filter(|l| l.0 >= 4).max_by(|a, b| a.1.total_cmp(&b.1)).map_or(1, |l| l.0)
}

/// Evaluates a skill: `warmup` steps, then whole strokes within the next `steps` steps; with
/// the deterministic policy, or the stochastic one when `stochastic` is a seed.
pub fn evaluate(
    policy: &Policy,
    warmup: usize,
    steps: usize,
    stochastic: Option<u64>,
) -> Result<(SkillReport, Recording)> {
    if steps < 12 {
        return Err(invalid("steps", steps, "must be at least 12"));
    }
    let (rec, env) = record(policy, warmup + steps, stochastic)?;
    let period = stroke_period(&rec.thetas[warmup..]);
    let strokes = (steps / period).max(1);
    let (a, b) = (warmup, warmup + strokes * period.min(steps));
    let sw = *env.swimmer();
    let c = |k: usize| sw.centroid(rec.poses[k], &rec.thetas[k]);
    let (c0, c1) = (c(a), c(b));
    let dt = env.rl_step() * (b - a) as f64;
    let win = b - a;
    let per = period.min(steps);
    let path: f64 = (0..strokes)
        .map(|k| {
            let (p, q) = (c(a + k * per), c(a + (k + 1) * per));
            (q[0] - p[0]).hypot(q[1] - p[1])
        })
        .sum();
    Ok((
        SkillReport {
            speed: (c1[0] - c0[0]).hypot(c1[1] - c0[1]) / dt,
            direction: (c1[1] - c0[1]).atan2(c1[0] - c0[0]),
            path_speed: path / dt,
            rotation_rate: (rec.poses[b].heading - rec.poses[a].heading) / dt,
            mean_reward: rec.rewards[a..b].iter().sum::<f64>() / win as f64,
            period_steps: period,
            strokes,
            null_fraction: rec.nulls[a..b].iter().filter(|&&x| x).count() as f64 / win as f64,
            warmup,
            stochastic,
            medium: policy.meta.config.scenario()?.medium,
        },
        rec,
    ))
}

/// The walls of a skill's scenario: its wall and, with a channel, the plate's lower surface
/// (a horizontal line where it is flat; with a bump, the surface sampled every 0.01 over the
/// plate, at most 60 either way of the bump).
fn scenario_walls(sc: &crate::env::Scenario) -> (Vec<f64>, Vec<Vec<(f64, f64)>>) {
    let mut walls: Vec<f64> = sc.effective_wall().map(|w| w.wall.y).into_iter().collect();
    let mut surfaces = Vec::new();
    if let Some(g) = sc.channel.as_ref().map(|c| &c.geometry).filter(|g| g.plate) {
        if g.bump_amplitude() > 0.0 {
            let reach = if g.bump_period > 0.0 { 60.0 } else { g.half_length.min(60.0) };
            let n = (200.0 * reach) as usize;
            surfaces.push(g.lower_surface_points(-reach, reach, n));
        } else {
            walls.push(g.height);
        }
    }
    (walls, surfaces)
}

/// Snapshots of one stroke from step `from` (`count` of them), the flow of each as arrows on a
/// grid around the body (in free space only: between walls the free-space flow would be
/// wrong, and the walls are drawn instead).
pub fn stroke_frames(policy: &Policy, rec: &Recording, from: usize, period: usize, count: usize) -> Result<Vec<Frame>> {
    let cfg = &policy.meta.config;
    let sc = cfg.scenario()?;
    let sw = sc.swimmer.build()?;
    let (walls, surfaces) = scenario_walls(sc);
    let mut solver = Solver::new(sw, &sc.discretization, sc.mu)?.with_medium(sc.medium)?;
    let mut frames = Vec::new();
    for k in 0..count.max(1) {
        let step = (from + k * period / count.max(1)).min(rec.actions.len() - 1);
        let (pose, theta) = (rec.poses[step], &rec.thetas[step]);
        let a: Vec<f64> = rec.actions[step].iter().map(|x| sc.omega_hat * x).collect();
        let mut rates = vec![0.0; a.len()];
        sw.admissible_rates(theta, &a, sc.omega_hat, &mut rates);
        let verts = sw.vertices(pose, theta);
        let sol = solver.solve(&SolveInput { pose, theta, rates: &rates, flow: None, time: 0.0 })?;
        let cen = sw.centroid(pose, theta);
        let mut arrows = Vec::new();
        let h = 0.12 * sw.length();
        for i in -5i32..=5 {
            for j in -4i32..=4 {
                let p = [cen[0] + h * f64::from(i), cen[1] + h * f64::from(j)];
                let near = verts.iter().any(|v| (v[0] - p[0]).hypot(v[1] - p[1]) < 0.04 * sw.length());
                if !near && walls.is_empty() && surfaces.is_empty() {
                    let u = sol.velocity_at([p[0], p[1], 0.0]);
                    arrows.push((p, [u[0], u[1]]));
                }
            }
        }
        let (walls, surfaces) = (walls.clone(), surfaces.clone());
        frames.push(Frame { vertices: verts, outline: sw.outline(), front: sw.front(), arrows, walls, surfaces });
    }
    Ok(frames)
}

/// What `eval-skill --side-by-side D` reports: two copies of a skill in one fluid.
#[derive(Debug, Clone, Serialize)]
pub struct PairReport {
    /// Distance between the two chains' axes at the start (units of L).
    pub distance: f64,
    /// Steps the second swimmer's stroke was ahead at the start.
    pub offset_steps: usize,
    /// Each swimmer's centroid speed over the measured window (units of `Omega_hat L`).
    pub speeds: [f64; 2],
    /// Each swimmer's rotation rate over the window.
    pub rotation_rates: [f64; 2],
    /// The same skill alone over the same window.
    pub alone_speed: f64,
    /// Stroke period in steps (the first swimmer's, over the window).
    pub period_steps: usize,
    /// Lag of the second swimmer's stroke behind the first's, as a fraction of the period in
    /// `(-1/2, 1/2]`, over the first and the last stroke periods of the run.
    pub phase_lag: [f64; 2],
    /// Distance between the centroids at the end.
    pub final_distance: f64,
    /// Null steps of the two swimmers in the window.
    pub null_fraction: [f64; 2],
    /// Both bodies' vertices at the start and after every step (for the animation; not
    /// written to JSON).
    #[serde(skip)]
    pub vertices: Vec<[Vec<[f64; 2]>; 2]>,
    /// The bodies' outline and front (see [`Frame`]).
    #[serde(skip)]
    pub outline: (Vec<Vec<usize>>, Option<usize>),
}

impl PairReport {
    /// The pair at every `every`-th recorded step, as pictures' frames.
    pub fn frames(&self, every: usize) -> Vec<[Frame; 2]> {
        let (outline, front) = &self.outline;
        self.vertices
            .iter()
            .step_by(every.max(1))
            .map(|both| {
                both.clone().map(|vertices| Frame {
                    vertices,
                    outline: outline.clone(),
                    front: *front,
                    arrows: vec![],
                    walls: vec![],
                    surfaces: vec![],
                })
            })
            .collect()
    }
}

/// The lag (steps, within `+- period / 2`) that best aligns `b` with `a` over `window` steps
/// from `from`, by the correlation of the hinge angles.
fn stroke_lag(a: &[Vec<f64>], b: &[Vec<f64>], from: usize, window: usize, period: usize) -> i64 {
    let half = (period / 2) as i64;
    let mut best = (0i64, f64::NEG_INFINITY);
    for lag in -half..=half {
        let mut c = 0.0;
        for (t, at) in a.iter().enumerate().skip(from).take(window) {
            let u = t as i64 + lag;
            if u < 0 || u as usize >= b.len() {
                continue;
            }
            c += at.iter().zip(&b[u as usize]).map(|(x, y)| x * y).sum::<f64>();
        }
        if c > best.1 {
            best = (lag, c);
        }
    }
    best.0
}

/// Two copies of `policy`'s skill side by side in one fluid, `distance` apart (link 1 of both
/// along x), the second started `offset` steps into its stroke (by running the skill alone
/// first): their speeds against the skill alone, and whether their strokes lock in phase.
pub fn side_by_side(policy: &Policy, distance: f64, offset: usize, warmup: usize, steps: usize) -> Result<PairReport> {
    if !(distance.is_finite() && distance > 0.0) {
        return Err(invalid("side-by-side", distance, "must be a positive distance (units of L)"));
    }
    if steps < 12 {
        return Err(invalid("steps", steps, "must be at least 12"));
    }
    let (lead, _) = record(policy, offset, None)?;
    let (alone, _) = evaluate(policy, warmup, steps, None)?;
    let mut cfg = policy.meta.config.clone();
    let sc = cfg.scenario.as_mut().ok_or_else(|| invalid("scenario", "none", "the policy has no scenario"))?;
    sc.batch = 2;
    sc.jitter = Default::default();
    sc.shared_fluid = Some(crate::env::scenario::SharedFluidConfig { group: Some(2), ..Default::default() });
    cfg.threads = 1;
    let mut env = build_env(&cfg, &crate::env::EnvBackend::Cpu { threads: 1 })?;
    let mut snap = env.snapshot();
    let n = env.swimmer().shape_len();
    snap.state.pose.copy_from_slice(&[0.0, 0.5 * distance, 0.0, 0.0, -0.5 * distance, 0.0]);
    snap.state.theta[n..].copy_from_slice(lead.thetas.last().expect("the lead run's last shape"));
    env.restore(&snap)?;
    let total = warmup + steps;
    let mut thetas: [Vec<Vec<f64>>; 2] = [vec![], vec![]];
    let mut centroids: [Vec<[f64; 2]>; 2] = [vec![], vec![]];
    let mut headings: [Vec<f64>; 2] = [vec![], vec![]];
    let mut nulls = [0usize; 2];
    let mut vertices = Vec::with_capacity(total + 1);
    let mut rng: StdRng = SeedableRng::seed_from_u64(0);
    let sw = *env.swimmer();
    let mut keep = |env: &crate::env::VecEnv, thetas: &mut [Vec<Vec<f64>>; 2], centroids: &mut [Vec<[f64; 2]>; 2]| {
        let st = env.state();
        let mut both: [Vec<[f64; 2]>; 2] = [vec![], vec![]];
        for i in 0..2 {
            let th = st.theta[i * n..(i + 1) * n].to_vec();
            let p = &st.pose[3 * i..3 * i + 3];
            let pose = Pose { x: p[0], y: p[1], heading: p[2] };
            centroids[i].push(sw.centroid(pose, &th));
            both[i] = sw.vertices(pose, &th);
            headings[i].push(p[2]);
            thetas[i].push(th);
        }
        vertices.push(both);
    };
    keep(&env, &mut thetas, &mut centroids);
    for k in 0..total {
        let sampled = policy.sample(&RlEnv::observe(&env), 2, &mut rng, true);
        let a: Vec<f64> = sampled.iter().map(|&x| f64::from(x).clamp(-1.0, 1.0)).collect();
        let out = crate::env::VecEnv::step(&mut env, &a)?;
        if let Some(f) = out.failures.first() {
            return Err(invalid(
                "side-by-side",
                format!("swimmer {}", f.index),
                format!("the solve failed: {}", f.reason),
            ));
        }
        if k >= warmup {
            for (i, c) in nulls.iter_mut().enumerate() {
                *c += usize::from(out.info[i].null);
            }
        }
        keep(&env, &mut thetas, &mut centroids);
    }
    let period = stroke_period(&thetas[0][warmup..]).max(1);
    let strokes = (steps / period).max(1);
    let (a, b) = (warmup, warmup + strokes * period.min(steps));
    let dt = env.rl_step() * (b - a) as f64;
    let speed =
        |i: usize| (centroids[i][b][0] - centroids[i][a][0]).hypot(centroids[i][b][1] - centroids[i][a][1]) / dt;
    let turn = |i: usize| (headings[i][b] - headings[i][a]) / dt;
    let lag = |from: usize| {
        let l = stroke_lag(&thetas[0], &thetas[1], from, period, period) as f64 / period as f64;
        if l <= -0.5 { l + 1.0 } else { l }
    };
    let last = thetas[0].len() - 1 - period - period / 2;
    let end = [centroids[0][total], centroids[1][total]];
    Ok(PairReport {
        distance,
        offset_steps: offset,
        speeds: [speed(0), speed(1)],
        rotation_rates: [turn(0), turn(1)],
        alone_speed: alone.speed,
        period_steps: period,
        phase_lag: [lag(period / 2), lag(last)],
        final_distance: (end[0][0] - end[1][0]).hypot(end[0][1] - end[1][1]),
        null_fraction: [nulls[0] as f64 / steps as f64, nulls[1] as f64 / steps as f64],
        vertices,
        outline: (sw.outline(), sw.front()),
    })
}
