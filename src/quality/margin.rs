//! Exact force-closure tests with Coulomb friction cones, as second-order cone programmes
//! solved by Clarabel: the margin s*, the minimum friction coefficient μ*, and the independent
//! simplex check of Boyd & Wegbreit used to confirm verdicts in tests.
//!
//! Margin programme (n contacts, forces fᵢ, unit inward normals nᵢ, tangents t1ᵢ, t2ᵢ):
//!
//! ```text
//! maximise s  subject to  G f = 0,  Σᵢ nᵢ·fᵢ = n,  ‖(t1ᵢ·fᵢ, t2ᵢ·fᵢ)‖ ≤ μ nᵢ·fᵢ − s  ∀i
//! ```
//!
//! The normalisation makes the mean normal force 1 N, so s is in newtons per newton of normal
//! force and has the closed form s* = μ − tan θ for three contacts 120° apart at latitude θ on a
//! sphere (each carries normal force 1 and tangential force tan θ). It also bounds the
//! programme: summing the cone constraints gives n s ≤ μ Σ nᵢ·fᵢ = μ n, so s* ≤ μ; in
//! particular s* ≤ 0 at μ = 0 (the margin measures friction slack, so a frictionless
//! force-closure grasp has s* = 0, not > 0). When no equilibrium with positive total normal force
//! exists at all (e.g. a single contact) the programme is infeasible and s* = −∞.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector, Vector3, Vector6};

use super::ContactSet;
use super::grasp_matrix::grasp_matrix;
use crate::error::{ErrorKind, HoldfastError, Result};

/// s* above this (N/N) counts as strictly inside the friction cones (the solver's accuracy is
/// about 1e-8).
pub const MARGIN_TOLERANCE: f64 = 1e-7;

/// The largest friction coefficient μ* is searched up to; beyond it μ* is reported as infinite.
pub const MAX_FRICTION_SEARCHED: f64 = 1e3;

/// Relative bracket width (μ_hi − μ_lo)/μ_hi at which the μ* search stops (dimensionless).
/// Finer would chase solver noise: s* is accurate to about 1e-9, which blurs the verdict by
/// 1e-8 relative in μ or more (more where s* is flat), and the threshold MARGIN_TOLERANCE itself
/// moves μ* by about 1e-7 from where s* crosses 0.
const FRICTION_TOLERANCE: f64 = 1e-7;

fn solver_settings() -> DefaultSettings<f64> {
    // The programmes are small and already well scaled (entries of G and the normalisation are
    // O(1)), so equilibration and presolve only cost time (about a third of a solve). Presolve
    // off also keeps the data-updating path of the reused margin solvers available.
    DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .presolve_enable(false)
        .equilibrate_enable(false)
        // The KKT systems are tiny (≤ 40 rows) and regularised; refinement costs about a
        // quarter of each solve's instructions and changes s* by < 1e-12 on the benchmarks.
        .iterative_refinement_enable(false)
        .build()
        .expect("constant Clarabel settings are valid")
}

/// Appends the rows of G (6 × 3n) as triplets at row offset `row0`, scaled by `sign`.
fn push_grasp_rows(
    set: &ContactSet,
    row0: usize,
    triplets: &mut (Vec<usize>, Vec<usize>, Vec<f64>),
) {
    for (i, p) in set.points.iter().enumerate() {
        let r = set.scaling.scaled_arm(p);
        let cross = r.cross_matrix();
        for a in 0..3 {
            push(triplets, row0 + a, 3 * i + a, 1.0);
            for c in 0..3 {
                if cross[(a, c)] != 0.0 {
                    push(triplets, row0 + 3 + a, 3 * i + c, cross[(a, c)]);
                }
            }
        }
    }
}

fn push(triplets: &mut (Vec<usize>, Vec<usize>, Vec<f64>), row: usize, col: usize, value: f64) {
    triplets.0.push(row);
    triplets.1.push(col);
    triplets.2.push(value);
}

/// Appends, per contact, the three rows whose slack is `(μ nᵢ·fᵢ − s, t1ᵢ·fᵢ, t2ᵢ·fᵢ)` (Clarabel's
/// `s = b − A x` with b = 0); `margin_column` is the column of s, if the programme has one.
fn push_cone_rows(
    set: &ContactSet,
    mu: f64,
    row0: usize,
    margin_column: Option<usize>,
    triplets: &mut (Vec<usize>, Vec<usize>, Vec<f64>),
) -> Vec<SupportedConeT<f64>> {
    let mut cones = Vec::with_capacity(set.len());
    for (i, (n, (t1, t2))) in set.normals.iter().zip(&set.frames).enumerate() {
        let row = row0 + 3 * i;
        for a in 0..3 {
            push(triplets, row, 3 * i + a, -mu * n[a]);
            push(triplets, row + 1, 3 * i + a, -t1[a]);
            push(triplets, row + 2, 3 * i + a, -t2[a]);
        }
        if let Some(col) = margin_column {
            push(triplets, row, col, 1.0);
        }
        cones.push(SupportedConeT::SecondOrderConeT(3));
    }
    cones
}

fn solve(
    n_vars: usize,
    q: &[f64],
    rows: usize,
    triplets: (Vec<usize>, Vec<usize>, Vec<f64>),
    b: &[f64],
    cones: &[SupportedConeT<f64>],
) -> Result<(SolverStatus, Vec<f64>)> {
    let p = CscMatrix::zeros((n_vars, n_vars));
    let a = CscMatrix::new_from_triplets(rows, n_vars, triplets.0, triplets.1, triplets.2);
    let mut solver = DefaultSolver::new(&p, q, &a, b, cones, solver_settings()).map_err(|e| {
        HoldfastError::new(
            ErrorKind::InvalidArgument,
            format!("cannot set up the cone programme: {e}"),
        )
    })?;
    solver.solve();
    let solution = &solver.solution;
    Ok((solution.status, solution.x.clone()))
}

