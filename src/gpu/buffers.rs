//! Host-side buffer helpers over the pool: scratch, zeroed and uploaded storage buffers, host
//! writes and read-backs. Every buffer of the crate comes from here ([`pool`](super::pool)).

use super::pool::{GpuBuffer, Usage};
use super::GpuContext;
use anyhow::{anyhow, Result};

impl GpuContext {
    /// A pooled buffer of at least `bytes` for `usage` (contents undefined).
    /// Past the `CSSC_GPU_MEMORY` budget the request is an out-of-memory fault (see
    /// [`fault`](super::fault)) and a small stand-in comes back: nothing reaches the host after it.
    pub fn buffer(&self, bytes: u64, usage: Usage) -> GpuBuffer {
        let bytes = bytes.max(16).next_multiple_of(4);
        let cap = self.max_binding();
        match self
            .pool
            .take(&self.device, bytes, cap, usage, self.memory_budget)
        {
            Ok(b) => b,
            Err(held) => {
                self.faults.record(
                    super::fault::Kind::OutOfMemory,
                    format!(
                    "GPU out of memory: {} MiB more on top of the {} MiB in use exceeds CSSC_GPU_MEMORY={} MiB",
                    bytes.div_ceil(1 << 20),
                    held >> 20,
                    self.memory_budget.unwrap_or(0) >> 20
                    ),
                );
                self.pool
                    .take(&self.device, 16, cap, usage, None)
                    .expect("no budget")
            }
        }
    }

    /// A storage buffer of at least `bytes` (contents undefined).
    pub fn scratch(&self, bytes: u64) -> GpuBuffer {
        self.buffer(bytes, Usage::Storage)
    }

    /// A zero-filled storage buffer of at least `bytes` (the clear is recorded).
    pub fn zeroed(&self, bytes: u64) -> GpuBuffer {
        let b = self.scratch(bytes);
        self.clear(&b);
        b
    }

    /// A storage buffer holding `data`.
    pub fn upload<T: bytemuck::Pod>(&self, data: &[T]) -> GpuBuffer {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        let b = self.scratch(bytes.len() as u64);
        self.write_bytes(&b, 0, bytes);
        b
    }

    /// Overwrite `buf` from `offset` with `data`. What is recorded is submitted first, so the
    /// write lands after every recorded use of the buffer's previous contents.
    pub fn write<T: bytemuck::Pod>(&self, buf: &wgpu::Buffer, offset: u64, data: &[T]) {
        self.write_bytes(buf, offset, bytemuck::cast_slice(data));
    }

    fn write_bytes(&self, buf: &wgpu::Buffer, offset: u64, bytes: &[u8]) {
        if bytes.is_empty() {
            return;
        }
        self.flush();
        if bytes.len().is_multiple_of(4) {
            self.queue.write_buffer(buf, offset, bytes);
        } else {
            let mut padded = bytes.to_vec();
            padded.resize(bytes.len().next_multiple_of(4), 0);
            self.queue.write_buffer(buf, offset, &padded);
        }
    }

    /// Copy `bytes` of `buffer` from `offset` back to the host (submits and waits).
    pub fn read_bytes_at(&self, buffer: &wgpu::Buffer, offset: u64, bytes: u64) -> Result<Vec<u8>> {
        self.read_mapped(buffer, offset, bytes, |m| m.to_vec())
    }

    /// `f` of the `bytes` of `buffer` from `offset`, seen in a mapped staging copy (submits
    /// and waits), so that the host copies them once, into what `f` makes of them.
    fn read_mapped<R>(
        &self,
        buffer: &wgpu::Buffer,
        offset: u64,
        bytes: u64,
        f: impl FnOnce(&[u8]) -> R,
    ) -> Result<R> {
        if bytes == 0 {
            return Ok(f(&[]));
        }
        let staging = self.buffer(bytes, Usage::Readback);
        self.copy(buffer, offset, &staging, 0, bytes.next_multiple_of(4));
        self.flush();
        self.check()?;
        let slice = staging.slice(..bytes.next_multiple_of(4));
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.poll_wait()?;
        self.check()?;
        rx.recv()
            .map_err(|_| anyhow!("GPU read-back was dropped"))?
            .map_err(|e| anyhow!("GPU read-back failed: {e}"))?;
        let out = f(&slice
            .get_mapped_range()
            .map_err(|e| anyhow!("GPU read-back failed: {e}"))?[..bytes as usize]);
        staging.unmap();
        Ok(out)
    }

    /// Copy the first `bytes` of `buffer` back to the host.
    pub fn read_bytes(&self, buffer: &wgpu::Buffer, bytes: u64) -> Result<Vec<u8>> {
        self.read_bytes_at(buffer, 0, bytes)
    }

    /// Read `count` elements of `T` from the start of `buffer`.
    pub fn read<T: bytemuck::Pod>(&self, buffer: &wgpu::Buffer, count: usize) -> Result<Vec<T>> {
        self.read_at(buffer, 0, count)
    }

    /// Read `count` elements of `T` from element `first` of `buffer`.
    pub fn read_at<T: bytemuck::Pod>(
        &self,
        buffer: &wgpu::Buffer,
        first: usize,
        count: usize,
    ) -> Result<Vec<T>> {
        let size = std::mem::size_of::<T>();
        self.read_mapped(buffer, (first * size) as u64, (count * size) as u64, |m| {
            bytemuck::pod_collect_to_vec(m)
        })
    }
}
