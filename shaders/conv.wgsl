// Convolution 3-D (2-D is D = 1) as implicit GEMM (host side: src/nn/conv.rs, f64 reference:
// src/nn/conv_cpu.rs). Tensors are NCDHW, weights (OC, IC, KD, KH, KW), groups = 1.
//
// Register blocking for SIMD-lane hardware (llvmpipe runs 8 invocations side by side): each
// invocation owns PB output positions x OCB output channels. The position side is per lane
// (adjacent invocations read adjacent addresses). The operand shared by all lanes (weights, or
// dy for backward_weight) is first packed by `pack` into 64 KiB segments of rows of OCB values,
// and one segment is bound as a uniform buffer: every lane reads the same address. llvmpipe
// still gathers it inside the loops (it takes loop-carried indices as divergent), but a uniform
// gather has no per-lane branches, where a storage load is a loop over the lanes with a bounds
// check each (docs/benchmarks.md "Row-window convolutions"). No workgroup memory, no barriers.
//
//   forward          y[n,o,p]  = b[o] + sum_{c,t} w[o,c,t] x[n,c,p*s + t*d - pad]
//   backward_data    dx[n,c,q] = sum_{o,t} w[o,c,t] dy[n,o,(q + pad - t*d)/s]  (where divisible);
//                    positions are walked per stride phase so a tap is valid for all lanes or none.
//   backward_weight  partial sums over chunks of output rows of dy[n,o,p] x[n,c,p*s+t*d-pad]
//                    (lane = (c,t), plus one lane with x = 1 for the bias); reduce_weight and reduce_bias add
//                    the chunks into dw / db (accumulating onto what is there).

const CWG: u32 = 64u; // invocations per workgroup of the convolution passes
const OCB: u32 = 16u; // channel block
const OCV: u32 = OCB / 4u; // vec4s per channel block
const PB: u32 = 8u; // positions per invocation
const WB: u32 = 8u; // backward_weight: (channel, tap) lanes per invocation

struct Params {
    n: u32,
    ic: u32,
    oc: u32,
    taps: u32,
    id: u32,
    ih: u32,
    iw: u32,
    has_bias: u32,
    od: u32,
    oh: u32,
    ow: u32,
    rows_per_chunk: u32,
    kd: u32,
    kh: u32,
    kw: u32,
    chunks: u32,
    sd: u32,
    sh: u32,
    sw: u32,
    accumulate: u32,
    pd: u32,
    ph: u32,
    pw: u32,
    phase: u32, // backward_data: the stride phase (rz, ry, rx) packed; backward_weight: workgroups per chunk
    dd: u32,
    dh: u32,
    dw: u32,
    half: u32, // positions per PB slot
    j0: u32,   // first channel of this dispatch's block
    r_lo: u32, // summed channels [r_lo, r_hi) of this part (forward, backward_data)
    r_hi: u32,
    add: u32,  // add onto dst instead of overwriting
    flip: u32, // forward_row3: weight rows of the reversed tap (backward_data as a forward pass)
    out_mask: u32, // backward_data: the sums times omask[n, 0, position] (a partial conv's mask)
    _f1: u32,
    _f2: u32,
}

// pack: dst[seg - seg0][r][j] = src[blk*OCB*sj + j*sj + (L / r0)*s1 + (L % r0)*s0],
// L = part*rp + r, seg = blk*parts + part for the segments seg0 .. seg0 + segs of this buffer;
// zero where r >= rp, L >= rows or blk*OCB + j >= jn.
struct Pack {
    rows: u32,
    rp: u32,
    r0: u32,
    s1: u32,
    s0: u32,
    sj: u32,
    jn: u32,
    parts: u32,
    seg0: u32,
    segs: u32,
    _p0: u32,
    _p1: u32,
}

const SEG_ROWS: u32 = 16384u / OCB; // 64 KiB of OCB floats

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;    // x (forward, weight) or dy (data)
@group(0) @binding(2) var<uniform> blk: array<vec4<f32>, 4096>; // packed w, or dy (weight)
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> dst: array<f32>;
@group(0) @binding(5) var<storage, read> omask: array<f32>; // one channel over dst's positions
@group(0) @binding(0) var<uniform> pk: Pack; // pack only

fn block_load(row: u32) -> array<vec4<f32>, OCV> {
    var r: array<vec4<f32>, OCV>;
    for (var q = 0u; q < OCV; q++) {
        r[q] = blk[OCV * row + q];
    }
    return r;
}

@group(0) @binding(4) var<storage, read_write> dst4: array<vec4<f32>>; // pack: rows as vec4

// One invocation a row of OCB values (the index arithmetic, with its divisions by parameters,
// once a row, the row written as OCV vec4).
@compute @workgroup_size(64)
fn pack(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x + gid.y * 65535u * 64u;
    // the grid spills whole rows of 65535 workgroups into y: invocations past the buffer
    if i >= pk.segs * SEG_ROWS {
        return;
    }
    let r = i % SEG_ROWS;
    let seg = pk.seg0 + i / SEG_ROWS;
    let part = seg % pk.parts;
    let b = seg / pk.parts;
    let l = part * pk.rp + r;
    let live = r < pk.rp && l < pk.rows;
    let at = select(0u, (l / pk.r0) * pk.s1 + (l % pk.r0) * pk.s0, live);
    var v: array<vec4<f32>, OCV>;
    for (var j = 0u; j < OCB; j++) {
        let ch = b * OCB + j;
        if live && ch < pk.jn {
            v[j / 4u][j % 4u] = src[ch * pk.sj + at];
        }
    }
    for (var q = 0u; q < OCV; q++) {
        dst4[i * OCV + q] = v[q];
    }
}

