//! CPU reference of [`knn`](super::knn), and its fallback for far outliers: a kd-tree
//! (kiddo) over the targets, queries on all cores.
//!
//! Queries run in the order of a Morton (Z-order) code of their position, so that neighbouring
//! queries walk mostly the same nodes and leaves of the tree while they are in cache (point
//! clouds come in scan or sampling order: uniform sampling over a mesh's faces puts consecutive
//! points anywhere in the room); the results go back to the queries' own order.

use super::knn::{check, check_queries, Nearest};
use anyhow::Result;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

/// CPU reference: kd-tree, queries in parallel in Morton order.
pub fn nearest(targets: &[[f32; 3]], queries: &[[f32; 3]]) -> Result<Nearest> {
    Tree::new(targets)?.nearest(queries)
}

/// A kd-tree over fixed targets, for queries against them again and again (R_pcacc's ground
/// truth at every step).
pub struct Tree {
    tree: ImmutableKdTree<f32, 3>,
}

impl Tree {
    pub fn new(targets: &[[f32; 3]]) -> Result<Self> {
        check(targets, &[])?;
        let tree = ImmutableKdTree::new_from_slice(targets)
            .map_err(|e| anyhow::anyhow!("kd-tree construction failed: {e:?}"))?;
        Ok(Tree { tree })
    }

    /// The nearest target to each of `queries`.
    pub fn nearest(&self, queries: &[[f32; 3]]) -> Result<Nearest> {
        check_queries(queries)?;
        let order = morton_order(queries);
        let res: Vec<(f32, u32)> = order
            .par_iter()
            .map(|&i| {
                let n = self
                    .tree
                    .query(&queries[i as usize])
                    .nearest_one::<SquaredEuclidean<f32>>()
                    .execute();
                (n.distance, n.item)
            })
            .collect();
        let mut out = Nearest {
            d2: vec![0.0; queries.len()],
            index: vec![0; queries.len()],
        };
        for (&i, &(d, t)) in order.iter().zip(&res) {
            out.d2[i as usize] = d;
            out.index[i as usize] = t;
        }
        Ok(out)
    }
}

/// Indices of `points` sorted by the Morton code of their cell in a 2^10 grid over their
/// bounding box (non-finite coordinates were refused by `check`).
fn morton_order(points: &[[f32; 3]]) -> Vec<u32> {
    let (lo, hi) = points
        .iter()
        .fold(([f32::MAX; 3], [f32::MIN; 3]), |(lo, hi), p| {
            (
                [lo[0].min(p[0]), lo[1].min(p[1]), lo[2].min(p[2])],
                [hi[0].max(p[0]), hi[1].max(p[1]), hi[2].max(p[2])],
            )
        });
    let scale: [f32; 3] = std::array::from_fn(|a| 1023.0 / (hi[a] - lo[a]).max(1e-12));
    let mut keyed: Vec<(u32, u32)> = points
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let cell = |a: usize| ((p[a] - lo[a]) * scale[a]).clamp(0.0, 1023.0) as u32;
            let key = spread(cell(0)) | spread(cell(1)) << 1 | spread(cell(2)) << 2;
            (key, i as u32)
        })
        .collect();
    keyed.par_sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// The 10 low bits of `x` spread to every third bit.
fn spread(x: u32) -> u32 {
    let mut x = x & 0x3ff;
    x = (x | x << 16) & 0x030000ff;
    x = (x | x << 8) & 0x0300f00f;
    x = (x | x << 4) & 0x030c30c3;
    (x | x << 2) & 0x09249249
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_interleaves_bits() {
        assert_eq!(spread(0b1), 0b1);
        assert_eq!(spread(0b11), 0b1001);
        assert_eq!(spread(0x3ff), 0x09249249);
        // Every point gets its own nearest in its own slot, whatever the order queried in.
        let pts: Vec<[f32; 3]> = (0..500)
            .map(|i| {
                let f = i as f32;
                [(f * 0.37).sin() * 3.0, (f * 0.11).cos(), f * 0.01]
            })
            .collect();
        let n = nearest(&pts, &pts).unwrap();
        assert!(n.d2.iter().all(|&d| d == 0.0));
        assert!(n.index.iter().enumerate().all(|(i, &t)| t as usize == i));
    }
}
