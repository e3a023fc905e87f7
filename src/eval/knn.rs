//! Exact nearest-neighbour search: a uniform grid on the GPU (`shaders/knn.wgsl`) and the CPU
//! reference, a kd-tree (`kiddo`).
//!
//! How it works: the target cloud is cut into chunks that fit one storage binding; each chunk is
//! counting-sorted by grid cell on the host (cell edge = largest extent / cbrt(4 n), at most 2^24
//! cells), uploaded with its cell offsets, and every query scans shells of cells outwards until
//! no unvisited cell can hold a nearer point. Queries that a chunk leaves open after
//! [`MAX_RINGS`] shells (far outliers) are answered by a kd-tree of that chunk. Results of the
//! chunks combine by the smaller (distance, index).

use crate::gpu::kernels;
use crate::gpu::kernels::knn::Params;
use crate::gpu::{at, GpuContext, Groups};
use anyhow::{bail, Result};
use rayon::prelude::*;

/// Shells scanned on the GPU before a query is handed to the kd-tree.
pub const MAX_RINGS: u32 = 6;
const QUERY_BLOCK: usize = 64 * 4;

/// Nearest target of every query: squared distance and target index.
#[derive(Clone, Debug, PartialEq)]
pub struct Nearest {
    pub d2: Vec<f32>,
    pub index: Vec<u32>,
}

impl Nearest {
    fn merge(&mut self, other: &Nearest) {
        for i in 0..self.d2.len() {
            if (other.d2[i], other.index[i]) < (self.d2[i], self.index[i]) {
                self.d2[i] = other.d2[i];
                self.index[i] = other.index[i];
            }
        }
    }
}

pub(super) fn check(targets: &[[f32; 3]], queries: &[[f32; 3]]) -> Result<()> {
    if targets.is_empty() {
        bail!("nearest-neighbour search needs at least one target point");
    }
    if targets.len() > u32::MAX as usize - 1 {
        bail!("too many target points ({})", targets.len());
    }
    check_queries(targets)?;
    check_queries(queries)
}

pub(super) fn check_queries(points: &[[f32; 3]]) -> Result<()> {
    if !points.par_iter().all(|p| p.iter().all(|v| v.is_finite())) {
        bail!("nearest-neighbour search got non-finite coordinates");
    }
    Ok(())
}

/// A target chunk sorted by cell: points as `[x, y, z, original index]` bits, cell offsets.
struct Grid {
    origin: [f32; 3],
    cell: f32,
    dims: [u32; 3],
    sorted: Vec<[u32; 4]>,
    cell_start: Vec<u32>,
}