// Output position pos of image n, channels j0 .. j0 + OCB (those below oc): the sums (times
// the mask where p.out_mask), plus the bias where p.has_bias, plus what dst holds where p.add
// (forward, forward_row3).
fn store_position(a: array<vec4<f32>, OCV>, n: u32, pos: u32) {
    let plane_o = p.od * p.oh * p.ow;
    var m = 1.0;
    if p.out_mask != 0u {
        m = omask[n * plane_o + pos];
    }
    for (var j = 0u; j < OCB; j++) {
        let o = p.j0 + j;
        if o < p.oc {
            let at = (n * p.oc + o) * plane_o + pos;
            var v = a[j / 4u][j % 4u] * m;
            if p.has_bias != 0u {
                v += bias[o];
            }
            if p.add != 0u {
                v += dst[at];
            }
            dst[at] = v;
        }
    }
}

@compute @workgroup_size(CWG)
fn forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>) {
    // invocations past `half` own no position: whole SIMD groups of them skip the work
    if gid.x >= p.half {
        return;
    }
    let plane_o = p.od * p.oh * p.ow;
    let plane_i = p.id * p.ih * p.iw;
    let n = wg.z;
    var acc: array<array<vec4<f32>, OCV>, PB>;
    var pos: array<u32, PB>;
    var iz0: array<i32, PB>;
    var iy0: array<i32, PB>;
    var ix0: array<i32, PB>;
    for (var k = 0u; k < PB; k++) {
        // invocations past `half` would repeat the next slot's positions
        let o = select(plane_o, gid.x + k * p.half, gid.x < p.half);
        pos[k] = o;
        let ox = o % p.ow;
        let oy = (o / p.ow) % p.oh;
        let oz = o / (p.ow * p.oh);
        iz0[k] = i32(oz * p.sd) - i32(p.pd);
        iy0[k] = i32(oy * p.sh) - i32(p.ph);
        ix0[k] = i32(ox * p.sw) - i32(p.pw);
    }
    let xbase = n * p.ic * plane_i;
    for (var kz = 0u; kz < p.kd; kz++) {
        for (var ky = 0u; ky < p.kh; ky++) {
            for (var kx = 0u; kx < p.kw; kx++) {
                let t = (kz * p.kh + ky) * p.kw + kx;
                var idx: array<u32, PB>;
                var okf: array<f32, PB>;
                for (var k = 0u; k < PB; k++) {
                    let iz = iz0[k] + i32(kz * p.dd);
                    let iy = iy0[k] + i32(ky * p.dh);
                    let ix = ix0[k] + i32(kx * p.dw);
                    let ok = pos[k] < plane_o && iz >= 0 && iz < i32(p.id) && iy >= 0
                        && iy < i32(p.ih) && ix >= 0 && ix < i32(p.iw);
                    idx[k] = xbase + select(0u, (u32(iz) * p.ih + u32(iy)) * p.iw + u32(ix), ok);
                    okf[k] = select(0.0, 1.0, ok);
                }
                for (var k = 0u; k < PB; k++) {
                    idx[k] += p.r_lo * plane_i;
                }
                var row = t;
                for (var c = p.r_lo; c < p.r_hi; c++) {
                    let wb = block_load(row);
                    for (var k = 0u; k < PB; k++) {
                        let xv = src[idx[k]] * okf[k];
                        for (var q = 0u; q < OCV; q++) {
                            acc[k][q] += xv * wb[q];
                        }
                        idx[k] += plane_i;
                    }
                    row += p.taps;
                }
            }
        }
    }
    for (var k = 0u; k < PB; k++) {
        if pos[k] < plane_o {
            store_position(acc[k], n, pos[k]);
        }
    }
}

// forward for rows of 3 taps at stride 1 with "same" padding (p = d, d = 1 or 2 along x; kernel
// 1 or 3 with the same rule along z and y) and planes of a multiple of 4 values: an invocation
// owns RB consecutive positions of two output rows x OCB channels and reads each input row it
// needs once as four aligned vec4 loads (the 16 values from ox0 - 4; five and a shift where rows
// do not start on a vec4, ROW4 = 0), which give all three taps of its
// RB positions in that row. llvmpipe loads what differs across lanes one lane at a time, so the
// load count is what costs: 4 vec4 loads here for 24 scalar ones in `forward` (RB positions x 3
// taps), a vec4 costs about twice a scalar load, and the weights (gathered too, see the top)
// serve both rows (docs/benchmarks.md "Row-window convolutions"). With
// p.flip the weight rows are those of the reversed tap: a stride-1 backward_data is this
// forward pass over dy with the kernel turned around (c and o swapped by the host).
const RB: u32 = 8u; // forward_row3: positions of one row per invocation (row8's calls)

@group(0) @binding(1) var<storage, read> src4: array<vec4<f32>>; // forward_row3: x as vec4

// 1 where every input row starts on a vec4 (iw % 4 == 0: the window's four vec4 hold it as
// it is); 0 for other widths (the plane still a multiple of 4), where the window is read from
// five vec4 and shifted by the row's start modulo 4 (the row-window kernels only).
override ROW4: u32 = 1u;

// The vec4 (offsets from the channel plane's start) of the window of the input row that starts
// at element rs of the plane, around positions ox0 ..: vec4 j holds the values from
// rs + ox0 - 4 - sh + 4 j, sh = (rs + ox0) % 4 (0 where ROW4). Those wholly outside the row
// (their values all masked) are replaced by one inside it.
struct RowWindow {
    v: array<u32, 5>,
    sh: u32,
}

