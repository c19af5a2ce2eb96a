//! The pruned restricted LP of column generation solved by a dedicated primal-dual interior-point
//! method (Mehrotra predictor-corrector) whose Newton systems are reduced to `|A| x |A|`.
//!
//! The LP (costs scaled by their largest magnitude; `j` runs over the kept pairs `(k_j, t_j)`):
//!
//! ```text
//! min  sum_j c_j z_j + sum_t c_t u_t
//! s.t. sum_{j in t} z_j + u_t = 1      (every t; dual v_t; u_t only where a slack exists)
//!      z_j - y_{k_j} + w_j = 0,  w_j >= 0          (dual lam_j >= 0)
//!      sum_k y_k + w_b = s,      w_b >= 0          (dual lam_b >= 0)
//!      z, u, y >= 0                                (duals s_z, s_u, s_y)
//! ```
//!
//! Eliminating the inequality slacks and duals leaves `H dx - E' dv = r1, E dx = r2` with `H`
//! diagonal on the `(z, u)` of each observation, coupled to `y` only through the link rows.
//! Each observation's block (diagonal plus one equality row) is eliminated in closed form, which
//! leaves a dense symmetric positive definite system in `dy` alone:
//!
//! ```text
//! S = diag(s_y / y + sum_{j in k} g_j (s_zj / z_j) / d_j) + g_b 1 1' + sum_t q_t q_t' / alpha_t
//! ```
//!
//! with `g = lam / w`, `d_j = s_zj / z_j + g_j`, `alpha_t = sum_{j in t} 1 / d_j + u_t / s_ut` and
//! `q_t` the vector of `-g_j / d_j` at `k_j`. Forming `S` costs `sum_t |t|^2 / 2` (at most
//! `T keep^2 / 2`, in parallel over blocks of observations), factoring it `|A|^3 / 3`; the rest
//! of an iteration is a few sequential passes over the kept pairs. Mehrotra's corrector is
//! followed by up to three Gondzio centrality correctors. Measured on the fractional restricted
//! LPs of `bench-select` at `T = 8000` (up to 440,000 pairs): 50-80 iterations of 40-80 ms.
//! See `docs/selection.md`.

use crate::lp::{LpSolution, primal_value, repair};
use crate::pruned::Pruned;
use rayon::prelude::*;

/// Iteration limit; the caller falls back to another solver beyond it.
const MAX_ITER: usize = 150;
/// A stalled run is still returned when its certified gap is within this factor of the requested
/// one (its `v` is then a little less tight; the caller's bound is valid for any `v`).
const ACCEPT_FACTOR: f64 = 100.0;
const MU0_COST: f64 = 1.0;
/// Gondzio's centrality correctors: at most `CORRECTORS` per iteration, each aiming at steps
/// `STEP_AIM` longer, pulling products into `[B_MIN, B_MAX]` times the target, kept while the
/// sum of the step lengths grows by a factor `1 + STEP_GAIN`.
const CORRECTORS: usize = 3;
const STEP_AIM: f64 = 0.2;
const B_MIN: f64 = 0.1;
const B_MAX: f64 = 10.0;
const STEP_GAIN: f64 = 0.01;
/// Observations per block of the parallel formation of `S` (fixed: the sum over blocks is taken
/// in block order, so the result does not depend on the number of threads).
const OBS_CHUNK: usize = 256;
/// Iterations without improvement of the best merit after which the method stops, once that
/// gap is below `STALL_BELOW` (early on, the gap is not monotone).
const STALL: usize = 5;
const STALL_BELOW: f64 = 1e-5;

/// A solution of the pruned restricted LP.
pub(crate) struct IpmSolution {
    /// `y_k` of the active candidates, repaired to be feasible (`0 <= y <= 1`, `sum y <= s`,
    /// and `sum y >= 1` unless every observation has a slack); the certificate is for this `y`.
    pub y: Vec<f64>,
    /// Multipliers `v_t` of the assignment rows, in the caller's cost units.
    pub v: Vec<f64>,
    /// Interior-point iterations taken.
    pub iterations: usize,
}

/// The LP data, flattened: observation `t` owns pairs `start[t]..start[t + 1]`.
struct Lp {
    a: usize,
    s: f64,
    start: Vec<usize>,
    cand: Vec<usize>,
    cost: Vec<f64>,
    /// Scaled slack cost, `None` where the observation has no slack.
    slack: Vec<Option<f64>>,
    /// The scale the costs were divided by.
    scale: f64,
    /// Offsets of the blocks of `OBS_CHUNK` observations, in observations and in pairs: every
    /// parallel pass works over these blocks.
    obs_offs: Vec<usize>,
    pair_offs: Vec<usize>,
}

impl Lp {
    fn new(pr: &Pruned, a: usize, s: usize) -> Self {
        let t = pr.t();
        let mut start = Vec::with_capacity(t + 1);
        let mut cand = Vec::new();
        let mut cost = Vec::new();
        let mut slack = Vec::with_capacity(t);
        start.push(0);
        for j in 0..t {
            for i in pr.range(j) {
                cand.push(pr.idx[i] as usize);
                cost.push(pr.loss[i]);
            }
            start.push(cand.len());
            slack.push(pr.slack[j].is_finite().then_some(pr.slack[j]));
        }
        let scale = cost
            .iter()
            .chain(slack.iter().flatten())
            .fold(0.0f64, |m, &c| m.max(c.abs()))
            .max(1e-300);
        cost.iter_mut().for_each(|c| *c /= scale);
        slack.iter_mut().flatten().for_each(|c| *c /= scale);
        let obs_offs: Vec<usize> = (0..=t.div_ceil(OBS_CHUNK))
            .map(|c| (c * OBS_CHUNK).min(t))
            .collect();
        let pair_offs = obs_offs.iter().map(|&j| start[j]).collect();
        Self {
            a,
            s: s as f64,
            start,
            cand,
            cost,
            slack,
            scale,
            obs_offs,
            pair_offs,
        }
    }

