//! The volume-guided inpainting kernels (`shaders/inpaint.wgsl`, `GuidedInpaint`) against
//! their CPU reference: the label pass marks the holes where `Sc` has enough surface mass
//! with its best class; the depth pass gives marked holes the expected hit depth where `Sc`
//! is confident, else the multi-scale fill of known depth that the depth net also starts
//! from (`View::rule_fill_at`), and unmarks holes it has no depth for.

mod common;
use common::*;

use cssc::cloud::{pack_attr, unpack_attr};
use cssc::complete::stages::{
    Filled, GuideView, GuidedInpaint, Inpainter, MapsView, StepView, CHANNELS,
};
use cssc::nets::inputs::View;
use cssc::rng::Rng;
use glam::Vec3;

#[test]
fn guided_inpainting_matches_its_cpu_reference() {
    let (w, h) = (48usize, 36usize);
    let n = w * h;
    let cam = small_camera(Vec3::new(0.0, 0.0, -1.0), w as u32, h as u32);
    let far = 6.0;
    let voxel = 0.05;
    let mut rng = Rng::new(21);
    // known pixels in a band at the top and scattered below; a large empty block at the bottom
    // right that the fill cannot reach from every pixel (radius 16 at most)
    let mut depth = vec![0f32; n];
    let mut attr = vec![0u32; n];
    for i in 0..n {
        let (x, y) = (i % w, i / w);
        let known = y < 6 || (y < 20 && rng.uniform() < 0.3) || (x < 8 && rng.uniform() < 0.5);
        if known {
            depth[i] = 1.0 + 2.0 * rng.uniform();
            attr[i] = pack_attr([rng.below(256) as u8, 9, 9], 1 + rng.below(5) as u8);
        }
    }
    // guidance: a third of the pixels show a surface (mass 1, 0.7 or 0.4 over classes 1..),
    // the rest none
    let mut dc = vec![far; n];
    let mut sc = vec![0f32; n * CHANNELS];
    for i in 0..n {
        let kind = rng.below(9);
        if kind < 3 {
            let mass = [1.0, 0.7, 0.4][kind as usize];
            let hit = 1.0 + 3.0 * rng.uniform();
            dc[i] = mass * hit + (1.0 - mass) * far;
            let (a, b) = (
                1 + rng.below(CHANNELS as u64 - 1),
                1 + rng.below(CHANNELS as u64 - 1),
            );
            sc[i * CHANNELS + a as usize] += 0.6 * mass;
            sc[i * CHANNELS + b as usize] += 0.4 * mass;
        }
    }
    let c = ctx();
    let (sd, sa) = (c.upload(&depth), c.upload(&attr));
    let (gd, gs) = (c.upload(&dc), c.upload(&sc));
    let sv = StepView {
        cam: &cam,
        splat: MapsView {
            depth: &sd,
            attr: &sa,
            offset: 0,
        },
        guide: GuideView {
            depth: &gd,
            seg: &gs,
            offset: 0,
        },
        far,
        voxel,
    };
    let rule = GuidedInpaint::default();
    let view = View {
        width: w,
        height: h,
        depth: depth.clone(),
        rgb: vec![[0; 3]; n],
        label: vec![0; n],
        dc: dc.clone(),
        sc: sc.clone(),
        far,
    };
    let mass =
        |i: usize, from: usize| -> f32 { sc[i * CHANNELS + from..(i + 1) * CHANNELS].iter().sum() };

    // label pass
    let f = rule.label(c, &sv).unwrap();
    let mask: Vec<u32> = c.read(&f.mask, n).unwrap();
    let out: Vec<u32> = c.read(&f.attr, n).unwrap();
    let conf: Vec<f32> = c.read(&f.confidence, n).unwrap();
    let mut marked = 0;
    for i in 0..n {
        let want = depth[i] <= 0.0 && mass(i, 1) >= rule.min_mass;
        assert_eq!(mask[i] == 1, want, "pixel {i}: marked");
        if want {
            marked += 1;
            let s = &sc[i * CHANNELS..(i + 1) * CHANNELS];
            let best = (1..CHANNELS).fold(1, |b, k| if s[k] > s[b] { k } else { b });
            assert_eq!(unpack_attr(out[i]).1 as usize, best, "pixel {i}: class");
            assert_eq!(conf[i], s[best], "pixel {i}: the class's probability");
        } else {
            assert_eq!(out[i], attr[i], "pixel {i}: kept");
            assert_eq!(conf[i], 0.0, "pixel {i}: no fill, no confidence");
        }
    }
    assert!(marked > 50, "{marked} guided holes marked");

    // depth pass with every hole marked: guided (confident) holes from Dc, others filled
    let holes: Vec<u32> = depth.iter().map(|&d| (d <= 0.0) as u32).collect();
    let f = rule
        .depth(
            c,
            &sv,
            Filled {
                depth: c.upload(&depth),
                attr: c.upload(&attr),
                mask: c.upload(&holes),
                confidence: c.zeroed(4 * n as u64),
            },
        )
        .unwrap();
    let mask: Vec<u32> = c.read(&f.mask, n).unwrap();
    let out: Vec<f32> = c.read(&f.depth, n).unwrap();
    let (mut from_dc, mut filled, mut dropped) = (0, 0, 0);
    for i in 0..n {
        if holes[i] == 0 {
            assert_eq!((mask[i], out[i]), (0, depth[i]), "pixel {i}: known kept");
            continue;
        }
        let m = mass(i, 0);
        let want = if m >= rule.confident_mass {
            from_dc += 1;
            Some((dc[i] - (1.0 - m) * far) / m + rule.depth_offset_voxels * voxel)
        } else {
            view.rule_fill_at(i % w, i / w)
        };
        match want {
            Some(d) => {
                assert_eq!(mask[i], 1, "pixel {i}: filled");
                assert!((out[i] - d).abs() < 1e-4, "pixel {i}: {} vs {d}", out[i]);
                filled += 1;
            }
            None => {
                assert_eq!(mask[i], 0, "pixel {i}: no depth, unmarked");
                dropped += 1;
            }
        }
    }
    assert!(
        from_dc > 50 && filled > from_dc + 50 && dropped > 10,
        "{from_dc} {filled} {dropped}"
    );
}