fn row_window(rs: u32, ox0: u32) -> RowWindow {
    let a = rs + ox0;
    let sh = select(a % 4u, 0u, ROW4 == 1u);
    let q1 = a / 4u;
    var v: array<u32, 5>;
    for (var j = 0u; j < 5u; j++) {
        let lo = i32(ox0 + 4u * j) - 4 - i32(sh);
        let outside = lo + 3 < 0 || lo >= i32(p.iw);
        v[j] = select(q1 + j - 1u, q1, outside);
    }
    return RowWindow(v, sh);
}

// window16 of a row that starts off a vec4: value e is raw value e + sh of the five vec4.
fn window16s(a0: vec4<f32>, a1: vec4<f32>, a2: vec4<f32>, a3: vec4<f32>, a4: vec4<f32>, sh: u32,
    m: array<f32, 16>) -> array<f32, 16> {
    let s1 = sh == 1u;
    let s2 = sh == 2u;
    let s3 = sh == 3u;
    return array<f32, 16>(
        select(select(select(a0.x, a0.y, s1), a0.z, s2), a0.w, s3) * m[0],
        select(select(select(a0.y, a0.z, s1), a0.w, s2), a1.x, s3) * m[1],
        select(select(select(a0.z, a0.w, s1), a1.x, s2), a1.y, s3) * m[2],
        select(select(select(a0.w, a1.x, s1), a1.y, s2), a1.z, s3) * m[3],
        select(select(select(a1.x, a1.y, s1), a1.z, s2), a1.w, s3) * m[4],
        select(select(select(a1.y, a1.z, s1), a1.w, s2), a2.x, s3) * m[5],
        select(select(select(a1.z, a1.w, s1), a2.x, s2), a2.y, s3) * m[6],
        select(select(select(a1.w, a2.x, s1), a2.y, s2), a2.z, s3) * m[7],
        select(select(select(a2.x, a2.y, s1), a2.z, s2), a2.w, s3) * m[8],
        select(select(select(a2.y, a2.z, s1), a2.w, s2), a3.x, s3) * m[9],
        select(select(select(a2.z, a2.w, s1), a3.x, s2), a3.y, s3) * m[10],
        select(select(select(a2.w, a3.x, s1), a3.y, s2), a3.z, s3) * m[11],
        select(select(select(a3.x, a3.y, s1), a3.z, s2), a3.w, s3) * m[12],
        select(select(select(a3.y, a3.z, s1), a3.w, s2), a4.x, s3) * m[13],
        select(select(select(a3.z, a3.w, s1), a4.x, s2), a4.y, s3) * m[14],
        select(select(select(a3.w, a4.x, s1), a4.y, s2), a4.z, s3) * m[15],
    );
}

// The window of one input row (the values from ox0 - 4 of the row, masked by m) of the
// channel whose plane starts at vec4 xi: four aligned vec4 where ROW4, else five and a shift.
fn row_values(xi: u32, w: RowWindow, m: array<f32, 16>) -> array<f32, 16> {
    let v = w.v;
    if ROW4 == 1u {
        return window16(src4[xi + v[0]], src4[xi + v[1]], src4[xi + v[2]], src4[xi + v[3]], m);
    }
    return window16s(src4[xi + v[0]], src4[xi + v[1]], src4[xi + v[2]], src4[xi + v[3]],
        src4[xi + v[4]], w.sh, m);
}

// acc + x0 w0 + x1 w1 + x2 w2 over the channel block
fn mac3(
    acc: array<vec4<f32>, OCV>,
    x0: f32,
    x1: f32,
    x2: f32,
    w0: array<vec4<f32>, OCV>,
    w1: array<vec4<f32>, OCV>,
    w2: array<vec4<f32>, OCV>,
) -> array<vec4<f32>, OCV> {
    var a = acc;
    for (var q = 0u; q < OCV; q++) {
        a[q] += x0 * w0[q] + x1 * w1[q] + x2 * w2[q];
    }
    return a;
}

// The 16 window values of one input row, masked.
fn window16(a0: vec4<f32>, a1: vec4<f32>, a2: vec4<f32>, a3: vec4<f32>, m: array<f32, 16>) -> array<f32, 16> {
    return array<f32, 16>(
        a0.x * m[0], a0.y * m[1], a0.z * m[2], a0.w * m[3],
        a1.x * m[4], a1.y * m[5], a1.z * m[6], a1.w * m[7],
        a2.x * m[8], a2.y * m[9], a2.z * m[10], a2.w * m[11],
        a3.x * m[12], a3.y * m[13], a3.z * m[14], a3.w * m[15],
    );
}

