//! One Gauss-Newton/SQP step: minimise the linearised, weighted tip error plus a
//! damping term on the change of shape,
//!
//!   min 1/2 sum_a |J_a d_a - e_a|^2 + lambda/2 |d - p|^2
//!
//! where p is a preferred step in the null space of J (zero, or the secondary
//! objective's step; see `rest`): as J p = 0, the free minimiser is the plain
//! Levenberg-Marquardt step plus p, whatever lambda.
//!
//! subject to the bending cones |(u, v)_i + d_i| <= theta_max_i, a box trust region
//! |d|_inf <= Delta, and linear rows a^T d <= b (cable travel and speed through the
//! cable Jacobian, clearance through the disk Jacobians).
//!
//! The unconstrained minimiser comes from a direct solve. If it satisfies every
//! constraint it is also the minimiser of the constrained convex problem, so it is
//! taken as is (shortened along itself if it leaves the trust region, which only
//! guards the linearisation); otherwise the whole program goes to `clarabel`,
//! which makes the limits exact.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector, SMatrix, SVector, Vector2};

use crate::shape::DOF;

/// One solved arm's share of the step.
pub(super) struct ArmBlock {
    /// J^T J + lambda I.
    pub hessian: SMatrix<f64, DOF, DOF>,
    /// J^T e + lambda p.
    pub gradient: SVector<f64, DOF>,
    /// p, the step the damping pulls towards.
    pub preferred: SVector<f64, DOF>,
    /// Per section: the bending vector now and its limit.
    pub cones: Vec<(Vector2<f64>, f64)>,
    /// Shape coordinates held at their value (planar mode: every v).
    pub fixed: Vec<usize>,
}

/// a^T d <= b over all solved arms' coordinates.
pub(super) struct Row {
    pub a: DVector<f64>,
    pub b: f64,
}

pub(super) struct Program {
    pub blocks: Vec<ArmBlock>,
    pub rows: Vec<Row>,
    pub trust_region: f64,
}

#[derive(Debug, Clone)]
pub(super) enum StepError {
    /// The constraints cannot all hold, even without moving.
    Infeasible,
    /// The solver gave up; its status, for the log.
    Solver(#[allow(dead_code)] String),
}

/// Feasibility slack for the direct step's check: the convex program's own tolerance.
const SLACK: f64 = 1e-12;

/// A step fitted to the trust region fills it to this share at least.
pub(super) const FILLED: f64 = 0.98;

impl Program {
    fn size(&self) -> usize {
        DOF * self.blocks.len()
    }

    /// The step, whether it took the convex program, and the extra damping a
    /// free step took to fit the trust region (0 when it fitted as it was).
    pub fn step(&self) -> Result<(DVector<f64>, bool, f64), StepError> {
        let direct = self.direct();
        // A free step longer than the trust region is the Levenberg-Marquardt
        // step that just fits it (more damping, turning it towards steepest
        // descent), not the Gauss-Newton step cut short: near a singular shape the
        // Gauss-Newton direction can lead far from the nearest solution.
        if direct.amax() > self.trust_region {
            let (fitted, extra) = self.fitted(&direct);
            if self.admits(&fitted) {
                return Ok((fitted, false, extra));
            }
            // A row binds: the constrained step gets the same damping, so the
            // step does not jump from the fitted one to the undamped one clipped
            // to the box the moment a limit comes into play.
            return self.with_damping(extra).constrained().map(|(d, convex)| (d, convex, extra));
        }
        if self.admits(&direct) {
            return Ok((direct, false, 0.0));
        }
        self.constrained().map(|(d, convex)| (d, convex, 0.0))
    }

    /// The step of the full program, by active set where only rows bind, else
    /// by the interior point.
    fn constrained(&self) -> Result<(DVector<f64>, bool), StepError> {
        if let Some(d) = self.active_set(&self.direct()) {
            return Ok((d, true));
        }
        self.convex().map(|d| (d, true))
    }

