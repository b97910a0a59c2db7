//! The camera's response in a fit: every observation's image is `k L + b` of the model's `L`, with the
//! exposure `k` and the black level `b` of each observation known or estimated.
//!
//! Both enter linearly, so for given coefficients they have a closed form, and they are profiled out of
//! every evaluation (variable projection, Golub and Pereyra 1973): the solvers stay two-dimensional.
//! With the linear parameters `alpha` (the free exposures and offsets) and `theta = (ln sigma_a,
//! ln sigma_s)`, the weighted residuals are `r = sqrt(w) (c + A alpha - y)` with `c` the known part of
//! the prediction and `A` the columns `sqrt(w) f L` of a free exposure (`f` an observation's known
//! ratio) and `sqrt(w)` of a free offset; for given `theta`,
//!
//! ```text
//! alpha*(theta) = (A^T A - N)^-1 A^T sqrt(w) (y - c)
//! ```
//!
//! where `N` is a Monte Carlo model's own noise in `A^T A` (`w f^2 var L` on a free exposure's
//! diagonal: `E[L^2] = (E L)^2 + var L`), zero for a deterministic model. The cost is the model's at
//! `alpha*`, its gradient the partial one in `theta` (`alpha*` is stationary), and its Gauss-Newton
//! matrix the Schur complement `J^T J - J^T A (A^T A)^-1 A^T J` (Kaufman's): the curvature in `theta`
//! with the linear parameters free, so that the covariance of the coefficients accounts for them. The
//! Jacobian the statistics see is the projected `(I - A (A^T A)^-1 A^T) J`.

use super::options::{Exposure, Offset};
use super::problem::{FitProblem, Objective, Response};
use crate::image_model::{Evaluation, ImageModel};
use crate::material::Material;
use nalgebra::{DMatrix, DVector, Matrix2};

/// How one observation's exposure or offset enters the prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Linear {
    /// Known.
    Fixed(f64),
    /// The free linear parameter `index`, times `factor` (an exposure's known ratio; 1 otherwise).
    Free {
        /// The parameter.
        index: usize,
        /// Its factor for this observation.
        factor: f64,
    },
}

/// What a free linear parameter is (for the report).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    /// An exposure.
    Exposure,
    /// An offset.
    Offset,
}

/// The camera's response of every observation of a fit: known, or free linear parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Photometry {
    exposure: Vec<Linear>,
    offset: Vec<Linear>,
    /// The free parameters, in order: what each is, and the first observation it applies to.
    free: Vec<(Kind, usize)>,
}

impl Photometry {
    /// The response of `n` observations with the known exposure `ratios` (each positive, or none) for
    /// the fit's `exposure` and `offset`: a free exposure is one per observation, unless the
    /// observations give their ratios (then one, times each ratio), as a shared one is; a free offset is
    /// one per observation, a shared one one for all.
    pub fn new(exposure: Exposure, offset: Offset, ratios: &[Option<f64>]) -> Self {
        let ratio = |i: usize| ratios[i].unwrap_or(1.0);
        let n = ratios.len();
        let mut free = Vec::new();
        let mut param = |kind: Kind, first: usize| {
            free.push((kind, first));
            free.len() - 1
        };
        let tied = ratios.iter().any(Option::is_some);
        let exposure = match exposure {
            Exposure::Fixed(k) => (0..n).map(|i| Linear::Fixed(k * ratio(i))).collect(),
            Exposure::Free if !tied => (0..n)
                .map(|i| Linear::Free {
                    index: param(Kind::Exposure, i),
                    factor: 1.0,
                })
                .collect(),
            Exposure::Free | Exposure::Shared => {
                let index = param(Kind::Exposure, 0);
                (0..n)
                    .map(|i| Linear::Free {
                        index,
                        factor: ratio(i),
                    })
                    .collect::<Vec<_>>()
            }
        };
        let offset = match offset {
            Offset::Fixed(b) => vec![Linear::Fixed(b); n],
            Offset::Free => (0..n)
                .map(|i| Linear::Free {
                    index: param(Kind::Offset, i),
                    factor: 1.0,
                })
                .collect(),
            Offset::Shared => {
                let index = param(Kind::Offset, 0);
                vec![Linear::Free { index, factor: 1.0 }; n]
            }
        };
        Self {
            exposure,
            offset,
            free,
        }
    }

