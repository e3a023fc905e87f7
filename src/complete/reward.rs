//! The seed's rewards (SPEC.md), computed each step when ground truth is given:
//! `R_acc = -(L1(D) + L1(I) + L1(S)) / (3 |Omega|)` over the step view's hole pixels (depth in
//! meters, color in [0, 1] averaged over channels, labels as a 0/1 mismatch; an unfilled hole
//! counts as depth 0, black, label 0), `R_hole = (Area(P_{i-1}) - Area(P_i)) / Area(P_0) - 1`
//! (1 at termination), `R_pcacc` = share of new points whose label equals their nearest
//! ground-truth point's, `R_total = 0.05 R_acc + (R_pcacc - 1) + 0.1 R_hole`.

use super::GroundTruth;
use crate::cloud::PointCloud;
use crate::gpu::GpuContext;
use crate::render::ViewMaps;
use anyhow::Result;
use serde::Serialize;

pub const ALPHA: f64 = 0.05;
pub const BETA: f64 = 1.0;
pub const GAMMA: f64 = 0.1;
/// Discount of the agent's returns.
pub const DELTA: f64 = 0.9;

#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Rewards {
    pub acc: f64,
    pub hole: f64,
    pub pcacc: f64,
    pub total: f64,
}

/// `R_acc` of inpainted maps against ground truth over the `holes` (true = hole) pixels.
pub fn r_acc(inpainted: &ViewMaps, gt: &ViewMaps, holes: &[bool]) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (i, &h) in holes.iter().enumerate() {
        if !h {
            continue;
        }
        n += 1;
        sum += (inpainted.depth[i] as f64 - gt.depth[i] as f64).abs();
        sum += (0..3)
            .map(|c| (inpainted.rgb[i][c] as f64 - gt.rgb[i][c] as f64).abs() / 255.0)
            .sum::<f64>()
            / 3.0;
        sum += (inpainted.label[i] != gt.label[i]) as u8 as f64;
    }
    if n == 0 {
        0.0
    } else {
        -sum / (3.0 * n as f64)
    }
}

/// `R_hole`; 1 at termination.
pub fn r_hole(prev_area: u64, area: u64, area0: u64, terminal: bool) -> f64 {
    if terminal {
        1.0
    } else {
        (prev_area as f64 - area as f64) / area0.max(1) as f64 - 1.0
    }
}

/// `R_pcacc`: share of `new` points labeled like their nearest ground-truth point (1 when none;
/// the nearest by the faster backend on `ctx`, as `cssc eval` takes it: on a CPU adapter the
/// ground truth's kd-tree, built at the first step and queried at each, where the GPU grid
/// rebuilt over the ground truth every step cost more than the queries of the step's new
/// points).
pub fn r_pcacc(ctx: &GpuContext, new: &PointCloud, gt: &GroundTruth) -> Result<f64> {
    if new.is_empty() || gt.cloud.is_empty() {
        return Ok(1.0);
    }
    let near = gt.nearest(ctx, &new.positions)?;
    let same = near
        .index
        .iter()
        .zip(&new.labels)
        .filter(|(&g, &l)| gt.cloud.labels[g as usize] == l)
        .count();
    Ok(same as f64 / new.len() as f64)
}

pub fn total(acc: f64, pcacc: f64, hole: f64) -> f64 {
    ALPHA * acc + BETA * (pcacc - 1.0) + GAMMA * hole
}
