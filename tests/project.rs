//! The projection layer: analytic cases, GPU against an independent f64 implementation (sorted
//! plane crossings), finite differences against the analytic backward, GPU backward against the
//! f64 reference, batched action views.

mod common;
use common::*;
use cssc::camera::{action_intrinsics, Camera, Intrinsics, SceneFrame};
use cssc::volume::project::{backward, forward, Volume};
use cssc::volume::{project_cpu, Grid};
use glam::{DVec3, Vec3};

const C: usize = 12;

fn grid() -> Grid {
    Grid {
        origin: [-2.0, 0.0, -2.0],
        voxel_size: 0.2,
        dims: [20, 12, 20],
    }
}

fn camera(w: u32, h: u32) -> Camera {
    let intr = Intrinsics::centred(w, h, w as f32 * 0.9);
    Camera::look_at(
        Vec3::new(0.7, 1.9, 4.3),
        Vec3::new(0.0, 1.0, 0.0),
        Vec3::Y,
        intr,
    )
    .unwrap()
}

fn volume<'a>(g: &'a Grid, v: &'a [f32], s: &'a [f32]) -> Volume<'a> {
    Volume {
        grid: g,
        v,
        s,
        channels: C,
    }
}

fn random_volume(rng: &mut Rng, g: &Grid) -> (Vec<f32>, Vec<f32>) {
    let n = g.voxels();
    let v = (0..n)
        .map(|_| {
            if rng.uniform() < 0.05 {
                rng.range(0.0, 0.3)
            } else {
                rng.range(0.85, 1.0)
            }
        })
        .collect();
    let s = (0..n * C).map(|_| rng.range(-3.0, 3.0)).collect();
    (v, s)
}

/// Independent f64 layer: voxels from sorted plane crossings, then SPEC.md's sums.
fn independent(g: &Grid, v: &[f32], s: &[f32], cam: &Camera, far: f64) -> (Vec<f64>, Vec<f64>) {
    let lo = DVec3::from(g.origin.map(|x| x as f64));
    let vs = g.voxel_size as f64;
    let dims = g.dims.map(|d| d as i64);
    let hi = lo + DVec3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64) * vs;
    let (mut depth, mut seg) = (vec![], vec![]);
    for p in 0..cam.pixels() {
        let (o, d) = project_cpu::pixel_ray(cam, p as u32 % cam.width, p as u32 / cam.width);
        let mut t0: f64 = 0.0;
        let mut t1 = f64::INFINITY;
        for a in 0..3 {
            let (ta, tb) = ((lo[a] - o[a]) / d[a], (hi[a] - o[a]) / d[a]);
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
        let (mut dep, mut trans, mut sg) = (0.0, 1.0, vec![0.0; C]);
        if t0 < t1 {
            let mut ts = vec![t0, t1];
            for a in 0..3 {
                for i in 0..=dims[a] {
                    let t = (lo[a] + i as f64 * vs - o[a]) / d[a];
                    if t > t0 && t < t1 {
                        ts.push(t);
                    }
                }
            }
            ts.sort_by(f64::total_cmp);
            for w in ts.windows(2) {
                if w[1] - w[0] < 1e-12 {
                    continue;
                }
                let m = o + d * (0.5 * (w[0] + w[1]));
                let c: Vec<i64> = (0..3)
                    .map(|a| (((m[a] - lo[a]) / vs).floor() as i64).clamp(0, dims[a] - 1))
                    .collect();
                let k = ((c[0] * dims[1] + c[1]) * dims[2] + c[2]) as usize;
                let e = v[k] as f64;
                let pk = (1.0 - e) * trans;
                dep += pk * w[0];
                let lg = &s[k * C..(k + 1) * C];
                let mx = lg.iter().fold(f64::MIN, |a, &b| a.max(b as f64));
                let ex: Vec<f64> = lg.iter().map(|&x| (x as f64 - mx).exp()).collect();
                let sum: f64 = ex.iter().sum();
                for q in 0..C {
                    sg[q] += pk * ex[q] / sum;
                }
                trans *= e;
            }
        }
        depth.push(dep + trans * far);
        seg.extend(sg);
    }
    (depth, seg)
}