/// The balanced force sets of a contact set: every f with G f = 0 and Σ nᵢ·fᵢ = n is
/// `particular + null_space · z`; `None` when no f satisfies both.
struct BalancedForces {
    particular: DVector<f64>,
    null_space: DMatrix<f64>,
}

/// E = [G; nᵀ] (7 × 3n): the grasp matrix over the normalisation row Σ nᵢ·fᵢ.
fn balance_matrix(set: &ContactSet) -> DMatrix<f64> {
    let dim = 3 * set.len();
    let mut e = DMatrix::zeros(7, dim);
    e.view_mut((0, 0), (6, dim))
        .copy_from(&grasp_matrix(&set.points, &set.scaling));
    for (i, normal) in set.normals.iter().enumerate() {
        e.fixed_view_mut::<1, 3>(6, 3 * i)
            .copy_from(&normal.transpose());
    }
    e
}

/// Eigenvalues of E Eᵀ below this fraction of the largest count as zero (E = [G; nᵀ]).
const NULL_SPACE_RELATIVE_TOLERANCE: f64 = 1e-12;

/// The minimum-norm f with E f = b (E = [G; nᵀ], b = (0, n)) and an orthonormal basis of
/// E's null space. Works on the 7 × 7 matrix E Eᵀ rather than the 3n × 3n EᵀE: its eigenvectors
/// uⱼ give the orthonormal row-space basis wⱼ = Eᵀuⱼ / √λⱼ, and the null space is completed by
/// pivoted Gram–Schmidt on the unit vectors (each step takes the one with the largest remainder,
/// at least 1/√(3n) in norm, so the basis is well conditioned even for degenerate sets).
fn balanced_forces(set: &ContactSet) -> Option<BalancedForces> {
    let n = set.len();
    let dim = 3 * n;
    let e = balance_matrix(set);
    let mut b = DVector::zeros(7);
    b[6] = n as f64;
    let eigen = (&e * e.transpose()).symmetric_eigen();
    let threshold = NULL_SPACE_RELATIVE_TOLERANCE * eigen.eigenvalues.max().max(f64::MIN_POSITIVE);
    let mut particular = DVector::zeros(dim);
    let mut orthonormal: Vec<DVector<f64>> = Vec::with_capacity(dim);
    for (j, &lambda) in eigen.eigenvalues.iter().enumerate() {
        if lambda > threshold {
            let u = eigen.eigenvectors.column(j);
            let w = e.tr_mul(&u) / lambda.sqrt();
            particular += &w * (u.dot(&b) / lambda.sqrt());
            orthonormal.push(w);
        }
    }
    let residual = (&e * &particular - &b).norm();
    if residual > 1e-9 * n as f64 {
        return None;
    }
    let rank = orthonormal.len();
    let mut remainders: Vec<DVector<f64>> = (0..dim)
        .map(|k| {
            let mut unit = DVector::zeros(dim);
            unit[k] = 1.0;
            for w in &orthonormal {
                unit.axpy(-w[k], w, 1.0);
            }
            unit
        })
        .collect();
    for _ in rank..dim {
        let (best, _) = remainders
            .iter()
            .enumerate()
            .map(|(k, r)| (k, r.norm_squared()))
            .fold(
                (0, -1.0),
                |acc, item| if item.1 > acc.1 { item } else { acc },
            );
        let mut v = remainders[best].clone();
        // Second orthogonalisation pass keeps the basis orthonormal to rounding.
        for w in &orthonormal {
            let c = w.dot(&v);
            v.axpy(-c, w, 1.0);
        }
        v.normalize_mut();
        for r in remainders.iter_mut() {
            let c = v.dot(r);
            r.axpy(-c, &v, 1.0);
        }
        orthonormal.push(v);
    }
    let null_space = if rank == dim {
        DMatrix::zeros(dim, 0)
    } else {
        DMatrix::from_columns(&orthonormal[rank..])
    };
    Some(BalancedForces {
        particular,
        null_space,
    })
}

/// The force-closure margin s* (N per N of mean normal force) of a validated contact set at
/// friction coefficient `mu`; −∞ when no equilibrium with positive normal force exists.
///
/// The equalities are eliminated first (f = f₀ + N z over the null space of [G; nᵀ]), which
/// leaves Clarabel only the cone constraints on (z, s): a smaller KKT system, about twice as
/// fast as handing it the equalities. The constraint matrix is stored dense, so its sparsity
/// pattern depends only on (contacts, null-space dimension) and one solver per pattern and thread
/// is kept and updated in place ([`with_margin_solver`]): this skips Clarabel's set-up (symbolic
/// factorisation, allocations), about a sixth of a solve, in optimiser loops and μ* searches.
pub(crate) fn margin_of(set: &ContactSet, mu: f64) -> Result<f64> {
    Ok(margin_programme(set, mu, Read::Margin)?.map_or(f64::NEG_INFINITY, |o| o.margin))
}

/// The margin programme's optimum: s* and the forces that reach it (3n entries, contact i's
/// force at 3i..3i+3, mean normal force 1 N); `None` when no equilibrium with positive total
/// normal force exists (s* = −∞).
pub(crate) fn margin_forces(set: &ContactSet, mu: f64) -> Result<Option<(f64, DVector<f64>)>> {
    Ok(margin_programme(set, mu, Read::Forces)?
        .map(|o| (o.margin, o.forces.expect("forces were asked for"))))
}

/// s*, the forces stacked and the further equalities' unknowns at the optimum.
pub(crate) type ConstrainedOptimum = (f64, DVector<f64>, Vec<f64>);