    /// The same program with `extra` damping in every block.
    fn with_damping(&self, extra: f64) -> Program {
        let blocks = self
            .blocks
            .iter()
            .map(|b| ArmBlock {
                hessian: b.hessian + SMatrix::<f64, DOF, DOF>::identity() * extra,
                gradient: b.gradient + b.preferred * extra,
                preferred: b.preferred,
                cones: b.cones.clone(),
                fixed: b.fixed.clone(),
            })
            .collect();
        let rows = self.rows.iter().map(|r| Row { a: r.a.clone(), b: r.b }).collect();
        Program { blocks, rows, trust_region: self.trust_region }
    }

    /// The damped step whose largest coordinate is the trust region (to `FILLED`),
    /// by bisection on the extra damping, and that damping; `free` is the
    /// undamped one, too long.
    fn fitted(&self, free: &DVector<f64>) -> (DVector<f64>, f64) {
        let trust = self.trust_region;
        // The scale of the Hessians bounds the damping that can be needed.
        let scale = self.blocks.iter().map(|b| b.hessian.diagonal().amax()).fold(1e-12, f64::max);
        let (mut low, mut high) = (0.0_f64, scale * 1e3);
        let longest = free.amax();
        let mut best = (free * (trust / longest), 0.0);
        for _ in 0..40 {
            let mu = if low == 0.0 { high * 1e-9 } else { (low * high).sqrt() };
            let d = self.damped(mu);
            let longest = d.amax();
            if longest > trust {
                low = mu;
            } else {
                best = (d, mu);
                high = mu;
                if longest >= FILLED * trust {
                    break;
                }
            }
        }
        best
    }

    /// Every block's preferred step, in one vector over all solved arms.
    pub fn preferred(&self) -> DVector<f64> {
        let mut out = DVector::zeros(self.size());
        for (k, block) in self.blocks.iter().enumerate() {
            out.fixed_rows_mut::<DOF>(DOF * k).copy_from(&block.preferred);
        }
        out
    }

    /// The unconstrained minimiser, arm by arm (the objective does not couple them).
    pub fn direct(&self) -> DVector<f64> {
        self.damped(0.0)
    }

    /// The unconstrained minimiser with `extra` damping added.
    fn damped(&self, extra: f64) -> DVector<f64> {
        let mut rhs = DVector::zeros(self.size());
        for (k, block) in self.blocks.iter().enumerate() {
            rhs.fixed_rows_mut::<DOF>(DOF * k).copy_from(&(block.gradient + block.preferred * extra));
        }
        self.solve_with(extra, &rhs)
    }

    /// (H + extra I)^-1 r, arm by arm, the fixed coordinates held at zero.
    pub fn solve_with(&self, extra: f64, rhs: &DVector<f64>) -> DVector<f64> {
        let mut step = DVector::zeros(self.size());
        for (k, block) in self.blocks.iter().enumerate() {
            let mut h = block.hessian + SMatrix::<f64, DOF, DOF>::identity() * extra;
            let mut g: SVector<f64, DOF> = rhs.fixed_rows::<DOF>(DOF * k).into_owned();
            for &i in &block.fixed {
                h.row_mut(i).fill(0.0);
                h.column_mut(i).fill(0.0);
                h[(i, i)] = 1.0;
                g[i] = 0.0;
            }
            // lambda > 0 keeps H positive definite; LU is the fallback should it not be.
            let d = h.cholesky().map(|c| c.solve(&g)).or_else(|| h.lu().solve(&g)).unwrap_or_else(SVector::zeros);
            step.fixed_rows_mut::<DOF>(DOF * k).copy_from(&d);
        }
        step
    }

    /// Whether `d` satisfies every constraint of the program.
    fn admits(&self, d: &DVector<f64>) -> bool {
        if d.amax() > self.trust_region {
            return false;
        }
        for (k, block) in self.blocks.iter().enumerate() {
            for (i, (uv, max)) in block.cones.iter().enumerate() {
                let moved = uv + Vector2::new(d[DOF * k + 2 * i], d[DOF * k + 2 * i + 1]);
                if moved.norm() > max + SLACK {
                    return false;
                }
            }
        }
        self.rows.iter().all(|r| r.a.dot(d) <= r.b + SLACK)
    }