#[test]
fn analytic_cases() {
    let g = grid();
    let n = g.voxels();
    let cam = camera(96, 72);
    let s = vec![0.0; n * C];
    // Empty volume: far plane everywhere, no class mass.
    let v = vec![1.0; n];
    let vol = Volume {
        grid: &g,
        v: &v,
        s: &s,
        channels: C,
    };
    let m = forward(ctx(), &vol, &[cam], 6.0).unwrap().remove(0);
    assert!(m.depth.iter().all(|&d| (d - 6.0).abs() < 1e-6));
    assert!(m.seg.iter().all(|&x| x.abs() < 1e-7));
    // One opaque voxel: its entry depth where rays hit it, far elsewhere.
    let mut v = vec![1.0; n];
    let k = g.index(10, 5, 12);
    v[k] = 0.0;
    let vol = Volume {
        grid: &g,
        v: &v,
        s: &s,
        channels: C,
    };
    let m = forward(ctx(), &vol, &[cam], 6.0).unwrap().remove(0);
    let bmin = DVec3::new(-2.0 + 10.0 * 0.2, 5.0 * 0.2, -2.0 + 12.0 * 0.2);
    let bmax = bmin + DVec3::splat(0.2);
    let mut hits = 0;
    for p in 0..cam.pixels() {
        let (o, d) = project_cpu::pixel_ray(&cam, p as u32 % 96, p as u32 / 96);
        let (ta, tb) = ((bmin - o) / d, (bmax - o) / d);
        let (t0, t1) = (ta.min(tb).max_element(), ta.max(tb).min_element());
        let want = if t0 < t1 { t0 } else { 6.0 };
        if t0 < t1 && t1 - t0 > 1e-3 {
            hits += 1;
            assert!(
                (m.depth[p] as f64 - want).abs() < 1e-4,
                "pixel {p}: {} vs {want}",
                m.depth[p]
            );
            let mass: f32 = m.seg[p * C..(p + 1) * C].iter().sum();
            assert!((mass - 1.0).abs() < 1e-5);
        } else if t0 >= t1 {
            assert!((m.depth[p] - 6.0).abs() < 1e-5);
        }
    }
    assert!(hits > 5, "the voxel must be seen");
}

#[test]
fn gpu_forward_matches_independent_f64() {
    let g = grid();
    let (v, s) = random_volume(&mut Rng::new(31), &g);
    let vol = volume(&g, &v, &s);
    let cam = camera(64, 48);
    let gpu = forward(ctx(), &vol, &[cam], 6.0).unwrap().remove(0);
    let (dw, sw) = independent(&g, &v, &s, &cam, 6.0);
    let good = (0..cam.pixels())
        .filter(|&p| {
            (gpu.depth[p] as f64 - dw[p]).abs() < 1e-3
                && (0..C).all(|q| (gpu.seg[p * C + q] as f64 - sw[p * C + q]).abs() < 1e-3)
        })
        .count();
    assert!(
        good as f64 >= 0.99 * cam.pixels() as f64,
        "{good} of {} pixels agree",
        cam.pixels()
    );
    let cpu = project_cpu::forward(&vol, &[cam], 6.0).remove(0);
    let close = (0..cam.pixels())
        .filter(|&p| (gpu.depth[p] - cpu.depth[p]).abs() < 1e-4)
        .count();
    assert!(close as f64 >= 0.999 * cam.pixels() as f64);
    // Some rays must really composite (not only far plane).
    assert!(gpu.depth.iter().filter(|&&d| d < 5.0).count() > cam.pixels() / 2);
}

