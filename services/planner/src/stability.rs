//! Stability of a placement pose: the paper's two-stage criterion (its Eqs. 1–2).
//!
//! **Wrench model (simplified Ferrari–Canny, L∞).** Contact i at point pᵢ with unit normal nᵢ
//! pointing *into the part* can push with any force f in its friction cone ‖f − (nᵢ·f)nᵢ‖ ≤
//! μ nᵢ·f, and — the L∞ bound — with a normal component nᵢ·f ≤ 1. Forces are in units of the
//! part's weight m g, so the gravity wrench is w_g = (0, 0, −1, 0, 0, 0). Torques are taken
//! about the COM c and divided by the torque scale ρ (m): wᵢ = (f, (pᵢ − c) × f / ρ). The
//! contact wrench space W is the Minkowski sum of the per-contact sets (a convex set; with
//! pyramid cones it is the paper's ConvexHull of the sum).
//!
//! **Sign.** To hold the part, the contacts must supply q = −w_g = (0, 0, 1, 0, 0, 0): the pose
//! passes the wrench test when q ∈ W. This is decided as a second-order cone program with
//! clarabel, with the exact (circular) friction cones.
//!
//! **Margin M.** The Euclidean distance from q to the boundary of W:
//! M = min over unit u ∈ ℝ⁶ of h_W(u) − u·q, where h_W is the support function. h_W is a sum
//! of closed-form per-contact terms: with vᵢ = u_f + u_τ × (pᵢ − c)/ρ, aᵢ = vᵢ·nᵢ and βᵢ the
//! tangential length of vᵢ, hᵢ(u) = max(0, aᵢ + μ βᵢ) (for a pyramid: max(0, maxₖ vᵢ·gᵢₖ)).
//! The minimum over the 5-sphere is found by multi-start Nelder–Mead on h_W(u)/‖u‖ − u·q/‖u‖;
//! every evaluated direction bounds M from above, so the result is an upper bound on M. Nelder–
//! Mead is a local search: no convergence to the global minimum is guaranteed. Against a
//! brute-force facet enumeration on pyramid cones it agrees to 1e-6 on the test tripods; on
//! seats of the catalog parts (five contacts, three-sided pyramids) it finds the minimum on
//! most and stops in another basin on some, overestimating M by up to a sixth (the test
//! `margin_matches_brute_force_facets_on_catalog_seats` prints it). An exact M is a facet
//! enumeration of the Minkowski sum (exponential in the contacts): minimising a convex
//! function over the sphere is not a convex problem.
//! A flat (rank-deficient) W has a direction with h_W(u) = u·q, so its margin is 0.
//!
//! **Fallback.** When the wrench test fails: the COM's vertical projection against the
//! convex hull of the contacts' projections (the support polygon); the margin is then the
//! distance to the polygon's boundary, in m.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{Point3, Vector3, Vector6};
use softjig_shared::rng::Rng;

/// One contact: where, and the unit normal pointing into the part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Contact point, m.
    pub point: Point3<f64>,
    /// Unit normal into the part.
    pub normal: Vector3<f64>,
}

/// The contact set of a pose: contacts, COM, friction and the torque scale.
#[derive(Debug, Clone, PartialEq)]
pub struct WrenchModel {
    /// The contacts.
    pub contacts: Vec<Contact>,
    /// The part's centre of mass, m, same frame (gravity is −z).
    pub com: Point3<f64>,
    /// Friction coefficient μ ≥ 0.
    pub mu: f64,
    /// Torque scale ρ, m.
    pub rho: f64,
}

/// The wrench contacts must supply to hold the part: −w_g.
pub const HOLD: [f64; 6] = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0];

/// Which test accepted the pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// q ∈ W, strictly inside.
    Wrench,
    /// The COM's projection inside the support polygon.
    Polygon,
    /// Neither.
    None,
}

