//! CPU reference of [`knn`](super::knn), and its fallback for far outliers: a kd-tree
//! (kiddo) over the targets, queries on all cores.

use super::knn::{check, Nearest};
use anyhow::Result;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

/// CPU reference: kd-tree, queries in parallel.
pub fn nearest(targets: &[[f32; 3]], queries: &[[f32; 3]]) -> Result<Nearest> {
    check(targets, queries)?;
    let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(targets)
        .map_err(|e| anyhow::anyhow!("kd-tree construction failed: {e:?}"))?;
    let res: Vec<(f32, u32)> = queries
        .par_iter()
        .map(|q| {
            let n = tree
                .query(q)
                .nearest_one::<SquaredEuclidean<f32>>()
                .execute();
            (n.distance, n.item)
        })
        .collect();
    Ok(Nearest {
        d2: res.iter().map(|r| r.0).collect(),
        index: res.iter().map(|r| r.1).collect(),
    })
}