// The RB positions of one output row: position k takes the taps at ix = ox0 + k - d, ox0 + k,
// ox0 + k + d (window values k + 4 - d, k + 4, k + 4 + d); written out because llvmpipe keeps a
// loop over k (and acc[k] in per-lane scratch).
fn row8(
    acc: array<array<vec4<f32>, OCV>, RB>,
    xw: array<f32, 16>,
    d2: bool,
    w0: array<vec4<f32>, OCV>,
    w1: array<vec4<f32>, OCV>,
    w2: array<vec4<f32>, OCV>,
) -> array<array<vec4<f32>, OCV>, RB> {
    var a = acc;
    a[0] = mac3(a[0], select(xw[3], xw[2], d2), xw[4], select(xw[5], xw[6], d2), w0, w1, w2);
    a[1] = mac3(a[1], select(xw[4], xw[3], d2), xw[5], select(xw[6], xw[7], d2), w0, w1, w2);
    a[2] = mac3(a[2], select(xw[5], xw[4], d2), xw[6], select(xw[7], xw[8], d2), w0, w1, w2);
    a[3] = mac3(a[3], select(xw[6], xw[5], d2), xw[7], select(xw[8], xw[9], d2), w0, w1, w2);
    a[4] = mac3(a[4], select(xw[7], xw[6], d2), xw[8], select(xw[9], xw[10], d2), w0, w1, w2);
    a[5] = mac3(a[5], select(xw[8], xw[7], d2), xw[9], select(xw[10], xw[11], d2), w0, w1, w2);
    a[6] = mac3(a[6], select(xw[9], xw[8], d2), xw[10], select(xw[11], xw[12], d2), w0, w1, w2);
    a[7] = mac3(a[7], select(xw[10], xw[9], d2), xw[11], select(xw[12], xw[13], d2), w0, w1, w2);
    return a;
}

// Stores the RB positions from ox0 of output row r.
fn store_row8(acc: array<array<vec4<f32>, OCV>, RB>, n: u32, r: u32, ox0: u32) {
    for (var k = 0u; k < RB; k++) {
        if ox0 + k < p.ow {
            store_position(acc[k], n, r * p.ow + ox0 + k);
        }
    }
}

@compute @workgroup_size(CWG)
fn forward_row3(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>) {
    // p.half = planes x pairs of output rows x blocks of RB positions per image: an invocation
    // owns RB positions of rows oy and oy + 1, so each weight it loads serves 2 RB positions
    if gid.x >= p.half {
        return;
    }
    let plane = p.id * p.ih * p.iw; // = the output plane
    let nbx = (p.ow + RB - 1u) / RB;
    let nby = (p.oh + 1u) / 2u;
    let rp = gid.x / nbx;
    let ox0 = (gid.x % nbx) * RB;
    let oy = (rp % nby) * 2u;
    let oz = rp / nby;
    let second = oy + 1u < p.oh;
    let n = wg.z;
    let d2 = p.dw == 2u;
    // validity of the window's values along x (value e sits at ix = ox0 - 4 + e)
    var mx: array<f32, 16>;
    for (var e = 0u; e < 16u; e++) {
        let ix = i32(ox0 + e) - 4;
        mx[e] = select(0.0, 1.0, ix >= 0 && ix < i32(p.iw));
    }
    let plane4 = plane / 4u;
    var acc: array<array<vec4<f32>, OCV>, RB>;
    var acc2: array<array<vec4<f32>, OCV>, RB>;
    for (var kz = 0u; kz < p.kd; kz++) {
        let iz = i32(oz + kz * p.dd) - i32(p.pd);
        let zok = iz >= 0 && iz < i32(p.id);
        for (var ky = 0u; ky < p.kh; ky++) {
            // input rows iy (for output row oy) and iy + 1 (for oy + 1)
            let iy = i32(oy + ky * p.dh) - i32(p.ph);
            let ok = zok && iy >= 0 && iy < i32(p.ih);
            let ok2 = zok && second && iy + 1 >= 0 && iy + 1 < i32(p.ih);
            let rf = select(0.0, 1.0, ok);
            let rf2 = select(0.0, 1.0, ok2);
            var m: array<f32, 16>;
            var m2: array<f32, 16>;
            for (var e = 0u; e < 16u; e++) {
                m[e] = mx[e] * rf;
                m2[e] = mx[e] * rf2;
            }
            // the two rows' windows (an invalid row reads row 0: its values are masked)
            let rs = select(0u, (u32(iz) * p.ih + u32(iy)) * p.iw, ok);
            let rs2 = select(0u, (u32(iz) * p.ih + u32(iy + 1)) * p.iw, ok2);
            let win = row_window(rs, ox0);
            let win2 = row_window(rs2, ox0);
            let t0 = (kz * p.kh + ky) * 3u;
            // weight rows of taps t0 .. t0 + 2 (reversed: T - 1 - t)
            let wt0 = select(t0, p.taps - 1u - t0, p.flip != 0u);
            let wt1 = select(t0 + 1u, p.taps - 2u - t0, p.flip != 0u);
            let wt2 = select(t0 + 2u, p.taps - 3u - t0, p.flip != 0u);
            var row = 0u;
            var xi = (n * p.ic + p.r_lo) * plane4;
            for (var c = p.r_lo; c < p.r_hi; c++) {
                let xw = row_values(xi, win, m);
                let xw2 = row_values(xi, win2, m2);
                let w0 = block_load(row + wt0);
                let w1 = block_load(row + wt1);
                let w2 = block_load(row + wt2);
                // one write of each accumulator a trip (llvmpipe blends each such write)
                let b = row8(acc, xw, d2, w0, w1, w2);
                let b2 = row8(acc2, xw2, d2, w0, w1, w2);
                acc = b;
                acc2 = b2;
                row += p.taps;
                xi += plane4;
            }
        }
    }
    let r = oz * p.oh + oy;
    store_row8(acc, n, r, ox0);
    if second {
        store_row8(acc2, n, r + 1u, ox0);
    }
}