#[test]
fn packed_rows_hold_every_class_count() {
    // The packed rows keep two classes a word in 16-bit fixed point: odd counts leave half a
    // word, 16 classes take a third vec4. Each count's probabilities read back within one unit
    // (1/65535) of the f64 softmax and summing to 1, and the forward and backward match the
    // f64 reference.
    let g = Grid {
        origin: [-1.0, 0.0, -1.0],
        voxel_size: 0.2,
        dims: [10, 8, 10],
    };
    let cam = Camera::look_at(
        Vec3::new(0.4, 1.2, 2.6),
        Vec3::new(0.0, 0.7, 0.0),
        Vec3::Y,
        Intrinsics::centred(24, 20, 22.0),
    )
    .unwrap();
    let mut rng = Rng::new(77);
    for c in [1usize, 2, 3, 7, 16] {
        let n = g.voxels();
        let v: Vec<f32> = (0..n).map(|_| rng.range(0.3, 1.0)).collect();
        let s: Vec<f32> = (0..n * c).map(|_| rng.range(-4.0, 4.0)).collect();
        let vol = Volume {
            grid: &g,
            v: &v,
            s: &s,
            channels: c,
        };
        let (rv, sigma) = cssc::volume::project::GpuVolume::upload(ctx(), &vol)
            .unwrap()
            .read(ctx())
            .unwrap();
        assert_eq!(rv, v, "{c} classes: V is stored exactly");
        let exact = project_cpu::sigma_volume(&vol);
        for i in 0..n {
            for k in 0..c {
                let want = exact[i * c + k];
                let got = sigma[i * c + k] as f64;
                assert!(
                    (got - want).abs() <= 1.05 / 65535.0,
                    "{c} classes, voxel {i}: {got} vs {want}"
                );
            }
            let units: f64 = sigma[i * c..(i + 1) * c]
                .iter()
                .map(|&x| (x as f64 * 65535.0).round())
                .sum();
            assert_eq!(units, 65535.0, "{c} classes, voxel {i}: the row sums to 1");
        }
        let gpu = forward(ctx(), &vol, &[cam], 6.0).unwrap().remove(0);
        let cpu = project_cpu::forward(&vol, &[cam], 6.0).remove(0);
        for p in 0..cam.pixels() {
            assert!(
                (gpu.depth[p] - cpu.depth[p]).abs() < 1e-4,
                "{c} classes: depth at {p}"
            );
            for k in 0..c {
                let (a, b) = (gpu.seg[p * c + k], cpu.seg[p * c + k]);
                assert!(
                    (a - b).abs() < 1e-4,
                    "{c} classes: seg at {p}.{k}: {a} vs {b}"
                );
            }
        }
        let gd: Vec<f32> = (0..cam.pixels()).map(|_| rng.range(-1.0, 1.0)).collect();
        let gs: Vec<f32> = (0..cam.pixels() * c)
            .map(|_| rng.range(-1.0, 1.0))
            .collect();
        let gds = std::slice::from_ref(&gd);
        let gss = std::slice::from_ref(&gs);
        let (gv, gsg) = backward(ctx(), &vol, &[cam], 6.0, gds, Some(gss)).unwrap();
        let (cv, csg) = project_cpu::backward(&vol, &[cam], 6.0, gds, Some(gss));
        assert!(
            rel_l2(&gv, &cv) < 1e-3,
            "{c} classes: dL/dV rel L2 {}",
            rel_l2(&gv, &cv)
        );
        assert!(
            rel_l2(&gsg, &csg) < 1e-3,
            "{c} classes: dL/ds rel L2 {}",
            rel_l2(&gsg, &csg)
        );
    }
}