    fn t(&self) -> usize {
        self.slack.len()
    }

    fn nz(&self) -> usize {
        self.cand.len()
    }
}

/// Primal-dual iterate (and, with the same layout, a Newton direction).
#[derive(Clone)]
struct Point {
    z: Vec<f64>,
    sz: Vec<f64>,
    w: Vec<f64>,
    lam: Vec<f64>,
    /// Slack `u_t` and its dual (kept at 1 / 0 where there is no slack; never used there).
    u: Vec<f64>,
    su: Vec<f64>,
    y: Vec<f64>,
    sy: Vec<f64>,
    wb: f64,
    lb: f64,
    v: Vec<f64>,
}

impl Point {
    fn zeros(lp: &Lp) -> Self {
        let (nz, t, a) = (lp.nz(), lp.t(), lp.a);
        Self {
            z: vec![0.0; nz],
            sz: vec![0.0; nz],
            w: vec![0.0; nz],
            lam: vec![0.0; nz],
            u: vec![0.0; t],
            su: vec![0.0; t],
            y: vec![0.0; a],
            sy: vec![0.0; a],
            wb: 0.0,
            lb: 0.0,
            v: vec![0.0; t],
        }
    }

    /// A strictly interior (in the cone sense) starting point; the equality rows hold exactly.
    fn start(lp: &Lp) -> Self {
        let mut p = Self::zeros(lp);
        for j in 0..lp.t() {
            let (lo, hi) = (lp.start[j], lp.start[j + 1]);
            let n = (hi - lo) + usize::from(lp.slack[j].is_some());
            let share = 1.0 / n.max(1) as f64;
            p.z[lo..hi].iter_mut().for_each(|x| *x = share);
            p.u[j] = if lp.slack[j].is_some() { share } else { 1.0 };
        }
        let y0 = lp.s / (lp.a as f64 + 1.0);
        p.y.iter_mut().for_each(|x| *x = y0);
        p.wb = lp.s - y0 * lp.a as f64;
        for (i, w) in p.w.iter_mut().enumerate() {
            *w = (y0 - p.z[i]).max(0.0) + 0.1;
        }
        // Dual start on the central path of the primal start: every product equal to mu0, at
        // the scale of the costs; v_t the cheapest cost of t.
        let mins: Vec<f64> = (0..lp.t())
            .map(|j| {
                let r = lp.start[j]..lp.start[j + 1];
                let m = lp.cost[r].iter().copied().fold(f64::INFINITY, f64::min);
                m.min(lp.slack[j].unwrap_or(f64::INFINITY))
            })
            .collect();
        let mean_min = mins.iter().sum::<f64>() / mins.len().max(1) as f64;
        // The mean primal value over z, the slacks in use and y (never zero: y0 > 0, even when
        // no pair is kept at all).
        let slacks = (0..lp.t()).filter(|&j| lp.slack[j].is_some());
        let (sum_x, n_x) = slacks.fold(
            (
                p.z.iter().sum::<f64>() + p.y.iter().sum::<f64>(),
                p.z.len() + p.y.len(),
            ),
            |(sx, nx), j| (sx + p.u[j], nx + 1),
        );
        let mu0 = (mean_min.abs().max(MU0_COST) + 1e-6) * sum_x / n_x as f64;
        p.v.copy_from_slice(&mins);
        for i in 0..p.z.len() {
            p.sz[i] = mu0 / p.z[i];
            p.lam[i] = mu0 / p.w[i];
        }
        for j in 0..lp.t() {
            p.su[j] = if lp.slack[j].is_some() {
                mu0 / p.u[j]
            } else {
                1.0
            };
        }
        for k in 0..lp.a {
            p.sy[k] = mu0 / p.y[k];
        }
        p.lb = mu0 / p.wb;
        p
    }
}

/// Residuals of the KKT conditions at a point.
struct Residuals {
    dz: Vec<f64>,
    du: Vec<f64>,
    dy: Vec<f64>,
    p: Vec<f64>,
    g: Vec<f64>,
    gb: f64,
}

fn residuals(lp: &Lp, x: &Point, r: &mut Residuals) {
    r.dy.iter_mut()
        .zip(&x.sy)
        .for_each(|(d, &sy)| *d = x.lb - sy);
    for j in 0..lp.t() {
        let (lo, hi) = (lp.start[j], lp.start[j + 1]);
        let mut sum = 0.0;
        for i in lo..hi {
            let k = lp.cand[i];
            r.dz[i] = lp.cost[i] - x.v[j] + x.lam[i] - x.sz[i];
            r.g[i] = x.z[i] - x.y[k] + x.w[i];
            r.dy[k] -= x.lam[i];
            sum += x.z[i];
        }
        match lp.slack[j] {
            Some(c) => {
                r.du[j] = c - x.v[j] - x.su[j];
                sum += x.u[j];
            }
            None => r.du[j] = 0.0,
        }
        r.p[j] = sum - 1.0;
    }
    r.gb = x.y.iter().sum::<f64>() + x.wb - lp.s;
}

impl Residuals {
    fn zeros(lp: &Lp) -> Self {
        Self {
            dz: vec![0.0; lp.nz()],
            du: vec![0.0; lp.t()],
            dy: vec![0.0; lp.a],
            p: vec![0.0; lp.t()],
            g: vec![0.0; lp.nz()],
            gb: 0.0,
        }
    }
}

/// Right-hand sides of the complementarity rows (`x_i s_i` targets minus the current products).
struct Compl {
    z: Vec<f64>,
    u: Vec<f64>,
    y: Vec<f64>,
    w: Vec<f64>,
    b: f64,
}

