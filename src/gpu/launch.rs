//! The one kernel-launch path: every dispatch, buffer copy and clear of the crate is recorded
//! into the context's open command encoder, and submitted together when the host needs a
//! result (a read-back, a wait, a host write) or the recording grows large.
//!
//! How it works: [`GpuContext::dispatch`] takes a [`Kernel`] handle, a parameter
//! block and the storage bindings. The parameter block (and any other uniform data, such as
//! camera arrays, passed with [`Bind::data`]) is appended to a uniform ring of the recording
//! at the device's offset alignment; the bind group holds only the bindings the entry point
//! uses (from naga's analysis), so callers may pass their family's full set. Consecutive
//! dispatches share one compute pass (each dispatch is its own usage scope, so wgpu orders
//! their accesses); copies and clears close it. On [`flush`](GpuContext::flush) the ring is
//! written with one host write and the encoder is submitted; nothing waits.
//!
//! Workgroup counts past the 65535-per-dimension limit spill into y ([`Groups::Spill`]);
//! kernels that can get that many linearise their invocation index as `x + y * 65535 * 64`.

use super::kernels::Kernel;
use super::pool::{GpuBuffer, Usage};
use super::GpuContext;
use anyhow::{bail, Result};
use std::sync::atomic::{AtomicBool, Ordering};

/// Invocations per workgroup of the 1-D kernels (`@workgroup_size(64)` in the shaders).
pub const WG: u32 = 64;
/// Bytes of one uniform ring buffer.
const RING_BYTES: u64 = 1 << 18;
/// Dispatches after which a recording is submitted without waiting for a host request, so the
/// device starts while the host records the rest.
const FLUSH_EVERY: usize = 256;

/// With `CSSC_PROFILE` set, every dispatch is submitted and waited for alone and its host time
/// (recording, submission, wait) and device time (timestamp queries, where the adapter has
/// them: [`timestamps`](super::timestamps)) are added to a per-kernel table
/// ([`profile_report`], printed by the `cssc` commands at exit): slow, for finding where time
/// goes.
pub fn profiling() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var_os("CSSC_PROFILE").is_some()) || SCOPED.load(Ordering::SeqCst)
}

/// Device milliseconds of every dispatch profiled so far (a clock to difference around a stage);
/// `None` unless profiling with timestamp queries.
pub fn device_clock_ms() -> Option<f64> {
    if !profiling() {
        return None;
    }
    let p = PROFILE.lock().unwrap();
    p.values().map(|r| r.2).sum::<Option<f64>>()
}

/// With `CSSC_PROFILE=layers`, the tag a caller set with [`profile_tag`] (a layer's shape)
/// is added to its dispatches' kernel names, so the table splits a kernel by layer.
static TAG: std::sync::Mutex<Option<String>> = std::sync::Mutex::new(None);

/// Tag the dispatches until the guard drops (only under `CSSC_PROFILE=layers`; `tag` is not
/// called otherwise).
pub fn profile_tag(tag: impl FnOnce() -> String) -> TagGuard {
    static LAYERS: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let on = *LAYERS.get_or_init(|| std::env::var("CSSC_PROFILE").is_ok_and(|v| v == "layers"));
    if on {
        *TAG.lock().unwrap() = Some(tag());
    }
    TagGuard(on)
}

/// Clears the [`profile_tag`] when dropped.
pub struct TagGuard(bool);

impl Drop for TagGuard {
    fn drop(&mut self) {
        if self.0 {
            *TAG.lock().unwrap() = None;
        }
    }
}

/// Set while [`device_ms_of`] runs its closure.
static SCOPED: AtomicBool = AtomicBool::new(false);