#[test]
fn transparent_bricks_are_stepped_through_exactly() {
    // A mostly empty room (V = 1, as the classical volume leaves free and unseen space) on a
    // grid that is no multiple of the 4-voxel bricks, with a few surfaces and a haze: the
    // forward steps through the clear bricks without reading them and must still match.
    let g = Grid {
        origin: [-2.0, 0.0, -2.0],
        voxel_size: 0.2,
        dims: [21, 11, 19],
    };
    let mut rng = Rng::new(57);
    let (_, s) = random_volume(&mut rng, &g);
    let [nx, ny, nz] = g.dims.map(|d| d as usize);
    let mut v = vec![1.0f32; g.voxels()];
    for x in 0..nx {
        for y in 0..ny {
            for z in 0..nz {
                let i = (x * ny + y) * nz + z;
                if z == nz - 2 || y == 0 || (x == 9 && y > 3) {
                    v[i] = 0.05; // a back wall, the floor, a thin panel
                } else if (12..15).contains(&x) && (4..7).contains(&y) && z < 8 {
                    v[i] = 0.93; // haze
                } else if rng.uniform() < 0.003 {
                    v[i] = rng.range(0.0, 0.5); // specks
                }
            }
        }
    }
    let vol = volume(&g, &v, &s);
    let cam = camera(96, 72);
    let gpu = forward(ctx(), &vol, &[cam], 6.0).unwrap().remove(0);
    let cpu = project_cpu::forward(&vol, &[cam], 6.0).remove(0);
    let close = (0..cam.pixels())
        .filter(|&p| {
            (gpu.depth[p] - cpu.depth[p]).abs() < 1e-4
                && (0..C).all(|q| (gpu.seg[p * C + q] - cpu.seg[p * C + q]).abs() < 1e-4)
        })
        .count();
    assert!(
        close as f64 >= 0.999 * cam.pixels() as f64,
        "{close} of {} pixels agree",
        cam.pixels()
    );
    let hit = gpu.depth.iter().filter(|&&d| d < 5.9).count();
    assert!(hit > cam.pixels() / 2, "{hit} rays reach a surface");
}

#[test]
fn backward_matches_finite_differences_and_gpu() {
    let g = Grid {
        origin: [-1.0, 0.0, -1.0],
        voxel_size: 0.25,
        dims: [8, 6, 8],
    };
    let mut rng = Rng::new(77);
    let n = g.voxels();
    let v: Vec<f32> = (0..n).map(|_| rng.range(0.2, 0.95)).collect();
    let s: Vec<f32> = (0..n * C).map(|_| rng.range(-2.0, 2.0)).collect();
    let cam = Camera::look_at(
        Vec3::new(0.4, 1.2, 3.0),
        Vec3::new(0.0, 0.7, 0.0),
        Vec3::Y,
        Intrinsics::centred(24, 18, 22.0),
    )
    .unwrap();
    let gd: Vec<f32> = (0..cam.pixels()).map(|_| rng.range(-1.0, 1.0)).collect();
    let gs: Vec<f32> = (0..cam.pixels() * C)
        .map(|_| rng.range(-1.0, 1.0))
        .collect();
    let vol = Volume {
        grid: &g,
        v: &v,
        s: &s,
        channels: C,
    };
    let (av, asg) = project_cpu::backward(
        &vol,
        &[cam],
        6.0,
        std::slice::from_ref(&gd),
        Some(std::slice::from_ref(&gs)),
    );
    let loss = |v: &[f32], s: &[f32]| -> f64 {
        let vol = Volume {
            grid: &g,
            v,
            s,
            channels: C,
        };
        let m = project_cpu::forward(&vol, &[cam], 6.0).remove(0);
        // Recompute in f64 from the f32 maps' inputs: use the reference's own f64 sums.
        m.depth
            .iter()
            .zip(&gd)
            .map(|(a, b)| *a as f64 * *b as f64)
            .sum::<f64>()
            + m.seg
                .iter()
                .zip(&gs)
                .map(|(a, b)| *a as f64 * *b as f64)
                .sum::<f64>()
    };
    let h = 1e-2f32;
    let mut checked = 0;
    for _ in 0..12 {
        let k = rng.below(n as u64) as usize;
        if av[k].abs() < 1e-3 {
            continue;
        }
        let (mut vp, mut vm) = (v.clone(), v.clone());
        vp[k] += h;
        vm[k] -= h;
        let fd = (loss(&vp, &s) - loss(&vm, &s)) / (2.0 * h as f64);
        assert!(
            (fd - av[k]).abs() <= 2e-2 * av[k].abs().max(0.05),
            "dL/dV[{k}]: fd {fd} analytic {}",
            av[k]
        );
        let q = rng.below((n * C) as u64) as usize;
        let (mut sp, mut sm) = (s.clone(), s.clone());
        sp[q] += h;
        sm[q] -= h;
        let fd = (loss(&v, &sp) - loss(&v, &sm)) / (2.0 * h as f64);
        assert!(
            (fd - asg[q]).abs() <= 2e-2 * asg[q].abs().max(0.05),
            "dL/ds[{q}]: fd {fd} analytic {}",
            asg[q]
        );
        checked += 1;
    }
    assert!(checked >= 6);
    let (gv, gsg) = backward(
        ctx(),
        &vol,
        &[cam],
        6.0,
        std::slice::from_ref(&gd),
        Some(std::slice::from_ref(&gs)),
    )
    .unwrap();
    assert!(rel_l2(&gv, &av) < 5e-3, "dL/dV rel L2 {}", rel_l2(&gv, &av));
    assert!(
        rel_l2(&gsg, &asg) < 5e-3,
        "dL/ds rel L2 {}",
        rel_l2(&gsg, &asg)
    );
    // Depth gradient alone leaves dL/ds at zero.
    let (_, gs0) = backward(ctx(), &vol, &[cam], 6.0, &[gd], None).unwrap();
    assert!(gs0.iter().all(|&x| x == 0.0));
}