impl Compl {
    fn zeros(lp: &Lp) -> Self {
        Self {
            z: vec![0.0; lp.nz()],
            u: vec![0.0; lp.t()],
            y: vec![0.0; lp.a],
            w: vec![0.0; lp.nz()],
            b: 0.0,
        }
    }
}

/// Scaling quantities of one kept pair at an iterate (reciprocals precomputed: divisions
/// dominate otherwise).
#[derive(Clone, Copy, Default)]
struct PairScale {
    /// `g = lam / w`, `1 / d`, `g / d`, `1 / z`, `1 / w`.
    g: f64,
    inv_d: f64,
    gd: f64,
    inv_z: f64,
    inv_w: f64,
}

/// Scaling quantities of one observation: `1 / alpha_t` and `u_t / s_ut` (0 without slack).
#[derive(Clone, Copy, Default)]
struct ObsScale {
    inv_alpha: f64,
    inv_du: f64,
}

/// The factored reduced system at one iterate.
struct Reduced {
    pair: Vec<PairScale>,
    obs: Vec<ObsScale>,
    /// Cholesky factor of `S` (lower, row-major `a x a`).
    chol: Vec<f64>,
    /// Scratch: `r1` of every pair, `beta` of every observation, the per-block parts of `S`.
    r1z: Vec<f64>,
    beta: Vec<f64>,
    parts: Vec<f64>,
    /// Scratch: the per-block parts of the right-hand side in `dy`.
    rhs_parts: Vec<f64>,
}

impl Reduced {
    fn new(lp: &Lp) -> Self {
        let (nz, t, a) = (lp.nz(), lp.t(), lp.a);
        Self {
            pair: vec![PairScale::default(); nz],
            obs: vec![ObsScale::default(); t],
            chol: vec![0.0; a * a],
            r1z: vec![0.0; nz],
            beta: vec![0.0; t],
            parts: Vec::new(),
            rhs_parts: Vec::new(),
        }
    }
}

/// Forms and factors `S` at `x`; `false` if it is not numerically positive definite. Only the
/// lower triangle is formed (the Cholesky reads no more); the per-observation terms are summed
/// over fixed blocks of observations in parallel, then the blocks in order.
fn factor(lp: &Lp, x: &Point, f: &mut Reduced) -> bool {
    let a = lp.a;
    let gb = x.lb / x.wb;
    let nchunks = lp.obs_offs.len() - 1;
    f.parts.resize(nchunks * a * a, 0.0);
    // Each block of observations writes its own ranges of pairs and observations, and its own
    // part of S.
    let blocks: Vec<_> = split_at_offsets(&mut f.pair, &lp.pair_offs)
        .into_iter()
        .zip(split_at_offsets(&mut f.obs, &lp.obs_offs))
        .zip(f.parts.chunks_mut((a * a).max(1)))
        .enumerate()
        .map(|(c, ((p, o), sm))| (c, p, o, sm))
        .collect();
    blocks.into_par_iter().for_each(|(c, pair, obs, sm)| {
        sm.iter_mut().for_each(|e| *e = 0.0);
        // `q_t` scattered into a dense vector: each pair's row of the outer product is then one
        // contiguous multiply-add over the lower triangle (vectorised, no branches).
        let mut qd = vec![0.0; a];
        let base = lp.pair_offs[c];
        for (jl, o) in obs.iter_mut().enumerate() {
            let j = lp.obs_offs[c] + jl;
            let (lo, hi) = (lp.start[j], lp.start[j + 1]);
            let mut al = 0.0;
            for i in lo..hi {
                let inv_w = 1.0 / x.w[i];
                let inv_z = 1.0 / x.z[i];
                let g = x.lam[i] * inv_w;
                let bz = x.sz[i] * inv_z;
                let inv_d = 1.0 / (bz + g);
                pair[i - base] = PairScale {
                    g,
                    inv_d,
                    gd: g * inv_d,
                    inv_z,
                    inv_w,
                };
                al += inv_d;
                let k = lp.cand[i];
                sm[k * a + k] += g * bz * inv_d;
            }
            o.inv_du = if lp.slack[j].is_some() {
                x.u[j] / x.su[j]
            } else {
                0.0
            };
            al += o.inv_du;
            o.inv_alpha = 1.0 / al;
            for i in lo..hi {
                qd[lp.cand[i]] = pair[i - base].gd;
            }
            for i1 in lo..hi {
                let k1 = lp.cand[i1];
                let q1 = pair[i1 - base].gd * o.inv_alpha;
                let row = &mut sm[k1 * a..k1 * a + k1 + 1];
                for (e, &q2) in row.iter_mut().zip(&qd[..=k1]) {
                    *e += q1 * q2;
                }
            }
            for i in lo..hi {
                qd[lp.cand[i]] = 0.0;
            }
        }
    });
    let (sm, parts) = (&mut f.chol, &f.parts);
    sm.iter_mut().for_each(|e| *e = gb);
    for k in 0..a {
        sm[k * a + k] += x.sy[k] / x.y[k];
    }
    for part in parts.chunks_exact(a * a) {
        for k1 in 0..a {
            let row = k1 * a;
            for k2 in 0..=k1 {
                sm[row + k2] += part[row + k2];
            }
        }
    }
    cholesky(sm, a)
}