/// The verdict on one contact set.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Verdict {
    /// Whether the conic program found q in W.
    pub inside: bool,
    /// The accepting test.
    pub method: Method,
    /// The margin of that test (weight units for `wrench`, m for `polygon`; 0 for `none`).
    pub margin: f64,
}

/// Orthonormal tangents of `n`.
fn tangents(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let a = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let t1 = n.cross(&a).normalize();
    (t1, n.cross(&t1))
}

impl WrenchModel {
    fn arm(&self, c: &Contact) -> Vector3<f64> {
        (c.point - self.com) / self.rho
    }

    /// The 6-D wrench of force `f` at contact `c`.
    pub fn wrench(&self, c: &Contact, f: &Vector3<f64>) -> Vector6<f64> {
        let t = self.arm(c).cross(f);
        Vector6::new(f.x, f.y, f.z, t.x, t.y, t.z)
    }

    /// The support function h_W(u) with exact friction cones.
    pub fn support(&self, u: &Vector6<f64>) -> f64 {
        support_of(&self.arms(), self.mu, u)
    }

    /// (normal, arm) per contact, for repeated support evaluations.
    fn arms(&self) -> Vec<(Vector3<f64>, Vector3<f64>)> {
        self.contacts
            .iter()
            .map(|c| (c.normal, self.arm(c)))
            .collect()
    }

    /// Pyramid generators (normal component 1) of each contact's cone with `sides` edges;
    /// `scale` 1 inscribes the cone, 1/cos(π/sides) circumscribes it.
    pub fn pyramid(&self, sides: usize, scale: f64) -> Vec<Vec<Vector6<f64>>> {
        self.contacts
            .iter()
            .map(|c| {
                let (t1, t2) = tangents(&c.normal);
                (0..sides)
                    .map(|k| {
                        let th = std::f64::consts::TAU * k as f64 / sides as f64;
                        let f = c.normal + (t1 * th.cos() + t2 * th.sin()) * self.mu * scale;
                        self.wrench(c, &f)
                    })
                    .collect()
            })
            .collect()
    }

    /// Decides q ∈ W with the exact cones (a second-order cone program).
    pub fn contains_hold(&self) -> bool {
        let m = self.contacts.len();
        if m == 0 {
            return false;
        }
        let n = 3 * m;
        let mut rows: Vec<Vec<f64>> = Vec::new();
        let mut b = Vec::new();
        // 6 equalities: Σ wᵢ = q.
        for r in 0..6 {
            let mut row = vec![0.0; n];
            for (i, c) in self.contacts.iter().enumerate() {
                for k in 0..3 {
                    let w = self.wrench(c, &Vector3::ith(k, 1.0));
                    row[3 * i + k] = w[r];
                }
            }
            rows.push(row);
            b.push(HOLD[r]);
        }
        // L∞ bound: nᵢ·fᵢ ≤ 1.
        for (i, c) in self.contacts.iter().enumerate() {
            let mut row = vec![0.0; n];
            for k in 0..3 {
                row[3 * i + k] = c.normal[k];
            }
            rows.push(row);
            b.push(1.0);
        }
        // Cones: (μ n·f, t1·f, t2·f) ∈ SOC(3), as s = −A f.
        for (i, c) in self.contacts.iter().enumerate() {
            let (t1, t2) = tangents(&c.normal);
            for v in [c.normal * self.mu, t1, t2] {
                let mut row = vec![0.0; n];
                for k in 0..3 {
                    row[3 * i + k] = -v[k];
                }
                rows.push(row);
                b.push(0.0);
            }
        }
        let mut cones = vec![
            SupportedConeT::ZeroConeT(6),
            SupportedConeT::NonnegativeConeT(m),
        ];
        cones.extend((0..m).map(|_| SupportedConeT::SecondOrderConeT(3)));
        solve_feasibility(n, &rows, &b, &cones)
    }