#[test]
fn batched_action_views_match_reference() {
    let g = grid();
    let (v, s) = random_volume(&mut Rng::new(12), &g);
    let vol = volume(&g, &v, &s);
    let frame = SceneFrame::new(Vec3::new(0.0, 1.2, 0.0), Vec3::new(0.0, 1.5, 3.0));
    let cams = frame.action_cameras(action_intrinsics(32));
    let gpu = forward(ctx(), &vol, &cams, 6.0).unwrap();
    let cpu = project_cpu::forward(&vol, &cams, 6.0);
    assert_eq!(gpu.len(), 20);
    for (k, (a, b)) in gpu.iter().zip(&cpu).enumerate() {
        let ok = a
            .depth
            .iter()
            .zip(&b.depth)
            .filter(|(x, y)| (*x - *y).abs() < 1e-3)
            .count();
        assert!(ok as f64 >= 0.99 * a.depth.len() as f64, "view {k}");
    }
    // A resident volume projects repeatedly without re-uploading, with the same maps.
    let resident = cssc::volume::project::GpuVolume::upload(ctx(), &vol).unwrap();
    for _ in 0..2 {
        let again = cssc::volume::project::project(ctx(), &resident, &cams, 6.0).unwrap();
        assert_eq!(again.read(ctx()).unwrap(), gpu);
        let (_, _, offset) = again.buffers(3);
        assert_eq!(offset, 3 * 32 * 32);
    }
    // The previews (the class each pixel's picture shows, found on the GPU) are
    // labels::probs_color's choice on the probabilities read back, black ones included.
    let shown = cssc::volume::project::project(ctx(), &resident, &cams, 6.0)
        .unwrap()
        .read_previews(ctx())
        .unwrap();
    let (mut black, mut classes) = (0, std::collections::BTreeSet::new());
    for (p, m) in shown.iter().zip(&gpu) {
        assert_eq!(p.depth, m.depth);
        for (&k, probs) in p.class.iter().zip(m.seg.chunks(C)) {
            let want = cssc::labels::probs_color(probs);
            let got = cssc::labels::PALETTE
                .get(k as usize)
                .copied()
                .unwrap_or([0; 3]);
            assert_eq!(got, want, "class {k} for {probs:?}");
            if k == cssc::volume::project::Preview::NONE {
                black += 1;
            } else {
                classes.insert(k);
            }
        }
    }
    assert!(
        black > 0 && classes.len() > 3,
        "{black} black, classes {classes:?}"
    );
    let gd: Vec<Vec<f32>> = cams.iter().map(|c| vec![1.0; c.pixels()]).collect();
    let (gv, _) = backward(ctx(), &vol, &cams, 6.0, &gd, None).unwrap();
    let (av, _) = project_cpu::backward(&vol, &cams, 6.0, &gd, None);
    assert!(rel_l2(&gv, &av) < 5e-3);
}