/// Dense Cholesky `S = L L'` in place (lower triangle, row-major). A pivot that rounding has made
/// non-positive (S is positive definite in exact arithmetic) is replaced by a huge one, which
/// drops that direction: the usual interior-point safeguard.
fn cholesky(m: &mut [f64], n: usize) -> bool {
    let dmax = (0..n).map(|i| m[i * n + i]).fold(0.0f64, f64::max);
    if !dmax.is_finite() {
        return false;
    }
    let floor = dmax.max(1e-300) * 1e-30;
    for j in 0..n {
        let (head, tail) = m.split_at_mut(j * n + j);
        let rowj = &head[j * n..];
        let djj = tail[0] - rowj.iter().map(|x| x * x).sum::<f64>();
        let djj = if djj > floor { djj.sqrt() } else { 1e100 };
        tail[0] = djj;
        let inv = 1.0 / djj;
        for i in j + 1..n {
            let (top, bottom) = m.split_at_mut(i * n);
            let (rj, ri) = (&top[j * n..j * n + j], &mut bottom[..=j]);
            let e = ri[j] - rj.iter().zip(&ri[..j]).map(|(p, q)| p * q).sum::<f64>();
            ri[j] = e * inv;
        }
    }
    true
}

fn chol_solve(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let e = b[i]
            - l[i * n..i * n + i]
                .iter()
                .zip(&b[..i])
                .map(|(p, q)| p * q)
                .sum::<f64>();
        b[i] = e / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut e = b[i];
        for p in i + 1..n {
            e -= l[p * n + i] * b[p];
        }
        b[i] = e / l[i * n + i];
    }
}

/// Newton direction for the given complementarity targets.
fn direction(lp: &Lp, x: &Point, r: &Residuals, f: &mut Reduced, c: &Compl, dx: &mut Point) {
    let a = lp.a;
    let (obs_offs, pair_offs) = (&lp.obs_offs, &lp.pair_offs);
    let nb = obs_offs.len() - 1;
    let rho_b = (x.lb * r.gb + c.b) / x.wb;
    // Pass 1, per block of observations: r1 of every pair, beta of every observation, and the
    // block's part of the right-hand side in dy (summed over blocks in order below).
    f.rhs_parts.clear();
    f.rhs_parts.resize(nb * a.max(1), 0.0);
    {
        let (pair, obs) = (&f.pair, &f.obs);
        let r1z = split_at_offsets(&mut f.r1z, pair_offs);
        let beta = split_at_offsets(&mut f.beta, obs_offs);
        let u1 = split_at_offsets(&mut dx.u, obs_offs);
        let parts: Vec<&mut [f64]> = f.rhs_parts.chunks_mut(a.max(1)).collect();
        r1z.into_par_iter()
            .zip(beta)
            .zip(u1)
            .zip(parts)
            .enumerate()
            .for_each(|(b, (((r1z, beta), u1), rhs))| {
                let (j0, base) = (obs_offs[b], pair_offs[b]);
                for (jl, (bj, uj)) in beta.iter_mut().zip(u1.iter_mut()).enumerate() {
                    let j = j0 + jl;
                    let (lo, hi) = (lp.start[j], lp.start[j + 1]);
                    let mut e_dinv_r1 = 0.0;
                    for i in lo..hi {
                        let ps = &pair[i];
                        let rho = (x.lam[i] * r.g[i] + c.w[i]) * ps.inv_w;
                        let r1 = -r.dz[i] - rho + c.z[i] * ps.inv_z;
                        r1z[i - base] = r1;
                        // rho enters r1_y; - (C' D^-1 r1)_k = + g r1 / d.
                        rhs[lp.cand[i]] += rho + ps.gd * r1;
                        e_dinv_r1 += r1 * ps.inv_d;
                    }
                    let r1u = if lp.slack[j].is_some() {
                        -r.du[j] + c.u[j] / x.u[j]
                    } else {
                        0.0
                    };
                    e_dinv_r1 += r1u * obs[j].inv_du;
                    let bv = (-r.p[j] - e_dinv_r1) * obs[j].inv_alpha;
                    *bj = bv;
                    *uj = r1u; // the slack's r1, until dv is known
                    for i in lo..hi {
                        // - q_t beta_t with q = -g / d.
                        rhs[lp.cand[i]] += pair[i].gd * bv;
                    }
                }
            });
    }
    for k in 0..a {
        dx.y[k] = -r.dy[k] - rho_b + c.y[k] / x.y[k];
    }
    for part in f.rhs_parts.chunks_exact(a.max(1)) {
        dx.y.iter_mut().zip(part).for_each(|(d, p)| *d += p);
    }
    chol_solve(&f.chol, a, &mut dx.y);
    // Pass 2, per block: dv, then every pair's and slack's direction.
    {
        let (pair, obs, r1z_all, beta_all, dy) = (&f.pair, &f.obs, &f.r1z, &f.beta, &dx.y);
        let v = split_at_offsets(&mut dx.v, obs_offs);
        let u = split_at_offsets(&mut dx.u, obs_offs);
        let su = split_at_offsets(&mut dx.su, obs_offs);
        let z = split_at_offsets(&mut dx.z, pair_offs);
        let w = split_at_offsets(&mut dx.w, pair_offs);
        let lam = split_at_offsets(&mut dx.lam, pair_offs);
        let sz = split_at_offsets(&mut dx.sz, pair_offs);
        v.into_par_iter()
            .zip(u)
            .zip(su)
            .zip(z)
            .zip(w)
            .zip(lam)
            .zip(sz)
            .enumerate()
            .for_each(|(b, ((((((v, u), su), z), w), lam), sz))| {
                let (j0, base) = (obs_offs[b], pair_offs[b]);
                for jl in 0..v.len() {
                    let j = j0 + jl;
                    let (lo, hi) = (lp.start[j], lp.start[j + 1]);
                    let mut qdy = 0.0;
                    for i in lo..hi {
                        qdy -= pair[i].gd * dy[lp.cand[i]];
                    }
                    let dv = beta_all[j] + qdy * obs[j].inv_alpha;
                    v[jl] = dv;
                    for i in lo..hi {
                        let ps = &pair[i];
                        let dyk = dy[lp.cand[i]];
                        let dz = (r1z_all[i] + ps.g * dyk + dv) * ps.inv_d;
                        let il = i - base;
                        z[il] = dz;
                        let dw = -r.g[i] - dz + dyk;
                        w[il] = dw;
                        lam[il] = (c.w[i] - x.lam[i] * dw) * ps.inv_w;
                        sz[il] = (c.z[i] - x.sz[i] * dz) * ps.inv_z;
                    }
                    if lp.slack[j].is_some() {
                        let du = (u[jl] + dv) * obs[j].inv_du;
                        u[jl] = du;
                        su[jl] = (c.u[j] - x.su[j] * du) / x.u[j];
                    } else {
                        u[jl] = 0.0;
                        su[jl] = 0.0;
                    }
                }
            });
    }
    let sum_dy: f64 = dx.y.iter().sum();
    dx.wb = -r.gb - sum_dy;
    dx.lb = (c.b - x.lb * dx.wb) / x.wb;
    for k in 0..a {
        dx.sy[k] = (c.y[k] - x.sy[k] * dx.y[k]) / x.y[k];
    }
}