    /// Decides q ∈ W with pyramid cones of `sides` edges (a linear program).
    pub fn contains_hold_pyramid(&self, sides: usize, scale: f64) -> bool {
        let gens = self.pyramid(sides, scale);
        let n: usize = gens.iter().map(Vec::len).sum();
        if n == 0 {
            return false;
        }
        let mut rows: Vec<Vec<f64>> = Vec::new();
        let mut b = Vec::new();
        for r in 0..6 {
            rows.push(gens.iter().flatten().map(|g| g[r]).collect());
            b.push(HOLD[r]);
        }
        // λ ≥ 0 and Σₖ λᵢₖ ≤ 1 per contact.
        let mut col = 0;
        let mut sums = Vec::new();
        for g in &gens {
            let mut row = vec![0.0; n];
            for k in 0..g.len() {
                row[col + k] = 1.0;
            }
            col += g.len();
            sums.push(row);
        }
        for r in sums {
            rows.push(r);
            b.push(1.0);
        }
        for k in 0..n {
            let mut row = vec![0.0; n];
            row[k] = -1.0;
            rows.push(row);
            b.push(0.0);
        }
        let cones = [
            SupportedConeT::ZeroConeT(6),
            SupportedConeT::NonnegativeConeT(gens.len() + n),
        ];
        solve_feasibility(n, &rows, &b, &cones)
    }

    /// M: the distance from q to the boundary of W (0 when q is not inside).
    pub fn margin(&self) -> f64 {
        let arms = self.arms();
        min_gap(
            |u| support_of(&arms, self.mu, u),
            self.contacts.len() as u64,
        )
    }

    /// An upper bound on [`margin`](Self::margin), from the search's start directions alone
    /// (a hundredth of its cost): a seat whose bound is below another's margin cannot win.
    pub fn margin_upper_bound(&self) -> f64 {
        let arms = self.arms();
        let q = Vector6::from_row_slice(&HOLD);
        let gap = |u: &Vector6<f64>| support_of(&arms, self.mu, u) - u.dot(&q);
        starts(&gap, self.contacts.len() as u64)[0].0.max(0.0)
    }

    /// The two-stage verdict.
    pub fn evaluate(&self) -> Verdict {
        let inside = self.contains_hold();
        if inside {
            let margin = self.margin();
            if margin > 1e-9 {
                return Verdict {
                    inside,
                    method: Method::Wrench,
                    margin,
                };
            }
        }
        match polygon_margin(&self.contacts, &self.com) {
            Some(d) if d > 0.0 => Verdict {
                inside,
                method: Method::Polygon,
                margin: d,
            },
            _ => Verdict {
                inside,
                method: Method::None,
                margin: 0.0,
            },
        }
    }
}

/// Σᵢ max(0, aᵢ + μ βᵢ) with vᵢ = u_f + u_τ × armᵢ (see the module docs).
fn support_of(arms: &[(Vector3<f64>, Vector3<f64>)], mu: f64, u: &Vector6<f64>) -> f64 {
    let uf = Vector3::new(u[0], u[1], u[2]);
    let ut = Vector3::new(u[3], u[4], u[5]);
    arms.iter()
        .map(|(n, arm)| {
            let v = uf + ut.cross(arm);
            let a = v.dot(n);
            let beta = (v.norm_squared() - a * a).max(0.0).sqrt();
            (a + mu * beta).max(0.0)
        })
        .sum()
}

fn solve_feasibility(
    n: usize,
    rows: &[Vec<f64>],
    b: &[f64],
    cones: &[SupportedConeT<f64>],
) -> bool {
    let a = CscMatrix::from(rows);
    let p = CscMatrix::zeros((n, n));
    let q = vec![0.0; n];
    let settings = DefaultSettings {
        verbose: false,
        ..DefaultSettings::default()
    };
    let Ok(mut solver) = DefaultSolver::new(&p, &q, &a, b, cones, settings) else {
        return false;
    };
    solver.solve();
    matches!(
        solver.solution.status,
        SolverStatus::Solved | SolverStatus::AlmostSolved
    )
}

