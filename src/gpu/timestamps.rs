//! Device time of single dispatches under `CSSC_PROFILE` (see [`launch`](super::launch)).
//!
//! How it works: where the adapter has `TIMESTAMP_QUERY` (lavapipe does), the profiled dispatch
//! runs alone in a compute pass that writes a timestamp at its beginning and end into a
//! two-entry query set; the pair is resolved into a buffer in the same submission and read
//! back after the wait (through the context's read-back), times the queue's timestamp period.
//! Without the feature the profile has host times only.

use super::GpuContext;
use anyhow::Result;

/// The query set and resolve buffer of one timed dispatch.
pub struct Timestamps {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    period_ns: f64,
}

impl Timestamps {
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue) -> Self {
        Timestamps {
            set: device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("dispatch timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count: 2,
            }),
            resolve: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamps"),
                size: 16,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            }),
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

    /// Record the resolve (after the pass has ended).
    pub fn resolve(&self, enc: &mut wgpu::CommandEncoder) {
        enc.resolve_query_set(&self.set, 0..2, &self.resolve, 0);
    }

    /// Milliseconds between the two timestamps (after the submission is done).
    pub fn read_ms(&self, ctx: &GpuContext) -> Result<f64> {
        let t: Vec<u64> = ctx.read(&self.resolve, 2)?;
        Ok(t[1].saturating_sub(t[0]) as f64 * self.period_ns * 1e-6)
    }
}
