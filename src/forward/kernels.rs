//! The lane kernels of the forward model: a pixel's samples evaluated `W` at a time.
//!
//! A pixel's sample set is cut into chunks of `W` samples (the last one padded with copies of the
//! pixel's first sample, of weight 0). For each chunk, the model's [geometry](BssrdfModel::geometry)
//! (everything of `S_d` that does not depend on the coefficients) is computed on lanes, once per sample
//! set and model and kept ([`ChunkedGeometry`], structure of arrays per chunk), and every evaluation is
//! then `sum_chunks weight * sd_at(coefficients, geometry)` with the sum in the lanes of one register
//! set, reduced across the lanes at the end in a fixed order. Without the kept geometry (over the
//! memory budget) the chunks are built from the samples at every evaluation.
//!
//! Each kernel is a [`Task`] that [`crate::lanes::enter`] runs compiled for the chosen instruction set.

use super::integrators::{PixelGeometry, Sample, SamplingContext};
use crate::lanes::{Lanes, Task, Vec3};
use crate::material::Coefficients;
use crate::models::{BssrdfModel, Query};
use crate::scalar::{Real, Scalar, Vector};
use std::any::{Any, TypeId};
use std::sync::{Arc, Mutex};

/// The query of sample `s` of pixel `px`.
#[inline(always)]
pub(super) fn query(ctx: &SamplingContext, px: &PixelGeometry, s: &Sample) -> Query {
    Query {
        xi: ctx.center + ctx.radius * s.ni,
        ni: s.ni,
        wi: ctx.w_l,
        xo: px.view.xo,
        no: px.view.no,
        wo: px.view.wo,
    }
}

/// The queries and weights of one chunk of at most `W` samples, padded with the first sample at
/// weight 0 (a valid query, so that its `S_d` is finite and contributes exactly 0).
///
/// Only `n_i` and the weight differ between the samples of a pixel: they are gathered lane by lane,
/// `x_i = c + R n_i` is formed on the lanes (the operations of [`query`], so the same bits), and the
/// pixel's vectors are splatted. Gathering all six vectors of [`query`] per lane went through the
/// stack and stalled on store forwarding (most of the time of building the kept geometry).
#[inline(always)]
fn chunk<const W: usize>(
    ctx: &SamplingContext,
    px: &PixelGeometry,
    samples: &[Sample],
) -> (Query<Lanes<W>>, Lanes<W>) {
    let at = |i: usize| samples.get(i).unwrap_or(&samples[0]);
    let ni = Vec3 {
        x: Lanes(std::array::from_fn(|i| at(i).ni.x)),
        y: Lanes(std::array::from_fn(|i| at(i).ni.y)),
        z: Lanes(std::array::from_fn(|i| at(i).ni.z)),
    };
    let q = Query {
        xi: Vec3::splat(ctx.center) + ni * ctx.radius,
        ni,
        wi: Vec3::splat(ctx.w_l),
        xo: Vec3::splat(px.view.xo),
        no: Vec3::splat(px.view.no),
        wo: Vec3::splat(px.view.wo),
    };
    let w = Lanes(std::array::from_fn(|i| {
        samples.get(i).map_or(0.0, |s| s.weight)
    }));
    (q, w)
}

/// One chunk of kept geometry: the model's geometry of `W` samples and their weights.
pub(super) type GeometryChunk<M, const W: usize> =
    (<M as BssrdfModel>::Geometry<Lanes<W>>, Lanes<W>);

/// The geometry of every computed pixel's samples, chunk by chunk, one vector per pixel (as the pixels'
/// geometry is built in parallel; copied into one array it was a serial copy of about 120 MB and its
/// page faults at every re-centring of a fit on a 1.4 M-sample set).
pub(super) struct ChunkedGeometry<M: BssrdfModel, const W: usize> {
    per_pixel: Vec<Vec<GeometryChunk<M, W>>>,
}

impl<M: BssrdfModel, const W: usize> ChunkedGeometry<M, W> {
    /// The bytes `n_chunks` chunks need.
    pub(super) fn bytes(n_chunks: usize) -> usize {
        n_chunks * std::mem::size_of::<GeometryChunk<M, W>>()
    }