/// The search's start directions (the ±axes and 52 seeded random ones) with their gaps, best
/// first. The best of them bounds the margin from above.
fn starts(gap: &impl Fn(&Vector6<f64>) -> f64, seed: u64) -> Vec<(f64, Vector6<f64>)> {
    let mut rng = Rng::new(0x5EED ^ seed);
    let mut starts: Vec<(f64, Vector6<f64>)> = Vec::new();
    for k in 0..6 {
        for s in [1.0, -1.0] {
            let u = Vector6::ith(k, s);
            starts.push((gap(&u), u));
        }
    }
    for _ in 0..52 {
        let u = Vector6::from_fn(|_, _| rng.normal()).normalize();
        starts.push((gap(&u), u));
    }
    starts.sort_by(|a, b| a.0.total_cmp(&b.0));
    starts
}

/// Margins below this (weight units) are numerically zero.
pub const MARGIN_FLOOR: f64 = 1e-9;

/// min over unit u of support(u) − u·q, clamped at 0 (see the module docs).
pub fn min_gap(support: impl Fn(&Vector6<f64>) -> f64, seed: u64) -> f64 {
    let q = Vector6::from_row_slice(&HOLD);
    let gap = |u: &Vector6<f64>| {
        let u = u.normalize();
        support(&u) - u.dot(&q)
    };
    let starts = starts(&gap, seed);
    // One short Nelder–Mead from each of the six best starts, then polish the two best.
    let mut refined: Vec<(f64, Vector6<f64>)> = starts
        .iter()
        .take(6)
        .map(|&(f0, u0)| descend(&gap, u0, f0, 0.2, 1))
        .collect();
    refined.sort_by(|a, b| a.0.total_cmp(&b.0));
    let best = refined
        .iter()
        .take(2)
        .map(|&(f, u)| descend(&gap, u, f, 0.05, 40).0)
        .fold(starts[0].0, f64::min);
    if best < MARGIN_FLOOR { 0.0 } else { best }
}

/// Nelder–Mead in a 5-D chart of the sphere around `u`, re-centred after each improvement
/// and shrunk after each failure, for at most `rounds` rounds.
fn descend(
    gap: &impl Fn(&Vector6<f64>) -> f64,
    u0: Vector6<f64>,
    f0: f64,
    scale0: f64,
    rounds: usize,
) -> (f64, Vector6<f64>) {
    let (mut u, mut f, mut scale) = (u0, f0, scale0);
    for _ in 0..rounds {
        let basis = tangent_basis(&u);
        let point = |z: &[f64; 5]| {
            let mut v = u;
            for (k, b) in basis.iter().enumerate() {
                v += b * z[k];
            }
            v
        };
        let (z, fz) = nelder_mead(&|z: &[f64; 5]| gap(&point(z)), scale, 150);
        if fz < f - 1e-15 {
            u = point(&z).normalize();
            f = fz;
        } else {
            scale *= 0.1;
            if scale < 1e-7 {
                break;
            }
        }
    }
    (f, u)
}

/// An orthonormal basis of the tangent space of the unit 6-vector `u`.
fn tangent_basis(u: &Vector6<f64>) -> [Vector6<f64>; 5] {
    let mut basis: Vec<Vector6<f64>> = Vec::with_capacity(5);
    for k in 0..6 {
        let mut v = Vector6::ith(k, 1.0);
        v -= u * u.dot(&v);
        for b in &basis {
            v -= b * b.dot(&v);
        }
        if v.norm() > 1e-6 && basis.len() < 5 {
            basis.push(v.normalize());
        }
    }
    [basis[0], basis[1], basis[2], basis[3], basis[4]]
}

