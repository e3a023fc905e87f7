//! Convolution 2-D / 3-D (groups = 1): forward, backward-data and backward-weight as
//! register-blocked implicit GEMM in `shaders/conv.wgsl`; [`conv_cpu`](super::conv_cpu) is the
//! float64 reference.
//!
//! How it works: a 2-D convolution is the 3-D one with D = 1, so one kernel family serves both.
//! Each invocation computes `PB` output positions x `OCB` channels, reading the weights of its
//! channel block at addresses that are the same across SIMD lanes. Backward-data walks input
//! positions one stride phase at a time so that every lane agrees on which taps contribute.
//! Backward-weight sums over chunks of output rows into partials (one extra lane sums the bias
//! gradient), then `reduce_weight` / `reduce_bias` add the chunks onto `dw` / `db`.
//!
//! Layers with rows of 3 taps at stride 1 and "same" padding over planes of a multiple of 4
//! values (most decoder, U-Net and volume-net layers, [`row3`]) take the row-window kernels
//! instead (rows that do not start on a vec4, such as the volume net's 30-wide ones, read one
//! more vec4 a window and shift it by the row's start modulo 4: the `ROW4` constant):
//! `forward_row3` for the forward pass and, with the kernel turned around, for backward_data
//! (each invocation owns 8 consecutive positions of two rows and reads the input rows as
//! aligned vec4 windows, a sixth of the loads), and `backward_weight_row3` where the kernel has 3 rows
//! (a lane owns one input channel's 3 x 3 taps of one kernel plane and slides vec4 windows along
//! its three input rows). docs/benchmarks.md "Row-window convolutions" has the figures.

use super::tape::{Tape, Var};
use super::tensor::Tensor;
pub use crate::gpu::kernels::conv::Pack;
use crate::gpu::kernels::conv::Params;
use crate::gpu::kernels::{self, Kernel, Specialisation};
use crate::gpu::GpuContext;
use crate::gpu::{at, groups, Bind, GpuBuffer, Groups, Usage};
use anyhow::{bail, Result};

/// Positions per invocation (`PB` in the shader).
/// Invocations per workgroup of the convolution passes (`CWG`).
const CWG: usize = 64;
const PB: usize = 8;
const WB: usize = 8;
/// Workgroups a backward-weight dispatch should have at least (lavapipe runs one dispatch at
/// a time, spreading its workgroups over the cores).
const MIN_GROUPS: usize = 4;
/// Bytes of one packed uniform segment (64 KiB, the smallest uniform binding limit WebGPU
/// allows, aligned for any offset rule).
const SEG_BYTES: u64 = 65536;

/// The channel block of a pass (`OCB` in the shader): 16 channels per invocation, or 8 / 4 (the
/// `conv_ocb8` / `conv_ocb4` specialisations of the family) where a layer has no more, so thin
/// layers do not multiply-add zero weights.
#[derive(Clone, Copy, Debug)]
struct Blocking {
    ocb: usize,
    /// The family's specialisation for `ocb` (none at 16, the family's own).
    spec: Option<&'static Specialisation>,
}

impl Blocking {
    fn for_channels(c: usize) -> Blocking {
        if c <= 4 {
            Blocking {
                ocb: 4,
                spec: Some(&kernels::CONV_OCB4),
            }
        } else if c <= 8 {
            Blocking {
                ocb: 8,
                spec: Some(&kernels::CONV_OCB8),
            }
        } else {
            Blocking {
                ocb: 16,
                spec: None,
            }
        }
    }

    /// Kernel `k` of the convolution family at this blocking.
    fn kernel(self, k: Kernel) -> Kernel {
        self.spec.map_or(k, |s| k.specialised(s))
    }

    /// Rows of `ocb` floats in one segment.
    fn seg_rows(self) -> usize {
        SEG_BYTES as usize / (4 * self.ocb)
    }
}

/// Shape of a convolution layer. 2-D layers have `kernel[0] = stride[0] = dilation[0] = 1`,
/// `pad[0] = 0` and take NCHW tensors; 3-D layers take NCDHW.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvSpec {
    pub in_ch: usize,
    pub out_ch: usize,
    pub kernel: [usize; 3],
    pub stride: [usize; 3],
    pub pad: [usize; 3],
    pub dilation: [usize; 3],
    pub dims: usize,
}