    /// From the chunks of every pixel, in order.
    pub(super) fn new(per_pixel: Vec<Vec<GeometryChunk<M, W>>>) -> Self {
        Self { per_pixel }
    }

    /// The chunks of pixel `k`.
    pub(super) fn pixel(&self, k: usize) -> &[GeometryChunk<M, W>] {
        &self.per_pixel[k]
    }

    /// The per-pixel vectors, to be written again (their memory reused).
    pub(super) fn into_buffers(self) -> Vec<Vec<GeometryChunk<M, W>>> {
        self.per_pixel
    }
}

/// The kept geometries of a forward model, one per model type, lane width and `eta`, built on first
/// use. Shared by the clones of a forward model (the sample sets do not change).
#[derive(Clone, Default)]
pub(super) struct GeometryCache {
    entries: Arc<Mutex<Vec<CacheEntry>>>,
    /// The geometries of an earlier sample set of the same forward model (after an in-place
    /// re-centring), whose memory the next builds of the same type write into.
    spare: Arc<Mutex<Vec<Arc<dyn Any + Send + Sync>>>>,
}

struct CacheEntry {
    key: (TypeId, usize, u64),
    /// `None` when it would exceed the memory budget (then it is not tried again).
    data: Option<Arc<dyn Any + Send + Sync>>,
}

impl GeometryCache {
    /// The kept geometry of model `M` with `W` lanes at `eta`, built by `build` (or `None`, when it
    /// returns `None`) on first use.
    ///
    /// `build` gets the per-pixel vectors of a spare geometry of the same type to write into, when
    /// there is one (empty otherwise).
    pub(super) fn get_or_build<M: BssrdfModel, const W: usize>(
        &self,
        eta: f64,
        build: impl FnOnce(Vec<Vec<GeometryChunk<M, W>>>) -> Option<ChunkedGeometry<M, W>>,
    ) -> Option<Arc<ChunkedGeometry<M, W>>> {
        let key = (TypeId::of::<M>(), W, eta.to_bits());
        // A poisoned lock only means that another evaluation panicked while building; the entries that
        // are there are complete.
        let mut entries = self.entries.lock().unwrap_or_else(|e| e.into_inner());
        let data = match entries.iter().find(|e| e.key == key) {
            Some(entry) => entry.data.clone(),
            None => {
                let data = build(self.take_spare::<M, W>())
                    .map(|g| Arc::new(g) as Arc<dyn Any + Send + Sync>);
                entries.push(CacheEntry {
                    key,
                    data: data.clone(),
                });
                data
            }
        };
        data.map(|d| {
            d.downcast::<ChunkedGeometry<M, W>>()
                .unwrap_or_else(|_| unreachable!("the key names the type"))
        })
    }

    /// The buffers of a spare geometry of model `M` with `W` lanes (empty when there is none).
    fn take_spare<M: BssrdfModel, const W: usize>(&self) -> Vec<Vec<GeometryChunk<M, W>>> {
        let mut spare = self.spare.lock().unwrap_or_else(|e| e.into_inner());
        let Some(i) = spare.iter().position(|d| d.is::<ChunkedGeometry<M, W>>()) else {
            return Vec::new();
        };
        let any = spare.swap_remove(i);
        any.downcast::<ChunkedGeometry<M, W>>()
            .ok()
            .and_then(|g| Arc::try_unwrap(g).ok())
            .map_or_else(Vec::new, ChunkedGeometry::into_buffers)
    }

    /// An empty cache whose builds reuse the memory of this one's geometries, when no clone of the
    /// forward model shares them (an in-place re-centring: the sample sets change, so the geometries
    /// are stale; writing the new ones into the old memory saves the page faults of fresh memory).
    pub(super) fn recycled(self) -> Self {
        let spare = match Arc::try_unwrap(self.entries) {
            Ok(entries) => entries
                .into_inner()
                .unwrap_or_else(|e| e.into_inner())
                .into_iter()
                .filter_map(|e| e.data)
                .collect(),
            Err(_) => Vec::new(),
        };
        Self {
            entries: Arc::default(),
            spare: Arc::new(Mutex::new(spare)),
        }
    }
}

