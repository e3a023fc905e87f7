//! The colored, labeled point cloud exchanged by every stage, and its GPU packing.

use glam::Vec3;

/// Points with an sRGB color and a label id (0..=11) each.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    pub positions: Vec<[f32; 3]>,
    pub colors: Vec<[u8; 3]>,
    pub labels: Vec<u8>,
    /// False when the source had no label property (labels are then all 0).
    pub has_labels: bool,
    /// Per point where the cloud carries it (else empty): 0 observed, k filled at step k of a
    /// completion (`completed.ply`'s `source`).
    pub source: Vec<u8>,
    /// Per point where the cloud carries it (else empty): 1 for observed points, the class
    /// probability of the pixel a filled point came from (`completed.ply`'s `confidence`).
    pub confidence: Vec<f32>,
}

impl PointCloud {
    pub fn with_capacity(n: usize) -> Self {
        Self {
            positions: Vec::with_capacity(n),
            colors: Vec::with_capacity(n),
            labels: Vec::with_capacity(n),
            has_labels: true,
            source: Vec::new(),
            confidence: Vec::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    pub fn push(&mut self, p: [f32; 3], c: [u8; 3], l: u8) {
        self.positions.push(p);
        self.colors.push(c);
        self.labels.push(l);
    }

    pub fn position(&self, i: usize) -> Vec3 {
        Vec3::from(self.positions[i])
    }

    /// Append all points of `other` (the per-point sources and confidences only where both
    /// carry them).
    pub fn extend(&mut self, other: &PointCloud) {
        let keep = self.has_sources() && other.has_sources();
        self.positions.extend_from_slice(&other.positions);
        self.colors.extend_from_slice(&other.colors);
        self.labels.extend_from_slice(&other.labels);
        self.has_labels &= other.has_labels;
        if keep {
            self.source.extend_from_slice(&other.source);
            self.confidence.extend_from_slice(&other.confidence);
        } else {
            self.source.clear();
            self.confidence.clear();
        }
    }

    /// Whether every point has its source and confidence.
    pub fn has_sources(&self) -> bool {
        self.source.len() == self.len() && self.confidence.len() == self.len()
    }

    /// The points `range` (their sources and confidences too, where carried).
    pub fn slice(&self, range: std::ops::Range<usize>) -> PointCloud {
        let extras = self.has_sources();
        PointCloud {
            positions: self.positions[range.clone()].to_vec(),
            colors: self.colors[range.clone()].to_vec(),
            labels: self.labels[range.clone()].to_vec(),
            has_labels: self.has_labels,
            source: if extras {
                self.source[range.clone()].to_vec()
            } else {
                vec![]
            },
            confidence: if extras {
                self.confidence[range].to_vec()
            } else {
                vec![]
            },
        }
    }

    /// GPU layout: one `vec4<u32>` per point, xyz as f32 bits and [`pack_attr`] in w.
    pub fn packed(&self) -> Vec<[u32; 4]> {
        (0..self.len())
            .map(|i| {
                let p = self.positions[i];
                [
                    p[0].to_bits(),
                    p[1].to_bits(),
                    p[2].to_bits(),
                    pack_attr(self.colors[i], self.labels[i]),
                ]
            })
            .collect()
    }

    /// Inverse of [`PointCloud::packed`].
    pub fn from_packed(packed: &[[u32; 4]]) -> Self {
        let mut c = Self::with_capacity(packed.len());
        for q in packed {
            let (rgb, l) = unpack_attr(q[3]);
            c.push(
                [
                    f32::from_bits(q[0]),
                    f32::from_bits(q[1]),
                    f32::from_bits(q[2]),
                ],
                rgb,
                l,
            );
        }
        c
    }

    /// Index of the first point with a non-finite coordinate.
    pub fn first_non_finite(&self) -> Option<usize> {
        self.positions
            .iter()
            .position(|p| !p.iter().all(|v| v.is_finite()))
    }

    /// Axis-aligned bounds (min, max); `None` when empty.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let first = Vec3::from(*self.positions.first()?);
        Some(self.positions.iter().fold((first, first), |(lo, hi), p| {
            let p = Vec3::from(*p);
            (lo.min(p), hi.max(p))
        }))
    }
}

impl PointCloud {
    /// Approximate minimal bounding sphere (Ritter's algorithm, deterministic): (centre, radius).
    /// Non-finite points are ignored; `None` when no point is finite.
    pub fn bounding_sphere(&self) -> Option<(Vec3, f32)> {
        let pts: Vec<Vec3> = self
            .positions
            .iter()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .map(|p| Vec3::from(*p))
            .collect();
        let first = *pts.first()?;
        let far = |from: Vec3| {
            *pts.iter()
                .max_by(|a, b| {
                    a.distance_squared(from)
                        .total_cmp(&b.distance_squared(from))
                })
                .unwrap()
        };
        let a = far(first);
        let b = far(a);
        let mut c = (a + b) * 0.5;
        let mut r = a.distance(b) * 0.5;
        for &p in &pts {
            let d = p.distance(c);
            if d > r {
                let nr = (r + d) * 0.5;
                c += (p - c) * ((nr - r) / d);
                r = nr;
            }
        }
        Some((c, r))
    }
}

impl PointCloud {
    /// The points inside `cam`'s view frustum with camera depth in `[near, far]` (the seed cuts
    /// ground truth at 0.1 m and 6 m).
    pub fn frustum_cut(&self, cam: &crate::camera::Camera, near: f32, far: f32) -> PointCloud {
        let m = cam.camera_from_world();
        let keep: Vec<bool> = self
            .positions
            .iter()
            .map(|p| cam.frames(m.transform_point3(Vec3::from(*p)), near, far))
            .collect();
        self.select(&keep)
    }

    /// The points where `keep` is true (positions, colors, labels; not the per-point sources).
    pub fn select(&self, keep: &[bool]) -> PointCloud {
        let mut out = PointCloud::with_capacity(keep.iter().filter(|&&k| k).count());
        out.has_labels = self.has_labels;
        for i in (0..self.len()).filter(|&i| keep[i]) {
            out.push(self.positions[i], self.colors[i], self.labels[i]);
        }
        out
    }
}

/// Pack color and label into one word: r | g << 8 | b << 16 | label << 24.
pub fn pack_attr(c: [u8; 3], label: u8) -> u32 {
    c[0] as u32 | (c[1] as u32) << 8 | (c[2] as u32) << 16 | (label as u32) << 24
}

/// Inverse of [`pack_attr`].
pub fn unpack_attr(a: u32) -> ([u8; 3], u8) {
    ([a as u8, (a >> 8) as u8, (a >> 16) as u8], (a >> 24) as u8)
}