#[test]
fn bad_volumes_are_refused() {
    let g = grid();
    let n = g.voxels();
    let cam = camera(8, 6);
    let s = vec![0.0; n * C];
    let bad_v = vec![1.5; n];
    let e = forward(
        ctx(),
        &Volume {
            grid: &g,
            v: &bad_v,
            s: &s,
            channels: C,
        },
        &[cam],
        6.0,
    )
    .unwrap_err();
    assert!(format!("{e}").contains("probability"));
    let v = vec![1.0; n];
    let mut bad_s = s.clone();
    bad_s[5] = f32::NAN;
    assert!(forward(
        ctx(),
        &Volume {
            grid: &g,
            v: &v,
            s: &bad_s,
            channels: C
        },
        &[cam],
        6.0
    )
    .is_err());
    assert!(forward(
        ctx(),
        &Volume {
            grid: &g,
            v: &v[..10],
            s: &s,
            channels: C
        },
        &[cam],
        6.0
    )
    .is_err());
    // A grid longer along an axis than the device's 3D textures hold is refused, naming it.
    let max = ctx().limits.max_texture_dimension_3d;
    let long = Grid {
        origin: [0.0; 3],
        voxel_size: 0.01,
        dims: [max + 1, 1, 1],
    };
    let (lv, ls) = (vec![0.5; long.voxels()], vec![0.0; long.voxels()]);
    let e = forward(
        ctx(),
        &Volume {
            grid: &long,
            v: &lv,
            s: &ls,
            channels: 1,
        },
        &[cam],
        6.0,
    )
    .unwrap_err();
    assert!(
        format!("{e:#}").contains(&format!("at most {max} voxels")),
        "{e:#}"
    );
    // A camera looking away sees only the far plane (handled, not refused).
    let away = Camera::look_at(
        Vec3::new(0.0, 1.0, 5.0),
        Vec3::new(0.0, 1.0, 10.0),
        Vec3::Y,
        cam.intrinsics(),
    )
    .unwrap();
    let m = forward(
        ctx(),
        &Volume {
            grid: &g,
            v: &v,
            s: &s,
            channels: C,
        },
        &[away],
        6.0,
    )
    .unwrap()
    .remove(0);
    assert!(m.depth.iter().all(|&d| d == 6.0));
    // A camera inside the grid: rays start at the camera (first entry depth 0), as the reference.
    let mut rng = Rng::new(3);
    let (v, s) = random_volume(&mut rng, &g);
    let vol = Volume {
        grid: &g,
        v: &v,
        s: &s,
        channels: C,
    };
    let inside = Camera::look_at(
        Vec3::new(0.1, 1.1, 0.2),
        Vec3::new(0.0, 1.0, -1.0),
        Vec3::Y,
        cam.intrinsics(),
    )
    .unwrap();
    let a = forward(ctx(), &vol, &[inside], 6.0).unwrap().remove(0);
    let b = project_cpu::forward(&vol, &[inside], 6.0).remove(0);
    for (x, y) in a.depth.iter().zip(&b.depth) {
        assert!(
            x.is_finite() && *x <= 6.0 && (x - y).abs() < 1e-3,
            "{x} vs {y}"
        );
    }
}

