//! Ground-truth rendering of triangle meshes on the GPU (`shaders/raster.wgsl`): depth (camera
//! z), color and label per pixel centre, no back-face culling. Each triangle tests the pixel
//! centres of its screen box by exact ray-triangle intersection and the nearest hit wins through
//! a 64-bit atomic (like splatting); a resolve pass shades the winners. The CPU reference
//! [`raster_cpu`](super::raster_cpu) casts the same rays against every triangle.

use super::ViewMaps;
use crate::camera::{Camera, GpuPinhole};
use crate::gpu::kernels;
use crate::gpu::{at, GpuBuffer, GpuContext, Groups};
use crate::mesh::Mesh;
use anyhow::{bail, Result};

/// Hits nearer than this (m) are ignored, as in the kernel.
pub const NEAR: f32 = 0.01;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    cam: GpuPinhole,
    num_tris: u32,
    far: f32,
    base: u32,
    first_chunk: u32,
}

fn pack(c: [u8; 3]) -> u32 {
    c[0] as u32 | (c[1] as u32) << 8 | (c[2] as u32) << 16
}

/// One chunk of triangles with its own (re-indexed) vertices.
struct Chunk {
    positions: GpuBuffer,
    tris: GpuBuffer,
    colors: GpuBuffer,
    uvs: GpuBuffer,
    num_tris: u32,
    base: u32,
}

/// A mesh uploaded once and rendered at many cameras, in chunks that fit one binding.
pub struct GpuMesh {
    chunks: Vec<Chunk>,
    materials: GpuBuffer,
    texels: GpuBuffer,
}

impl GpuMesh {
    pub fn upload(ctx: &GpuContext, mesh: &Mesh) -> Result<Self> {
        let by_binding = (ctx.max_binding() / 16) as usize;
        Self::upload_chunked(ctx, mesh, by_binding.min(65535 * 256))
    }

    /// [`GpuMesh::upload`] with at most `chunk` triangles per chunk (tests force several).
    pub fn upload_chunked(ctx: &GpuContext, mesh: &Mesh, chunk: usize) -> Result<Self> {
        mesh.validate("mesh")?;
        let mut texels = Vec::new();
        let mats: Vec<[u32; 4]> = mesh
            .materials
            .iter()
            .map(|m| match &m.texture {
                Some(t) => {
                    let off = texels.len() as u32;
                    texels.extend_from_slice(&t.texels);
                    [pack(m.color), off, t.width, t.height]
                }
                None => [pack(m.color), 0, 0, 0],
            })
            .collect();
        if texels.len() as u64 * 4 > ctx.max_binding() {
            bail!("the mesh's textures exceed one storage binding");
        }
        let mut chunks = Vec::new();
        for (k, tris) in mesh.triangles.chunks(chunk.max(1)).enumerate() {
            let base = k * chunk.max(1);
            // Re-index the chunk's vertices.
            let mut map = std::collections::HashMap::new();
            let (mut pos, mut col, mut uv) = (Vec::new(), Vec::new(), Vec::new());
            let mut local = Vec::with_capacity(tris.len());
            for (i, t) in tris.iter().enumerate() {
                let idx = t.map(|v| {
                    *map.entry(v).or_insert_with(|| {
                        let p = mesh.positions[v as usize];
                        pos.push([p[0], p[1], p[2], 1.0f32]);
                        col.push(pack(mesh.colors[v as usize]));
                        uv.push(mesh.uvs[v as usize]);
                        pos.len() as u32 - 1
                    })
                });
                let g = base + i;
                local.push([
                    idx[0],
                    idx[1],
                    idx[2],
                    mesh.tri_material[g] | (mesh.tri_label[g] as u32) << 24,
                ]);
            }
            if pos.len() as u64 * 16 > ctx.max_binding() {
                bail!("a chunk's vertices exceed one storage binding");
            }
            chunks.push(Chunk {
                positions: ctx.upload(&pos),
                tris: ctx.upload(&local),
                colors: ctx.upload(&col),
                uvs: ctx.upload(&uv),
                num_tris: tris.len() as u32,
                base: base as u32,
            });
        }
        Ok(GpuMesh {
            chunks,
            materials: ctx.upload(&mats),
            texels: ctx.upload(&texels),
        })
    }

    pub fn num_chunks(&self) -> usize {
        self.chunks.len()
    }

    /// Render at `cam`; nothing beyond `far` meters.
    pub fn render(&self, ctx: &GpuContext, cam: &Camera, far: f32) -> Result<ViewMaps> {
        cam.validate("camera")?;
        let n = cam.pixels() as u64;
        if n * 8 > ctx.max_binding() {
            bail!(
                "a {}x{} render needs a {} MiB z-buffer, over the device's {} MiB storage binding limit",
                cam.width,
                cam.height,
                (n * 8) >> 20,
                ctx.max_binding() >> 20
            );
        }
        let pinhole = GpuPinhole::camera_from_world(cam);
        let params = |c: &Chunk, first: bool| Params {
            cam: pinhole,
            num_tris: c.num_tris,
            far,
            base: c.base,
            first_chunk: first as u32,
        };
        let zbuf = ctx.zeroed(n * 8);
        let depth = ctx.zeroed(n * 4);
        let attr = ctx.zeroed(n * 4);
        for (k, c) in self.chunks.iter().enumerate() {
            // x: blocks of 256 triangles, y: bands of 16 image rows.
            ctx.dispatch(
                kernels::raster::RASTER,
                &params(c, k == 0),
                &[at(1, &c.positions), at(2, &c.tris), at(3, &zbuf)],
                Groups::Grid([c.num_tris.div_ceil(256), cam.height.div_ceil(16), 1]),
            )?;
        }
        for (k, c) in self.chunks.iter().enumerate() {
            ctx.dispatch(
                kernels::raster::RESOLVE,
                &params(c, k == 0),
                &[
                    at(1, &c.positions),
                    at(2, &c.tris),
                    at(4, &zbuf),
                    at(5, &c.colors),
                    at(6, &c.uvs),
                    at(7, &self.materials),
                    at(8, &self.texels),
                    at(9, &depth),
                    at(10, &attr),
                ],
                crate::gpu::groups(n as usize),
            )?;
        }
        let d: Vec<f32> = ctx.read(&depth, n as usize)?;
        let a: Vec<u32> = ctx.read(&attr, n as usize)?;
        Ok(ViewMaps::from_packed(cam.width, cam.height, d, &a))
    }
}