// blk holds w packed per block of input channels c (rows o*T + t): sum over o and t.
@compute @workgroup_size(CWG)
fn backward_data(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>) {
    if gid.x >= p.half {
        return;
    }
    let plane_o = p.od * p.oh * p.ow;
    let plane_i = p.id * p.ih * p.iw;
    let c0 = p.j0;
    let n = wg.z;
    let rz = p.phase >> 16u;
    let ry = (p.phase >> 8u) & 255u;
    let rx = p.phase & 255u;
    // positions of this phase: q = r + s*m, m in (mz, my, mx)
    let mz = (p.id - rz + p.sd - 1u) / p.sd;
    let my = (p.ih - ry + p.sh - 1u) / p.sh;
    let mx = (p.iw - rx + p.sw - 1u) / p.sw;
    let count = mz * my * mx;
    var acc: array<array<vec4<f32>, OCV>, PB>;
    var qpos: array<u32, PB>;
    var live: array<bool, PB>;
    var qz: array<i32, PB>;
    var qy: array<i32, PB>;
    var qx: array<i32, PB>;
    for (var k = 0u; k < PB; k++) {
        let m = gid.x + k * p.half;
        live[k] = m < count && gid.x < p.half;
        let z = rz + p.sd * (m / (mx * my));
        let y = ry + p.sh * ((m / mx) % my);
        let x = rx + p.sw * (m % mx);
        qz[k] = i32(z);
        qy[k] = i32(y);
        qx[k] = i32(x);
        qpos[k] = (z * p.ih + y) * p.iw + x;
    }
    let ybase = n * p.oc * plane_o + p.r_lo * plane_o;
    for (var kz = 0u; kz < p.kd; kz++) {
        let nz = i32(rz + p.pd) - i32(kz * p.dd);
        if nz % i32(p.sd) != 0 {
            continue;
        }
        for (var ky = 0u; ky < p.kh; ky++) {
            let ny = i32(ry + p.ph) - i32(ky * p.dh);
            if ny % i32(p.sh) != 0 {
                continue;
            }
            for (var kx = 0u; kx < p.kw; kx++) {
                let nx = i32(rx + p.pw) - i32(kx * p.dw);
                if nx % i32(p.sw) != 0 {
                    continue;
                }
                let t = (kz * p.kh + ky) * p.kw + kx;
                var idx: array<u32, PB>;
                var okf: array<f32, PB>;
                for (var k = 0u; k < PB; k++) {
                    // o = (q + pad - t*d) / s, exact for this phase
                    let oz = (qz[k] + i32(p.pd) - i32(kz * p.dd)) / i32(p.sd);
                    let oy = (qy[k] + i32(p.ph) - i32(ky * p.dh)) / i32(p.sh);
                    let ox = (qx[k] + i32(p.pw) - i32(kx * p.dw)) / i32(p.sw);
                    let ok = live[k] && qz[k] + i32(p.pd) >= i32(kz * p.dd) && oz < i32(p.od)
                        && qy[k] + i32(p.ph) >= i32(ky * p.dh) && oy < i32(p.oh)
                        && qx[k] + i32(p.pw) >= i32(kx * p.dw) && ox < i32(p.ow);
                    idx[k] = ybase + select(0u, (u32(oz) * p.oh + u32(oy)) * p.ow + u32(ox), ok);
                    okf[k] = select(0.0, 1.0, ok);
                }
                var row = t;
                for (var o = p.r_lo; o < p.r_hi; o++) {
                    let wb = block_load(row);
                    for (var k = 0u; k < PB; k++) {
                        let gv = src[idx[k]] * okf[k];
                        for (var q = 0u; q < OCV; q++) {
                            acc[k][q] += gv * wb[q];
                        }
                        idx[k] += plane_o;
                    }
                    row += p.taps;
                }
            }
        }
    }
    for (var k = 0u; k < PB; k++) {
        if !live[k] {
            continue;
        }
        var m = 1.0;
        if p.out_mask != 0u {
            m = omask[n * plane_i + qpos[k]];
        }
        for (var j = 0u; j < OCB; j++) {
            let c = c0 + j;
            if c < p.ic {
                let at = (n * p.ic + c) * plane_i + qpos[k];
                var v = acc[k][j / 4u][j % 4u] * m;
                if p.add != 0u {
                    v += dst[at];
                }
                dst[at] = v;
            }
        }
    }
}

