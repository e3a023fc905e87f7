//! A pool of storage buffers, reused by size class, so that layers allocating fresh activations and
//! gradients every step do not ask the driver for memory every time.
//!
//! Sizes round up to a class (powers of two split in 8 steps, so at most 12.5% is wasted); a
//! returned buffer goes back to its class and the next request of that class takes it. Reuse is
//! safe within one queue: commands run in submission order and wgpu orders passes that touch the
//! same buffer.

use std::collections::HashMap;
use std::sync::Mutex;

#[derive(Default)]
pub struct BufferPool {
    free: Mutex<HashMap<u64, Vec<wgpu::Buffer>>>,
}

/// The size class holding `bytes` (at least 256).
pub fn size_class(bytes: u64) -> u64 {
    let b = bytes.max(256);
    let top = 63 - b.leading_zeros() as u64; // 2^top <= b
    let step = 1u64 << top.saturating_sub(3);
    b.next_multiple_of(step)
}

impl BufferPool {
    /// A storage buffer of at least `bytes` (contents undefined), no larger than
    /// `cap.max(bytes)` (one binding's limit).
    pub fn take(&self, device: &wgpu::Device, bytes: u64, cap: u64) -> wgpu::Buffer {
        let class = size_class(bytes).min(cap.max(bytes).next_multiple_of(4));
        if let Some(b) = self
            .free
            .lock()
            .unwrap()
            .get_mut(&class)
            .and_then(|v| v.pop())
        {
            return b;
        }
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("pooled"),
            size: class,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    /// Give a buffer from [`take`](Self::take) back.
    pub fn give(&self, buffer: wgpu::Buffer) {
        let class = buffer.size();
        self.free
            .lock()
            .unwrap()
            .entry(class)
            .or_default()
            .push(buffer);
    }

    /// Bytes held by free buffers.
    pub fn free_bytes(&self) -> u64 {
        self.free
            .lock()
            .unwrap()
            .iter()
            .map(|(k, v)| k * v.len() as u64)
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