    /// The identity response for `n` observations (a render, or a calibrated camera).
    pub fn identity(n: usize) -> Self {
        Self {
            exposure: vec![Linear::Fixed(1.0); n],
            offset: vec![Linear::Fixed(0.0); n],
            free: Vec::new(),
        }
    }

    /// The number of free linear parameters.
    pub fn count(&self) -> usize {
        self.free.len()
    }

    /// What each free parameter is, and the first observation it applies to.
    pub(crate) fn free(&self) -> &[(Kind, usize)] {
        &self.free
    }

    /// The observations the free parameter `index` applies to.
    pub(crate) fn members_of(&self, index: usize) -> Vec<usize> {
        let uses = |l: Linear| matches!(l, Linear::Free { index: j, .. } if j == index);
        (0..self.exposure.len())
            .filter(|&i| uses(self.exposure[i]) || uses(self.offset[i]))
            .collect()
    }

    /// How observation `i`'s exposure and offset enter.
    pub(crate) fn linear(&self, i: usize) -> (Linear, Linear) {
        (self.exposure[i], self.offset[i])
    }

    /// The free parameters at a neutral start: every exposure 1, every offset 0 (the members'
    /// responses before the first profiled evaluation).
    pub(crate) fn neutral(&self) -> Vec<f64> {
        self.free
            .iter()
            .map(|(kind, _)| match kind {
                Kind::Exposure => 1.0,
                Kind::Offset => 0.0,
            })
            .collect()
    }

    /// Observation `i`'s response for the free parameters `alpha`.
    pub(crate) fn response(&self, i: usize, alpha: &[f64]) -> Response {
        let value = |l: Linear| match l {
            Linear::Fixed(x) => x,
            Linear::Free { index, factor } => factor * alpha[index],
        };
        Response {
            exposure: value(self.exposure[i]),
            offset: value(self.offset[i]),
        }
    }
}

/// The row of the linear parameters' Jacobian `A` of one pixel of observation `i` whose model value
/// is `l` and square root of weight `s`, and the known part `c` of its prediction.
pub(crate) fn pixel_row(photometry: &Photometry, i: usize, l: f64, s: f64, row: &mut [f64]) -> f64 {
    row.fill(0.0);
    let (exposure, offset) = photometry.linear(i);
    let mut known = 0.0;
    match exposure {
        Linear::Fixed(k) => known += k * l,
        Linear::Free { index, factor } => row[index] += s * factor * l,
    }
    match offset {
        Linear::Fixed(b) => known += b,
        Linear::Free { index, .. } => row[index] += s,
    }
    known
}

/// The sums of the linear solve: `A^T A` (plain and less the model's noise), and `A^T sqrt(w) (y - c)`.
#[derive(Debug, Clone)]
pub(crate) struct LinearSums {
    pub(crate) plain: DMatrix<f64>,
    pub(crate) expected: DMatrix<f64>,
    pub(crate) rhs: DVector<f64>,
}

impl LinearSums {
    pub(crate) fn new(m: usize) -> Self {
        Self {
            plain: DMatrix::zeros(m, m),
            expected: DMatrix::zeros(m, m),
            rhs: DVector::zeros(m),
        }
    }

    /// Add one pixel: its row of `A`, its residual target `sqrt(w) (y - c)`, and the Monte Carlo noise of
    /// its model value, `w f^2 var L` on the free exposure of its observation (if any).
    pub(crate) fn add(&mut self, row: &[f64], target: f64, exposure_noise: Option<(usize, f64)>) {
        let m = row.len();
        for a in 0..m {
            if row[a] == 0.0 {
                continue;
            }
            self.rhs[a] += row[a] * target;
            for b in 0..m {
                self.plain[(a, b)] += row[a] * row[b];
            }
        }
        if let Some((index, noise)) = exposure_noise {
            self.expected[(index, index)] -= noise;
        }
    }