// src = x, blk = dy of one chunk of output rows for one block of OCB channels (rows = positions).
// Lane j = c*T + t (j = IC*T is the bias lane); workgroup row wg.y takes one of p.phase
// shares of the chunk's positions (so layers with few lanes still fill the cores); dst =
// partials (chunks x shares, OC, IC*T + 1).
@compute @workgroup_size(CWG)
fn backward_weight(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>) {
    // invocations past `half` own no (channel, tap) lane
    if gid.x >= p.half {
        return;
    }
    let plane_o = p.od * p.oh * p.ow;
    let plane_i = p.id * p.ih * p.iw;
    let ict = p.ic * p.taps;
    let lanes = ict + 1u;
    var jl: array<u32, WB>;
    var live: array<bool, WB>;
    var bias_lane: array<f32, WB>;
    var xoff: array<u32, WB>;
    var kz: array<u32, WB>;
    var ky: array<u32, WB>;
    var kx: array<u32, WB>;
    for (var k = 0u; k < WB; k++) {
        let j = select(lanes, gid.x + k * p.half, gid.x < p.half);
        jl[k] = j;
        live[k] = j < ict;
        bias_lane[k] = select(0.0, 1.0, j == ict);
        let jj = min(j, ict - 1u);
        let t = jj % p.taps;
        xoff[k] = (jj / p.taps) * plane_i;
        kx[k] = t % p.kw;
        ky[k] = (t / p.kw) % p.kh;
        kz[k] = t / (p.kw * p.kh);
    }
    let chunk = p.r_lo;
    var acc: array<array<vec4<f32>, OCV>, WB>;
    let rows = p.n * p.od * p.oh;
    let r0 = chunk * p.rows_per_chunk;
    let r1 = min(rows, r0 + p.rows_per_chunk);
    let subs = p.phase;
    let positions = (r1 - r0) * p.ow;
    let sub_lo = wg.y * positions / subs;
    let sub_hi = (wg.y + 1u) * positions / subs;
    for (var r = r0; r < r1; r++) {
        let oy = r % p.oh;
        let oz = (r / p.oh) % p.od;
        let n = r / (p.oh * p.od);
        var xrow: array<u32, WB>;
        var row_ok: array<bool, WB>;
        var ix0: array<i32, WB>;
        for (var k = 0u; k < WB; k++) {
            let iz = i32(oz * p.sd + kz[k] * p.dd) - i32(p.pd);
            let iy = i32(oy * p.sh + ky[k] * p.dh) - i32(p.ph);
            row_ok[k] = live[k] && iz >= 0 && iz < i32(p.id) && iy >= 0 && iy < i32(p.ih);
            xrow[k] = n * p.ic * plane_i + xoff[k]
                + select(0u, (u32(iz) * p.ih + u32(iy)) * p.iw, row_ok[k]);
            ix0[k] = i32(kx[k] * p.dw) - i32(p.pw);
        }
        // this workgroup's share (wg.y of p.phase) of the chunk's positions, clipped to the row
        let e0 = (r - r0) * p.ow;
        let lo = max(sub_lo, e0) - e0;
        let hi = min(sub_hi, e0 + p.ow);
        var gi = e0 + lo;
        for (var ox = lo; e0 + ox < hi; ox++) {
            let gb = block_load(gi);
            for (var k = 0u; k < WB; k++) {
                let ix = ix0[k] + i32(ox * p.sw);
                let ok = row_ok[k] && ix >= 0 && ix < i32(p.iw);
                let xv = src[xrow[k] + select(0u, u32(ix), ok)] * select(0.0, 1.0, ok) + bias_lane[k];
                for (var q = 0u; q < OCV; q++) {
                    acc[k][q] += xv * gb[q];
                }
            }
            gi += 1u;
        }
    }
    for (var k = 0u; k < WB; k++) {
        if jl[k] >= lanes {
            continue;
        }
        for (var q = 0u; q < OCB; q++) {
            let o = p.j0 + q;
            if o < p.oc {
                dst[((chunk * subs + wg.y) * p.oc + o) * lanes + jl[k]] = acc[k][q / 4u][q % 4u];
            }
        }
    }
}

// a + x0 g, x1 g, x2 g on the channel blocks of three taps
fn mac_taps(
    acc: array<array<vec4<f32>, OCV>, 3>,
    x0: f32,
    x1: f32,
    x2: f32,
    g: array<vec4<f32>, OCV>,
) -> array<array<vec4<f32>, OCV>, 3> {
    var a = acc;
    for (var q = 0u; q < OCV; q++) {
        a[0][q] += x0 * g[q];
        a[1][q] += x1 * g[q];
        a[2][q] += x2 * g[q];
    }
    return a;
}

// The window (12 values from ox0 - 4) of one input row as an array.
fn window(a: vec4<f32>, b: vec4<f32>, c: vec4<f32>) -> array<f32, 12> {
    return array<f32, 12>(a.x, a.y, a.z, a.w, b.x, b.y, b.z, b.w, c.x, c.y, c.z, c.w);
}

// The taps of position k of a window for one row of 3 taps of dilation 1 or 2.
fn row_taps(acc: array<array<vec4<f32>, OCV>, 3>, w: array<f32, 12>, k: u32, d2: bool,
    g: array<vec4<f32>, OCV>) -> array<array<vec4<f32>, OCV>, 3> {
    return mac_taps(acc, select(w[3u + k], w[2u + k], d2), w[4u + k], select(w[5u + k], w[6u + k], d2), g);
}

// Positions 0 .. 3 of a window.
fn quad(acc: array<array<vec4<f32>, OCV>, 3>, w: array<f32, 12>, d2: bool,
    g0: array<vec4<f32>, OCV>, g1: array<vec4<f32>, OCV>, g2: array<vec4<f32>, OCV>,
    g3: array<vec4<f32>, OCV>) -> array<array<vec4<f32>, OCV>, 3> {
    return row_taps(row_taps(row_taps(row_taps(acc, w, 0u, d2, g0), w, 1u, d2, g1), w, 2u, d2, g2), w, 3u, d2, g3);
}

// The 12 window values from ox0 - 4 of a row off the vec4 grid: raw value e + sh of four vec4
// (window16s), times m[e] (the row's and the value's validity), plus `one` (the bias lane's).
fn window_shifted(a: vec4<f32>, b: vec4<f32>, c: vec4<f32>, d: vec4<f32>, sh: u32,
    m: array<f32, 12>, one: f32) -> array<f32, 12> {
    let m16 = array<f32, 16>(m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8], m[9], m[10],
        m[11], 0.0, 0.0, 0.0, 0.0);
    let v = window16s(a, b, c, d, d, sh, m16);
    return array<f32, 12>(v[0] + one, v[1] + one, v[2] + one, v[3] + one, v[4] + one, v[5] + one,
        v[6] + one, v[7] + one, v[8] + one, v[9] + one, v[10] + one, v[11] + one);
}