/// `(a[i], b[i]) = f(i)` for every pair `i`, in parallel.
fn par_pairs(a: &mut [f64], b: &mut [f64], f: impl Fn(usize) -> (f64, f64) + Sync) {
    a.par_iter_mut()
        .zip(b.par_iter_mut())
        .enumerate()
        .with_min_len(4096)
        .for_each(|(i, (ai, bi))| (*ai, *bi) = f(i));
}

/// Splits `v` at the increasing offsets `offs` (the first 0, the last `v.len()`).
fn split_at_offsets<'a, T>(mut v: &'a mut [T], offs: &[usize]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(offs.len().saturating_sub(1));
    for w in offs.windows(2) {
        let (head, tail) = std::mem::take(&mut v).split_at_mut(w[1] - w[0]);
        out.push(head);
        v = tail;
    }
    out
}

/// Largest step in `(0, 1]` keeping `x + step dx > 0` for all pairs.
fn max_step(x: &[f64], dx: &[f64], mask: Option<&[Option<f64>]>) -> f64 {
    // The smallest ratio `-x_i / dx_i` over decreasing entries, in fixed blocks (a minimum does
    // not depend on the order it is taken in).
    const BLOCK: usize = 16_384;
    let block = |b: usize| {
        let mut step = 1.0f64;
        let hi = ((b + 1) * BLOCK).min(x.len());
        for i in b * BLOCK..hi {
            if mask.is_some_and(|m| m[i].is_none()) {
                continue;
            }
            if x[i] + step * dx[i] < 0.0 {
                step = -x[i] / dx[i];
            }
        }
        step
    };
    let nb = x.len().div_ceil(BLOCK);
    if nb <= 1 {
        return block(0);
    }
    (0..nb).into_par_iter().map(block).reduce(|| 1.0, f64::min)
}

fn steps(lp: &Lp, x: &Point, dx: &Point) -> (f64, f64) {
    let m = Some(lp.slack.as_slice());
    let p = max_step(&x.z, &dx.z, None)
        .min(max_step(&x.w, &dx.w, None))
        .min(max_step(&x.u, &dx.u, m))
        .min(max_step(&x.y, &dx.y, None))
        .min(max_step(&[x.wb], &[dx.wb], None));
    let d = max_step(&x.sz, &dx.sz, None)
        .min(max_step(&x.lam, &dx.lam, None))
        .min(max_step(&x.su, &dx.su, m))
        .min(max_step(&x.sy, &dx.sy, None))
        .min(max_step(&[x.lb], &[dx.lb], None));
    (p, d)
}

/// `sum x s` over all complementary pairs, and their number.
fn complementarity(lp: &Lp, x: &Point, dx: Option<(&Point, f64, f64)>) -> (f64, usize) {
    let pair = |a: f64, da: f64, b: f64, db: f64| match dx {
        Some((_, ap, ad)) => (a + ap * da) * (b + ad * db),
        None => a * b,
    };
    let d = dx.map(|(d, _, _)| d);
    // The pairs in fixed blocks, summed in block order (deterministic for any thread count).
    const BLOCK: usize = 16_384;
    let nz = lp.nz();
    let parts: Vec<f64> = (0..nz.div_ceil(BLOCK))
        .into_par_iter()
        .map(|b| {
            let mut sum = 0.0;
            for i in b * BLOCK..((b + 1) * BLOCK).min(nz) {
                let (dz, dsz, dw, dl) = d.map_or((0.0, 0.0, 0.0, 0.0), |d| {
                    (d.z[i], d.sz[i], d.w[i], d.lam[i])
                });
                sum += pair(x.z[i], dz, x.sz[i], dsz) + pair(x.w[i], dw, x.lam[i], dl);
            }
            sum
        })
        .collect();
    let mut sum: f64 = parts.iter().sum();
    let mut n = 2 * nz;
    for j in 0..lp.t() {
        if lp.slack[j].is_some() {
            let (du, dsu) = d.map_or((0.0, 0.0), |d| (d.u[j], d.su[j]));
            sum += pair(x.u[j], du, x.su[j], dsu);
            n += 1;
        }
    }
    for k in 0..lp.a {
        let (dy, dsy) = d.map_or((0.0, 0.0), |d| (d.y[k], d.sy[k]));
        sum += pair(x.y[k], dy, x.sy[k], dsy);
        n += 1;
    }
    let (dwb, dlb) = d.map_or((0.0, 0.0), |d| (d.wb, d.lb));
    sum += pair(x.wb, dwb, x.lb, dlb);
    (sum, n + 1)
}

