//! Voxel IoU of SPEC.md: cells `floor((p - o) / e)`; a cell's label is the most frequent label of
//! its points, a tie going to the tied label whose point lies nearest the cell's minimum corner;
//! per-class IoU over cells, their mean over the classes whose union is non-empty, and
//! completion IoU (occupied vs empty). Sort-based (rayon), no hash maps.

use crate::labels::NUM_CLASSES;
use anyhow::{bail, Result};
use rayon::prelude::*;

/// IoU at one cell size, in percent; `None` where a class's union is empty.
#[derive(Clone, Debug, PartialEq)]
pub struct IouRow {
    pub per_class: [Option<f64>; NUM_CLASSES],
    pub mean: Option<f64>,
    pub completion: f64,
}

const BITS: u32 = 21;
const OFF: i64 = 1 << (BITS - 1);

/// Labeled cells of a cloud, sorted by cell key.
fn cells(points: &[[f32; 3]], labels: &[u8], origin: [f64; 3], e: f64) -> Result<Vec<(u64, u8)>> {
    let keyed: Vec<(u64, u8, f64)> = points
        .par_iter()
        .zip(labels.par_iter())
        .map(|(p, &l)| {
            let mut key = 0u64;
            let mut d2 = 0.0;
            for k in 0..3 {
                let t = (p[k] as f64 - origin[k]) / e;
                let c = t.floor();
                let ci = c as i64 + OFF;
                if !(0..(1i64 << BITS)).contains(&ci) {
                    return Err(());
                }
                key = (key << BITS) | ci as u64;
                let frac = (t - c) * e;
                d2 += frac * frac;
            }
            Ok((key, l, d2))
        })
        .collect::<std::result::Result<_, ()>>()
        .or_else(|_| {
            bail!("points lie more than 2^20 cells of {e} m from the origin; use --region")
        })?;
    let mut keyed = keyed;
    keyed.par_sort_unstable_by(|a, b| a.0.cmp(&b.0));
    let mut out = Vec::new();
    let mut i = 0;
    while i < keyed.len() {
        let key = keyed[i].0;
        let mut count = [0u32; NUM_CLASSES + 1];
        let mut nearest = [f64::INFINITY; NUM_CLASSES + 1];
        while i < keyed.len() && keyed[i].0 == key {
            let (_, l, d2) = keyed[i];
            count[l as usize] += 1;
            nearest[l as usize] = nearest[l as usize].min(d2);
            i += 1;
        }
        let top = *count.iter().max().unwrap();
        let label = (0..=NUM_CLASSES)
            .filter(|&l| count[l] == top)
            .min_by(|&a, &b| nearest[a].total_cmp(&nearest[b]).then(a.cmp(&b)))
            .unwrap();
        out.push((key, label as u8));
    }
    Ok(out)
}

/// IoU of `pred` against `gt` at cell edge `e` (meters) with grid origin `origin`.
/// Without labels (`labels = false`) only completion IoU is meaningful; per-class is all `None`.
pub fn iou(
    pred: (&[[f32; 3]], &[u8]),
    gt: (&[[f32; 3]], &[u8]),
    origin: [f64; 3],
    e: f64,
    labels: bool,
) -> Result<IouRow> {
    let a = cells(pred.0, pred.1, origin, e)?;
    let b = cells(gt.0, gt.1, origin, e)?;
    let mut inter = [0u64; NUM_CLASSES + 1];
    let mut union = [0u64; NUM_CLASSES + 1];
    let (mut both, mut either) = (0u64, 0u64);
    let (mut i, mut j) = (0, 0);
    while i < a.len() || j < b.len() {
        let ka = a.get(i).map_or(u64::MAX, |c| c.0);
        let kb = b.get(j).map_or(u64::MAX, |c| c.0);
        either += 1;
        let (la, lb) = if ka == kb {
            both += 1;
            i += 1;
            j += 1;
            (a[i - 1].1, b[j - 1].1)
        } else if ka < kb {
            i += 1;
            (a[i - 1].1, 0xff)
        } else {
            j += 1;
            (0xff, b[j - 1].1)
        };
        for l in 1..=NUM_CLASSES as u8 {
            let (ia, ib) = (la == l, lb == l);
            if ia && ib {
                inter[l as usize] += 1;
            }
            if ia || ib {
                union[l as usize] += 1;
            }
        }
    }
    let mut per_class = [None; NUM_CLASSES];
    if labels {
        for l in 1..=NUM_CLASSES {
            if union[l] > 0 {
                per_class[l - 1] = Some(100.0 * inter[l] as f64 / union[l] as f64);
            }
        }
    }
    let present: Vec<f64> = per_class.iter().flatten().copied().collect();
    let mean = (!present.is_empty()).then(|| present.iter().sum::<f64>() / present.len() as f64);
    let completion = if either == 0 {
        0.0
    } else {
        100.0 * both as f64 / either as f64
    };
    Ok(IouRow {
        per_class,
        mean,
        completion,
    })
}