// dy row `row` of the chunk's segment times `f` (0 for positions past the output row)
fn dy_row(row: u32, f: f32) -> array<vec4<f32>, OCV> {
    var g = block_load(min(row, SEG_ROWS - 1u));
    for (var q = 0u; q < OCV; q++) {
        g[q] *= f;
    }
    return g;
}

// One output row of backward_weight_row3 over input rows that start off the vec4 grid (ROW4 =
// 0): the row's input rows start at elements rs of the channel plane at vec4 cbase, with
// validity f; dy from segment row gi. Each window is four vec4 (the value ox0 - 4 - sh on,
// sh = the row's start modulo 4) sliding by one vec4 a trip, shifted and masked per value;
// positions past the output row (its last trip) take zero dy.
fn shifted_rows(acc0: array<array<vec4<f32>, OCV>, 3>, acc1: array<array<vec4<f32>, OCV>, 3>,
    acc2: array<array<vec4<f32>, OCV>, 3>, cbase: u32, rs: array<u32, 3>, f: array<f32, 3>,
    one: f32, d2: bool, gi0: u32) -> array<array<array<vec4<f32>, OCV>, 3>, 3> {
    var a0 = acc0;
    var a1 = acc1;
    var a2 = acc2;
    let lim = arrayLength(&src4) - 1u;
    var q: array<u32, 3>;
    var sh: array<u32, 3>;
    for (var k = 0u; k < 3u; k++) {
        q[k] = cbase + rs[k] / 4u;
        sh[k] = rs[k] % 4u;
    }
    // the vec4 before each row's first (wholly outside the row when it is not the row's own)
    var w0 = src4[max(q[0], 1u) - 1u];
    var w1 = src4[max(q[1], 1u) - 1u];
    var w2 = src4[max(q[2], 1u) - 1u];
    var x0 = src4[q[0]];
    var x1 = src4[q[1]];
    var x2 = src4[q[2]];
    var y0 = src4[min(q[0] + 1u, lim)];
    var y1 = src4[min(q[1] + 1u, lim)];
    var y2 = src4[min(q[2] + 1u, lim)];
    var gi = gi0;
    for (var ox0 = 0u; ox0 < p.ow; ox0 += 4u) {
        let t = ox0 / 4u;
        let z0 = src4[min(q[0] + t + 2u, lim)];
        let z1 = src4[min(q[1] + t + 2u, lim)];
        let z2 = src4[min(q[2] + t + 2u, lim)];
        var me: array<f32, 12>;
        for (var e = 0u; e < 12u; e++) {
            let ix = i32(ox0 + e) - 4;
            me[e] = select(0.0, 1.0, ix >= 0 && ix < i32(p.iw));
        }
        var m0: array<f32, 12>;
        var m1: array<f32, 12>;
        var m2: array<f32, 12>;
        for (var e = 0u; e < 12u; e++) {
            m0[e] = me[e] * f[0];
            m1[e] = me[e] * f[1];
            m2[e] = me[e] * f[2];
        }
        let g0 = dy_row(gi, 1.0);
        let g1 = dy_row(gi + 1u, select(0.0, 1.0, ox0 + 1u < p.ow));
        let g2 = dy_row(gi + 2u, select(0.0, 1.0, ox0 + 2u < p.ow));
        let g3 = dy_row(gi + 3u, select(0.0, 1.0, ox0 + 3u < p.ow));
        let b0 = quad(a0, window_shifted(w0, x0, y0, z0, sh[0], m0, one), d2, g0, g1, g2, g3);
        let b1 = quad(a1, window_shifted(w1, x1, y1, z1, sh[1], m1, one), d2, g0, g1, g2, g3);
        let b2 = quad(a2, window_shifted(w2, x2, y2, z2, sh[2], m2, one), d2, g0, g1, g2, g3);
        a0 = b0;
        a1 = b1;
        a2 = b2;
        w0 = x0;
        w1 = x1;
        w2 = x2;
        x0 = y0;
        x1 = y1;
        x2 = y2;
        y0 = z0;
        y1 = z1;
        y2 = z2;
        gi += 4u;
    }
    return array<array<array<vec4<f32>, OCV>, 3>, 3>(a0, a1, a2);
}

