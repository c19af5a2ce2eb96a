//! Shared test helpers: random hopper-like PWA systems in random per-mode coordinates, an
//! independent forward-mode (dual number) simulator for them, and a wrapper that hides a
//! system's affine modes (so the Runge-Kutta costate runs on it).
#![allow(dead_code)]

use hopper_model::HopperParams;
use hybrid_sim::{AffineMode, HybridSystem, HyperplaneGuard, PwaHybrid};
use num_dual::Dual64;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The hopper of these tests (hopper-model's one definition; mm, mm/s, N): mass 1 kg, 11.2 Hz,
/// damping 8 N s/m, a 100 mm leg, restitution `c`. The tests start it in the air at
/// `(120 mm, -500 mm/s)`.
pub fn hopper_params(c: f64) -> HopperParams {
    let p = HopperParams::default();
    HopperParams {
        damping_ratio: 8.0 / (2.0 * p.omega()),
        rest_length_mm: 100.0,
        restitution: c,
        force_limit_n: 100.0,
        ..p
    }
}

/// The hopper's initial state in the tests.
pub const HOPPER_X0: [f64; 2] = [120.0, -500.0];

/// A random system and its initial state (in mode 0 coordinates).
pub struct RandomSystem {
    pub sys: PwaHybrid,
    pub x0: Vec<f64>,
}

fn inv2(t: &[f64; 4]) -> [f64; 4] {
    let d = t[0] * t[3] - t[1] * t[2];
    [t[3] / d, -t[1] / d, -t[2] / d, t[0] / d]
}
fn mul2(a: &[f64], b: &[f64]) -> [f64; 4] {
    [
        a[0] * b[0] + a[1] * b[2],
        a[0] * b[1] + a[1] * b[3],
        a[2] * b[0] + a[3] * b[2],
        a[2] * b[1] + a[3] * b[3],
    ]
}
fn mv2(a: &[f64], x: &[f64]) -> [f64; 2] {
    [a[0] * x[0] + a[1] * x[1], a[2] * x[0] + a[3] * x[1]]
}
fn vm2(x: &[f64], a: &[f64]) -> [f64; 2] {
    [x[0] * a[0] + x[1] * a[2], x[0] * a[1] + x[1] * a[3]]
}

/// Hopper-like system (aerial mode 0, ground mode 1, state (h, v), scalar input) with random
/// parameters, restitution `c < 1` and each mode in its own random coordinates x~ = T_m x
/// (so guard normals, vector fields and resets are all generic). `rotate = false` keeps the
/// physical coordinates.
pub fn random_hopper(seed: u64, rotate: bool) -> RandomSystem {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let m = r.random_range(0.5..2.0);
    let f: f64 = r.random_range(2.0..4.0);
    let k = m * (2.0 * std::f64::consts::PI * f).powi(2);
    let b = r.random_range(0.5..3.0) * m;
    let g = r.random_range(5.0..12.0);
    let l = r.random_range(0.5..1.5);
    let c = r.random_range(0.5..0.95);
    let mut t = [[1.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 1.0]];
    if rotate {
        for tm in t.iter_mut() {
            for (i, v) in tm.iter_mut().enumerate() {
                let diag = if i == 0 || i == 3 { 1.0 } else { 0.0 };
                *v = diag + r.random_range(-0.4..0.4);
            }
        }
    }
    // physical modes
    let a_phys = [[0.0, 1.0, 0.0, 0.0], [0.0, 1.0, -k / m, -b / m]];
    let b_phys = [[0.0, 1.0 / m], [0.0, 1.0 / m]];
    let c_phys = [[0.0, -g], [0.0, -g + k * l / m]];
    let mut sys = PwaHybrid::new(1);
    for md in 0..2 {
        let ti = inv2(&t[md]);
        let a = mul2(&mul2(&t[md], &a_phys[md]), &ti);
        let bb = mv2(&t[md], &b_phys[md]);
        let cc = mv2(&t[md], &c_phys[md]);
        sys.add_mode(AffineMode::from_rows(2, 1, a.to_vec(), bb.to_vec(), cc.to_vec()).unwrap())
            .unwrap();
    }
    // Guards in physical coordinates, hybrid-sim convention (g >= 0 inside, fires when < 0):
    // aerial: g = h - l; ground: g = l - h. Resets: touchdown (h, c v), lift-off identity.
    let normals = [[1.0, 0.0], [-1.0, 0.0]];
    let offsets = [-l, l];
    let resets = [[1.0, 0.0, 0.0, c], [1.0, 0.0, 0.0, 1.0]];
    for md in 0..2 {
        let to = 1 - md;
        let nt = vm2(&normals[md], &inv2(&t[md]));
        let mt = mul2(&mul2(&t[to], &resets[md]), &inv2(&t[md]));
        sys.add_guard(
            md,
            HyperplaneGuard {
                normal: nt.to_vec(),
                offset: offsets[md],
                target: to,
                reset_matrix: mt.to_vec(),
                reset_offset: vec![0.0, 0.0],
            },
        )
        .unwrap();
    }
    // start in the air above the leg, moving
    let h0 = l + r.random_range(0.05..0.3);
    let v0 = r.random_range(-1.5..0.5);
    let x0 = mv2(&t[0], &[h0, v0]).to_vec();
    RandomSystem { sys, x0 }
}

// ---------- dual-number forward simulator (independent of the adjoint) ----------

type D = Dual64;

fn dmatmul(a: &[D], b: &[D], k: usize) -> Vec<D> {
    let mut out = vec![D::from(0.0); k * k];
    for i in 0..k {
        for l in 0..k {
            for j in 0..k {
                out[i * k + j] += a[i * k + l] * b[l * k + j];
            }
        }
    }
    out
}

/// exp(h M) for dual M, h (Taylor of degree 20 after scaling by 2^s, s from the real parts).
fn dexpm(m: &[D], k: usize, h: D) -> Vec<D> {
    let nrm: f64 = (0..k)
        .map(|j| (0..k).map(|i| m[i * k + j].re.abs()).sum::<f64>())
        .fold(0.0, f64::max)
        * h.re.abs();
    let s = if nrm > 0.1 {
        (nrm / 0.1).log2().ceil() as i32
    } else {
        0
    };
    let scale = h / 2f64.powi(s);
    let x: Vec<D> = m.iter().map(|v| *v * scale).collect();
    let mut out = vec![D::from(0.0); k * k];
    for i in 0..k {
        out[i * k + i] = D::from(1.0);
    }
    for d in (1..=20).rev() {
        let t = dmatmul(&x, &out, k);
        for i in 0..k * k {
            out[i] = t[i] / d as f64;
        }
        for i in 0..k {
            out[i * k + i] += 1.0;
        }
    }
    for _ in 0..s {
        out = dmatmul(&out, &out, k);
    }
    out
}

fn flow(sys: &PwaHybrid, mode: usize, x: &[D], u: &[D], h: D) -> Vec<D> {
    // augmented (x, 1): [[A, B u + c], [0, 0]]
    let md = &sys.modes()[mode];
    let (n, p) = (md.n(), md.p());
    let k = n + 1;
    let mut m = vec![D::from(0.0); k * k];
    for i in 0..n {
        for j in 0..n {
            m[i * k + j] = D::from(md.a()[i * n + j]);
        }
        let mut v = D::from(md.c()[i]);
        for j in 0..p {
            v += u[j] * md.b()[i * p + j];
        }
        m[i * k + n] = v;
    }
    let e = dexpm(&m, k, h);
    (0..n)
        .map(|i| {
            let mut v = e[i * k + n];
            for j in 0..n {
                v += e[i * k + j] * x[j];
            }
            v
        })
        .collect()
}

/// The guard `a . x + b` (>= 0 inside, fires when it falls below 0), in dual numbers.
fn gval(gd: &HyperplaneGuard, x: &[D]) -> D {
    let mut v = D::from(gd.offset);
    for (a, xi) in gd.normal.iter().zip(x) {
        v += *xi * *a;
    }
    v
}

/// Result of a dual simulation: final mode, final state, transition times (real parts).
pub struct DualRun {
    pub mode: usize,
    pub x: Vec<D>,
    pub events: Vec<f64>,
}

/// Simulates `sys` from `x0` in mode 0 at t = 0 to `tf` under a piecewise-constant input
/// (`values[k * p + i]` on `[knots[k], knots[k+1])`), all in dual numbers, without any of
/// hybrid-sim's integrators or saltation matrices. Event times are found on real parts by
/// sub-stepping and bisection, then refined by one Newton step in dual arithmetic
/// (implicit-function derivative of the event time).
pub fn dual_simulate(sys: &PwaHybrid, x0: &[D], knots: &[f64], values: &[D], tf: f64) -> DualRun {
    let p = sys.p();
    let mut mode = 0;
    let mut x = x0.to_vec();
    let mut t = D::from(0.0);
    let mut events = Vec::new();
    let re = |v: &[D]| -> Vec<D> { v.iter().map(|d| D::from(d.re)).collect() };
    let mut guard_count = 0;
    while t.re < tf {
        let kidx = knots.partition_point(|&k| k <= t.re).saturating_sub(1);
        let u: Vec<D> = values[kidx * p..(kidx + 1) * p].to_vec();
        let s1 = if kidx + 1 < knots.len() {
            knots[kidx + 1].min(tf)
        } else {
            tf
        };
        let h = s1 - t.re;
        let n = sys.modes()[mode].n();
        let nsub = 64;
        let guards = sys.guards(mode);
        let ur = re(&u);
        let xr = re(&x);
        let mut found: Option<(usize, f64)> = None;
        let mut ta = 0.0;
        let mut xa = xr.clone();
        'sub: for sidx in 1..=nsub {
            let tb = h * sidx as f64 / nsub as f64;
            let xb = flow(sys, mode, &xr, &ur, D::from(tb));
            for (g, gd) in guards.iter().enumerate() {
                let (ga, gb) = (gval(gd, &xa).re, gval(gd, &xb).re);
                if ga >= 0.0 && gb < 0.0 {
                    let (mut lo, mut hi) = (ta, tb);
                    for _ in 0..200 {
                        let mid = 0.5 * (lo + hi);
                        if mid <= lo || mid >= hi {
                            break;
                        }
                        let xm = flow(sys, mode, &xr, &ur, D::from(mid));
                        if gval(gd, &xm).re < 0.0 {
                            hi = mid;
                        } else {
                            lo = mid;
                        }
                    }
                    if found.is_none_or(|(_, r)| hi < r) {
                        found = Some((g, hi));
                    }
                }
            }
            if found.is_some() {
                break 'sub;
            }
            ta = tb;
            xa = xb;
        }
        match found {
            Some((g, tau)) => {
                // Newton step in dual arithmetic at the real root.
                let gd = &guards[g];
                let elapsed0 = D::from(tau);
                let xe0 = flow(sys, mode, &x, &u, elapsed0);
                let gv = gval(gd, &xe0);
                let mut fx = vec![0.0; n];
                let md = &sys.modes()[mode];
                let xe0r: Vec<f64> = xe0.iter().map(|d| d.re).collect();
                for i in 0..n {
                    fx[i] = md.c()[i]
                        + (0..n).map(|j| md.a()[i * n + j] * xe0r[j]).sum::<f64>()
                        + (0..p).map(|j| md.b()[i * p + j] * ur[j].re).sum::<f64>();
                }
                let gdot: f64 = gd.normal.iter().zip(&fx).map(|(a, b)| a * b).sum();
                let elapsed = elapsed0 - gv / gdot;
                let xe = flow(sys, mode, &x, &u, elapsed);
                let nt = sys.modes()[gd.target].n();
                let mut xp = vec![D::from(0.0); nt];
                for i in 0..nt {
                    xp[i] = D::from(gd.reset_offset[i]);
                    for j in 0..n {
                        xp[i] += xe[j] * gd.reset_matrix[i * n + j];
                    }
                }
                t += elapsed;
                events.push(t.re);
                x = xp;
                mode = gd.target;
                guard_count += 1;
                assert!(guard_count < 10_000, "dual simulator: too many events");
            }
            None => {
                // advance to the knot (a fixed time): elapsed = s1 - t (dual if t is dual)
                let elapsed = D::from(s1) - t;
                x = flow(sys, mode, &x, &u, elapsed);
                t = D::from(s1);
            }
        }
    }
    DualRun { mode, x, events }
}