/// Nelder–Mead (standard coefficients) from the origin with an initial simplex of edge `scale`.
fn nelder_mead(f: &impl Fn(&[f64; 5]) -> f64, scale: f64, iters: usize) -> ([f64; 5], f64) {
    type P = [f64; 5];
    let lin = |a: &P, b: &P, t: f64| -> P { std::array::from_fn(|k| a[k] + t * (b[k] - a[k])) };
    let mut simplex: Vec<(P, f64)> = (0..6)
        .map(|k| {
            let mut x = [0.0; 5];
            if k > 0 {
                x[k - 1] = scale;
            }
            (x, f(&x))
        })
        .collect();
    for _ in 0..iters {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        if (simplex[5].1 - simplex[0].1).abs() < 1e-12 {
            break;
        }
        let mut c = [0.0; 5];
        for s in &simplex[..5] {
            for (ck, sk) in c.iter_mut().zip(&s.0) {
                *ck += sk / 5.0;
            }
        }
        let worst = simplex[5];
        let xr = lin(&c, &worst.0, -1.0);
        let fr = f(&xr);
        if fr < simplex[0].1 {
            let xe = lin(&c, &worst.0, -2.0);
            let fe = f(&xe);
            simplex[5] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < simplex[4].1 {
            simplex[5] = (xr, fr);
        } else {
            let xc = lin(&c, &worst.0, 0.5);
            let fc = f(&xc);
            if fc < worst.1 {
                simplex[5] = (xc, fc);
            } else {
                let best = simplex[0].0;
                for s in simplex.iter_mut().skip(1) {
                    s.0 = lin(&best, &s.0, 0.5);
                    s.1 = f(&s.0);
                }
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    simplex[0]
}

/// Signed distance of the COM's vertical projection to the boundary of the contacts'
/// projected convex hull (> 0 inside); `None` with fewer than two distinct contacts.
pub fn polygon_margin(contacts: &[Contact], com: &Point3<f64>) -> Option<f64> {
    let hull = convex_hull_2d(contacts.iter().map(|c| [c.point.x, c.point.y]).collect());
    let p = [com.x, com.y];
    if hull.len() < 2 {
        return None;
    }
    let edge_distance = |a: [f64; 2], b: [f64; 2]| {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0);
        ((p[0] - a[0] - t * dx).powi(2) + (p[1] - a[1] - t * dy).powi(2)).sqrt()
    };
    let n = hull.len();
    let dist = (0..n)
        .map(|i| edge_distance(hull[i], hull[(i + 1) % n]))
        .fold(f64::INFINITY, f64::min);
    if n < 3 {
        return Some(-dist);
    }
    let inside = (0..n).all(|i| {
        let (a, b) = (hull[i], hull[(i + 1) % n]);
        (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= 0.0
    });
    Some(if inside { dist } else { -dist })
}

/// Andrew's monotone chain, counter-clockwise, without collinear points.
pub fn convex_hull_2d(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup_by(|a, b| (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9);
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 1e-15
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, SVD};
    use softjig_shared::config::SurfaceSampling;

    fn model(contacts: &[([f64; 3], [f64; 3])], com: [f64; 3], mu: f64, rho: f64) -> WrenchModel {
        WrenchModel {
            contacts: contacts
                .iter()
                .map(|(p, n)| Contact {
                    point: Point3::from(*p),
                    normal: Vector3::from(*n).normalize(),
                })
                .collect(),
            com: Point3::from(com),
            mu,
            rho,
        }
    }

    /// The exact distance from q to the boundary of Σᵢ conv{0, gᵢₖ}: every facet normal of a
    /// Minkowski sum is orthogonal to five independent edges of the summands, so the minimum
    /// of h(u) − u·q over all such normals is the distance.
    fn brute_force_margin(gens: &[Vec<Vector6<f64>>]) -> f64 {
        let mut edges: Vec<Vector6<f64>> = Vec::new();
        for g in gens {
            for (k, a) in g.iter().enumerate() {
                edges.push(*a);
                edges.push(g[(k + 1) % g.len()] - a);
            }
        }
        let support = |u: &Vector6<f64>| -> f64 {
            gens.iter()
                .map(|g| g.iter().map(|w| w.dot(u)).fold(0.0, f64::max))
                .sum()
        };
        let q = Vector6::from_row_slice(&HOLD);
        let mut best = f64::INFINITY;
        let n = edges.len();
        let mut idx = [0usize, 1, 2, 3, 4];
        loop {
            let m = DMatrix::from_fn(5, 6, |r, c| edges[idx[r]][c]);
            let svd = SVD::new(m.clone().transpose() * m, true, true);
            let s = svd.singular_values.clone();
            let (kmin, smin) =
                s.iter().enumerate().fold(
                    (0, f64::INFINITY),
                    |a, (k, v)| {
                        if *v < a.1 { (k, *v) } else { a }
                    },
                );
            let rank_ok = s.iter().filter(|v| **v > 1e-10).count() == 5 && smin < 1e-10;
            if rank_ok {
                let u = svd.v_t.unwrap().row(kmin).transpose();
                let u = Vector6::from_iterator(u.iter().copied()).normalize();
                for u in [u, -u] {
                    best = best.min(support(&u) - u.dot(&q));
                }
            }
            // next 5-combination
            let mut i = 4;
            loop {
                if idx[i] < n - 5 + i {
                    idx[i] += 1;
                    for j in i + 1..5 {
                        idx[j] = idx[j - 1] + 1;
                    }
                    break;
                }
                if i == 0 {
                    return best.max(0.0);
                }
                i -= 1;
            }
        }
    }

    fn pyramid_margin(gens: &[Vec<Vector6<f64>>]) -> f64 {
        min_gap(
            |u| {
                gens.iter()
                    .map(|g| g.iter().map(|w| w.dot(u)).fold(0.0, f64::max))
                    .sum()
            },
            7,
        )
    }

    /// A tripod: three contacts under the COM with tilted normals.
    fn tripod(mu: f64) -> WrenchModel {
        let s = 0.02;
        let cs: Vec<([f64; 3], [f64; 3])> = (0..3)
            .map(|k| {
                let th = std::f64::consts::TAU * k as f64 / 3.0;
                (
                    [s * th.cos(), s * th.sin(), 0.0],
                    [-0.3 * th.cos(), -0.3 * th.sin(), 1.0],
                )
            })
            .collect();
        model(&cs, [0.0, 0.0, 0.01], mu, 0.03)
    }

    #[test]
    fn margin_matches_brute_force_facets_on_pyramids() {
        for (mu, sides) in [(0.5, 3), (1.0, 4), (0.2, 4)] {
            let m = tripod(mu);
            let gens = m.pyramid(sides, 1.0);
            let exact = brute_force_margin(&gens);
            let ours = pyramid_margin(&gens);
            assert!(exact > 0.0);
            assert!(
                (ours - exact).abs() < 1e-6,
                "mu {mu} sides {sides}: {ours} vs {exact}"
            );
        }
    }

    /// What the multi-start Nelder–Mead guarantees on the contact sets the planner meets: on
    /// seats of every catalog part (five of each seat's contacts, one per face first;
    /// three-sided pyramids, so that the facet enumeration stays small), wherever the hold is
    /// inside the wrench set it is never below the exact margin (every direction it tries
    /// bounds it from above). It is a local search: on most seats it finds the minimum, on
    /// some it stops in another basin; its worst excess is printed and held under a fifth.
    #[test]
    fn margin_matches_brute_force_facets_on_catalog_seats() {
        use crate::seat::{self, Seatable};
        use softjig_model::jig::Jig;
        use softjig_model::part::Part;
        use softjig_shared::config::{CellConfig, PartCatalog};
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let cell = CellConfig::default();
        let catalog = PartCatalog::load_dir(&root.join("config/parts")).expect("config/parts");
        let jig = Jig::from_config(&cell, 1e-3);
        let (mut worst, mut checked) = (0.0f64, 0);
        for cfg in &catalog.parts {
            let part = Part::build(cfg, 2.0 * jig.ring_radius).expect("part");
            let seatable = Seatable::new(&part.mesh, part.com, 2e-3, 0.5e-3, SurfaceSampling::Mesh);
            let rotations = seat::orientations(&part.mesh, &jig, 2, 1, 0, 1, SurfaceSampling::Mesh);
            for r in &rotations {
                let s = seat::seat(&jig, None, r, &seatable, None);
                // Five contacts, one per face (normals 15° apart) before a second from any.
                let mut picked: Vec<Contact> = Vec::new();
                for round in 0..s.contacts.len() {
                    for c in &s.contacts {
                        let same = picked
                            .iter()
                            .filter(|p| p.normal.dot(&c.normal) > 15f64.to_radians().cos())
                            .count();
                        let taken = picked.iter().any(|p| p.point == c.point);
                        if same == round && !taken && picked.len() < 5 {
                            picked.push(Contact {
                                point: c.point,
                                normal: c.normal,
                            });
                        }
                    }
                }
                let contacts = picked;
                let m = WrenchModel {
                    contacts,
                    com: s.com,
                    mu: cell.jig.membrane_friction,
                    rho: part.radius_about_com(),
                };
                let gens = m.pyramid(3, 1.0);
                let (exact, ours) = (brute_force_margin(&gens), pyramid_margin(&gens));
                if exact > 0.0 {
                    assert!(ours >= exact - 1e-12, "{}: {ours} below {exact}", cfg.id);
                    if ours - exact > 1e-6 {
                        println!("part {}: exact {exact:.4}, found {ours:.4}", cfg.id);
                    }
                    worst = worst.max((ours - exact) / exact);
                    checked += 1;
                }
            }
        }
        println!(
            "{checked} catalog seats with a margin; worst excess {:.1} %",
            worst * 1e2
        );
        assert!(checked >= 20, "only {checked} seats had a margin");
        assert!(worst < 0.2, "worst excess {:.1} %", worst * 1e2);
    }

    #[test]
    fn exact_cone_margin_lies_between_inscribed_and_circumscribed_pyramids() {
        let m = tripod(0.8);
        let cone = m.margin();
        let sides = 32;
        let inner = pyramid_margin(&m.pyramid(sides, 1.0));
        let outer =
            pyramid_margin(&m.pyramid(sides, 1.0 / (std::f64::consts::PI / sides as f64).cos()));
        assert!(
            inner - 1e-6 <= cone && cone <= outer + 1e-6,
            "{inner} {cone} {outer}"
        );
    }

    #[test]
    fn cube_in_a_cube_corner_is_stable_with_the_analytic_polygon_margin() {
        // Cube of side s in the corner: its three lower faces on the cube axes, diagonal vertical.
        let s = 0.02;
        let rot =
            nalgebra::Rotation3::rotation_between(&Vector3::new(1.0, 1.0, 1.0), &Vector3::z())
                .unwrap();
        let mut contacts = Vec::new();
        for axis in 0..3 {
            for (a, b) in [(0.0, 0.0), (s, 0.0), (0.0, s), (s, s)] {
                let mut p = Vector3::zeros();
                p[(axis + 1) % 3] = a;
                p[(axis + 2) % 3] = b;
                contacts.push(Contact {
                    point: Point3::from(rot * p),
                    normal: rot * Vector3::ith(axis, 1.0),
                });
            }
        }
        let com = Point3::from(rot * Vector3::new(s, s, s) / 2.0);
        for mu in [0.0, 0.5, 1.97] {
            let m = WrenchModel {
                contacts: contacts.clone(),
                com,
                mu,
                rho: s,
            };
            let v = m.evaluate();
            assert_eq!(v.method, Method::Wrench, "mu {mu}");
            assert!(v.inside && v.margin > 0.0);
        }
        // Its projection is a regular hexagon of circumradius s√(2/3): inradius s/√2.
        let d = polygon_margin(&contacts, &com).unwrap();
        assert!((d - s / 2f64.sqrt()).abs() < 1e-9, "{d}");
        // Frictionless, W is a zonotope: check its margin against the facet enumeration.
        let m0 = WrenchModel {
            contacts,
            com,
            mu: 0.0,
            rho: s,
        };
        let gens: Vec<Vec<Vector6<f64>>> = m0
            .contacts
            .iter()
            .map(|c| vec![m0.wrench(c, &c.normal)])
            .collect();
        let exact = brute_force_margin(&gens);
        assert!(
            (m0.margin() - exact).abs() < 1e-6,
            "{} vs {exact}",
            m0.margin()
        );
    }

    #[test]
    fn tall_thin_part_on_a_small_support_is_not_stable() {
        // Three contacts 1 mm around the axis, COM 50 mm up and 3 mm off the axis.
        let cs: Vec<([f64; 3], [f64; 3])> = (0..3)
            .map(|k| {
                let th = std::f64::consts::TAU * k as f64 / 3.0;
                ([0.001 * th.cos(), 0.001 * th.sin(), 0.0], [0.0, 0.0, 1.0])
            })
            .collect();
        let m = model(&cs, [0.003, 0.0, 0.05], 1.97, 0.05);
        let v = m.evaluate();
        assert!(!v.inside);
        assert_eq!(v.method, Method::None);
    }

    #[test]
    fn margin_never_shrinks_as_friction_grows() {
        let mut last = 0.0;
        for mu in [0.1, 0.3, 0.6, 1.0, 1.97, 3.0] {
            let m = tripod(mu).margin();
            assert!(m + 1e-6 >= last, "mu {mu}: {m} < {last}");
            last = m;
        }
    }

    #[test]
    fn flat_wrench_set_gives_zero_margin_without_a_crash() {
        // Two contacts: no torque about the line through them can be resisted.
        let m = model(
            &[
                ([-0.01, 0.0, 0.0], [0.0, 0.0, 1.0]),
                ([0.01, 0.0, 0.0], [0.0, 0.0, 1.0]),
            ],
            [0.0, 0.0, 0.01],
            1.0,
            0.02,
        );
        assert_eq!(m.margin(), 0.0);
        let v = m.evaluate();
        assert_ne!(v.method, Method::Wrench);
        // One contact, and none.
        let one = model(
            &[([0.0, 0.0, 0.0], [0.0, 0.0, 1.0])],
            [0.0, 0.0, 0.01],
            1.0,
            0.02,
        );
        assert_eq!(one.margin(), 0.0);
        let none = model(&[], [0.0, 0.0, 0.0], 1.0, 0.02);
        assert_eq!(none.evaluate().method, Method::None);
    }

    #[test]
    fn containment_agrees_with_pyramid_lps_on_random_contact_sets() {
        let mut rng = Rng::new(42);
        let (mut inside, mut outside) = (0, 0);
        for _ in 0..60 {
            let n = 3 + rng.below(4);
            let cs: Vec<([f64; 3], [f64; 3])> = (0..n)
                .map(|_| {
                    let p = [
                        rng.normal() * 0.01,
                        rng.normal() * 0.01,
                        rng.normal() * 0.003,
                    ];
                    let nn = [rng.normal() * 0.5, rng.normal() * 0.5, 1.0];
                    (p, nn)
                })
                .collect();
            let m = model(
                &cs,
                [rng.normal() * 0.004, rng.normal() * 0.004, 0.01],
                0.2 + rng.uniform(),
                0.02,
            );
            let sides = 16;
            let inner = m.contains_hold_pyramid(sides, 1.0);
            let outer =
                m.contains_hold_pyramid(sides, 1.0 / (std::f64::consts::PI / sides as f64).cos());
            let cone = m.contains_hold();
            // Inscribed ⊂ cone ⊂ circumscribed.
            if inner {
                assert!(cone, "inscribed pyramid holds but the cone does not");
            }
            if cone {
                assert!(outer, "cone holds but the circumscribed pyramid does not");
            }
            if cone { inside += 1 } else { outside += 1 }
        }
        assert!(
            inside > 5 && outside > 5,
            "both outcomes exercised: {inside} / {outside}"
        );
    }
}