// backward_weight for the layers of forward_row3 with 3 rows of taps (src4 = x, blk = dy of one
// chunk of output rows as in backward_weight): lane j = c * KD + kz owns the 3 x 3 taps (ky, kx)
// of plane kz of the kernel for input channel c (j = IC * KD is the bias lane, which reads ones).
// Each output row is walked in blocks of 4 positions with a sliding window of three aligned vec4
// per input row, so 3 vec4 loads per lane and 4 dy rows serve 4 positions x 9 taps (rows off
// the vec4 grid, ROW4 = 0: shifted_rows). Workgroup row wg.y takes every p.phase-th row of the
// chunk; dst = partials (chunks x shares, OC, IC*T + 1) as in backward_weight.
@compute @workgroup_size(CWG)
fn backward_weight_row3(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>) {
    let nl = p.ic * p.kd;
    let j = gid.x;
    if j > nl {
        return;
    }
    let bias_lane = j == nl;
    let jj = min(j, nl - 1u);
    let c = jj / p.kd;
    let kz = jj % p.kd;
    let plane4 = p.id * p.ih * p.iw / 4u;
    let rowv = p.iw / 4u;
    let d2 = p.dw == 2u;
    let one = select(0.0, 1.0, bias_lane);
    let xs = 1.0 - one;
    let chunk = p.r_lo;
    let rows = p.n * p.od * p.oh;
    let r0 = chunk * p.rows_per_chunk;
    let r1 = min(rows, r0 + p.rows_per_chunk);
    // accumulators of the kernel rows ky = 0, 1, 2 (taps kx = 0, 1, 2 each)
    var a0: array<array<vec4<f32>, OCV>, 3>;
    var a1: array<array<vec4<f32>, OCV>, 3>;
    var a2: array<array<vec4<f32>, OCV>, 3>;
    for (var r = r0 + wg.y; r < r1; r += p.phase) {
        let oy = r % p.oh;
        let oz = (r / p.oh) % p.od;
        let n = r / (p.oh * p.od);
        let iz = i32(oz + kz * p.dd) - i32(p.pd);
        let zok = iz >= 0 && iz < i32(p.id);
        let cbase = (n * p.ic + c) * plane4;
        var xr: array<u32, 3>;
        var rs: array<u32, 3>;
        var f: array<f32, 3>;
        for (var ky = 0u; ky < 3u; ky++) {
            let iy = i32(oy + ky * p.dh) - i32(p.ph);
            let ok = zok && iy >= 0 && iy < i32(p.ih);
            f[ky] = select(0.0, 1.0, ok) * xs;
            xr[ky] = cbase + select(0u, (u32(iz) * p.ih + u32(iy)) * rowv, ok);
            rs[ky] = select(0u, (u32(iz) * p.ih + u32(iy)) * p.iw, ok);
        }
        if ROW4 == 0u {
            let b = shifted_rows(a0, a1, a2, cbase, rs, f, one, d2, (r - r0) * p.ow);
            a0 = b[0];
            a1 = b[1];
            a2 = b[2];
            continue;
        }
        var gi = (r - r0) * p.ow;
        // windows (prev | cur | next) of the three rows around positions ox0 .. ox0 + 3
        var p0 = vec4<f32>(one);
        var p1 = vec4<f32>(one);
        var p2 = vec4<f32>(one);
        var c0 = src4[xr[0]] * f[0] + one;
        var c1 = src4[xr[1]] * f[1] + one;
        var c2 = src4[xr[2]] * f[2] + one;
        for (var ox0 = 0u; ox0 < p.ow; ox0 += 4u) {
            let more = ox0 + 4u < p.iw;
            let nv = select(ox0 / 4u, ox0 / 4u + 1u, more);
            let mf = select(0.0, 1.0, more);
            let n0 = src4[xr[0] + nv] * (f[0] * mf) + one;
            let n1 = src4[xr[1] + nv] * (f[1] * mf) + one;
            let n2 = src4[xr[2] + nv] * (f[2] * mf) + one;
            let g0 = block_load(gi);
            let g1 = block_load(gi + 1u);
            let g2 = block_load(gi + 2u);
            let g3 = block_load(gi + 3u);
            // one write of each accumulator a trip (llvmpipe blends every write of a
            // loop-carried variable with the execution mask: four writes a trip cost 1.4x);
            // written out, since a loop over the positions stays a loop in llvmpipe. 8
            // positions a trip measured no faster.
            let b0 = quad(a0, window(p0, c0, n0), d2, g0, g1, g2, g3);
            let b1 = quad(a1, window(p1, c1, n1), d2, g0, g1, g2, g3);
            let b2 = quad(a2, window(p2, c2, n2), d2, g0, g1, g2, g3);
            a0 = b0;
            a1 = b1;
            a2 = b2;
            p0 = c0;
            p1 = c1;
            p2 = c2;
            c0 = n0;
            c1 = n1;
            c2 = n2;
            gi += 4u;
        }
    }
    let lanes = p.ic * p.taps + 1u;
    let base = (chunk * p.phase + wg.y) * p.oc;
    let t0 = c * p.taps + kz * 9u;
    for (var q = 0u; q < OCB; q++) {
        let o = p.j0 + q;
        if o >= p.oc {
            continue;
        }
        let at = (base + o) * lanes;
        let v = q / 4u;
        let e = q % 4u;
        if bias_lane {
            dst[at + p.ic * p.taps] = a1[1][v][e];
        } else {
            for (var kx = 0u; kx < 3u; kx++) {
                dst[at + t0 + kx] = a0[kx][v][e];
                dst[at + t0 + 3u + kx] = a1[kx][v][e];
                dst[at + t0 + 6u + kx] = a2[kx][v][e];
            }
        }
    }
}

// src = partials (chunks, OC, IC*T + 1), dst = dw (OC, IC*T), summed over chunks.
@compute @workgroup_size(64)
fn reduce_weight(@builtin(global_invocation_id) gid: vec3<u32>) {
    let ict = p.ic * p.taps;
    let lanes = ict + 1u;
    let i = gid.x + gid.y * 65535u * 64u;
    if i >= p.oc * ict {
        return;
    }
    let o = i / ict;
    let j = i % ict;
    var s = 0.0;
    for (var k = 0u; k < p.chunks; k++) {
        s += src[(k * p.oc + o) * lanes + j];
    }
    if p.accumulate != 0u {
        s += dst[i];
    }
    dst[i] = s;
}

// src = partials, dst = db (OC): the bias lane summed over chunks.
@compute @workgroup_size(64)
fn reduce_bias(@builtin(global_invocation_id) gid: vec3<u32>) {
    let ict = p.ic * p.taps;
    let lanes = ict + 1u;
    let o = gid.x;
    if o >= p.oc {
        return;
    }
    var s = 0.0;
    for (var k = 0u; k < p.chunks; k++) {
        s += src[(k * p.oc + o) * lanes + ict];
    }
    if p.accumulate != 0u {
        s += dst[o];
    }
    dst[o] = s;
}