/// The margin programme's optimum with further equalities on the forces and on extra
/// unknowns ([`super::ForceEqualities`]); `None` when no balanced forces in the cones' span
/// satisfy them (or the solver does not converge). Also gives the unknowns' values.
pub(crate) fn margin_forces_with_equalities(
    set: &ContactSet,
    mu: f64,
    equalities: &super::ForceEqualities,
) -> Result<Option<ConstrainedOptimum>> {
    Ok(
        margin_programme_with_rows(set, mu, Read::Forces, Some(equalities))?.map(|o| {
            (
                o.margin,
                o.forces.expect("forces were asked for"),
                o.unknowns,
            )
        }),
    )
}

/// s* and its gradient with respect to every contact's point (m⁻¹: N/N per m) and unit
/// normal (N/N per unit of normal, tangent to the unit sphere), from the optimal dual
/// variables, with no finite differences. By the envelope theorem, ds*/dθ = ∂L/∂θ at the
/// optimum of the Lagrangian
///
/// ```text
/// L = s + Σᵢ yᵢ·(μ nᵢ·fᵢ − s, t1ᵢ·fᵢ, t2ᵢ·fᵢ) + π·(E f − b),   E = [G; nᵀ], b = (0, n)
/// ```
///
/// with yᵢ the cone duals (Clarabel's z) and π from stationarity in f: Dᵀy + Eᵀπ = 0. So
/// ∂s*/∂pᵢ = (fᵢ × π_τ)/L (G's torque rows) and, as the tangents turn with the normal
/// (δtₖ = −(tₖ·δn) n; turning them about n changes nothing), ∂s*/∂nᵢ = (μ yᵢ₀ + π₇) fᵢ −
/// (nᵢ·fᵢ)(yᵢ₁ t1ᵢ + yᵢ₂ t2ᵢ), projected onto the tangent plane of nᵢ. Where the optimum is not
/// unique this is one subgradient. `None` when s* = −∞, and a zero gradient when the solver
/// stalled (s* is then only a certified lower bound).
pub(crate) fn margin_gradient(set: &ContactSet, mu: f64) -> Result<Option<MarginGradient>> {
    let Some(optimum) = margin_programme(set, mu, Read::ForcesAndDuals)? else {
        return Ok(None);
    };
    let n = set.len();
    let mut gradient = MarginGradient {
        margin: optimum.margin,
        points: vec![Vector3::zeros(); n],
        normals: vec![Vector3::zeros(); n],
    };
    let (Some(forces), Some(duals)) = (optimum.forces, optimum.cone_duals) else {
        return Ok(Some(gradient));
    };
    // c = Dᵀ y: each contact's cone rows (μ nᵢ, t1ᵢ, t2ᵢ) weighted by its duals.
    let mut c = DVector::zeros(3 * n);
    for (i, (normal, (t1, t2))) in set.normals.iter().zip(&set.frames).enumerate() {
        let y = &duals[3 * i..3 * i + 3];
        c.fixed_rows_mut::<3>(3 * i)
            .copy_from(&(normal * (mu * y[0]) + t1 * y[1] + t2 * y[2]));
    }
    let e = balance_matrix(set);
    // Eᵀπ = −c in least squares (E may lose rank on degenerate sets; any solution is a
    // subgradient there).
    let pi = -e
        .transpose()
        .svd(true, true)
        .solve(&c, 1e-12)
        .map_err(|m| HoldfastError::new(ErrorKind::InvalidArgument, m.to_string()))?;
    let torque_multiplier = Vector3::new(pi[3], pi[4], pi[5]);
    let inv_l = 1.0 / set.scaling.characteristic_length;
    for (i, (normal, (t1, t2))) in set.normals.iter().zip(&set.frames).enumerate() {
        let f = Vector3::new(forces[3 * i], forces[3 * i + 1], forces[3 * i + 2]);
        let y = &duals[3 * i..3 * i + 3];
        gradient.points[i] = f.cross(&torque_multiplier) * inv_l;
        let tangential_dual = t1 * y[1] + t2 * y[2];
        let along_normal = f * (mu * y[0] + pi[6]) - tangential_dual * normal.dot(&f);
        gradient.normals[i] = along_normal - normal * normal.dot(&along_normal);
    }
    Ok(Some(gradient))
}

/// s* with its gradient (see [`margin_gradient`]).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct MarginGradient {
    /// s* (N per N of mean normal force).
    pub(crate) margin: f64,
    /// ∂s*/∂pᵢ (1/m).
    pub(crate) points: Vec<Vector3<f64>>,
    /// ∂s*/∂nᵢ, tangent to the unit sphere at nᵢ.
    pub(crate) normals: Vec<Vector3<f64>>,
}

/// What [`margin_programme`] reads from its optimum besides s*.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Read {
    Margin,
    Forces,
    ForcesAndDuals,
}

/// The optimum of the margin programme.
struct MarginOptimum {
    margin: f64,
    forces: Option<DVector<f64>>,
    /// The cone duals y (3n, Clarabel's z) when asked for and the solver converged.
    cone_duals: Option<Vec<f64>>,
    /// The further equalities' extra unknowns x (empty without them).
    unknowns: Vec<f64>,
}

/// From this many contacts on, the margin programme keeps its equalities
/// ([`margin_programme_with_equalities`]) instead of eliminating them: the null-space form's
/// constraint matrix is dense (3n × (3n − 7)), so its KKT factorisation grows as n³ (16
/// contacts 2.2 ms, 64 contacts 121 ms), while the sparse form's grows about linearly (the
/// seven equality rows are its only dense part).
pub(crate) const SPARSE_MARGIN_MIN_CONTACTS: usize = 8;

/// s* and what `read` asks for at the optimum (see [`margin_of`]).
fn margin_programme(set: &ContactSet, mu: f64, read: Read) -> Result<Option<MarginOptimum>> {
    if set.len() >= SPARSE_MARGIN_MIN_CONTACTS {
        margin_programme_with_equalities(set, mu, read)
    } else {
        margin_programme_null_space(set, mu, read)
    }
}