    /// `alpha*`, from the expected sums (where they are positive definite; else the plain ones); `None`
    /// where neither can be solved (an exposure of an image the model predicts black everywhere).
    pub(crate) fn solve(&self) -> Option<(DVector<f64>, DMatrix<f64>)> {
        let expected = &self.plain + &self.expected;
        let chosen = match expected.clone().cholesky() {
            Some(_) => expected,
            None => self.plain.clone(),
        };
        let inverse = chosen.clone().cholesky()?.inverse();
        let alpha = &inverse * &self.rhs;
        alpha
            .iter()
            .all(|x| x.is_finite())
            .then_some((alpha, inverse))
    }
}

/// The Schur complement `N - C H^-1 C^T` of the normal matrix `N` (2 x 2) with the cross terms `C`
/// (2 x m) and the inverse `h_inverse` of the linear block.
pub(crate) fn schur(n: &Matrix2<f64>, c: &DMatrix<f64>, h_inverse: &DMatrix<f64>) -> Matrix2<f64> {
    let reduction = c * h_inverse * c.transpose();
    Matrix2::new(
        n[(0, 0)] - reduction[(0, 0)],
        n[(0, 1)] - reduction[(0, 1)],
        n[(1, 0)] - reduction[(1, 0)],
        n[(1, 1)] - reduction[(1, 1)],
    )
}

/// A profiled evaluation at one point: the objective in `theta` with the linear parameters at their
/// optimum, those parameters, every observation's response, and the blocks of the plain Gauss-Newton
/// matrix of all the parameters (for their covariance).
#[derive(Debug, Clone)]
pub(crate) struct Profiled {
    pub(crate) objective: Objective,
    pub(crate) alpha: DVector<f64>,
    pub(crate) responses: Vec<Response>,
    /// `J^T J` in `theta`, `J^T A` (2 x m), `A^T A` (m x m): plain, without the model's noise.
    pub(crate) blocks: (Matrix2<f64>, DMatrix<f64>, DMatrix<f64>),
    /// The same less a Monte Carlo model's own noise (`None` for a deterministic model).
    pub(crate) expected_blocks: Option<(Matrix2<f64>, DMatrix<f64>, DMatrix<f64>)>,
    /// Every pixel's row of the whole Jacobian `[J, A]` (not projected), in the members' order.
    pub(crate) rows: Vec<Vec<f64>>,
}

/// The sums of step 2 of [`profiled`]: the members' objectives with their responses (stacked), the
/// Jacobian's own noise, the cross terms `J^T A` and their noise, and every pixel's row of `A`.
struct Terms {
    objective: Objective,
    noise_normal: Matrix2<f64>,
    cross: DMatrix<f64>,
    cross_noise: DMatrix<f64>,
    rows: Vec<Vec<f64>>,
}

impl Terms {
    fn new(m: usize) -> Self {
        Self {
            objective: Objective {
                cost: 0.0,
                gradient: [0.0; 2],
                normal: Matrix2::zeros(),
                expected_normal: None,
                residuals: Vec::new(),
                jacobian: Vec::new(),
            },
            noise_normal: Matrix2::zeros(),
            cross: DMatrix::zeros(2, m),
            cross_noise: DMatrix::zeros(2, m),
            rows: Vec::new(),
        }
    }