/// Device milliseconds of the kernels `f` dispatches: `f` runs in profiling mode (each dispatch
/// alone, timed by timestamp queries) and the device times of its dispatches are summed; `None`
/// where the adapter has no timestamp queries. For benchmarks: dispatches of other threads
/// during `f` are timed with it, and the `CSSC_PROFILE` table is left as it was.
pub fn device_ms_of(f: impl FnOnce() -> Result<()>) -> Result<Option<f64>> {
    let before = std::mem::take(&mut *PROFILE.lock().unwrap());
    SCOPED.store(true, Ordering::SeqCst);
    let run = f();
    SCOPED.store(false, Ordering::SeqCst);
    let mine = std::mem::replace(&mut *PROFILE.lock().unwrap(), before);
    run?;
    Ok(mine
        .values()
        .map(|r| r.2)
        .sum::<Option<f64>>()
        .filter(|_| !mine.is_empty()))
}

/// Per kernel: calls, host ms, device ms (None without timestamp queries).
type ProfileRow = (usize, f64, Option<f64>);

static PROFILE: std::sync::Mutex<std::collections::BTreeMap<String, ProfileRow>> =
    std::sync::Mutex::new(std::collections::BTreeMap::new());

/// One kernel's line of the `CSSC_PROFILE` table.
#[derive(Clone, Debug)]
pub struct KernelTime {
    pub kernel: String,
    pub calls: usize,
    pub host_ms: f64,
    pub device_ms: Option<f64>,
}

/// The per-kernel times gathered under `CSSC_PROFILE`, most expensive first; the table is
/// emptied.
pub fn profile_report() -> Vec<KernelTime> {
    let mut p = PROFILE.lock().unwrap();
    let mut v: Vec<KernelTime> = std::mem::take(&mut *p)
        .into_iter()
        .map(|(kernel, (calls, host_ms, device_ms))| KernelTime {
            kernel,
            calls,
            host_ms,
            device_ms,
        })
        .collect();
    v.sort_by(|a, b| {
        let key = |k: &KernelTime| k.device_ms.unwrap_or(k.host_ms);
        key(b).total_cmp(&key(a))
    });
    v
}

/// The `CSSC_PROFILE` table as text (empty when nothing was profiled).
pub fn profile_table() -> String {
    let rows = profile_report();
    if rows.is_empty() {
        return String::new();
    }
    let total: f64 = rows.iter().map(|r| r.device_ms.unwrap_or(r.host_ms)).sum();
    let mut s = format!(
        "{:<34} {:>7} {:>11} {:>11} {:>6}\n",
        "kernel (CSSC_PROFILE)", "calls", "host ms", "device ms", "share"
    );
    for r in &rows {
        let dev = r.device_ms.map_or("-".to_string(), |d| format!("{d:.2}"));
        let share = 100.0 * r.device_ms.unwrap_or(r.host_ms) / total.max(1e-12);
        s += &format!(
            "{:<34} {:>7} {:>11.2} {:>11} {:>5.1}%\n",
            r.kernel, r.calls, r.host_ms, dev, share
        );
    }
    s
}

fn flush_every() -> usize {
    static N: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *N.get_or_init(|| {
        std::env::var("CSSC_FLUSH_EVERY")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(FLUSH_EVERY)
    })
}

/// One binding of a dispatch: a buffer (whole or a range), or uniform data to copy into the
/// recording's ring.
pub struct Bind<'a> {
    slot: u32,
    what: What<'a>,
}