fn build_grid(targets: &[[f32; 3]], base: u32) -> Grid {
    let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
    for p in targets {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let extent = (0..3).map(|k| hi[k] - lo[k]).fold(0f32, f32::max).max(1e-6);
    let mut cell = extent / (4.0 * targets.len() as f32).cbrt().max(1.0);
    let dims = loop {
        let d: [u32; 3] =
            std::array::from_fn(|k| (((hi[k] - lo[k]) / cell).floor() as u32 + 1).max(1));
        if (d[0] as u64) * (d[1] as u64) * (d[2] as u64) <= 1 << 24 {
            break d;
        }
        cell *= 1.25;
    };
    let inv = 1.0 / cell;
    let cell_of = |p: &[f32; 3]| -> usize {
        let c: [u32; 3] = std::array::from_fn(|k| {
            (((p[k] - lo[k]) * inv).floor().max(0.0) as u32).min(dims[k] - 1)
        });
        ((c[2] * dims[1] + c[1]) * dims[0] + c[0]) as usize
    };
    let ids: Vec<u32> = targets.par_iter().map(|p| cell_of(p) as u32).collect();
    let ncells = (dims[0] * dims[1] * dims[2]) as usize;
    let mut cell_start = vec![0u32; ncells + 1];
    for &id in &ids {
        cell_start[id as usize + 1] += 1;
    }
    for c in 0..ncells {
        cell_start[c + 1] += cell_start[c];
    }
    let mut fill = cell_start.clone();
    let mut sorted = vec![[0u32; 4]; targets.len()];
    for (i, p) in targets.iter().enumerate() {
        let slot = &mut fill[ids[i] as usize];
        sorted[*slot as usize] = [
            p[0].to_bits(),
            p[1].to_bits(),
            p[2].to_bits(),
            base + i as u32,
        ];
        *slot += 1;
    }
    Grid {
        origin: lo,
        cell,
        dims,
        sorted,
        cell_start,
    }
}

/// Largest target chunk on `ctx` (bounded by the binding limit of the sorted points).
pub fn target_chunk(ctx: &GpuContext) -> usize {
    ((ctx.max_binding() / 16) as usize).min(4 << 20)
}

/// Nearest target of every query on the GPU (exact; see the module docs).
pub fn nearest_gpu(
    ctx: &GpuContext,
    targets: &[[f32; 3]],
    queries: &[[f32; 3]],
) -> Result<Nearest> {
    nearest_gpu_chunked(ctx, targets, queries, target_chunk(ctx))
}

/// [`nearest_gpu`] with an explicit target chunk size (tests force several chunks).
pub fn nearest_gpu_chunked(
    ctx: &GpuContext,
    targets: &[[f32; 3]],
    queries: &[[f32; 3]],
    chunk: usize,
) -> Result<Nearest> {
    check(targets, queries)?;
    let mut best = Nearest {
        d2: vec![f32::INFINITY; queries.len()],
        index: vec![u32::MAX; queries.len()],
    };
    if queries.is_empty() {
        return Ok(best);
    }
    let qchunk = ((ctx.max_binding() / 16) as usize)
        .min(ctx.limits.max_compute_workgroups_per_dimension as usize * QUERY_BLOCK);
    let packed_queries: Vec<[f32; 4]> = queries.iter().map(|q| [q[0], q[1], q[2], 0.0]).collect();
    for (ci, tchunk) in targets.chunks(chunk.max(1)).enumerate() {
        let base = (ci * chunk) as u32;
        let grid = build_grid(tchunk, base);
        let tbuf = ctx.upload(&grid.sorted);
        let sbuf = ctx.upload(&grid.cell_start);
        let mut part = Nearest {
            d2: Vec::with_capacity(queries.len()),
            index: Vec::with_capacity(queries.len()),
        };
        for qs in packed_queries.chunks(qchunk) {
            let params = Params {
                origin: grid.origin,
                cell: grid.cell,
                dims: grid.dims,
                num_queries: qs.len() as u32,
                max_rings: MAX_RINGS,
                ..Default::default()
            };
            let qbuf = ctx.upload(qs);
            let rbuf = ctx.scratch(qs.len() as u64 * 8);
            ctx.dispatch(
                kernels::knn::QUERY,
                &params,
                &[at(1, &tbuf), at(2, &sbuf), at(3, &qbuf), at(4, &rbuf)],
                Groups::Spill(qs.len().div_ceil(QUERY_BLOCK) as u64),
            )?;
            let r: Vec<[u32; 2]> = ctx.read(&rbuf, qs.len())?;
            part.d2.extend(r.iter().map(|v| f32::from_bits(v[0])));
            part.index.extend(r.iter().map(|v| v[1]));
        }
        // Far outliers the shells did not settle: the kd-tree of this chunk answers them.
        let open: Vec<usize> = (0..queries.len())
            .filter(|&i| part.index[i] == u32::MAX)
            .collect();
        if !open.is_empty() {
            let qs: Vec<[f32; 3]> = open.iter().map(|&i| queries[i]).collect();
            let r = super::knn_cpu::nearest(tchunk, &qs)?;
            for (k, &i) in open.iter().enumerate() {
                part.d2[i] = r.d2[k];
                part.index[i] = base + r.index[k];
            }
        }
        best.merge(&part);
    }
    Ok(best)
}