impl ConvSpec {
    /// A 2-D convolution with a square kernel.
    pub fn conv2d(
        in_ch: usize,
        out_ch: usize,
        k: usize,
        stride: usize,
        pad: usize,
        dilation: usize,
    ) -> Self {
        Self::cubic(2, in_ch, out_ch, [k, stride, pad, dilation])
    }

    /// A 3-D convolution with a cubic kernel.
    pub fn conv3d(
        in_ch: usize,
        out_ch: usize,
        k: usize,
        stride: usize,
        pad: usize,
        dilation: usize,
    ) -> Self {
        Self::cubic(3, in_ch, out_ch, [k, stride, pad, dilation])
    }

    /// The same (kernel, stride, pad, dilation) on every spatial axis; 2-D layers get the
    /// identity on D.
    fn cubic(dims: usize, in_ch: usize, out_ch: usize, [k, s, p, d]: [usize; 4]) -> Self {
        let axis = |v: usize, flat: usize| if dims == 2 { [flat, v, v] } else { [v; 3] };
        ConvSpec {
            in_ch,
            out_ch,
            kernel: axis(k, 1),
            stride: axis(s, 1),
            pad: axis(p, 0),
            dilation: axis(d, 1),
            dims,
        }
    }

    pub fn taps(&self) -> usize {
        self.kernel.iter().product()
    }

    /// Weight shape: (OC, IC, KH, KW) or (OC, IC, KD, KH, KW).
    pub fn weight_shape(&self) -> Vec<usize> {
        let mut s = vec![self.out_ch, self.in_ch];
        s.extend_from_slice(&self.kernel[3 - self.dims..]);
        s
    }

    /// Output spatial extent (D, H, W) for an input extent, or an error where the kernel does
    /// not fit.
    pub fn out_dims(&self, input: [usize; 3]) -> Result<[usize; 3]> {
        let mut o = [0; 3];
        for a in 0..3 {
            let span = self.dilation[a] * (self.kernel[a] - 1) + 1;
            let padded = input[a] + 2 * self.pad[a];
            if self.kernel[a] == 0 || self.stride[a] == 0 || self.dilation[a] == 0 || padded < span
            {
                bail!("convolution {self:?} does not fit an input of extent {input:?}");
            }
            o[a] = (padded - span) / self.stride[a] + 1;
        }
        Ok(o)
    }

    /// Tensor shape of the output for batch `n` and output extent `o`.
    pub fn shape(&self, n: usize, ch: usize, e: [usize; 3]) -> Vec<usize> {
        let mut s = vec![n, ch];
        s.extend_from_slice(&e[3 - self.dims..]);
        s
    }

    /// The layer at batch `n` and input extent `i` in a few words (`CSSC_PROFILE=layers`).
    fn tag(&self, n: usize, i: [usize; 3]) -> String {
        let e = &i[3 - self.dims..];
        format!(
            "{}->{} k{:?} s{:?} d{:?} {n}x{e:?}",
            self.in_ch,
            self.out_ch,
            &self.kernel[3 - self.dims..],
            &self.stride[3 - self.dims..],
            &self.dilation[3 - self.dims..]
        )
    }

    /// Multiply-adds x 2 of one forward pass (the same count for each backward pass).
    pub fn flops(&self, n: usize, out: [usize; 3]) -> f64 {
        2.0 * (n * self.out_ch * self.in_ch * self.taps()) as f64
            * out.iter().product::<usize>() as f64
    }

    fn check_input(&self, x: &Tensor) -> Result<(usize, [usize; 3])> {
        let (n, c, e) = x.ncdhw()?;
        if x.shape.len() != self.dims + 2 {
            bail!(
                "a {}-D convolution takes {}-D tensors, got shape {:?}",
                self.dims,
                self.dims + 2,
                x.shape
            );
        }
        if c != self.in_ch {
            bail!(
                "convolution expects {} input channels, got shape {:?}",
                self.in_ch,
                x.shape
            );
        }
        Ok((n, e))
    }