/// Exact value of the pruned LP at the repaired `y` of `x` (each observation fills its unit from
/// its cheapest kept candidates, then its slack) and the dual bound of its `v`: `sum_t v_t -`
/// (the `s` largest gains `sum_t (v_t - c_kt)_+`), with `v_t` capped at the slack cost.
fn certificate(lp: &Lp, x: &Point, scratch: &mut (Vec<f64>, Vec<f64>)) -> (f64, f64) {
    // The same repair as the point returned by `solve`.
    let all_slack = lp.slack.iter().all(Option::is_some);
    let y = repair(&x.y, lp.s as usize, all_slack);
    let gains = &mut scratch.0;
    gains.clear();
    gains.resize(lp.a, 0.0);
    let (mut primal, mut sum_v) = (0.0, 0.0);
    for j in 0..lp.t() {
        let (lo, hi) = (lp.start[j], lp.start[j + 1]);
        let vj = lp.slack[j].map_or(x.v[j], |c| x.v[j].min(c));
        sum_v += vj;
        let mut rem = 1.0f64;
        for i in lo..hi {
            let (k, c) = (lp.cand[i], lp.cost[i]);
            gains[k] += (vj - c).max(0.0);
            if rem > 0.0 {
                let take = y[k].min(rem);
                primal += take * c;
                rem -= take;
            }
        }
        if rem > 0.0 {
            // Without a slack this is rounding only (`repair` keeps sum y >= 1).
            let c = lp.slack[j].unwrap_or(if hi > lo { lp.cost[hi - 1] } else { 0.0 });
            primal += rem * c;
        }
    }
    let top = &mut scratch.1;
    top.clear();
    top.extend_from_slice(gains);
    top.sort_by(|p, q| q.total_cmp(p));
    let dual = sum_v - top.iter().take(lp.s as usize).sum::<f64>();
    (primal, dual)
}

/// `x += (ap, ad) dx`: primal step `ap` on `z, w, u, y, w_b`, dual step `ad` on the rest.
fn take_step(lp: &Lp, x: &mut Point, dx: &Point, ap: f64, ad: f64) {
    axpy(&mut x.z, ap, &dx.z);
    axpy(&mut x.w, ap, &dx.w);
    axpy(&mut x.y, ap, &dx.y);
    x.wb += ap * dx.wb;
    axpy(&mut x.sz, ad, &dx.sz);
    axpy(&mut x.lam, ad, &dx.lam);
    axpy(&mut x.sy, ad, &dx.sy);
    axpy(&mut x.v, ad, &dx.v);
    x.lb += ad * dx.lb;
    for j in 0..lp.t() {
        if lp.slack[j].is_some() {
            x.u[j] += ap * dx.u[j];
            x.su[j] += ad * dx.su[j];
        }
    }
}

fn axpy(x: &mut [f64], alpha: f64, d: &[f64]) {
    x.iter_mut().zip(d).for_each(|(x, d)| *x += alpha * d);
}