    /// The full program through clarabel: A d + s = b with s in the cones.
    fn convex(&self) -> Result<DVector<f64>, StepError> {
        let n = self.size();
        // Solve in whitened coordinates d = M y, M = |c| L^-T with H = L L^T and
        // c = L^-1 g: the objective becomes 1/2 |y|^2 - (c/|c|)^T y, perfectly
        // conditioned and of unit size whatever the step, so the solver's
        // tolerances pin every direction of d alike, those held only by the
        // damping included.
        let mut m = DMatrix::zeros(n, n);
        let mut c = DVector::zeros(n);
        for (k, block) in self.blocks.iter().enumerate() {
            let Some(chol) = block.hessian.cholesky() else {
                return Err(StepError::Solver("objective not positive definite".into()));
            };
            let l = chol.l();
            let l_inv_t = l.transpose().try_inverse().ok_or_else(|| StepError::Solver("singular objective".into()))?;
            let ck = l.solve_lower_triangular(&block.gradient).unwrap_or_else(SVector::zeros);
            m.view_mut((DOF * k, DOF * k), (DOF, DOF)).copy_from(&l_inv_t);
            c.rows_mut(DOF * k, DOF).copy_from(&ck);
        }
        let size = c.norm();
        if size == 0.0 || !size.is_finite() {
            return Ok(DVector::zeros(n));
        }
        m *= size;
        let p = DMatrix::<f64>::identity(n, n);
        let q: Vec<f64> = c.iter().map(|v| -v / size).collect();
        let mut a_rows: Vec<DVector<f64>> = Vec::new();
        let mut b = Vec::new();
        let mut cones = Vec::new();

        let fixed: Vec<usize> =
            self.blocks.iter().enumerate().flat_map(|(k, bl)| bl.fixed.iter().map(move |i| DOF * k + i)).collect();
        for &i in &fixed {
            a_rows.push(DVector::from_fn(n, |j, _| if j == i { 1.0 } else { 0.0 }));
            b.push(0.0);
        }
        if !fixed.is_empty() {
            cones.push(SupportedConeT::ZeroConeT(fixed.len()));
        }

        let linear = 2 * n + self.rows.len();
        for i in 0..n {
            for sign in [1.0, -1.0] {
                a_rows.push(DVector::from_fn(n, |j, _| if j == i { sign } else { 0.0 }));
                b.push(self.trust_region);
            }
        }
        for row in &self.rows {
            a_rows.push(row.a.clone());
            b.push(row.b);
        }
        cones.push(SupportedConeT::NonnegativeConeT(linear));

        for (k, block) in self.blocks.iter().enumerate() {
            for (i, (uv, max)) in block.cones.iter().enumerate() {
                // s = (theta_max, u + du, v + dv) in the second-order cone.
                let (iu, iv) = (DOF * k + 2 * i, DOF * k + 2 * i + 1);
                a_rows.push(DVector::zeros(n));
                a_rows.push(DVector::from_fn(n, |j, _| if j == iu { -1.0 } else { 0.0 }));
                a_rows.push(DVector::from_fn(n, |j, _| if j == iv { -1.0 } else { 0.0 }));
                b.extend([*max, uv.x, uv.y]);
                cones.push(SupportedConeT::SecondOrderConeT(3));
            }
        }

        let a = DMatrix::from_fn(a_rows.len(), n, |i, j| a_rows[i][j]);
        let p_csc = csc(&p, true);
        let a_csc = csc(&(&a * &m), false);
        let settings = DefaultSettings {
            verbose: false,
            // The polish below makes the answer exact on the active set; the
            // interior point only has to find that set.
            tol_gap_abs: 1e-9,
            tol_gap_rel: 1e-9,
            tol_feas: 1e-9,
            // Whitened, the problem is already well scaled; and it is too small
            // for presolve to pay.
            equilibrate_enable: false,
            presolve_enable: false,
            ..DefaultSettings::default()
        };
        let mut solver = DefaultSolver::new(&p_csc, &q, &a_csc, &b, &cones, settings)
            .map_err(|e| StepError::Solver(format!("{e:?}")))?;
        solver.solve();
        let sol = &solver.solution;
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let x = &m * DVector::from_vec(sol.x.clone());
                let layout = Layout { zero: fixed.len(), linear };
                Ok(self.polish(&a, &b, layout, &sol.s, &sol.z).unwrap_or(x))
            }
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => Err(StepError::Infeasible),
            other => Err(StepError::Solver(format!("{other:?}"))),
        }
    }

    /// The interior-point answer is only as exact as its tolerance, and along
    /// directions held only by the damping that is loose. Its active set is right,
    /// though: solve the equality-constrained problem on that set exactly (the
    /// bending cones by their tangent plane) and keep it if it is feasible.
    fn polish(&self, a: &DMatrix<f64>, b: &[f64], layout: Layout, s: &[f64], z: &[f64]) -> Option<DVector<f64>> {
        let n = self.size();
        let mut rows: Vec<(DVector<f64>, f64)> = Vec::new();
        for i in 0..layout.zero + layout.linear {
            if i < layout.zero || z[i] > s[i] || s[i] <= 1e-9 * (1.0 + b[i].abs()) {
                rows.push((a.row(i).transpose(), b[i]));
            }
        }
        let mut offset = layout.zero + layout.linear;
        for (k, block) in self.blocks.iter().enumerate() {
            for (i, (uv, max)) in block.cones.iter().enumerate() {
                let at = Vector2::new(s[offset + 1], s[offset + 2]);
                if z[offset] > s[offset] - at.norm() && at.norm() > 0.0 {
                    let normal = at / at.norm();
                    let mut row = DVector::zeros(n);
                    row[DOF * k + 2 * i] = normal.x;
                    row[DOF * k + 2 * i + 1] = normal.y;
                    rows.push((row, max - normal.dot(uv)));
                }
                offset += 3;
            }
        }
        let (d, _) = self.equality_solve(&rows)?;
        self.admits_loosely(&d).then_some(d)
    }

    /// min 1/2 d^T H d - g^T d with each row a^T d = b held as an equality: the
    /// step and the rows' multipliers (from H d + A^T mu = g), by one KKT solve.
    fn equality_solve(&self, rows: &[(DVector<f64>, f64)]) -> Option<(DVector<f64>, DVector<f64>)> {
        let n = self.size();
        let m = rows.len();
        let mut kkt = DMatrix::zeros(n + m, n + m);
        let mut rhs = DVector::zeros(n + m);
        for (k, block) in self.blocks.iter().enumerate() {
            kkt.view_mut((DOF * k, DOF * k), (DOF, DOF)).copy_from(&block.hessian);
            rhs.rows_mut(DOF * k, DOF).copy_from(&block.gradient);
        }
        for (r, (row, value)) in rows.iter().enumerate() {
            kkt.view_mut((n + r, 0), (1, n)).copy_from(&row.transpose());
            kkt.view_mut((0, n + r), (n, 1)).copy_from(row);
            rhs[n + r] = *value;
        }
        let solution = kkt.lu().solve(&rhs)?;
        Some((solution.rows(0, n).into_owned(), solution.rows(n, m).into_owned()))
    }

    /// The program's exact answer when only linear rows bind and the bending
    /// cones do not: guess the binding rows from the free step, solve with them
    /// as equalities, drop a row whose multiplier is negative, add a row the
    /// answer crosses, and stop once the KKT conditions hold (then it is the
    /// convex program's own optimum). `None` when that does not settle, or a cone
    /// or the trust region is in play: the interior point decides then.
    fn active_set(&self, free: &DVector<f64>) -> Option<DVector<f64>> {
        let n = self.size();
        let cones_hold = |d: &DVector<f64>| {
            self.blocks.iter().enumerate().all(|(k, block)| {
                block.cones.iter().enumerate().all(|(i, (uv, max))| {
                    (uv + Vector2::new(d[DOF * k + 2 * i], d[DOF * k + 2 * i + 1])).norm() <= *max
                })
            })
        };
        if !cones_hold(free) {
            return None;
        }
        let fixed: Vec<(DVector<f64>, f64)> = self
            .blocks
            .iter()
            .enumerate()
            .flat_map(|(k, bl)| bl.fixed.iter().map(move |i| DOF * k + i))
            .map(|i| (DVector::from_fn(n, |j, _| if j == i { 1.0 } else { 0.0 }), 0.0))
            .collect();
        let excess = |d: &DVector<f64>, r: &Row| r.a.dot(d) - r.b;
        let mut active: Vec<usize> = (0..self.rows.len()).filter(|&i| excess(free, &self.rows[i]) > SLACK).collect();
        for _ in 0..2 * self.rows.len().max(1) {
            let mut equalities = fixed.clone();
            equalities.extend(active.iter().map(|&i| (self.rows[i].a.clone(), self.rows[i].b)));
            let (d, mu) = self.equality_solve(&equalities)?;
            let multipliers = mu.rows(fixed.len(), active.len());
            if let Some((worst, value)) = multipliers.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))
                && *value < -1e-12
            {
                active.remove(worst);
                continue;
            }
            let crossed = (0..self.rows.len())
                .filter(|i| !active.contains(i))
                .map(|i| (i, excess(&d, &self.rows[i])))
                .max_by(|a, b| a.1.total_cmp(&b.1));
            match crossed {
                Some((i, e)) if e > 1e-9 * (1.0 + self.rows[i].b.abs()) => active.push(i),
                _ => return (cones_hold(&d) && self.admits_loosely(&d)).then_some(d),
            }
        }
        None
    }

    /// `admits`, allowing the rounding of a solve and the tangent-plane cone.
    fn admits_loosely(&self, d: &DVector<f64>) -> bool {
        if !d.iter().all(|v| v.is_finite()) || d.amax() > self.trust_region * (1.0 + 1e-9) {
            return false;
        }
        for (k, block) in self.blocks.iter().enumerate() {
            for (i, (uv, max)) in block.cones.iter().enumerate() {
                let moved = uv + Vector2::new(d[DOF * k + 2 * i], d[DOF * k + 2 * i + 1]);
                if moved.norm() > max * (1.0 + 1e-6) {
                    return false;
                }
            }
            for &i in &block.fixed {
                if d[DOF * k + i].abs() > 1e-12 {
                    return false;
                }
            }
        }
        self.rows.iter().all(|r| r.a.dot(d) <= r.b + 1e-9 * (1.0 + r.b.abs()))
    }
}

