//! Compute dispatches of the NN kernels: a uniform block at binding 0, tensors (or uniform
//! segments) at the other bindings. A [`Batch`] records several dispatches into one command
//! buffer, each in its own pass so that each sees the writes of the ones before; the queue
//! keeps submission order, so layers chain without waiting for the device.

use super::tensor::Tensor;
use crate::gpu::GpuContext;
use anyhow::{bail, Result};
use wgpu::util::DeviceExt;

pub enum Binding<'a> {
    Read(u32, &'a Tensor),
    Write(u32, &'a Tensor),
    /// A raw storage buffer.
    Buffer(u32, &'a wgpu::Buffer),
    /// `size` bytes of a uniform-capable buffer from `offset`.
    Uniform(u32, &'a wgpu::Buffer, u64, u64),
}

/// Dispatches recorded into one command encoder.
pub struct Batch<'c> {
    ctx: &'c GpuContext,
    enc: wgpu::CommandEncoder,
}

impl<'c> Batch<'c> {
    pub fn new(ctx: &'c GpuContext) -> Self {
        Batch {
            ctx,
            enc: ctx.device.create_command_encoder(&Default::default()),
        }
    }

    /// Record `entry` of kernel family `shader` with `groups` workgroups.
    pub fn dispatch<P: bytemuck::Pod>(
        &mut self,
        shader: &'static str,
        entry: &'static str,
        params: &P,
        bindings: &[Binding],
        groups: [u32; 3],
    ) -> Result<()> {
        if groups.iter().any(|&g| g > 65535) {
            bail!("{shader}::{entry}: {groups:?} workgroups exceed one dispatch");
        }
        if groups.contains(&0) {
            return Ok(());
        }
        let ctx = self.ctx;
        let pipe = ctx.pipeline(shader, entry);
        let ub = ctx
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(entry),
                contents: bytemuck::bytes_of(params),
                usage: wgpu::BufferUsages::UNIFORM,
            });
        // bind what the entry point uses: callers pass the full set of their kernel family
        let used = ctx.bindings_used(shader, entry);
        let mut entries = vec![wgpu::BindGroupEntry {
            binding: 0,
            resource: ub.as_entire_binding(),
        }];
        for b in bindings {
            let (binding, resource) = match b {
                Binding::Read(i, t) | Binding::Write(i, t) => (*i, t.buffer().as_entire_binding()),
                Binding::Buffer(i, buf) => (*i, buf.as_entire_binding()),
                Binding::Uniform(i, buf, offset, size) => (
                    *i,
                    wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: buf,
                        offset: *offset,
                        size: std::num::NonZeroU64::new(*size),
                    }),
                ),
            };
            if used.contains(&binding) {
                entries.push(wgpu::BindGroupEntry { binding, resource });
            }
        }
        if !used.contains(&0) {
            entries.remove(0);
        }
        let bg = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(entry),
            layout: &pipe.get_bind_group_layout(0),
            entries: &entries,
        });
        let mut pass = self.enc.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipe);
        pass.set_bind_group(0, &bg, &[]);
        pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
        Ok(())
    }

    /// Submit everything recorded (does not wait).
    pub fn submit(self) {
        self.ctx.queue.submit([self.enc.finish()]);
    }
}

/// Dispatch one kernel and submit it.
pub fn launch<P: bytemuck::Pod>(
    ctx: &GpuContext,
    shader: &'static str,
    entry: &'static str,
    params: &P,
    bindings: &[Binding],
    groups: [u32; 3],
) -> Result<()> {
    let mut b = Batch::new(ctx);
    b.dispatch(shader, entry, params, bindings, groups)?;
    b.submit();
    Ok(())
}

/// Groups for `n` invocations of 64 along x, spilling into y past 65535 (kernels linearise
/// their index as `x + y * 65535 * 64`).
pub fn groups_1d(n: usize) -> Result<[u32; 3]> {
    let g = n.div_ceil(64).max(1);
    let gy = g.div_ceil(65535);
    if gy > 65535 {
        bail!("{n} elements exceed one dispatch");
    }
    Ok([g.min(65535) as u32, gy as u32, 1])
}