/// Solves the pruned restricted LP over `a` active candidates with budget `s`. `None` when the
/// method does not reach its tolerance within its iteration limit (or breaks down numerically).
/// `tol` is the relative gap between the value of the repaired primal point and the dual bound of
/// `v` at which it stops.
pub(crate) fn solve(pr: &Pruned, a: usize, s: usize, tol: f64) -> Option<IpmSolution> {
    let lp = Lp::new(pr, a, s);
    let t = lp.t();
    let mut x = Point::start(&lp);
    let mut dx = Point::zeros(&lp);
    let mut r = Residuals::zeros(&lp);
    let mut c = Compl::zeros(&lp);
    let mut c2 = Compl::zeros(&lp);
    let mut dx2 = Point::zeros(&lp);
    let mut f = Reduced::new(&lp);
    let mut cert_scratch = (Vec::new(), Vec::new());
    let mut best: Option<(f64, usize, Point)> = None;
    let all_slack = lp.slack.iter().all(Option::is_some);
    let finish = |x: Point, it: usize| IpmSolution {
        y: repair(&x.y, s, all_slack),
        v: x.v.iter().map(|v| v * lp.scale).collect(),
        iterations: it,
    };
    for it in 0..MAX_ITER {
        residuals(&lp, &x, &mut r);
        let (comp, ncomp) = complementarity(&lp, &x, None);
        let mu = comp / ncomp as f64;
        // Stop on the certificate the caller needs: the value of the repaired primal point
        // against the dual bound of `v` (valid for any `v`), both exact for the pruned LP.
        let (primal, dual) = certificate(&lp, &x, &mut cert_scratch);
        // A gap at the rounding level of T unit costs counts as closed (optimum near zero).
        let floor = 1e-14 * t as f64;
        let gap = (primal - dual) / primal.abs().max(floor / tol);
        if !gap.is_finite() || !mu.is_finite() {
            break;
        }
        if gap <= tol {
            return Some(finish(x, it));
        }
        match &best {
            Some((g, _, _)) if *g <= gap => {}
            _ => best = Some((gap, it, x.clone())),
        }
        if best
            .as_ref()
            .is_some_and(|(g, i, _)| *g <= STALL_BELOW && it >= i + STALL)
        {
            break;
        }
        if !factor(&lp, &x, &mut f) {
            break;
        }
        // Predictor (affine scaling): drive every product to zero.
        par_pairs(&mut c.z, &mut c.w, |i| {
            (-x.z[i] * x.sz[i], -x.w[i] * x.lam[i])
        });
        for j in 0..t {
            c.u[j] = if lp.slack[j].is_some() {
                -x.u[j] * x.su[j]
            } else {
                0.0
            };
        }
        for k in 0..a {
            c.y[k] = -x.y[k] * x.sy[k];
        }
        c.b = -x.wb * x.lb;
        direction(&lp, &x, &r, &mut f, &c, &mut dx);
        let (ap, ad) = steps(&lp, &x, &dx);
        let (comp_aff, _) = complementarity(&lp, &x, Some((&dx, ap, ad)));
        let sigma = (comp_aff / comp).clamp(0.0, 1.0).powi(3);
        let target = sigma * mu;
        // Corrector: centring plus Mehrotra's second-order term.
        par_pairs(&mut c.z, &mut c.w, |i| {
            (
                target - x.z[i] * x.sz[i] - dx.z[i] * dx.sz[i],
                target - x.w[i] * x.lam[i] - dx.w[i] * dx.lam[i],
            )
        });
        for j in 0..t {
            c.u[j] = if lp.slack[j].is_some() {
                target - x.u[j] * x.su[j] - dx.u[j] * dx.su[j]
            } else {
                0.0
            };
        }
        for k in 0..a {
            c.y[k] = target - x.y[k] * x.sy[k] - dx.y[k] * dx.sy[k];
        }
        c.b = target - x.wb * x.lb - dx.wb * dx.lb;
        direction(&lp, &x, &r, &mut f, &c, &mut dx);
        let (mut ap, mut ad) = steps(&lp, &x, &dx);
        // Gondzio's centrality correctors: aim at longer steps, pull the products of that trial
        // point back into [B_MIN, B_MAX] target, keep the corrected direction while it lengthens
        // the steps (one more back-substitution each; the factorisation is reused).
        for _ in 0..CORRECTORS {
            let (tp, td) = ((ap + STEP_AIM).min(1.0), (ad + STEP_AIM).min(1.0));
            let corr = |xi: f64, dxi: f64, si: f64, dsi: f64| {
                let p = (xi + tp * dxi) * (si + td * dsi);
                if p < B_MIN * target {
                    B_MIN * target - p
                } else if p > B_MAX * target {
                    (B_MAX * target - p).max(-B_MAX * target)
                } else {
                    0.0
                }
            };
            par_pairs(&mut c2.z, &mut c2.w, |i| {
                (
                    c.z[i] + corr(x.z[i], dx.z[i], x.sz[i], dx.sz[i]),
                    c.w[i] + corr(x.w[i], dx.w[i], x.lam[i], dx.lam[i]),
                )
            });
            for j in 0..t {
                c2.u[j] = if lp.slack[j].is_some() {
                    c.u[j] + corr(x.u[j], dx.u[j], x.su[j], dx.su[j])
                } else {
                    0.0
                };
            }
            for k in 0..a {
                c2.y[k] = c.y[k] + corr(x.y[k], dx.y[k], x.sy[k], dx.sy[k]);
            }
            c2.b = c.b + corr(x.wb, dx.wb, x.lb, dx.lb);
            direction(&lp, &x, &r, &mut f, &c2, &mut dx2);
            let (ap2, ad2) = steps(&lp, &x, &dx2);
            if ap2 + ad2 < (1.0 + STEP_GAIN) * (ap + ad) {
                break;
            }
            std::mem::swap(&mut dx, &mut dx2);
            std::mem::swap(&mut c, &mut c2);
            (ap, ad) = (ap2, ad2);
        }
        let (ap, ad) = ((0.995 * ap).min(1.0), (0.995 * ad).min(1.0));
        take_step(&lp, &mut x, &dx, ap, ad);
    }
    best.filter(|(m, _, _)| *m <= ACCEPT_FACTOR * tol)
        .map(|(_, it, x)| finish(x, it))
}