    /// Checks of a backward pass: `x` (the input, or its gradient), the weight and the output
    /// gradient agree; gives batch, input and output extents.
    fn check_backward(
        &self,
        x: &Tensor,
        w: &Tensor,
        dy: &Tensor,
    ) -> Result<(usize, [usize; 3], [usize; 3])> {
        let (n, i) = self.check_input(x)?;
        self.check_weight(w)?;
        let o = self.out_dims(i)?;
        if dy.shape != self.shape(n, self.out_ch, o) {
            bail!(
                "output gradient has shape {:?}, expected {:?}",
                dy.shape,
                self.shape(n, self.out_ch, o)
            );
        }
        Ok((n, i, o))
    }

    fn check_weight(&self, w: &Tensor) -> Result<()> {
        if w.shape != self.weight_shape() {
            bail!(
                "convolution weight should have shape {:?}, got {:?}",
                self.weight_shape(),
                w.shape
            );
        }
        Ok(())
    }
}

impl Params {
    /// Channel block `blk` of `bk` produced, part `part` (`per` of the `summed` channels) summed.
    fn part(&mut self, bk: Blocking, blk: usize, part: usize, per: usize, summed: usize) {
        self.j0 = (blk * bk.ocb) as u32;
        self.r_lo = (part * per) as u32;
        self.r_hi = ((part + 1) * per).min(summed) as u32;
    }
}

fn params(s: &ConvSpec, n: usize, i: [usize; 3], o: [usize; 3]) -> Params {
    let u = |v: usize| v as u32;
    Params {
        n: u(n),
        ic: u(s.in_ch),
        oc: u(s.out_ch),
        taps: u(s.taps()),
        id: u(i[0]),
        ih: u(i[1]),
        iw: u(i[2]),
        od: u(o[0]),
        oh: u(o[1]),
        ow: u(o[2]),
        kd: u(s.kernel[0]),
        kh: u(s.kernel[1]),
        kw: u(s.kernel[2]),
        sd: u(s.stride[0]),
        sh: u(s.stride[1]),
        sw: u(s.stride[2]),
        pd: u(s.pad[0]),
        ph: u(s.pad[1]),
        pw: u(s.pad[2]),
        dd: u(s.dilation[0]),
        dh: u(s.dilation[1]),
        dw: u(s.dilation[2]),
        ..Default::default()
    }
}

/// Workgroups along x for `positions` split in `PB` slots of `half` each.
fn position_groups(positions: usize) -> Result<(u32, u32)> {
    let half = positions.div_ceil(PB);
    let groups = half.div_ceil(CWG);
    if groups > 65535 {
        bail!(
            "{positions} positions per channel exceed one dispatch (at most {})",
            65535 * CWG * PB
        );
    }
    Ok((half as u32, groups.max(1) as u32))
}

/// Positions of one row per invocation of `forward_row3` (`RB` in the shader).
const RB: usize = 8;

/// Whether `forward_row3` serves this layer at input extent `i`: rows of 3 taps along x at
/// stride 1 with padding = dilation (1 or 2), 1 or 3 taps with the same "same" padding along z
/// and y, and planes of a multiple of 4 values (its vec4 loads; rows of another width are read
/// shifted, [`row4`]). The output extent is then the input's, and so is the backward_data's:
/// the same kernel turned around.
fn row3(s: &ConvSpec, i: [usize; 3]) -> bool {
    let same = |a: usize| match s.kernel[a] {
        1 => s.pad[a] == 0,
        3 => s.pad[a] == s.dilation[a],
        _ => false,
    };
    s.kernel[2] == 3
        && matches!(s.dilation[2], 1 | 2)
        && s.stride == [1, 1, 1]
        && (0..3).all(same)
        && (i[0] * i[1] * i[2]).is_multiple_of(4)
        && i[2] >= 4
}