/// The margin programme over (f, s) with its equalities E f = b (E = [G; nᵀ], b = (0, n)) as
/// a zero cone: sparse, for large contact sets (see [`SPARSE_MARGIN_MIN_CONTACTS`]). The same
/// optimum, forces and cone duals as [`margin_programme_null_space`].
fn margin_programme_with_equalities(
    set: &ContactSet,
    mu: f64,
    read: Read,
) -> Result<Option<MarginOptimum>> {
    margin_programme_with_rows(set, mu, read, None)
}

/// [`margin_programme_with_equalities`] with further equalities `forces · f + unknowns · x =
/// rhs` when given (f: 3n columns, mean normal force 1 N; x: extra unknowns, each free or
/// ≥ 0). Variables are (f, s, x); the sign conditions on x are a nonnegative cone after the
/// friction cones.
fn margin_programme_with_rows(
    set: &ContactSet,
    mu: f64,
    read: Read,
    extra: Option<&super::ForceEqualities>,
) -> Result<Option<MarginOptimum>> {
    let n = set.len();
    let forces_len = 3 * n;
    let unknowns_len = extra.map_or(0, |e| e.unknowns.ncols());
    let vars = forces_len + 1 + unknowns_len;
    let mut triplets = (Vec::new(), Vec::new(), Vec::new());
    push_grasp_rows(set, 0, &mut triplets);
    for (i, normal) in set.normals.iter().enumerate() {
        for a in 0..3 {
            push(&mut triplets, 6, 3 * i + a, normal[a]);
        }
    }
    let extra_rows = extra.map_or(0, |e| e.rhs.len());
    if let Some(e) = extra {
        for r in 0..extra_rows {
            for c in 0..forces_len {
                if e.forces[(r, c)] != 0.0 {
                    push(&mut triplets, 7 + r, c, e.forces[(r, c)]);
                }
            }
            for c in 0..unknowns_len {
                if e.unknowns[(r, c)] != 0.0 {
                    push(&mut triplets, 7 + r, forces_len + 1 + c, e.unknowns[(r, c)]);
                }
            }
        }
    }
    let equalities = 7 + extra_rows;
    let mut cones = vec![SupportedConeT::ZeroConeT(equalities)];
    cones.extend(push_cone_rows(
        set,
        mu,
        equalities,
        Some(forces_len),
        &mut triplets,
    ));
    let mut rows = equalities + forces_len;
    // x_j ≥ 0 as the slack b − A x = x_j of a row −e_j.
    let nonnegative: Vec<usize> = extra.map_or(Vec::new(), |e| {
        (0..unknowns_len).filter(|&j| e.nonnegative[j]).collect()
    });
    for (r, &j) in nonnegative.iter().enumerate() {
        push(&mut triplets, rows + r, forces_len + 1 + j, -1.0);
    }
    if !nonnegative.is_empty() {
        cones.push(SupportedConeT::NonnegativeConeT(nonnegative.len()));
    }
    rows += nonnegative.len();
    let mut b = vec![0.0; rows];
    b[6] = n as f64;
    if let Some(e) = extra {
        b[7..equalities].copy_from_slice(&e.rhs);
    }
    let mut q = vec![0.0; vars];
    q[forces_len] = -1.0;
    let p = CscMatrix::zeros((vars, vars));
    let a = CscMatrix::new_from_triplets(rows, vars, triplets.0, triplets.1, triplets.2);
    let mut solver =
        DefaultSolver::new(&p, &q, &a, &b, &cones, solver_settings()).map_err(|e| {
            HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!("cannot set up the cone programme: {e}"),
            )
        })?;
    solver.solve();
    #[cfg(test)]
    tests::SOLVES.with(|count| count.set(count.get() + 1));
    let solution = &solver.solution;
    let forces = DVector::from_column_slice(&solution.x[..forces_len]);
    match solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(Some(MarginOptimum {
            margin: solution.x[forces_len],
            forces: (read != Read::Margin).then_some(forces),
            cone_duals: (read == Read::ForcesAndDuals)
                .then(|| solution.z[equalities..equalities + forces_len].to_vec()),
            unknowns: solution.x[forces_len + 1..].to_vec(),
        })),
        // With the equalities solvable the programme is feasible (s unbounded below), so
        // infeasibility means no balanced forces with positive normal force exist.
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => Ok(None),
        // A stall's certificate covers the grasp's equalities only.
        _ if extra.is_some() => Ok(None),
        other => stalled_optimum(set, mu, other, forces, read != Read::Margin),
    }
}

/// A stalled solve's certified lower bound on s*: the worst cone slack of its last forces, if
/// they balance (see [`margin_programme_null_space`]).
fn stalled_optimum(
    set: &ContactSet,
    mu: f64,
    status: SolverStatus,
    forces: DVector<f64>,
    want_forces: bool,
) -> Result<Option<MarginOptimum>> {
    certified_slack(set, mu, forces.as_slice())
        .map(|s| MarginOptimum {
            margin: s,
            forces: want_forces.then_some(forces),
            cone_duals: None,
            unknowns: Vec::new(),
        })
        .inspect(|o| {
            tracing::debug!(
                ?status,
                s = o.margin,
                "margin programme stalled; lower bound"
            )
        })
        .ok_or_else(|| {
            HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!("force-closure margin programme failed: solver status {status:?}"),
            )
        })
        .map(Some)
}