/// The geometry of one pixel's samples, chunk by chunk.
pub(super) struct BuildGeometry<'a, M: BssrdfModel, const W: usize> {
    pub model: &'a M,
    pub eta: f64,
    pub ctx: &'a SamplingContext,
    pub px: &'a PixelGeometry,
    pub samples: &'a [Sample],
    /// Where the chunks go (cleared first; its memory reused).
    pub out: Vec<GeometryChunk<M, W>>,
}

impl<M: BssrdfModel, const W: usize> Task for BuildGeometry<'_, M, W> {
    type Output = Vec<GeometryChunk<M, W>>;
    const WIDTH: usize = W;
    #[inline(always)]
    fn run(self) -> Self::Output {
        let mut out = self.out;
        out.clear();
        out.extend(self.samples.chunks(W).map(|group| {
            let (q, w) = chunk::<W>(self.ctx, self.px, group);
            (self.model.geometry(self.eta, &q), w)
        }));
        out
    }
}

/// A chunk of kept geometry for the scalar `T` (whose real type is the lanes).
type KeptChunk<M, T> = (
    <M as BssrdfModel>::Geometry<<T as Scalar>::Real>,
    <T as Scalar>::Real,
);

/// `sum_k weight_k S_d,k` over one pixel's kept geometry, in lanes (not yet reduced across them).
pub(super) struct KeptSum<'a, M: BssrdfModel, T: Scalar> {
    pub model: &'a M,
    pub c: &'a Coefficients<T>,
    pub chunks: &'a [KeptChunk<M, T>],
}

impl<M: BssrdfModel, T: Scalar> Task for KeptSum<'_, M, T> {
    type Output = T;
    const WIDTH: usize = <T::Real as Real>::LANES;
    #[inline(always)]
    fn run(self) -> T {
        let mut sum = T::from(0.0);
        for (g, w) in self.chunks {
            sum += self.model.sd_at(self.c, g) * *w;
        }
        sum
    }
}

/// `sum_k weight_k S_d,k` over one pixel's samples, the geometry computed on the way, in lanes.
pub(super) struct SampleSum<'a, M: BssrdfModel, T: Scalar, const W: usize> {
    pub model: &'a M,
    pub c: &'a Coefficients<T>,
    pub ctx: &'a SamplingContext,
    pub px: &'a PixelGeometry,
    pub samples: &'a [Sample],
}

impl<M: BssrdfModel, T: Scalar<Real = Lanes<W>>, const W: usize> Task for SampleSum<'_, M, T, W> {
    type Output = T;
    const WIDTH: usize = W;
    #[inline(always)]
    fn run(self) -> T {
        let mut sum = T::from(0.0);
        for group in self.samples.chunks(W) {
            let (q, w) = chunk::<W>(self.ctx, self.px, group);
            sum += self.model.sd(self.c, &q) * w;
        }
        sum
    }
}

/// `weight_k S_d,k` of every sample of one pixel (for the batch statistics of mc and qmc), in lanes.
pub(super) struct SampleTerms<'a, M: BssrdfModel, const W: usize> {
    pub model: &'a M,
    pub c: &'a Coefficients<Lanes<W>>,
    pub ctx: &'a SamplingContext,
    pub px: &'a PixelGeometry,
    pub samples: &'a [Sample],
}

impl<M: BssrdfModel, const W: usize> Task for SampleTerms<'_, M, W> {
    type Output = Vec<f64>;
    const WIDTH: usize = W;
    #[inline(always)]
    fn run(self) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.samples.len() + W);
        for group in self.samples.chunks(W) {
            let (q, w) = chunk::<W>(self.ctx, self.px, group);
            let terms = self.model.sd(self.c, &q) * w;
            out.extend_from_slice(&terms.0[..group.len()]);
        }
        out
    }
}
