//! Device time of single dispatches under `CSSC_PROFILE` (see [`launch`](super::launch)).
//!
//! How it works: where the adapter has `TIMESTAMP_QUERY` (lavapipe does), the profiled dispatch
//! runs alone in a compute pass that writes a timestamp at its beginning and end into a
//! two-entry query set; the pair is resolved and copied to a host-readable buffer in the same
//! submission and read after the wait, times the queue's timestamp period. Without the feature
//! the profile has host times only.

use anyhow::{anyhow, Result};

/// The query set and buffers of one timed dispatch.
pub struct Timestamps {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    readback: wgpu::Buffer,
    period_ns: f64,
}

impl Timestamps {
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue) -> Self {
        let buffer = |label, usage| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: 16,
                usage,
                mapped_at_creation: false,
            })
        };
        use wgpu::BufferUsages as U;
        Timestamps {
            set: device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("dispatch timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count: 2,
            }),
            resolve: buffer("timestamps", U::QUERY_RESOLVE | U::COPY_SRC),
            readback: buffer("timestamps read-back", U::MAP_READ | U::COPY_DST),
            period_ns: queue.get_timestamp_period() as f64,
        }
    }

    /// The pass's timestamp writes: entry 0 at its beginning, 1 at its end.
    pub fn writes(&self) -> wgpu::ComputePassTimestampWrites<'_> {
        wgpu::ComputePassTimestampWrites {
            query_set: &self.set,
            beginning_of_pass_write_index: Some(0),
            end_of_pass_write_index: Some(1),
        }
    }

    /// Record the resolve and copy (after the pass has ended).
    pub fn resolve(&self, enc: &mut wgpu::CommandEncoder) {
        enc.resolve_query_set(&self.set, 0..2, &self.resolve, 0);
        enc.copy_buffer_to_buffer(&self.resolve, 0, &self.readback, 0, 16);
    }

    /// Milliseconds between the two timestamps (after the submission is done).
    pub fn read_ms(&self, device: &wgpu::Device) -> Result<f64> {
        let slice = self.readback.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        device
            .poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: None,
            })
            .map_err(|e| anyhow!("GPU wait failed: {e}"))?;
        rx.recv()
            .map_err(|_| anyhow!("timestamp read-back was dropped"))?
            .map_err(|e| anyhow!("timestamp read-back failed: {e}"))?;
        let t: Vec<u64> = bytemuck::pod_collect_to_vec(
            &slice
                .get_mapped_range()
                .map_err(|e| anyhow!("timestamp read-back failed: {e}"))?[..16],
        );
        self.readback.unmap();
        Ok(t[1].saturating_sub(t[0]) as f64 * self.period_ns * 1e-6)
    }
}
