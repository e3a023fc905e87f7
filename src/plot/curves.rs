//! Loss curves as a PNG: the smoothed training loss (left) and the validation figures (right,
//! in the order of `val.csv`'s columns: blue, red, green, ...; on one axis when all lie in
//! [0, 1], else each scaled to its own range), over steps, with the axis ranges written in a small digit
//! font ([`crate::plot`]).

use super::{Canvas, COLORS};
use anyhow::Result;
use std::path::Path;

const W: usize = 360;
const H: usize = 240;
const PAD: usize = 28;
fn fmt(v: f64) -> String {
    if v != 0.0 && (v.abs() < 0.01 || v.abs() >= 1e4) {
        format!("{v:.1e}")
    } else {
        format!("{v:.3}")
    }
}

/// One panel at `x0`: series of (step, value), each scaled to the common range when
/// `shared`, else to its own.
fn panel(c: &mut Canvas, x0: usize, series: &[Vec<(f64, f64)>], shared: bool) {
    let (l, r, t, b) = (x0 + PAD, x0 + W - 8, 8, H - PAD);
    for x in l..=r {
        c.set(x as i64, b as i64, [0, 0, 0]);
    }
    for y in t..=b {
        c.set(l as i64, y as i64, [0, 0, 0]);
    }
    let all: Vec<(f64, f64)> = series.iter().flatten().copied().collect();
    if all.is_empty() {
        return;
    }
    let xmax = all.iter().map(|p| p.0).fold(1.0, f64::max);
    let range = |pts: &[(f64, f64)]| {
        let lo = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let hi = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        (lo, if hi > lo { hi } else { lo + 1e-9 })
    };
    let common = range(&all);
    if shared {
        c.text(x0 + 2, t, &fmt(common.1));
        c.text(x0 + 2, b - 5, &fmt(common.0));
    }
    c.text(r - 24, b + 4, &format!("{xmax:.0}"));
    c.text(l, b + 4, "0");
    for (k, s) in series.iter().enumerate() {
        let (lo, hi) = if shared { common } else { range(s) };
        let at = |p: &(f64, f64)| {
            (
                l as f64 + (p.0 / xmax) * (r - l) as f64,
                b as f64 - (p.1 - lo) / (hi - lo) * (b - t) as f64,
            )
        };
        let col = COLORS[k % COLORS.len()];
        for w in s.windows(2) {
            c.line(at(&w[0]), at(&w[1]), col);
        }
        if s.len() == 1 {
            let (x, y) = at(&s[0]);
            c.line((x - 1.0, y), (x + 1.0, y), col);
        }
    }
}

/// Figures by name at a step (a row of `val.csv`).
pub type Figures = (u64, Vec<(String, f64)>);

/// Write the curves of a run: `train` (step, smoothed loss) on the left, the figures of `val`
/// on the right.
pub fn plot(path: &Path, train: &[(u64, f64)], val: &[Figures]) -> Result<()> {
    let mut c = Canvas::new(2 * W, H);
    let train: Vec<(f64, f64)> = train.iter().map(|&(k, v)| (k as f64, v)).collect();
    panel(&mut c, 0, &[train], true);
    let names: Vec<&String> = val
        .first()
        .map_or(vec![], |v| v.1.iter().map(|x| &x.0).collect());
    let val: Vec<Vec<(f64, f64)>> = (0..names.len())
        .map(|k| {
            val.iter()
                .filter_map(|(step, v)| v.get(k).map(|x| (*step as f64, x.1)))
                .collect()
        })
        .collect();
    // figures within [0, 1] (IoU, accuracy, SSIM) share one axis; others get their own
    let unit = val.iter().flatten().all(|p| (0.0..=1.0).contains(&p.1));
    panel(&mut c, W, &val, unit);
    c.save(path)
}
