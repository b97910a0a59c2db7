//! The bare BSSRDF at many queries at once: `S_d` and `S`, with or without their derivatives, in lanes.
//!
//! Each query has its own material. Consecutive queries are taken `W` at a time (the lane width of
//! the kernel's instruction set); within a group the coefficients are lane vectors (each lane its own
//! `sigma_a` and `sigma_s`), derived again only when the group's materials differ from the previous
//! group's, so that a batch of one material derives them once per thread. A group whose queries differ in
//! `g` or `eta` (constants of a material, not lanes) is evaluated one query at a time. Work is spread
//! over the rayon pool in fixed slices, so that the results do not depend on the thread count.

use super::{BssrdfModel, Query};
use crate::derivatives::{ValueAndGradient, seed_sigma};
use crate::lanes::{self, Isa, Kernel, Lanes, Task, Widen};
use crate::material::{Coefficients, Material};
use crate::scalar::Grad2;
use rayon::prelude::*;

/// Queries per parallel slice.
const SLICE: usize = 4096;

/// `S_d` and `S` (mm^-2 sr^-1) of `model` at every `(material, query)`, in f64, with `kernel`.
pub fn sd_and_s_many<M: BssrdfModel>(
    model: &M,
    cases: &[(Material, Query)],
    kernel: Kernel,
) -> Vec<[f64; 2]> {
    let lanes = model.lane_kernels();
    many::<f64, M>(
        model,
        cases,
        kernel,
        |m| *m,
        |cases, out, isa| lanes.batch_f64(cases, out, isa),
    )
}

/// `S_d` and `S` of `model` at every `(material, query)`, each with its derivatives with respect to
/// `(sigma_a, sigma_s)` (the batch form of [`bssrdf_wrt_sigma`]), with `kernel`.
pub fn bssrdf_wrt_sigma_many<M: BssrdfModel>(
    model: &M,
    cases: &[(Material, Query)],
    kernel: Kernel,
) -> Vec<(ValueAndGradient, ValueAndGradient)> {
    let lanes = model.lane_kernels();
    many::<Grad2, M>(model, cases, kernel, seed_sigma, |cases, out, isa| {
        lanes.batch_grad2(cases, out, isa)
    })
    .into_iter()
    .map(|[sd, s]| (sd.into(), s.into()))
    .collect()
}

/// `[S_d, S]` at every case over the scalar `S`, the material of each case seeded by `seed`; a lane
/// kernel through `in_lanes` (the model's [`super::LaneKernels`], compiled in the model's crate).
fn many<S: Widen, M: BssrdfModel>(
    model: &M,
    cases: &[(Material, Query)],
    kernel: Kernel,
    seed: fn(&Material) -> Material<S>,
    in_lanes: impl Fn(&[(Material, Query)], &mut [[S; 2]], Isa) + Sync,
) -> Vec<[S; 2]> {
    assert!(
        kernel.available(),
        "this CPU cannot run the {kernel} kernel"
    );
    let mut out = vec![[S::from(0.0); 2]; cases.len()];
    out.par_chunks_mut(SLICE)
        .zip(cases.par_chunks(SLICE))
        .for_each(|(out, cases)| match kernel {
            Kernel::Scalar => {
                for (o, (m, q)) in out.iter_mut().zip(cases) {
                    *o = scalar(model, &seed(m), q);
                }
            }
            Kernel::Lanes(isa) => in_lanes(cases, out, isa),
        });
    out
}

/// `[S_d, S]` at one query, one at a time.
fn scalar<S: Widen, M: BssrdfModel>(model: &M, m: &Material<S>, q: &Query) -> [S; 2] {
    let c = m.coefficients();
    let sd = model.sd(&c, q);
    [sd, sd * model.transmittance(m.eta, q)]
}

/// `[S_d, S]` of a slice of cases in lanes on `isa` (the body of [`super::LaneKernels::batch_f64`]
/// and [`super::LaneKernels::batch_grad2`]).
pub(super) fn lanes_of<S: Widen, M: BssrdfModel>(
    model: &M,
    cases: &[(Material, Query)],
    out: &mut [[S; 2]],
    isa: Isa,
    seed: fn(&Material) -> Material<S>,
) {
    crate::with_width!(isa.width(), W => lanes::enter(isa, Groups::<M, S, W> { model, cases, out, seed }))
}