/// Where each kind of row sits in the program's A: zero cone, then nonnegative, then cones.
#[derive(Clone, Copy)]
struct Layout {
    zero: usize,
    linear: usize,
}

/// A dense matrix in compressed sparse columns, exact zeros left out; the upper
/// triangle only for the objective.
fn csc(m: &DMatrix<f64>, upper: bool) -> CscMatrix<f64> {
    let mut colptr = vec![0];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for j in 0..m.ncols() {
        let last = if upper { j + 1 } else { m.nrows() };
        for i in 0..last {
            if m[(i, j)] != 0.0 {
                rowval.push(i);
                nzval.push(m[(i, j)]);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(m.nrows(), m.ncols(), colptr, rowval, nzval)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn block(seed: f64) -> ArmBlock {
        let j = SMatrix::<f64, 6, 6>::from_fn(|r, c| ((r * 7 + c * 3) as f64 * seed).sin() * 100.0);
        let e = SVector::<f64, 6>::from_fn(|r, _| (r as f64 + seed).cos());
        ArmBlock {
            hessian: j.transpose() * j + SMatrix::identity() * 1.0,
            gradient: j.transpose() * e,
            preferred: SVector::zeros(),
            cones: vec![(Vector2::new(0.1, 0.0), 1.5); 3],
            fixed: vec![],
        }
    }

    #[test]
    fn direct_and_convex_agree_when_nothing_binds() {
        let program = Program { blocks: vec![block(0.3)], rows: vec![], trust_region: 10.0 };
        let direct = program.direct();
        assert!(program.admits(&direct));
        let convex = program.convex().expect("solved");
        // The same problem, so the same answer, to the solver's precision.
        assert_relative_eq!(direct, convex, epsilon = 1e-8 * direct.amax());
    }

    #[test]
    fn convex_program_holds_a_binding_row_exactly() {
        let mut program = Program { blocks: vec![block(0.3)], rows: vec![], trust_region: 10.0 };
        let free = program.direct();
        // Allow a^T d only half of what the free step takes.
        let a = DVector::from_fn(6, |i, _| 1.0 + i as f64);
        let limit = 0.5 * a.dot(&free);
        program.rows.push(Row { a: a.clone(), b: limit });
        let (step, used_qp, _) = program.step().expect("solved");
        assert!(used_qp);
        // One active row has the closed form d = d* - H^-1 a (a^T d* - b) / (a^T H^-1 a).
        let h = DMatrix::from_fn(6, 6, |i, j| program.blocks[0].hessian[(i, j)]);
        let h_inv_a = h.clone().cholesky().expect("positive definite").solve(&a);
        let expected = &free - &h_inv_a * ((a.dot(&free) - limit) / a.dot(&h_inv_a));
        assert_relative_eq!(a.dot(&step), limit, epsilon = 1e-9 * limit.abs().max(1.0));
        assert_relative_eq!(step, expected, epsilon = 1e-7 * expected.amax().max(1e-3));
    }

    #[test]
    fn active_set_and_interior_point_give_the_same_answer() {
        for seed in [0.3, 0.7, 1.1, 1.9] {
            let mut program =
                Program { blocks: vec![block(seed), block(seed + 0.05)], rows: vec![], trust_region: 10.0 };
            let free = program.direct();
            // Rows that cut the free step at different depths; some bind, some do not.
            for (k, depth) in [0.2, 0.6, 1.4, 0.9].into_iter().enumerate() {
                let a = DVector::from_fn(12, |i, _| ((i * 5 + k * 3) as f64 * seed).cos());
                let b = depth * a.dot(&free);
                program.rows.push(Row { a: a * b.signum(), b: b.abs() });
            }
            let by_active_set = program.active_set(&free).expect("settles");
            let by_interior_point = program.convex().expect("solved");
            assert_relative_eq!(by_active_set, by_interior_point, epsilon = 1e-8 * by_active_set.amax());
        }
    }

    /// Issue 13, item 4: as a row comes into play, the step goes on from the
    /// fitted (damped) step, not from the undamped one clipped to the box.
    #[test]
    fn a_row_that_just_binds_leaves_the_fitted_step_almost_as_it_was() {
        let free = Program { blocks: vec![block(0.3)], rows: vec![], trust_region: 10.0 }.direct();
        let trust = 0.3 * free.amax();
        let program = Program { blocks: vec![block(0.3)], rows: vec![], trust_region: trust };
        let (fitted, convex, _) = program.step().expect("solved");
        assert!(!convex && fitted.amax() <= trust);
        // A row that the fitted step crosses by a millionth of its length.
        let a = DVector::from_fn(6, |i, _| 1.0 + i as f64);
        let limit = a.dot(&fitted) - 1e-6 * a.norm() * fitted.norm();
        let bound =
            Program { blocks: vec![block(0.3)], rows: vec![Row { a: a.clone(), b: limit }], trust_region: trust };
        let (step, convex, _) = bound.step().expect("solved");
        assert!(convex);
        assert!(a.dot(&step) <= limit + 1e-9);
        // Continuity: the step moves by about as much as the row asked, not by
        // the distance to the clipped Gauss-Newton step.
        let clipped = &free * (trust / free.amax());
        assert!((&step - &fitted).norm() < 1e-4 * fitted.norm(), "moved {}", (&step - &fitted).norm());
        assert!(
            (&clipped - &fitted).norm() > 1e-2 * fitted.norm(),
            "the test needs a fitted step unlike the clipped one"
        );
    }

    #[test]
    fn convex_program_holds_the_bending_cone() {
        let mut b = block(0.7);
        b.cones[1] = (Vector2::new(0.0, 0.0), 1e-3);
        let program = Program { blocks: vec![b], rows: vec![], trust_region: 10.0 };
        let (step, _, _) = program.step().expect("solved");
        assert!(Vector2::new(step[2], step[3]).norm() <= 1e-3 + 1e-8);
    }

    #[test]
    fn fixed_coordinates_do_not_move_in_either_solve() {
        let mut b = block(0.5);
        b.fixed = vec![1, 3, 5];
        let program = Program { blocks: vec![b], rows: vec![], trust_region: 10.0 };
        let direct = program.direct();
        let convex = program.convex().expect("solved");
        for i in [1, 3, 5] {
            assert_eq!(direct[i], 0.0);
            assert!(convex[i].abs() < 1e-9);
        }
        assert_relative_eq!(direct, convex, epsilon = 1e-8 * direct.amax());
    }
}

#[cfg(test)]
mod preferred {
    use super::*;
    use approx::assert_relative_eq;

    /// A task of five rows (the sixth zero, as in axis mode) and a preferred
    /// step in its null space: the free step is the plain one plus p, so the
    /// linearised task error J d - e is exactly the plain step's, at any
    /// damping and on the trust region's fitted step too.
    #[test]
    fn a_null_space_preference_changes_nothing_the_task_sees() {
        let mut j = SMatrix::<f64, 6, 6>::from_fn(|r, c| ((r * 5 + c * 2) as f64 * 0.9).sin() * 80.0);
        j.row_mut(5).fill(0.0);
        let e = SVector::<f64, 6>::from_fn(|r, _| if r < 5 { (r as f64 * 1.3).cos() } else { 0.0 });
        // The null vector of the five rows: the last right singular vector.
        let svd = j.svd(false, true);
        let v_t = svd.v_t.expect("asked for");
        let k = (0..6).min_by(|&a, &b| svd.singular_values[a].total_cmp(&svd.singular_values[b])).expect("six");
        let null = v_t.row(k).transpose();
        assert!((j * null).norm() < 1e-12 * j.norm());
        for damping in [1e-6, 1e-2, 10.0] {
            for trust in [10.0, 0.004] {
                // As the solver caps it: a quarter of the trust region at most.
                let p = null * 0.01_f64.min(0.25 * trust);
                let program = |preferred: SVector<f64, 6>| Program {
                    blocks: vec![ArmBlock {
                        hessian: j.transpose() * j + SMatrix::identity() * damping,
                        gradient: j.transpose() * e + preferred * damping,
                        preferred,
                        cones: vec![(Vector2::new(0.1, 0.0), 1.5); 3],
                        fixed: vec![],
                    }],
                    rows: vec![],
                    trust_region: trust,
                };
                let (plain, _, _) = program(SVector::zeros()).step().expect("solved");
                let (with, _, _) = program(p).step().expect("solved");
                let jm = DMatrix::from_fn(6, 6, |r, c| j[(r, c)]);
                let seen = |d: &DVector<f64>| &jm * d;
                if trust == 10.0 {
                    // Free: d = d_LM + p exactly (to the rounding of a Hessian
                    // whose condition is |J|^2 / lambda, up to 1e10 here).
                    let expected = plain.clone() + DVector::from_column_slice(p.as_slice());
                    assert_relative_eq!(with.clone(), expected, epsilon = 1e-4 * p.amax());
                }
                let scale = seen(&plain).norm().max(1e-9);
                let moved = (seen(&with) - seen(&plain)).norm() / scale;
                assert!(with.amax() <= trust * (1.0 + 1e-9));
                // Fitted to the trust region, the two steps take their own extra
                // damping, each within 2 % of filling it: the task sees about the same.
                assert!(moved <= 0.05, "damping {damping}, trust {trust}: the task sees {moved} of it changed");
            }
        }
    }
}