/// The row-window kernels' `ROW4` constant at input extent `i`: 1 where every row starts on a
/// vec4, 0 where the window is read from five vec4 and shifted.
fn row4(i: [usize; 3]) -> [(&'static str, u32); 1] {
    [("ROW4", i[2].is_multiple_of(4) as u32)]
}

/// Workgroups along x and invocations (`half`) of `forward_row3` at output extent `o` (an
/// invocation owns `RB` positions of two rows).
fn row_groups(o: [usize; 3]) -> Result<(u32, u32)> {
    let count = o[0] * o[1].div_ceil(2) * o[2].div_ceil(RB);
    let groups = count.div_ceil(CWG);
    if groups > 65535 {
        bail!("{count} row blocks per channel exceed one dispatch");
    }
    Ok((count as u32, groups.max(1) as u32))
}

/// An operand packed into uniform segments: segment `blk * parts + part` holds rows
/// `part * rp ..` of block `blk` (`ocb` channels), one row of `ocb` floats per summed index.
/// Segments are spread over as many buffers as one binding's size requires (each segment is
/// bound on its own).
struct Packed {
    bufs: Vec<GpuBuffer>,
    per_buf: usize,
    parts: usize,
}

impl Packed {
    fn segment(&self, blk: usize, part: usize) -> Bind<'_> {
        let g = blk * self.parts + part;
        Bind::range(
            2,
            &self.bufs[g / self.per_buf],
            (g % self.per_buf) as u64 * SEG_BYTES,
            SEG_BYTES,
        )
    }
}

/// Pack `src` (see `pack` in the shader) into `blocks x parts` segments.
fn pack(ctx: &GpuContext, bk: Blocking, src: &Tensor, pk: Pack, blocks: usize) -> Result<Packed> {
    let parts = pk.parts as usize;
    let total = blocks * parts;
    let per_buf = (ctx.max_binding() / SEG_BYTES) as usize;
    let mut bufs = Vec::with_capacity(total.div_ceil(per_buf));
    for seg0 in (0..total).step_by(per_buf) {
        let segs = per_buf.min(total - seg0);
        let buf = ctx.buffer(segs as u64 * SEG_BYTES, Usage::StorageUniform);
        pack_into(ctx, bk.ocb, src, pk, &buf, seg0, segs)?;
        bufs.push(buf);
    }
    Ok(Packed {
        bufs,
        per_buf,
        parts,
    })
}

/// Pack segments `seg0 .. seg0 + segs` of `src` into the start of `dst` in blocks of `ocb`
/// channels (4, 8 or 16: the family's specialisation for it); nothing past `segs` segments of
/// `dst` is written (`dst` is bound whole, so this holds whatever the driver does about
/// out-of-range stores).
pub fn pack_into(
    ctx: &GpuContext,
    ocb: usize,
    src: &Tensor,
    pk: Pack,
    dst: &wgpu::Buffer,
    seg0: usize,
    segs: usize,
) -> Result<()> {
    let bytes = segs as u64 * SEG_BYTES;
    if bytes > ctx.max_binding() || dst.size() < bytes {
        bail!(
            "{segs} packed segments do not fit one binding of {} bytes",
            dst.size()
        );
    }
    let p = Pack {
        seg0: seg0 as u32,
        segs: segs as u32,
        ..pk
    };
    let bk = Blocking::for_channels(ocb);
    if bk.ocb != ocb {
        bail!("channel blocks of {ocb} are not one of the families' (4, 8, 16)");
    }
    ctx.dispatch(
        bk.kernel(kernels::conv::PACK),
        &p,
        // the whole buffer: the kernel itself keeps to its segments
        &[at(1, src), at(4, dst)],
        // one invocation a row of the channel block
        groups(segs * bk.seg_rows()),
    )
}

/// The packing of a (rows, ocb) row-major tensor as one block of `ocb` channels: a plain copy
/// in segments of 64 KiB (the layout tests check packing against).
pub fn pack_rows(rows: usize, ocb: usize) -> Pack {
    let rp = SEG_BYTES as usize / (4 * ocb);
    Pack {
        rows: rows as u32,
        rp: rp as u32,
        r0: 1,
        s1: ocb as u32,
        s0: 0,
        sj: 1,
        jn: ocb as u32,
        parts: rows.div_ceil(rp) as u32,
        ..Default::default()
    }
}