/// The margin programme with its equalities eliminated (f = f₀ + N z): small and fast for a
/// few contacts (see [`margin_of`]).
fn margin_programme_null_space(
    set: &ContactSet,
    mu: f64,
    read: Read,
) -> Result<Option<MarginOptimum>> {
    let Some(balanced) = balanced_forces(set) else {
        return Ok(None);
    };
    let contacts = set.len();
    let free = balanced.null_space.ncols();
    let rows = 3 * contacts;
    // Column-major values of A (rows × (free + 1)): the z columns are dense, the s column has
    // one entry per cone (its first row).
    let mut a_values = Vec::with_capacity(rows * free + contacts);
    let mut b = vec![0.0; rows];
    let directions: Vec<[Vector3<f64>; 3]> = set
        .normals
        .iter()
        .zip(&set.frames)
        .map(|(n, (t1, t2))| [n * mu, *t1, *t2])
        .collect();
    for col in 0..free {
        let basis_column = balanced.null_space.column(col);
        for (i, cone_directions) in directions.iter().enumerate() {
            let block = basis_column.fixed_rows::<3>(3 * i);
            for direction in cone_directions {
                // Slack b − A x = (μ n·f − s, t1·f, t2·f) with f = f₀ + N z.
                a_values.push(-direction.dot(&block));
            }
        }
    }
    for (i, cone_directions) in directions.iter().enumerate() {
        let f0 = balanced.particular.fixed_rows::<3>(3 * i);
        for (k, direction) in cone_directions.iter().enumerate() {
            b[3 * i + k] = direction.dot(&f0);
        }
        a_values.push(1.0);
    }
    let (status, x, duals) = with_margin_solver(contacts, free, a_values, b, |solver| {
        let solution = &solver.solution;
        let duals = (read == Read::ForcesAndDuals).then(|| solution.z.clone());
        (solution.status, solution.x.clone(), duals)
    })?;
    // Only the force readers pay for the forces (μ* searches call this dozens of times).
    let want_forces = read != Read::Margin;
    let forces = || {
        let z = DVector::from_column_slice(&x[..free]);
        &balanced.particular + &balanced.null_space * z
    };
    match status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(Some(MarginOptimum {
            margin: x[free],
            forces: want_forces.then(forces),
            cone_duals: duals,
            unknowns: Vec::new(),
        })),
        // Only the cone constraints remain, and (z, s) = (0, −large) satisfies them: the
        // programme is always feasible, so an infeasibility verdict is a numerical failure.
        // Stalls can happen on degenerate sets whose optimum sits on every cone's boundary:
        // the iterate's forces balance by construction, so their worst cone slack is a
        // certified lower bound on s* and is reported instead of failing. Unbounded cannot
        // happen (s* ≤ μ).
        other => stalled_optimum(set, mu, other, forces(), want_forces),
    }
}

/// Margin solvers kept per thread, by (contacts, null-space dimension): at most a handful of
/// shapes occur (contact counts 1–8 or so, dimensions 3n − rank).
type MarginSolvers = Vec<((usize, usize), DefaultSolver<f64>)>;

thread_local! {
    static MARGIN_SOLVERS: std::cell::RefCell<MarginSolvers> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Solves the margin programme `max s` over (z, s) with cone rows `b − A x ∈ SOC(3)ⁿ`, where A
/// has the dense layout of [`margin_of`] (`a_values` column-major), and hands the solved solver to
/// `read`. Reuses this thread's solver for the shape, updating A and b in place; builds (and
/// keeps) one the first time a shape occurs.
fn with_margin_solver<R>(
    contacts: usize,
    free: usize,
    a_values: Vec<f64>,
    b: Vec<f64>,
    read: impl FnOnce(&DefaultSolver<f64>) -> R,
) -> Result<R> {
    let setup_error = |e: &dyn std::fmt::Display| {
        HoldfastError::new(
            ErrorKind::InvalidArgument,
            format!("cannot set up the cone programme: {e}"),
        )
    };
    MARGIN_SOLVERS.with_borrow_mut(|solvers| {
        let key = (contacts, free);
        let index = match solvers.iter().position(|(k, _)| *k == key) {
            Some(index) => {
                let solver = &mut solvers[index].1;
                solver.update_A(&a_values).map_err(|e| setup_error(&e))?;
                solver.update_b(&b).map_err(|e| setup_error(&e))?;
                index
            }
            None => {
                let rows = 3 * contacts;
                let n_vars = free + 1;
                let mut colptr = Vec::with_capacity(n_vars + 1);
                let mut rowval = Vec::with_capacity(a_values.len());
                for _ in 0..free {
                    colptr.push(rowval.len());
                    rowval.extend(0..rows);
                }
                colptr.push(rowval.len());
                rowval.extend((0..contacts).map(|i| 3 * i));
                colptr.push(rowval.len());
                let a = CscMatrix::new(rows, n_vars, colptr, rowval, a_values);
                let p = CscMatrix::zeros((n_vars, n_vars));
                let mut q = vec![0.0; n_vars];
                q[free] = -1.0;
                let cones = vec![SupportedConeT::SecondOrderConeT(3); contacts];
                let solver = DefaultSolver::new(&p, &q, &a, &b, &cones, solver_settings())
                    .map_err(|e| setup_error(&e))?;
                solvers.push((key, solver));
                solvers.len() - 1
            }
        };
        let solver = &mut solvers[index].1;
        solver.solve();
        #[cfg(test)]
        tests::SOLVES.with(|count| count.set(count.get() + 1));
        Ok(read(solver))
    })
}

/// `min_i (μ nᵢ·fᵢ − ‖fᵢ,t‖)` for forces `f` that balance (‖G f‖ and the normalisation's
/// residual below 1e-7), i.e. a feasible point's margin; `None` if `f` does not balance.
fn certified_slack(set: &ContactSet, mu: f64, f: &[f64]) -> Option<f64> {
    let mut wrench = Vector6::zeros();
    let mut normal_sum = 0.0;
    let mut slack = f64::INFINITY;
    for (i, ((p, n), (t1, t2))) in set
        .points
        .iter()
        .zip(&set.normals)
        .zip(&set.frames)
        .enumerate()
    {
        let force = Vector3::new(f[3 * i], f[3 * i + 1], f[3 * i + 2]);
        wrench += set.scaling.wrench(p, &force);
        normal_sum += n.dot(&force);
        let tangential = t1.dot(&force).hypot(t2.dot(&force));
        slack = slack.min(mu * n.dot(&force) - tangential);
    }
    let balanced =
        wrench.norm() < 1e-7 && (normal_sum - set.len() as f64).abs() < 1e-7 && slack.is_finite();
    balanced.then_some(slack)
}

/// Whether contact forces inside the friction cones produce `wrench` (N, N·m/L): the
/// feasibility programme `G f = w, ‖(t1ᵢ·fᵢ, t2ᵢ·fᵢ)‖ ≤ μ nᵢ·fᵢ`.
pub(crate) fn resists_wrench(set: &ContactSet, mu: f64, wrench: &Vector6<f64>) -> Result<bool> {
    let n_vars = 3 * set.len();
    let mut triplets = (Vec::new(), Vec::new(), Vec::new());
    push_grasp_rows(set, 0, &mut triplets);
    let mut cones = vec![SupportedConeT::ZeroConeT(6)];
    cones.extend(push_cone_rows(set, mu, 6, None, &mut triplets));
    let rows = 6 + 3 * set.len();
    let mut b = vec![0.0; rows];
    b[..6].copy_from_slice(wrench.as_slice());
    let q = vec![0.0; n_vars];
    let (status, _) = solve(n_vars, &q, rows, triplets, &b, &cones)?;
    match status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(true),
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => Ok(false),
        other => Err(HoldfastError::new(
            ErrorKind::InvalidArgument,
            format!("wrench feasibility programme failed: solver status {other:?}"),
        )),
    }
}