/// The layer on the tape (joint training's path into the volume net): its outputs are the
/// forward pass's and its gradients, for a loss weighting both outputs, are the backward
/// pass's (itself checked against finite differences above).
#[test]
fn tape_op_matches_forward_and_backward() {
    use cssc::nn::ops;
    use cssc::nn::tape::Tape;
    use cssc::nn::Tensor;
    use std::sync::Arc;
    let ctx = ctx();
    let g = grid();
    let mut rng = Rng::new(31);
    let (v, s) = random_volume(&mut rng, &g);
    let cams = [camera(24, 16), camera(24, 16)];
    let far = 6.0;
    let n = g.voxels();
    let t = Tape::new(ctx);
    let vt = t.leaf(Arc::new(Tensor::from_slice(ctx, &[n], &v).unwrap()));
    let st = t.leaf(Arc::new(Tensor::from_slice(ctx, &[n, C], &s).unwrap()));
    let (d, sc) = cssc::volume::project::project_on_tape(&t, &g, C, &vt, &st, &cams, far).unwrap();
    let px = cams[0].pixels();
    let wd = rng.fill(2 * px, -1.0, 1.0);
    let ws = rng.fill(2 * px * C, -1.0, 1.0);
    let want = forward(ctx, &volume(&g, &v, &s), &cams, far).unwrap();
    let dv = d.read(ctx).unwrap();
    let sv = sc.read(ctx).unwrap();
    for k in 0..2 {
        assert_eq!(&dv[k * px..(k + 1) * px], &want[k].depth[..]);
        assert_eq!(&sv[k * px * C..(k + 1) * px * C], &want[k].seg[..]);
    }
    let wdt = cssc::nn::tape::Var::constant(Tensor::from_slice(ctx, &[2, 1, 16, 24], &wd).unwrap());
    let wst = cssc::nn::tape::Var::constant(Tensor::from_slice(ctx, &[2, px, C], &ws).unwrap());
    let loss = ops::add(
        &t,
        &ops::sum_scaled(&t, &ops::mul(&t, &d, &wdt).unwrap(), 1.0).unwrap(),
        &ops::sum_scaled(&t, &ops::mul(&t, &sc, &wst).unwrap(), 1.0).unwrap(),
    )
    .unwrap();
    let grads = t.backward(&loss).unwrap();
    let gd: Vec<Vec<f32>> = (0..2).map(|k| wd[k * px..(k + 1) * px].to_vec()).collect();
    let gs: Vec<Vec<f32>> = (0..2)
        .map(|k| ws[k * px * C..(k + 1) * px * C].to_vec())
        .collect();
    let (bv, bs) = backward(ctx, &volume(&g, &v, &s), &cams, far, &gd, Some(&gs)).unwrap();
    let as64 = |x: &[f32]| x.iter().map(|&a| a as f64).collect::<Vec<_>>();
    let ev = rel_l2(&grads.of(&vt).unwrap().read(ctx).unwrap(), &as64(&bv));
    let es = rel_l2(&grads.of(&st).unwrap().read(ctx).unwrap(), &as64(&bs));
    assert!(ev < 1e-5 && es < 1e-5, "dV {ev}, dS {es}");
    assert!(bv.iter().any(|&x| x != 0.0) && bs.iter().any(|&x| x != 0.0));
}