    /// Add member `i` with its evaluation `e` at `material` and its `response`.
    fn add<M: ImageModel>(
        &mut self,
        member: &FitProblem<M>,
        e: &Evaluation,
        material: &Material,
        (photometry, i, response): (&Photometry, usize, Response),
    ) {
        let sigma = [material.sigma_a, material.sigma_s];
        let m = photometry.count();
        let (om, nm) = member.objective_parts(e, material, response);
        let o = &mut self.objective;
        o.cost += om.cost;
        o.gradient[0] += om.gradient[0];
        o.gradient[1] += om.gradient[1];
        o.normal += om.normal;
        self.noise_normal += nm;
        let exposure = free_exposure(photometry, i);
        let mut row = vec![0.0; m];
        for ((&k, &s), jr) in member
            .pixels()
            .iter()
            .zip(member.sqrt_weights())
            .zip(&om.jacobian)
        {
            pixel_row(photometry, i, e.values[k], s, &mut row);
            for (b, &r) in row.iter().enumerate() {
                self.cross[(0, b)] += jr[0] * r;
                self.cross[(1, b)] += jr[1] * r;
            }
            if let (Some((index, f)), Some(noise)) = (exposure, &e.noise) {
                // cov(sqrt(w) k sigma dL, sqrt(w) f L) = w k f sigma cov(L, dL).
                let wkf = s * s * response.exposure * f;
                self.cross_noise[(0, index)] += wkf * sigma[0] * noise[k].covariance[0];
                self.cross_noise[(1, index)] += wkf * sigma[1] * noise[k].covariance[1];
            }
            self.rows.push(row.clone());
        }
        o.residuals.extend(om.residuals);
        o.jacobian.extend(om.jacobian);
    }
}

/// The free exposure of observation `i`, if any: its parameter and factor.
fn free_exposure(photometry: &Photometry, i: usize) -> Option<(usize, f64)> {
    match photometry.linear(i).0 {
        Linear::Free { index, factor } => Some((index, factor)),
        Linear::Fixed(_) => None,
    }
}

/// `alpha*` of the model values `values` (and their variances `noise`, a Monte Carlo model's) of every
/// member: step 1 of the module documentation.
fn linear_optimum<M: ImageModel>(
    members: &[FitProblem<M>],
    photometry: &Photometry,
    values: &[(&[f64], Option<Vec<f64>>)],
) -> Option<(DVector<f64>, DMatrix<f64>, LinearSums)> {
    let m = photometry.count();
    let mut sums = LinearSums::new(m);
    let mut row = vec![0.0; m];
    for (i, (member, (l, variance))) in members.iter().zip(values).enumerate() {
        let exposure = free_exposure(photometry, i);
        for ((&k, &y), &s) in member
            .pixels()
            .iter()
            .zip(member.observed())
            .zip(member.sqrt_weights())
        {
            let c = pixel_row(photometry, i, l[k], s, &mut row);
            let noise = match (exposure, variance) {
                (Some((index, f)), Some(v)) => Some((index, s * s * f * f * v[k])),
                _ => None,
            };
            sums.add(&row, s * (y - c), noise);
        }
    }
    let (alpha, inverse) = sums.solve()?;
    Some((alpha, inverse, sums))
}

/// The objective of a point where the linear parameters cannot be solved: infinite (the solvers reject
/// it).
fn unsolvable(n: usize) -> Objective {
    Objective {
        cost: f64::INFINITY,
        gradient: [f64::NAN; 2],
        normal: Matrix2::from_element(f64::NAN),
        expected_normal: None,
        residuals: vec![f64::NAN; n],
        jacobian: vec![[f64::NAN; 2]; n],
    }
}