/// The 7 vertices (unit length) of a regular simplex centred on the origin of wrench space.
pub fn regular_simplex_wrenches() -> [Vector6<f64>; 7] {
    // e₁…e₆ and a·(1,…,1) with a = (1 − √7)/6 are a regular simplex (all edges √2).
    let a = (1.0 - 7.0_f64.sqrt()) / 6.0;
    let centre = (1.0 + a) / 7.0;
    std::array::from_fn(|k| {
        let vertex = if k < 6 {
            Vector6::from_fn(|i, _| if i == k { 1.0 } else { 0.0 })
        } else {
            Vector6::repeat(a)
        };
        (vertex - Vector6::repeat(centre)).normalize()
    })
}

/// Boyd & Wegbreit's test, independent of the margin programme: the set is force closure iff
/// forces inside the friction cones produce each vertex of a simplex containing the origin.
pub(crate) fn simplex_verdict(set: &ContactSet, mu: f64) -> Result<bool> {
    for w in regular_simplex_wrenches() {
        if !resists_wrench(set, mu, &w)? {
            return Ok(false);
        }
    }
    Ok(true)
}

/// One margin programme of the μ* search: s*(μ) (N per N of mean normal force) at friction
/// coefficient μ (dimensionless).
#[derive(Debug, Clone, Copy)]
struct FrictionProbe {
    mu: f64,
    margin: f64,
}

impl FrictionProbe {
    fn at(set: &ContactSet, mu: f64) -> Result<Self> {
        Ok(Self {
            mu,
            margin: margin_of(set, mu)?,
        })
    }

    /// The force-closure verdict at this μ, exactly as [`super::evaluate_set`] decides it
    /// (given rank G = 6).
    fn closes(&self) -> bool {
        self.margin > MARGIN_TOLERANCE
    }
}

/// Margins (N/N) within this of 0 may lie on the flat s* = 0 that a contact carrying no force
/// gives below μ* (the solver's noise there is up to about 5e-9), so the μ* search draws no
/// chord through them.
const PLATEAU_MARGIN: f64 = 0.1 * MARGIN_TOLERANCE;

/// Upper bound on the refinement steps of the μ* search; it usually ends within 5–25. Reaching
/// it would mean erratic margins, and the bracket's upper end (still a closing μ) is reported.
const MAX_FRICTION_STEPS: usize = 200;

/// How a trial friction of the μ* search was chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Step {
    /// Inverse interpolation of μ(s*) through the latest closing probes.
    FromAbove,
    /// The chord from a probe just found not closing to the upper end, Illinois-weighted.
    Chord,
    /// Just under the upper end, when the model puts μ* at or above it.
    Guard,
    /// The bracket's midpoint.
    Bisection,
}

/// The μ at which s* reaches [`MARGIN_TOLERANCE`], by inverse interpolation of μ(s*) through
/// closing probes (newest first): quadratic through three, the secant through two. `None` when
/// margins coincide or fewer than two probes are given.
fn interpolate_friction(probes: &[FrictionProbe]) -> Option<f64> {
    let target = MARGIN_TOLERANCE;
    let x = match *probes {
        [a, b, c] if a.margin != b.margin && b.margin != c.margin && a.margin != c.margin => {
            let term = |p: FrictionProbe, q: FrictionProbe, r: FrictionProbe| {
                p.mu * (target - q.margin) * (target - r.margin)
                    / ((p.margin - q.margin) * (p.margin - r.margin))
            };
            term(a, b, c) + term(b, a, c) + term(c, a, b)
        }
        [a, b, ..] if a.margin != b.margin => {
            a.mu + (target - a.margin) * (b.mu - a.mu) / (b.margin - a.margin)
        }
        _ => return None,
    };
    x.is_finite().then_some(x)
}