/// Split `count` summed channels of `taps` rows each into parts that fit a segment.
fn channel_parts(count: usize, taps: usize, bk: Blocking) -> Result<(usize, usize)> {
    let per = bk.seg_rows() / taps;
    if per == 0 {
        bail!(
            "kernels of more than {} taps are not supported",
            bk.seg_rows()
        );
    }
    Ok((per, count.div_ceil(per)))
}

/// `y = conv(x, w) + b`.
pub fn forward(
    ctx: &GpuContext,
    s: &ConvSpec,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
) -> Result<Tensor> {
    let (n, i) = s.check_input(x)?;
    s.check_weight(w)?;
    let o = s.out_dims(i)?;
    let y = Tensor::empty(ctx, &s.shape(n, s.out_ch, o))?;
    let _tag = crate::gpu::profile_tag(|| s.tag(n, i));
    super::stats::count(s.flops(n, o));
    let t = s.taps();
    let bk = Blocking::for_channels(s.out_ch);
    let (per, parts) = channel_parts(s.in_ch, t, bk)?;
    let blocks = s.out_ch.div_ceil(bk.ocb);
    let pk = Pack {
        rows: (s.in_ch * t) as u32,
        rp: (per * t) as u32,
        r0: t as u32,
        s1: t as u32,
        s0: 1,
        sj: (s.in_ch * t) as u32,
        jn: s.out_ch as u32,
        parts: parts as u32,
        ..Default::default()
    };
    let packed = pack(ctx, bk, w, pk, blocks)?;
    let rows = row4(i);
    let (kernel, (half, gx), consts) = if row3(s, i) {
        (kernels::conv::FORWARD_ROW3, row_groups(o)?, &rows[..])
    } else {
        let g = position_groups(o.iter().product())?;
        (kernels::conv::FORWARD, g, &[][..])
    };
    for blk in 0..blocks {
        for part in 0..parts {
            let mut p = params(s, n, i, o);
            p.half = half;
            p.part(bk, blk, part, per, s.in_ch);
            p.has_bias = (b.is_some() && part == 0) as u32;
            p.add = (part > 0) as u32;
            ctx.dispatch_with(
                bk.kernel(kernel),
                consts,
                &p,
                &[
                    at(1, x),
                    packed.segment(blk, part),
                    at(3, b.unwrap_or(w)),
                    at(4, &y),
                    at(5, x),
                ],
                Groups::Grid([gx, 1, n as u32]),
            )?;
        }
    }
    Ok(y)
}

/// `dx` (+)= the gradient of `sum(dy * conv(x, w))` with respect to `x`; `dx`'s shape gives
/// the input extent (strided layers map several extents to one output).
pub fn backward_data(
    ctx: &GpuContext,
    s: &ConvSpec,
    dy: &Tensor,
    w: &Tensor,
    dx: &Tensor,
    accumulate: bool,
) -> Result<()> {
    backward_data_masked(ctx, s, dy, w, dx, accumulate, None)
}