/// The volumes the method produces: exact zeros and ones (the classical volume), vanishing and
/// nearly-opaque probabilities (a net's sigmoid), so rays stop on their first voxel, cross long
/// transparent runs and divide by tiny `V` in the backward's suffix form. Every voxel's gradient
/// agrees with the f64 reference, and two runs agree bit for bit (fixed-point sums).
#[test]
fn backward_is_exact_and_reproducible_on_hard_volumes() {
    let g = grid();
    let mut rng = Rng::new(5);
    let n = g.voxels();
    let v: Vec<f32> = (0..n)
        .map(|_| match rng.below(6) {
            0 => 0.0,
            1 => 1e-6,
            2 => 1e-3,
            3 => rng.range(0.0, 1.0),
            _ => 1.0,
        })
        .collect();
    let s: Vec<f32> = (0..n * C).map(|_| rng.range(-4.0, 4.0)).collect();
    let vol = volume(&g, &v, &s);
    let cams = vec![camera(40, 30), camera(33, 17)];
    let gd: Vec<Vec<f32>> = cams
        .iter()
        .map(|c| (0..c.pixels()).map(|_| rng.range(-1.0, 1.0)).collect())
        .collect();
    let gs: Vec<Vec<f32>> = cams
        .iter()
        .map(|c| (0..c.pixels() * C).map(|_| rng.range(-1.0, 1.0)).collect())
        .collect();
    let (gv, gsg) = backward(ctx(), &vol, &cams, 6.0, &gd, Some(&gs)).unwrap();
    let (av, asg) = project_cpu::backward(&vol, &cams, 6.0, &gd, Some(&gs));
    for (name, got, want) in [("dL/dV", &gv, &av), ("dL/ds", &gsg, &asg)] {
        let scale = want.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(scale > 0.1, "{name}: the rays must reach the volume");
        for (i, (a, b)) in got.iter().zip(want.iter()).enumerate() {
            assert!(
                (*a as f64 - b).abs() <= 1e-5 * scale + 1e-4 * b.abs(),
                "{name}[{i}]: GPU {a} reference {b} (largest {scale})"
            );
        }
    }
    let (gv2, gsg2) = backward(ctx(), &vol, &cams, 6.0, &gd, Some(&gs)).unwrap();
    assert_eq!(
        gv.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        gv2.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    );
    assert_eq!(
        gsg.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        gsg2.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    );
}

/// Rays of hundreds of voxels: the kernel's per-ray history of steps (512 voxels) holds those
/// of a 240 x 8 x 240 grid (over 300 voxels here), and grids whose rays could visit more than
/// it holds (300 x 8 x 300: up to 606 voxels) take the two-walk kernel.
#[test]
fn backward_walks_long_rays() {
    for dims in [[240, 8, 240], [300, 8, 300]] {
        long_ray(dims);
    }
}

fn long_ray(dims: [u32; 3]) {
    let g = Grid {
        origin: [-6.0, 0.0, -6.0],
        voxel_size: 0.05,
        dims,
    };
    let n = g.voxels();
    let mut rng = Rng::new(9);
    let v: Vec<f32> = (0..n).map(|_| rng.range(0.995, 1.0)).collect();
    let s: Vec<f32> = (0..n * C).map(|_| rng.range(-1.0, 1.0)).collect();
    let vol = volume(&g, &v, &s);
    let cam = Camera::look_at(
        Vec3::new(-5.87, 0.21, -5.93),
        Vec3::new(6.0, 0.23, 1.7),
        Vec3::Y,
        Intrinsics::centred(16, 4, 30.0),
    )
    .unwrap();
    let gd = vec![vec![1.0; cam.pixels()]];
    let gs = vec![(0..cam.pixels() * C)
        .map(|_| rng.range(-1.0, 1.0))
        .collect()];
    let (gv, gsg) = backward(ctx(), &vol, &[cam], 20.0, &gd, Some(&gs)).unwrap();
    let (av, asg) = project_cpu::backward(&vol, &[cam], 20.0, &gd, Some(&gs));
    let steps = project_cpu::walk(
        &vol,
        project_cpu::pixel_ray(&cam, 8, 2).0,
        project_cpu::pixel_ray(&cam, 8, 2).1,
    )
    .len();
    assert!(steps > 300, "the ray crosses {steps} voxels");
    assert!(
        rel_l2(&gv, &av) < 1e-4,
        "{dims:?}: dL/dV rel L2 {}",
        rel_l2(&gv, &av)
    );
    assert!(
        rel_l2(&gsg, &asg) < 1e-4,
        "{dims:?}: dL/ds rel L2 {}",
        rel_l2(&gsg, &asg)
    );
}
