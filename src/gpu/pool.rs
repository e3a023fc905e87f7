//! The one allocation path for GPU buffers: a pool of buffers reused by usage and size class,
//! so that kernels allocating fresh outputs and scratch every call do not ask the driver for
//! memory every time.
//!
//! Sizes round up to a class (powers of two split in 8 steps, so at most 12.5% is wasted); a
//! [`GpuBuffer`] goes back to its class when dropped and the next request of that usage and
//! class takes it. Reuse is safe within one queue: commands run in recording order, and every
//! host write first submits what is recorded (see [`launch`](super::launch)), so a write never
//! overtakes a recorded command that still uses the buffer's previous contents.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// What a buffer is for; each usage has its own free lists.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Usage {
    /// Kernel inputs and outputs (storage, copy source and destination).
    Storage,
    /// Written by a kernel as storage, then bound as uniform segments (packed operands).
    StorageUniform,
    /// Uniform blocks written from the host (the parameter ring).
    Uniform,
    /// Host read-back (map for reading, copy destination).
    Readback,
}

impl Usage {
    pub fn flags(self) -> wgpu::BufferUsages {
        use wgpu::BufferUsages as U;
        match self {
            Usage::Storage => U::STORAGE | U::COPY_SRC | U::COPY_DST,
            Usage::StorageUniform => U::STORAGE | U::UNIFORM,
            Usage::Uniform => U::UNIFORM | U::COPY_DST,
            Usage::Readback => U::MAP_READ | U::COPY_DST,
        }
    }
}

#[derive(Default)]
pub struct BufferPool {
    free: Mutex<HashMap<(Usage, u64), Vec<wgpu::Buffer>>>,
    /// Bytes of buffers handed out and not given back, and the most there were since
    /// [`BufferPool::reset_peak`].
    live: AtomicU64,
    peak: AtomicU64,
}

/// The size class holding `bytes` (at least 256).
pub fn size_class(bytes: u64) -> u64 {
    let b = bytes.max(256);
    let top = 63 - b.leading_zeros() as u64; // 2^top <= b
    let step = 1u64 << top.saturating_sub(3);
    b.next_multiple_of(step)
}

/// A buffer from the pool; it goes back when dropped. Dereferences to the `wgpu::Buffer`.
pub struct GpuBuffer {
    buf: Option<wgpu::Buffer>,
    usage: Usage,
    pool: Arc<BufferPool>,
}

impl std::ops::Deref for GpuBuffer {
    type Target = wgpu::Buffer;
    fn deref(&self) -> &wgpu::Buffer {
        self.buf.as_ref().expect("present until drop")
    }
}

impl Drop for GpuBuffer {
    fn drop(&mut self) {
        if let Some(b) = self.buf.take() {
            self.pool.give(self.usage, b);
        }
    }
}

impl std::fmt::Debug for GpuBuffer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GpuBuffer({:?}, {} bytes)", self.usage, self.size())
    }
}

impl BufferPool {
    /// A buffer of at least `bytes` (contents undefined) for `usage`, no larger than
    /// `cap.max(bytes)` (one binding's limit). With a `budget`, a new buffer that would make the
    /// pool hold more than `budget` bytes (in use and free) first drops the free buffers, and is
    /// refused if that is not enough: `Err` carries the bytes in use.
    pub fn take(
        self: &Arc<Self>,
        device: &wgpu::Device,
        bytes: u64,
        cap: u64,
        usage: Usage,
        budget: Option<u64>,
    ) -> Result<GpuBuffer, u64> {
        let class = size_class(bytes).min(cap.max(bytes).next_multiple_of(4));
        let reused = self
            .free
            .lock()
            .unwrap()
            .get_mut(&(usage, class))
            .and_then(|v| v.pop());
        if reused.is_none() {
            if let Some(budget) = budget {
                if self.live_bytes() + self.free_bytes() + class > budget {
                    self.clear();
                }
                if self.live_bytes() + class > budget {
                    return Err(self.live_bytes());
                }
            }
        }
        let buf = reused.unwrap_or_else(|| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("pooled"),
                size: class,
                usage: usage.flags(),
                mapped_at_creation: false,
            })
        });
        let live = self.live.fetch_add(class, Ordering::Relaxed) + class;
        self.peak.fetch_max(live, Ordering::Relaxed);
        Ok(GpuBuffer {
            buf: Some(buf),
            usage,
            pool: self.clone(),
        })
    }

    fn give(&self, usage: Usage, buffer: wgpu::Buffer) {
        let class = buffer.size();
        self.live.fetch_sub(class, Ordering::Relaxed);
        self.free
            .lock()
            .unwrap()
            .entry((usage, class))
            .or_default()
            .push(buffer);
    }

    /// Bytes of buffers in use.
    pub fn live_bytes(&self) -> u64 {
        self.live.load(Ordering::Relaxed)
    }

    /// The most bytes in use since the last reset.
    pub fn peak_bytes(&self) -> u64 {
        self.peak.load(Ordering::Relaxed)
    }

    /// Start a new peak from what is in use now.
    pub fn reset_peak(&self) {
        self.peak.store(self.live_bytes(), Ordering::Relaxed);
    }

    /// Bytes held by free buffers.
    pub fn free_bytes(&self) -> u64 {
        self.free
            .lock()
            .unwrap()
            .iter()
            .map(|((_, k), v)| k * v.len() as u64)
            .sum()
    }

    /// Drop every free buffer.
    pub fn clear(&self) {
        self.free.lock().unwrap().clear();
    }
}

#[cfg(test)]
mod tests {
    use super::size_class;
    #[test]
    fn classes_cover_and_waste_little() {
        for b in [
            1u64,
            255,
            256,
            257,
            1000,
            4096,
            4097,
            33_177_600,
            100_000_000,
        ] {
            let c = size_class(b);
            assert!(c >= b && c >= 256);
            assert!(c as f64 <= (b.max(256) as f64) * 1.125 + 1.0, "{b} -> {c}");
        }
    }
}