/// The pruned restricted LP of [`crate::lp::solve_lp`] (same arguments and meaning) by the
/// interior-point method; `None` when it does not converge (the caller falls back to Clarabel).
pub(crate) fn solve_restricted(
    rows: &[f64],
    a: usize,
    t: usize,
    s: usize,
    rho: Option<f64>,
    pr: &Pruned,
    tol: f64,
) -> Option<LpSolution> {
    let sol = solve(pr, a, s, tol)?;
    let y = repair(&sol.y, s, rho.is_some());
    let mut order = Vec::with_capacity(a);
    let primal = primal_value(rows, a, t, &y, rho, &mut order);
    let fractional = y.iter().any(|&x| x > 1e-6 && x < 1.0 - 1e-6);
    Some(LpSolution {
        y,
        v: sol.v,
        primal,
        fractional,
        status: clarabel::solver::SolverStatus::Solved,
        iterations: sol.iterations,
        master_fallbacks: 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lp::solve_lp;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]

        /// The reduced Newton direction solves the full linearised KKT system: after a unit step
        /// every linear residual vanishes and every product `x_i s_i` moves to its target to
        /// first order.
        #[test]
        fn newton_direction_solves_the_kkt_system(seed in 0u64..1_000_000, a in 1usize..7,
                                                  t in 1usize..20, s in 1usize..4,
                                                  keep in 1usize..5, with_rho in any::<bool>()) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let rows: Vec<f64> = (0..a * t).map(|_| rng.random::<f64>() * 3.0).collect();
            let rho = with_rho.then_some(2.0);
            let pr = Pruned::new(&rows, a, t, rho, &vec![keep; t]);
            let lp = Lp::new(&pr, a, s.min(a));
            let mut x = Point::start(&lp);
            // A generic interior point: perturb every positive quantity.
            let mut jiggle = |v: &mut Vec<f64>| v.iter_mut().for_each(|e| *e *= rng.random_range(0.5..2.0));
            jiggle(&mut x.z); jiggle(&mut x.w); jiggle(&mut x.y); jiggle(&mut x.sz);
            jiggle(&mut x.lam); jiggle(&mut x.sy); jiggle(&mut x.u); jiggle(&mut x.su);
            jiggle(&mut x.v);
            let nz = lp.nz();
            let mut r = Residuals::zeros(&lp);
            residuals(&lp, &x, &mut r);
            let mut f = Reduced::new(&lp);
            prop_assert!(factor(&lp, &x, &mut f));
            let target = 0.1;
            let c = Compl {
                z: (0..nz).map(|i| target - x.z[i] * x.sz[i]).collect(),
                u: (0..t).map(|j| target - x.u[j] * x.su[j]).collect(),
                y: (0..a).map(|k| target - x.y[k] * x.sy[k]).collect(),
                w: (0..nz).map(|i| target - x.w[i] * x.lam[i]).collect(),
                b: target - x.wb * x.lb,
            };
            let mut dx = Point::zeros(&lp);
            direction(&lp, &x, &r, &mut f, &c, &mut dx);
            let mut x1 = x.clone();
            take_step(&lp, &mut x1, &dx, 1.0, 1.0);
            let mut r1 = Residuals::zeros(&lp);
            residuals(&lp, &x1, &mut r1);
            let tol = 1e-9;
            for v in [&r1.dz, &r1.du, &r1.dy, &r1.p, &r1.g] {
                prop_assert!(v.iter().all(|e| e.abs() <= tol), "residual {v:?}");
            }
            prop_assert!(r1.gb.abs() <= tol);
            for i in 0..nz {
                let lin = x.z[i] * dx.sz[i] + x.sz[i] * dx.z[i];
                prop_assert!((lin - c.z[i]).abs() <= tol);
                let lin = x.w[i] * dx.lam[i] + x.lam[i] * dx.w[i];
                prop_assert!((lin - c.w[i]).abs() <= tol);
            }
            for k in 0..a {
                prop_assert!((x.y[k] * dx.sy[k] + x.sy[k] * dx.y[k] - c.y[k]).abs() <= tol);
            }
            prop_assert!((x.wb * dx.lb + x.lb * dx.wb - c.b).abs() <= tol);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// The interior-point optimum of the pruned restricted LP equals Clarabel's (primal value
        /// and dual value of its `v`), on random losses and on small integer-valued ones (ties,
        /// fractional optima), with and without slacks and outlier cost.
        #[test]
        fn restricted_value_equals_clarabel(seed in 0u64..1_000_000, family in 0u8..3,
                                            a in 1usize..9, t in 1usize..40, s in 1usize..4,
                                            keep in 1usize..6, with_rho in any::<bool>()) {
            let rows = crate::pruned::random_rows(seed, family, a, t);
            let rho = with_rho.then_some(2.0);
            let s = s.min(a);
            let keep = vec![keep; t];
            let pr = Pruned::new(&rows, a, t, rho, &keep);
            let reference = solve_lp(&rows, a, t, s, rho, &pr).unwrap();
            let value = |y: &[f64]| (0..t).map(|j| pr.phi(j, y).0).sum::<f64>();
            let all_slack = pr.slack.iter().all(|c| c.is_finite());
            let Some(ours) = solve(&pr, a, s, 1e-9) else {
                // Allowed only where the gap asked for is below double precision at the scale of
                // the costs (the method scales them by the largest): then the caller falls back.
                let f_ref = value(&reference.y);
                let max_cost = rows.iter().fold(0.0f64, |m, &c| m.max(c));
                prop_assert!(1e-9 * f_ref.abs() < 1e-12 * max_cost,
                    "interior point failed at value {f_ref}, largest cost {max_cost}");
                return Ok(());
            };
            let f_ref = crate::lp::reference_points(&reference.y, s, all_slack)
                .iter()
                .map(|y| value(y))
                .fold(f64::INFINITY, f64::min);
            let f_ours = value(&ours.y);
            // Dual value of v in the pruned dual: sum v - (s largest gains), v capped by slacks.
            let mut gk = vec![0.0; a];
            let mut sum_v = 0.0;
            for j in 0..t {
                let vj = ours.v[j].min(pr.slack[j]);
                sum_v += vj;
                for i in pr.range(j) {
                    gk[pr.idx[i] as usize] += (vj - pr.loss[i]).max(0.0);
                }
            }
            gk.sort_by(|p, q| q.total_cmp(p));
            let dual = sum_v - gk[..s].iter().sum::<f64>();
            // Weak duality against Clarabel's primal, our own certificate (primal-dual gap), and
            // agreement of the two solvers (Clarabel's default accuracy is about 1e-8).
            let scale = f_ref.abs().max(1.0);
            prop_assert!(dual <= f_ref + 1e-9 * scale, "dual {dual} above clarabel's primal {f_ref}");
            prop_assert!(f_ours - dual <= 1e-8 * scale, "gap: primal {f_ours} dual {dual}");
            prop_assert!((f_ours - f_ref).abs() <= 1e-6 * scale, "ours {f_ours} clarabel {f_ref}");
        }
    }

    /// The blocked parallel passes (Schur complement, direction, step lengths, sums) give the
    /// same iterates bit for bit in pools of one and two threads, on an LP of several blocks.
    #[test]
    fn interior_point_is_deterministic_across_thread_counts() {
        let (a, t, s) = (7, 3 * OBS_CHUNK + 17, 2);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let rows: Vec<f64> = (0..a * t)
            .map(|_| [0.0, 1.0, 4.0][rng.random_range(0..3)] + 0.1 * rng.random::<f64>())
            .collect();
        let pr = Pruned::new(&rows, a, t, Some(3.0), &vec![4; t]);
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| solve(&pr, a, s, 1e-9).expect("interior point converged"))
        };
        let (one, two) = (run(1), run(2));
        assert_eq!(one.iterations, two.iterations);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&one.y), bits(&two.y));
        assert_eq!(bits(&one.v), bits(&two.v));
    }
}