/// [`backward_data`] with the gradient times a one-channel `mask` (N, 1, input extent) before
/// it is written or added: the input gradient of a convolution of `x * mask` (a partial
/// convolution's), without a pass of its own.
pub fn backward_data_masked(
    ctx: &GpuContext,
    s: &ConvSpec,
    dy: &Tensor,
    w: &Tensor,
    dx: &Tensor,
    accumulate: bool,
    mask: Option<&Tensor>,
) -> Result<()> {
    let (n, i, o) = s.check_backward(dx, w, dy)?;
    if let Some(m) = mask {
        let want = s.shape(n, 1, i);
        if m.shape != want {
            bail!(
                "gradient mask should have shape {want:?}, got {:?}",
                m.shape
            );
        }
    }
    let out_mask = mask.is_some() as u32;
    let omask = mask.unwrap_or(dy);
    super::stats::count(s.flops(n, o));
    let _tag = crate::gpu::profile_tag(|| s.tag(n, i));
    if s.stride.iter().any(|&v| v > 255) {
        bail!("strides above 255 are not supported");
    }
    let t = s.taps();
    let bk = Blocking::for_channels(s.in_ch);
    let (per, parts) = channel_parts(s.out_ch, t, bk)?;
    let blocks = s.in_ch.div_ceil(bk.ocb);
    let pk = Pack {
        rows: (s.out_ch * t) as u32,
        rp: (per * t) as u32,
        r0: t as u32,
        s1: (s.in_ch * t) as u32,
        s0: 1,
        sj: t as u32,
        jn: s.in_ch as u32,
        parts: parts as u32,
        ..Default::default()
    };
    let packed = pack(ctx, bk, w, pk, blocks)?;
    if row3(s, i) {
        // the forward pass over dy with the kernel turned around: o summed, c produced
        let turned = ConvSpec {
            in_ch: s.out_ch,
            out_ch: s.in_ch,
            ..*s
        };
        let (half, gx) = row_groups(i)?;
        for blk in 0..blocks {
            for part in 0..parts {
                let mut p = params(&turned, n, o, i);
                p.half = half;
                p.flip = 1;
                p.part(bk, blk, part, per, s.out_ch);
                p.add = (accumulate || part > 0) as u32;
                p.out_mask = out_mask;
                ctx.dispatch_with(
                    bk.kernel(kernels::conv::FORWARD_ROW3),
                    &row4(i),
                    &p,
                    &[
                        at(1, dy),
                        packed.segment(blk, part),
                        at(3, w),
                        at(4, dx),
                        at(5, omask),
                    ],
                    Groups::Grid([gx, 1, n as u32]),
                )?;
            }
        }
        return Ok(());
    }
    for rz in 0..s.stride[0] {
        for ry in 0..s.stride[1] {
            for rx in 0..s.stride[2] {
                let r = [rz, ry, rx];
                let count: usize = (0..3)
                    .map(|a| (i[a].saturating_sub(r[a])).div_ceil(s.stride[a]))
                    .product();
                if count == 0 {
                    continue;
                }
                let (half, gx) = position_groups(count)?;
                for blk in 0..blocks {
                    for part in 0..parts {
                        let mut p = params(s, n, i, o);
                        p.half = half;
                        p.phase = ((rz << 16) | (ry << 8) | rx) as u32;
                        p.part(bk, blk, part, per, s.out_ch);
                        p.add = (accumulate || part > 0) as u32;
                        p.out_mask = out_mask;
                        ctx.dispatch(
                            bk.kernel(kernels::conv::BACKWARD_DATA),
                            &p,
                            &[
                                at(1, dy),
                                packed.segment(blk, part),
                                at(4, dx),
                                at(5, omask),
                            ],
                            Groups::Grid([gx, 1, n as u32]),
                        )?;
                    }
                }
            }
        }
    }
    Ok(())
}