/// The profiled objective of `members` at `p` with their response `photometry` (module
/// documentation); `None` where the linear parameters cannot be solved.
pub(crate) fn profiled<M: ImageModel>(
    members: &[FitProblem<M>],
    photometry: &Photometry,
    p: [f64; 2],
) -> Option<Profiled> {
    let m = photometry.count();
    let material = members[0].material_at(p);
    let evaluations: Vec<_> = members.iter().map(|mm| mm.evaluation(&material)).collect();
    // 1. The linear parameters at their optimum, and every observation's response there.
    let values: Vec<(&[f64], Option<Vec<f64>>)> = evaluations
        .iter()
        .map(|e| {
            let variance = e
                .noise
                .as_ref()
                .map(|n| n.iter().map(|x| x.variance).collect());
            (e.values.as_slice(), variance)
        })
        .collect();
    let (alpha, expected_inverse, sums) = linear_optimum(members, photometry, &values)?;
    let responses: Vec<Response> = (0..members.len())
        .map(|i| photometry.response(i, alpha.as_slice()))
        .collect();
    // 2. Each member's objective with its response; the cross terms J^T A and their noise.
    let mut t = Terms::new(m);
    for (i, (member, e)) in members.iter().zip(&evaluations).enumerate() {
        t.add(member, e, &material, (photometry, i, responses[i]));
    }
    let Terms {
        objective: mut o,
        noise_normal,
        cross,
        cross_noise,
        rows,
    } = t;
    let noisy = evaluations.iter().any(|e| e.noise.is_some());
    // 3. The Schur complements: plain, and of the expected model (a Monte Carlo model's).
    let plain_inverse = sums.plain.clone().cholesky()?.inverse();
    let plain = schur(&o.normal, &cross, &plain_inverse);
    let blocks = (o.normal, cross.clone(), sums.plain.clone());
    let expected_blocks = noisy.then(|| {
        (
            blocks.0 - noise_normal,
            &cross - &cross_noise,
            &sums.plain + &sums.expected,
        )
    });
    o.normal = plain;
    if noisy {
        let expected = schur(
            &(blocks.0 - noise_normal),
            &(&cross - &cross_noise),
            &expected_inverse,
        );
        if expected[(0, 0)] > 0.0 && expected.determinant() > 0.0 {
            o.normal = expected;
        }
        o.expected_normal = Some(expected);
    }
    // 4. The projected Jacobian (I - A (A^T A)^-1 A^T) J: each row less its row of A times
    //    (A^T A)^-1 A^T J.
    let projection = &plain_inverse * cross.transpose();
    let full_rows: Vec<Vec<f64>> = o
        .jacobian
        .iter()
        .zip(&rows)
        .map(|(jr, a)| jr.iter().chain(a).copied().collect())
        .collect();
    for (jr, a) in o.jacobian.iter_mut().zip(&rows) {
        for (t, x) in jr.iter_mut().enumerate() {
            *x -= (0..m).map(|b| a[b] * projection[(b, t)]).sum::<f64>();
        }
    }
    Some(Profiled {
        objective: o,
        alpha,
        responses,
        blocks,
        expected_blocks,
        rows: full_rows,
    })
}

/// The profiled objective at `p`, infinite where the linear parameters cannot be solved.
pub(crate) fn profiled_objective<M: ImageModel>(
    members: &[FitProblem<M>],
    photometry: &Photometry,
    p: [f64; 2],
) -> Objective {
    profiled(members, photometry, p).map_or_else(
        || unsolvable(members.iter().map(FitProblem::len).sum()),
        |x| x.objective,
    )
}

/// The profiled cost at `p` from the models' values alone (the argmin solvers' cost-only
/// evaluations).
pub(crate) fn profiled_cost<M: ImageModel>(
    members: &[FitProblem<M>],
    photometry: &Photometry,
    p: [f64; 2],
) -> f64 {
    let material = members[0].material_at(p);
    let evaluated: Vec<(Vec<f64>, Option<Vec<f64>>)> = members
        .iter()
        .map(|m| m.model().values_and_variance(&material))
        .collect();
    let values: Vec<(&[f64], Option<Vec<f64>>)> = evaluated
        .iter()
        .map(|(v, var)| (v.as_slice(), var.clone()))
        .collect();
    let Some((alpha, _, _)) = linear_optimum(members, photometry, &values) else {
        return f64::INFINITY;
    };
    members
        .iter()
        .zip(&evaluated)
        .enumerate()
        .map(|(i, (m, (v, var)))| {
            m.cost_of(v, var.as_deref(), photometry.response(i, alpha.as_slice()))
        })
        .sum()
}