enum What<'a> {
    Buffer(&'a wgpu::Buffer, Option<(u64, u64)>),
    Data(&'a [u8]),
    Texture(&'a wgpu::TextureView),
}

impl<'a> Bind<'a> {
    /// The whole of `buf` at `slot`.
    pub fn buf(slot: u32, buf: &'a wgpu::Buffer) -> Self {
        Bind {
            slot,
            what: What::Buffer(buf, None),
        }
    }
    /// `size` bytes of `buf` from `offset` at `slot`.
    pub fn range(slot: u32, buf: &'a wgpu::Buffer, offset: u64, size: u64) -> Self {
        Bind {
            slot,
            what: What::Buffer(buf, Some((offset, size))),
        }
    }
    /// A texture (sampled or storage) at `slot`.
    pub fn texture(slot: u32, view: &'a wgpu::TextureView) -> Self {
        Bind {
            slot,
            what: What::Texture(view),
        }
    }
    /// Uniform data (e.g. an array of cameras) at `slot`, copied into the ring.
    pub fn data<T: bytemuck::Pod>(slot: u32, values: &'a [T]) -> Self {
        Bind {
            slot,
            what: What::Data(bytemuck::cast_slice(values)),
        }
    }
}

/// Anything that holds one device buffer (a raw buffer, a [`GpuBuffer`], a tensor).
pub trait Buffered {
    fn gpu_buffer(&self) -> &wgpu::Buffer;
}

impl Buffered for wgpu::Buffer {
    fn gpu_buffer(&self) -> &wgpu::Buffer {
        self
    }
}

impl Buffered for GpuBuffer {
    fn gpu_buffer(&self) -> &wgpu::Buffer {
        self
    }
}

impl<T: Buffered> Buffered for std::sync::Arc<T> {
    fn gpu_buffer(&self) -> &wgpu::Buffer {
        (**self).gpu_buffer()
    }
}

/// `Bind::buf` for anything that holds a buffer.
pub fn at(slot: u32, b: &impl Buffered) -> Bind<'_> {
    Bind::buf(slot, b.gpu_buffer())
}

/// Workgroups of a dispatch.
#[derive(Clone, Copy, Debug)]
pub enum Groups {
    /// `n` workgroups along x, spilling into y past 65535.
    Spill(u64),
    /// An explicit grid.
    Grid([u32; 3]),
}

/// Workgroups for `n` invocations of [`WG`] each (at least one), spilling into y.
pub fn groups(n: usize) -> Groups {
    Groups::Spill((n as u64).div_ceil(WG as u64).max(1))
}

/// Positions each invocation of a per-plane pass takes at least (it strides over the plane):
/// llvmpipe pays about a microsecond per workgroup, what a few thousand elements cost.
pub const PLANE_PER_INVOCATION: usize = 16;

/// The grid of a per-plane pass: `plane` positions along x (each invocation striding over
/// them, at most 256 workgroups), channel along y, batch item along z.
pub fn plane_groups(plane: usize, channels: u32, batch: u32) -> Groups {
    Groups::Grid([
        plane
            .div_ceil(WG as usize * PLANE_PER_INVOCATION)
            .clamp(1, 256) as u32,
        channels,
        batch,
    ])
}

impl Groups {
    fn grid(self) -> Result<[u32; 3]> {
        match self {
            Groups::Grid(g) => {
                if g.iter().any(|&v| v > 65535) {
                    bail!("{g:?} workgroups exceed one dispatch");
                }
                Ok(g)
            }
            Groups::Spill(n) => {
                let y = n.div_ceil(65535);
                if y > 65535 {
                    bail!("{n} workgroups exceed one dispatch");
                }
                Ok([n.min(65535) as u32, y as u32, 1])
            }
        }
    }
}

/// What has been recorded but not submitted.
#[derive(Default)]
pub(crate) struct Recorder {
    // the pass borrows the encoder: declared first so it is dropped first
    pass: Option<wgpu::ComputePass<'static>>,
    enc: Option<wgpu::CommandEncoder>,
    ring: Vec<(GpuBuffer, Vec<u8>)>,
    dispatches: usize,
}

impl Recorder {
    fn encoder(&mut self, device: &wgpu::Device) -> &mut wgpu::CommandEncoder {
        self.pass = None;
        self.enc
            .get_or_insert_with(|| device.create_command_encoder(&Default::default()))
    }

    fn is_empty(&self) -> bool {
        self.enc.is_none()
    }
}

impl GpuContext {
    fn ring_alignment(&self) -> u64 {
        self.limits.min_uniform_buffer_offset_alignment.max(16) as u64
    }

    /// Place `bytes` in the recording's uniform ring; returns (ring index, offset, size).
    fn push_uniform(&self, rec: &mut Recorder, bytes: &[u8]) -> Result<(usize, u64, u64)> {
        let size = (bytes.len() as u64).max(16).next_multiple_of(16);
        if size > self.limits.max_uniform_buffer_binding_size || size > RING_BYTES {
            bail!("{size} bytes of uniform data exceed one uniform binding");
        }
        let align = self.ring_alignment();
        let fits = rec
            .ring
            .last()
            .is_some_and(|(_, d)| (d.len() as u64).next_multiple_of(align) + size <= RING_BYTES);
        if !fits {
            let buf = self
                .pool
                .take(&self.device, RING_BYTES, RING_BYTES, Usage::Uniform, None)
                .expect("no budget");
            rec.ring
                .push((buf, Vec::with_capacity(RING_BYTES as usize)));
        }
        let k = rec.ring.len() - 1;
        let data = &mut rec.ring[k].1;
        let offset = (data.len() as u64).next_multiple_of(align);
        data.resize(offset as usize, 0);
        data.extend_from_slice(bytes);
        data.resize((offset + size) as usize, 0);
        Ok((k, offset, size))
    }

    /// Record kernel `k` with parameter block `params` at binding 0 and `binds` at the others
    /// (those the entry point does not use are skipped).
    pub fn dispatch<P: bytemuck::Pod>(
        &self,
        k: Kernel,
        params: &P,
        binds: &[Bind],
        groups: Groups,
    ) -> Result<()> {
        self.dispatch_with(k, &[], params, binds, groups)
    }

    /// [`dispatch`](Self::dispatch) of the pipeline specialised on `constants` (the family's
    /// WGSL `override` values).
    pub fn dispatch_with<P: bytemuck::Pod>(
        &self,
        k: Kernel,
        constants: super::kernels::Constants,
        params: &P,
        binds: &[Bind],
        groups: Groups,
    ) -> Result<()> {
        self.check()?;
        let grid = groups.grid().map_err(|e| anyhow::anyhow!("{k}: {e}"))?;
        if grid.contains(&0) {
            return Ok(());
        }
        let t0 = profiling().then(|| {
            let _ = self.wait();
            std::time::Instant::now()
        });
        let pipe = self.pipeline(k, constants);
        let used = self.bindings_used(k);
        let mut rec = self.recorder.lock().unwrap();
        // ring slots first (they may start a new ring buffer), then the bind group
        let mut slots = Vec::new();
        if used.contains(&0) {
            slots.push((0, self.push_uniform(&mut rec, bytemuck::bytes_of(params))?));
        }
        for b in binds {
            if let What::Data(d) = b.what {
                if used.contains(&b.slot) {
                    slots.push((b.slot, self.push_uniform(&mut rec, d)?));
                }
            }
        }
        let mut entries = Vec::with_capacity(binds.len() + 1);
        for &(slot, (k, offset, size)) in &slots {
            entries.push(wgpu::BindGroupEntry {
                binding: slot,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &rec.ring[k].0,
                    offset,
                    size: std::num::NonZeroU64::new(size),
                }),
            });
        }
        for b in binds {
            if let (What::Buffer(buf, range), true) = (&b.what, used.contains(&b.slot)) {
                let resource = match range {
                    None => buf.as_entire_binding(),
                    Some((offset, size)) => wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: buf,
                        offset: *offset,
                        size: std::num::NonZeroU64::new(*size),
                    }),
                };
                entries.push(wgpu::BindGroupEntry {
                    binding: b.slot,
                    resource,
                });
            }
            if let (What::Texture(view), true) = (&b.what, used.contains(&b.slot)) {
                entries.push(wgpu::BindGroupEntry {
                    binding: b.slot,
                    resource: wgpu::BindingResource::TextureView(view),
                });
            }
        }
        let bg = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(k.entry()),
            layout: &pipe.get_bind_group_layout(0),
            entries: &entries,
        });
        if rec.pass.is_none() {
            let pass = rec
                .encoder(&self.device)
                .begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: None,
                    timestamp_writes: self
                        .timestamps
                        .as_ref()
                        .filter(|_| profiling())
                        .map(|t| t.writes()),
                })
                .forget_lifetime();
            rec.pass = Some(pass);
        }
        let pass = rec.pass.as_mut().expect("opened above");
        pass.set_pipeline(&pipe);
        pass.set_bind_group(0, &bg, &[]);
        pass.dispatch_workgroups(grid[0], grid[1], grid[2]);
        rec.dispatches += 1;
        if profiling() {
            // time this dispatch alone (its recording included)
            if let Some(t) = &self.timestamps {
                t.resolve(rec.encoder(&self.device));
            }
            self.submit(&mut rec);
            drop(rec);
            self.poll_wait()?;
            let host = t0.map_or(0.0, |t| t.elapsed().as_secs_f64() * 1e3);
            let device = match &self.timestamps {
                Some(t) => Some(t.read_ms(self)?),
                None => None,
            };
            let key = match &*TAG.lock().unwrap() {
                Some(t) => format!("{k} {t}"),
                None => k.to_string(),
            };
            let mut p = PROFILE.lock().unwrap();
            let e = p.entry(key).or_insert((0, 0.0, None));
            e.0 += 1;
            e.1 += host;
            e.2 = device.map(|d| e.2.unwrap_or(0.0) + d);
            return Ok(());
        }
        if rec.dispatches >= flush_every() {
            self.submit(&mut rec);
        }
        Ok(())
    }

    /// Record a copy of `bytes` from `src` at `src_offset` to `dst` at `dst_offset`.
    pub fn copy(
        &self,
        src: &wgpu::Buffer,
        src_offset: u64,
        dst: &wgpu::Buffer,
        dst_offset: u64,
        bytes: u64,
    ) {
        if bytes == 0 {
            return;
        }
        let mut rec = self.recorder.lock().unwrap();
        rec.encoder(&self.device)
            .copy_buffer_to_buffer(src, src_offset, dst, dst_offset, bytes);
    }

    /// Record a copy of all of 2D/3D `tex` (mip 0) into `dst`, `bytes_per_row` apart (a
    /// multiple of `wgpu::COPY_BYTES_PER_ROW_ALIGNMENT`), one image of `height` rows per layer.
    pub fn copy_texture(&self, tex: &wgpu::Texture, dst: &wgpu::Buffer, bytes_per_row: u32) {
        let size = tex.size();
        let mut rec = self.recorder.lock().unwrap();
        rec.encoder(&self.device).copy_texture_to_buffer(
            tex.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: dst,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(bytes_per_row),
                    rows_per_image: Some(size.height),
                },
            },
            size,
        );
    }

    /// Record zeroing all of `buf`.
    pub fn clear(&self, buf: &wgpu::Buffer) {
        let mut rec = self.recorder.lock().unwrap();
        rec.encoder(&self.device).clear_buffer(buf, 0, None);
    }

    /// Submit everything recorded (does not wait).
    pub fn flush(&self) {
        let mut rec = self.recorder.lock().unwrap();
        self.submit(&mut rec);
    }

    fn submit(&self, rec: &mut Recorder) {
        rec.pass = None;
        let Some(enc) = rec.enc.take() else {
            return;
        };
        for (buf, data) in &rec.ring {
            self.queue.write_buffer(buf, 0, data);
        }
        self.queue.submit([enc.finish()]);
        rec.ring.clear();
        rec.dispatches = 0;
    }

    /// Whether nothing is recorded and unsubmitted.
    pub fn idle_recording(&self) -> bool {
        self.recorder.lock().unwrap().is_empty()
    }
}