/// `dw` (+)= dL/dw and `db` (+)= dL/db for `L = sum(dy * (conv(x, w) + b))`.
pub fn backward_weight(
    ctx: &GpuContext,
    s: &ConvSpec,
    x: &Tensor,
    dy: &Tensor,
    dw: &Tensor,
    db: Option<&Tensor>,
    accumulate: bool,
) -> Result<()> {
    let (n, i, o) = s.check_backward(x, dw, dy)?;
    super::stats::count(s.flops(n, o));
    let _tag = crate::gpu::profile_tag(|| s.tag(n, i));
    if let Some(db) = db {
        if db.shape != [s.out_ch] {
            bail!(
                "bias gradient should have shape [{}], got {:?}",
                s.out_ch,
                db.shape
            );
        }
    }
    let bk = Blocking::for_channels(s.out_ch);
    if o[2] > bk.seg_rows() {
        bail!(
            "output rows longer than {} are not supported by backward_weight",
            bk.seg_rows()
        );
    }
    let lanes = s.in_ch * s.taps() + 1;
    let rows = n * o[0] * o[1];
    let per = bk.seg_rows() / o[2];
    let chunks = rows.div_ceil(per);
    let blocks = s.out_ch.div_ceil(bk.ocb);
    let po: usize = o.iter().product();
    let pk = Pack {
        rows: (rows * o[2]) as u32,
        rp: (per * o[2]) as u32,
        r0: po as u32,
        s1: (s.out_ch * po) as u32,
        s0: 1,
        sj: po as u32,
        jn: s.out_ch as u32,
        parts: chunks as u32,
        ..Default::default()
    };
    let packed = pack(ctx, bk, dy, pk, blocks)?;
    // each dispatch covers one chunk; split it across enough workgroups to fill the device (by
    // positions, or by rows for the row-window kernel, whose lane owns a channel's 3 x 3 taps)
    let (kernel, groups_x, split) = if row3(s, i) && s.kernel[1] == 3 {
        let lanes3 = s.in_ch * s.kernel[0] + 1;
        (
            kernels::conv::BACKWARD_WEIGHT_ROW3,
            lanes3.div_ceil(CWG),
            per,
        )
    } else {
        let g = lanes.div_ceil(WB).div_ceil(CWG);
        (kernels::conv::BACKWARD_WEIGHT, g, per * o[2])
    };
    let mut shares = MIN_GROUPS.div_ceil(groups_x).min(split).max(1);
    while (chunks * shares * s.out_ch * lanes * 4) as u64 > ctx.max_binding() && shares > 1 {
        shares /= 2;
    }
    let partial = Tensor::empty(ctx, &[chunks * shares, s.out_ch, lanes])?;
    let mut p = params(s, n, i, o);
    p.rows_per_chunk = per as u32;
    p.chunks = (chunks * shares) as u32;
    p.phase = shares as u32;
    p.accumulate = accumulate as u32;
    p.half = lanes.div_ceil(WB) as u32;
    for blk in 0..blocks {
        for chunk in 0..chunks {
            let mut q = p;
            q.j0 = (blk * bk.ocb) as u32;
            q.r_lo = chunk as u32;
            ctx.dispatch_with(
                bk.kernel(kernel),
                &row4(i),
                &q,
                &[at(1, x), packed.segment(blk, chunk), at(4, &partial)],
                Groups::Grid([groups_x as u32, shares as u32, 1]),
            )?;
        }
    }
    ctx.dispatch(
        bk.kernel(kernels::conv::REDUCE_WEIGHT),
        &p,
        &[at(1, &partial), at(4, dw)],
        groups(s.out_ch * (lanes - 1)),
    )?;
    if let Some(db) = db {
        ctx.dispatch(
            bk.kernel(kernels::conv::REDUCE_BIAS),
            &p,
            &[at(1, &partial), at(4, db)],
            Groups::Grid([s.out_ch.div_ceil(64) as u32, 1, 1]),
        )?;
    }
    Ok(())
}

/// `conv(x, w) + b` on the tape.
pub fn conv(t: &Tape, s: &ConvSpec, x: &Var, w: &Var, b: Option<&Var>) -> Result<Var> {
    let y = forward(t.ctx(), s, x, w, b.map(|b| &**b))?;
    let (s, xs, ws) = (*s, x.arc(), w.arc());
    let want = (
        x.is_tracked(),
        w.is_tracked() || b.is_some_and(|b| b.is_tracked()),
    );
    let has_bias = b.is_some();
    let mut inputs = vec![x, w];
    inputs.extend(b);
    Ok(t.record(&inputs, y, move |ctx, dy| {
        let dx = if want.0 {
            let dx = Tensor::empty(ctx, &xs.shape)?;
            backward_data(ctx, &s, dy, &ws, &dx, false)?;
            Some(dx)
        } else {
            None
        };
        let mut g = vec![dx];
        if want.1 {
            let dw = Tensor::empty(ctx, &ws.shape)?;
            let db = has_bias
                .then(|| Tensor::empty(ctx, &[s.out_ch]))
                .transpose()?;
            backward_weight(ctx, &s, &xs, dy, &dw, db.as_ref(), false)?;
            g.push(Some(dw));
            if has_bias {
                g.push(db);
            }
        } else {
            g.push(None);
            if has_bias {
                g.push(None);
            }
        }
        Ok(g)
    }))
}