/// A system with its affine modes hidden: the same vector fields, guards and resets, but
/// `affine_mode` is `None`, so `Adjoint::gradient` takes the Runge-Kutta path on it.
pub struct Opaque<S>(pub S);

impl<S: HybridSystem> HybridSystem for Opaque<S> {
    fn n_modes(&self) -> usize {
        self.0.n_modes()
    }
    fn state_dim(&self, mode: usize) -> usize {
        self.0.state_dim(mode)
    }
    fn input_dim(&self) -> usize {
        self.0.input_dim()
    }
    fn vector_field(&self, mode: usize, t: f64, x: &[f64], u: &[f64], dx: &mut [f64]) {
        self.0.vector_field(mode, t, x, u, dx)
    }
    fn jacobian_x(&self, mode: usize, t: f64, x: &[f64], u: &[f64], out: &mut [f64]) {
        self.0.jacobian_x(mode, t, x, u, out)
    }
    fn jacobian_u(&self, mode: usize, t: f64, x: &[f64], u: &[f64], out: &mut [f64]) {
        self.0.jacobian_u(mode, t, x, u, out)
    }
    fn n_guards(&self, mode: usize) -> usize {
        self.0.n_guards(mode)
    }
    fn guard(&self, mode: usize, guard: usize, x: &[f64]) -> f64 {
        self.0.guard(mode, guard, x)
    }
    fn guard_gradient(&self, mode: usize, guard: usize, x: &[f64], out: &mut [f64]) {
        self.0.guard_gradient(mode, guard, x, out)
    }
    fn guard_target(&self, mode: usize, guard: usize) -> usize {
        self.0.guard_target(mode, guard)
    }
    fn reset(&self, mode: usize, guard: usize, x: &[f64], out: &mut [f64]) {
        self.0.reset(mode, guard, x, out)
    }
    fn reset_jacobian(&self, mode: usize, guard: usize, x: &[f64], out: &mut [f64]) {
        self.0.reset_jacobian(mode, guard, x, out)
    }
}