/// μ* (dimensionless) for a validated set: the infimum of the μ at which the set is force
/// closure by the verdict of [`super::evaluate_set`] (rank G = 6 and s*(μ) >
/// [`MARGIN_TOLERANCE`]). `None` (infinite) when rank G < 6, when no equilibrium exists, or when
/// the set is not closure at [`MAX_FRICTION_SEARCHED`]. The result is a μ at which the set is
/// closure, within a relative [`FRICTION_TOLERANCE`] above one at which it is not.
///
/// The search is on the verdict, which is monotone in μ (forces with margin s > 0 at μ have
/// nᵢ·fᵢ ≥ s/μ > 0, so they keep at least s at any larger μ), not on the root of s*(μ). s* is not
/// monotone where it is negative, because normal forces may then pull and a pulling force loses
/// margin as μ grows; and it is often flat at 0 below μ* (a contact carrying no force has
/// margin 0). A root search on s* therefore stopped far below μ* on some sets (at ≈ 2e-9 where
/// every normal line passes through the torque origin, so that s*(0) = 0).
///
/// A bracket is kept with closure at its upper end and none at its lower end, so the answer does
/// not depend on how trial points are chosen: doubling from μ = 1 (capped at
/// [`MAX_FRICTION_SEARCHED`]) finds it; s* ≤ μ makes μ = [`MARGIN_TOLERANCE`] its lower end until
/// a probe replaces it. Trials then interpolate where s* is monotone and smooth: μ(s*) through
/// the latest closing probes (s* > 0), or, right after a probe that does not close but has a
/// margin clearly off 0, the chord from it to the upper end. They are safeguarded as in Brent's
/// method (a trial outside the bracket, or a step not under half the step before last, becomes a
/// bisection) and kept half a tolerance inside the bracket, so that an accurate estimate next to
/// one end closes the bracket from the other.
pub(crate) fn min_friction_of(set: &ContactSet, rank: usize) -> Result<Option<f64>> {
    if rank < 6 {
        return Ok(None);
    }
    let mut hi = FrictionProbe::at(set, 1.0)?;
    if hi.margin == f64::NEG_INFINITY {
        // No balanced forces at all, at any μ (the equalities do not involve μ).
        return Ok(None);
    }
    let mut lo = MARGIN_TOLERANCE;
    while !hi.closes() {
        if hi.mu >= MAX_FRICTION_SEARCHED {
            return Ok(None);
        }
        lo = hi.mu;
        hi = FrictionProbe::at(set, (2.0 * hi.mu).min(MAX_FRICTION_SEARCHED))?;
    }
    // The latest closing probes, newest (`hi`) first.
    let mut closing = vec![hi];
    // s* at `lo` while `lo` is the latest probe, else `None`: only then is the chord drawn.
    let mut fresh_lo_margin: Option<f64> = None;
    // Chord trials that failed in a row; each halves the weight of `hi` (Illinois), so that a
    // chord creeping up a convex s* from below speeds up.
    let mut failed_chords = 0;
    let mut previous_trial = hi.mu;
    // The last two step lengths, for Brent's test.
    let mut steps = [f64::INFINITY; 2];
    let mut last = Step::Bisection;
    for _ in 0..MAX_FRICTION_STEPS {
        let width = hi.mu - lo;
        if width <= FRICTION_TOLERANCE * hi.mu {
            return Ok(Some(hi.mu));
        }
        let (model, kind) = match fresh_lo_margin {
            Some(s_lo) if s_lo.abs() >= PLATEAU_MARGIN => {
                let weight = 0.5_f64.powi(failed_chords);
                let s_hi = MARGIN_TOLERANCE + weight * (hi.margin - MARGIN_TOLERANCE);
                let x = lo + (MARGIN_TOLERANCE - s_lo) * width / (s_hi - s_lo);
                (Some(x), Step::Chord)
            }
            _ => (interpolate_friction(&closing), Step::FromAbove),
        };
        let midpoint = 0.5 * (lo + hi.mu);
        let inset = 0.5 * FRICTION_TOLERANCE * hi.mu;
        let (mu, step, kind) = match model {
            Some(x) if x > lo && x < hi.mu && (x - previous_trial).abs() < 0.5 * steps[0] => {
                let x = x.clamp(lo + inset, hi.mu - inset);
                (x, (x - previous_trial).abs(), kind)
            }
            // The model puts μ* at or above `hi`, so `hi` is about as close as the margin's
            // accuracy allows (s* can be flat enough there for solver noise to exceed the
            // tolerance): rather than bisect down from far below, try just under `hi`, by
            // twice the model's disagreement, but not twice running.
            Some(x) if x >= hi.mu && last != Step::Guard => {
                let x = (hi.mu - 2.0 * (x - hi.mu + inset)).max(midpoint);
                (x, 0.5 * width, Step::Guard)
            }
            _ => (midpoint, 0.5 * width, Step::Bisection),
        };
        steps = [steps[1], step];
        previous_trial = mu;
        last = kind;
        let probe = FrictionProbe::at(set, mu)?;
        if probe.closes() {
            hi = probe;
            closing.insert(0, probe);
            closing.truncate(3);
            fresh_lo_margin = None;
            failed_chords = 0;
        } else {
            lo = probe.mu;
            fresh_lo_margin = Some(probe.margin);
            if kind == Step::Chord {
                failed_chords += 1;
            }
        }
    }
    tracing::debug!(
        lo,
        hi = hi.mu,
        "μ* search did not converge; its upper end is reported"
    );
    Ok(Some(hi.mu))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quality::{Contact, WrenchScaling, grasp_rank};
    use nalgebra::Point3;

    thread_local! {
        /// Margin programmes solved on this thread (each test runs on its own thread).
        pub(super) static SOLVES: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
    }

    /// μ* of `contacts` (torque origin 0, L = 1 m) and the margin programmes it took.
    fn min_friction_and_solves(contacts: &[Contact]) -> (ContactSet, Option<f64>, usize) {
        let set = ContactSet::new(contacts, &WrenchScaling::default()).unwrap();
        let (rank, _) = grasp_rank(&set.points, &set.scaling);
        let before = SOLVES.with(|count| count.get());
        let mu = min_friction_of(&set, rank).unwrap();
        (set, mu, SOLVES.with(|count| count.get()) - before)
    }

    fn inward(points: &[[f64; 3]]) -> Vec<Contact> {
        points
            .iter()
            .map(|p| Contact {
                point: Point3::from(*p),
                normal: -Vector3::from(*p),
            })
            .collect()
    }

    #[test]
    fn latitude_triple_takes_a_few_programmes() {
        // s* = μ − tan θ exactly, so closure starts at μ = tan θ + MARGIN_TOLERANCE.
        for degrees in [20.0_f64, 30.0, 45.0, 60.0] {
            let theta = degrees.to_radians();
            let points: Vec<[f64; 3]> = (0..3)
                .map(|k| {
                    let phi = std::f64::consts::TAU * k as f64 / 3.0;
                    [
                        theta.cos() * phi.cos(),
                        theta.cos() * phi.sin(),
                        theta.sin(),
                    ]
                })
                .collect();
            let (_, mu, solves) = min_friction_and_solves(&inward(&points));
            let expected = theta.tan() + MARGIN_TOLERANCE;
            let mu = mu.unwrap();
            assert!((mu - expected).abs() < 1e-8, "θ = {degrees}°: μ* = {mu}");
            assert!(solves <= 6, "θ = {degrees}°: {solves} programmes");
        }
    }

    #[test]
    fn bracket_ends_straddle_the_verdict() {
        // The issue's sets with every normal line through the torque origin (s*(0) = 0), where
        // the root search on s* reported μ* ≈ 2e-9.
        let sets: [&[[f64; 3]]; 2] = [
            &[
                [0.8513, -0.2702, 0.4498],
                [0.1428, -0.9852, 0.0944],
                [-0.0567, 0.0769, -0.9954],
                [-0.2188, -0.1448, 0.965],
            ],
            &[
                [0.3319, -0.6781, 0.6558],
                [-0.5752, -0.1523, -0.8037],
                [-0.5188, 0.7356, 0.4356],
                [-0.1892, -0.41, -0.8922],
                [-0.9751, -0.0765, -0.2082],
            ],
        ];
        for points in sets {
            let (set, mu, solves) = min_friction_and_solves(&inward(points));
            let mu = mu.unwrap();
            assert!(solves <= 20, "{solves} programmes");
            // Ten tolerances either side: beyond the solver's noise in s* here.
            let margin = 10.0 * FRICTION_TOLERANCE;
            assert!(FrictionProbe::at(&set, mu).unwrap().closes());
            assert!(
                FrictionProbe::at(&set, mu * (1.0 + margin))
                    .unwrap()
                    .closes()
            );
            assert!(
                !FrictionProbe::at(&set, mu * (1.0 - margin))
                    .unwrap()
                    .closes()
            );
        }
    }

    /// [`tilted_sphere_contacts`] as a set, torques about an off-centre origin.
    fn tilted_sphere_set(count: usize, seed: u64) -> ContactSet {
        ContactSet::new(&tilted_sphere_contacts(count, seed), &off_centre_scaling()).unwrap()
    }

    fn off_centre_scaling() -> WrenchScaling {
        WrenchScaling {
            torque_origin: Point3::new(0.004, -0.003, 0.002),
            characteristic_length: 0.05,
        }
    }

    /// `count` contacts on a sphere of radius 0.05 m with inward normals tilted by up to
    /// ~0.3, from `seed` (a deterministic xorshift, so the sets are fixed).
    fn tilted_sphere_contacts(count: usize, seed: u64) -> Vec<Contact> {
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        (0..count)
            .map(|_| {
                let p = Vector3::new(uniform(), uniform(), uniform()).normalize();
                let tilt = Vector3::new(uniform(), uniform(), uniform()) * 0.3;
                Contact {
                    point: Point3::from(p * 0.05),
                    normal: (-p + tilt).normalize(),
                }
            })
            .collect()
    }

    #[test]
    fn sparse_and_null_space_forms_have_the_same_optimum() {
        let mut feasible = 0;
        for (k, count) in [8, 9, 12, 16, 32, 64]
            .into_iter()
            .cycle()
            .take(36)
            .enumerate()
        {
            let set = tilted_sphere_set(count, k as u64 + 1);
            for mu in [0.2, 0.6] {
                let sparse = margin_programme_with_equalities(&set, mu, Read::Forces).unwrap();
                let dense = margin_programme_null_space(&set, mu, Read::Margin).unwrap();
                let (Some(sparse), Some(dense)) = (sparse, dense) else {
                    panic!("{count} contacts, μ {mu}: an equilibrium exists for both forms");
                };
                assert!(
                    (sparse.margin - dense.margin).abs() < 1e-7,
                    "{count} contacts, μ {mu}: s* {} against {}",
                    sparse.margin,
                    dense.margin
                );
                // The sparse form's forces balance and reach its s*.
                let forces = sparse.forces.unwrap();
                let slack = certified_slack(&set, mu, forces.as_slice()).unwrap();
                assert!(
                    (slack - sparse.margin).abs() < 1e-6,
                    "{slack} against {}",
                    sparse.margin
                );
                feasible += usize::from(sparse.margin > 0.0);
            }
        }
        assert!(feasible >= 12, "only {feasible} sets in force closure");
        // No equilibrium at all: every normal along +z, so Σ nᵢ·fᵢ > 0 cannot balance.
        let mut contacts = tilted_sphere_contacts(12, 99);
        for contact in &mut contacts {
            contact.normal = Vector3::z();
        }
        let set = ContactSet::new(&contacts, &off_centre_scaling()).unwrap();
        assert!(
            margin_programme_with_equalities(&set, 0.6, Read::Margin)
                .unwrap()
                .is_none()
        );
        assert!(
            margin_programme_null_space(&set, 0.6, Read::Margin)
                .unwrap()
                .is_none()
        );
    }
}