/// A slice of cases in groups of `W`.
struct Groups<'a, M, S: Widen, const W: usize> {
    model: &'a M,
    cases: &'a [(Material, Query)],
    out: &'a mut [[S; 2]],
    seed: fn(&Material) -> Material<S>,
}

impl<M: BssrdfModel, S: Widen, const W: usize> Task for Groups<'_, M, S, W> {
    type Output = ();
    const WIDTH: usize = W;
    /// Two passes over the slice, as the forward model does with its kept geometry: first the
    /// geometry and the transmittance of every group (gathered from the cases into lanes), then `S_d`
    /// of every group from its stored geometry. Evaluated in one pass, the gathers and the model's
    /// arithmetic were compiled together into 2-wide code with many shuffles (measured: no faster
    /// than one query at a time); from stored lanes the arithmetic is compiled to full-width vectors.
    #[inline(always)]
    fn run(self) {
        // 1. The geometry of every group whose queries share `g` and `eta` (constants of a material,
        //    not lanes); the others are evaluated one query at a time.
        let mut groups = Vec::with_capacity(self.cases.len().div_ceil(W));
        for (k, (group, out)) in self.cases.chunks(W).zip(self.out.chunks_mut(W)).enumerate() {
            let (g, eta) = (group[0].0.g, group[0].0.eta);
            if group.iter().any(|(m, _)| m.g != g || m.eta != eta) {
                for (o, (m, q)) in out.iter_mut().zip(group) {
                    *o = scalar(self.model, &(self.seed)(m), q);
                }
                continue;
            }
            // Padding (the last group): the group's first case again.
            let at = |i: usize| group.get(i).unwrap_or(&group[0]);
            let q = Query::<Lanes<W>>::from_fn(|i| at(i).1);
            let geometry = self.model.geometry(eta, &q);
            let transmittance = self.model.transmittance(eta, &q);
            groups.push((k, geometry, transmittance));
        }
        // 2. S_d and S of every group, the coefficients derived again only where the materials change.
        let mut current: Option<([Material; W], Coefficients<S::Wide<W>>)> = None;
        for (k, geometry, transmittance) in &groups {
            let group = &self.cases[k * W..(k * W + W).min(self.cases.len())];
            let materials: [Material; W] =
                std::array::from_fn(|i| group.get(i).unwrap_or(&group[0]).0);
            if current.as_ref().is_none_or(|(m, _)| *m != materials) {
                current = Some((materials, coefficients(&materials, self.seed)));
            }
            let c = &current.as_ref().expect("set above").1;
            let sd = self.model.sd_at(c, geometry);
            let s = sd * *transmittance;
            for (i, o) in self.out[k * W..(k * W + group.len())]
                .iter_mut()
                .enumerate()
            {
                *o = [S::lane(&sd, i), S::lane(&s, i)];
            }
        }
    }
}

/// The coefficients of `W` materials of the same `g` and `eta`, lane by lane.
fn coefficients<S: Widen, const W: usize>(
    materials: &[Material; W],
    seed: fn(&Material) -> Material<S>,
) -> Coefficients<S::Wide<W>> {
    if materials.iter().all(|m| m == &materials[0]) {
        return seed(&materials[0]).coefficients().map(|x| x.widen::<W>());
    }
    let seeded: [Material<S>; W] = std::array::from_fn(|i| seed(&materials[i]));
    Material {
        sigma_a: S::gather(std::array::from_fn(|i| seeded[i].sigma_a)),
        sigma_s: S::gather(std::array::from_fn(|i| seeded[i].sigma_s)),
        g: materials[0].g,
        eta: materials[0].eta,
    }
    .coefficients()
}

/// `S_d` and `S` of a model at one query, each with its derivatives with respect to
/// `(sigma_a, sigma_s)`, from one evaluation of `S_d` over [`Grad2`] (the Fresnel factors do not depend
/// on the coefficients).
pub fn bssrdf_wrt_sigma<M: BssrdfModel>(
    model: &M,
    material: &Material,
    query: &Query,
) -> (ValueAndGradient, ValueAndGradient) {
    let sd = model.sd(&seed_sigma(material).coefficients(), query);
    let s = sd * model.transmittance(material.eta, query);
    (sd.into(), s.into())
}
