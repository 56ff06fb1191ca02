//! The voxel-to-world transform of a grid, as NIfTI stores it (sform rows), so that what the
//! tool writes (segmentations, attributes) lands where the source lies in scanner space.

/// Voxel index (i, j, k) to world (x, y, z): `world = rows · (i, j, k, 1)`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Affine {
    /// The three rows of the 3×4 matrix (NIfTI's srow_x, srow_y, srow_z).
    pub rows: [[f64; 4]; 3],
}

impl Affine {
    /// The transform of a grid with only a spacing: axis-aligned, origin at voxel (0, 0, 0).
    pub fn diagonal(spacing: [f32; 3]) -> Self {
        let mut rows = [[0.0; 4]; 3];
        for (a, row) in rows.iter_mut().enumerate() {
            row[a] = spacing[a] as f64;
        }
        Self { rows }
    }

    /// Every entry finite, and the 3×3 part invertible (a grid that has extent on each axis).
    pub fn is_valid(&self) -> bool {
        self.rows.iter().flatten().all(|v| v.is_finite()) && self.determinant().abs() > 0.0
    }

    fn determinant(&self) -> f64 {
        let m = &self.rows;
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    }

    /// World position of voxel index `ijk` (fractional indices allowed).
    pub fn apply(&self, ijk: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|r| {
            let row = &self.rows[r];
            row[0] * ijk[0] + row[1] * ijk[1] + row[2] * ijk[2] + row[3]
        })
    }

    /// The transform of a sub-grid whose voxel (0, 0, 0) is this grid's voxel `offset`
    /// (`--crop`).
    pub fn cropped(&self, offset: [usize; 3]) -> Self {
        let origin = self.apply(offset.map(|o| o as f64));
        let mut rows = self.rows;
        for (row, o) in rows.iter_mut().zip(origin) {
            row[3] = o;
        }
        Self { rows }
    }

    /// The transform of the grid `factor` times coarser (`--downsample`): a coarse voxel is
    /// the mean of a block of `factor`³ voxels, so it sits at its block's centre.
    pub fn downsampled(&self, factor: usize) -> Self {
        let f = factor as f64;
        let centre = (f - 1.0) / 2.0;
        let origin = self.apply([centre; 3]);
        let mut rows = self.rows;
        for (row, o) in rows.iter_mut().zip(origin) {
            for v in &mut row[..3] {
                *v *= f;
            }
            row[3] = o;
        }
        Self { rows }
    }
}

/// The transform of a NIfTI header's quaternion form (qform): rotation from (b, c, d), the
/// spacing, `qfac` (pixdim[0], whose sign flips the third axis) and the offsets.
pub fn from_quaternion(
    [b, c, d]: [f64; 3],
    spacing: [f64; 3],
    qfac: f64,
    offset: [f64; 3],
) -> Affine {
    let a = (1.0 - (b * b + c * c + d * d)).max(0.0).sqrt();
    let r = [
        [
            a * a + b * b - c * c - d * d,
            2.0 * (b * c - a * d),
            2.0 * (b * d + a * c),
        ],
        [
            2.0 * (b * c + a * d),
            a * a + c * c - b * b - d * d,
            2.0 * (c * d - a * b),
        ],
        [
            2.0 * (b * d - a * c),
            2.0 * (c * d + a * b),
            a * a + d * d - c * c - b * b,
        ],
    ];
    let scale = [spacing[0], spacing[1], spacing[2] * qfac.signum()];
    let rows = std::array::from_fn(|i| {
        [
            r[i][0] * scale[0],
            r[i][1] * scale[1],
            r[i][2] * scale[2],
            offset[i],
        ]
    });
    Affine { rows }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn oblique() -> Affine {
        Affine {
            rows: [
                [-0.9, 0.1, 0.0, 90.0],
                [0.1, 0.9, 0.2, -126.0],
                [0.0, -0.2, 1.1, -72.0],
            ],
        }
    }

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
    }

    #[test]
    fn a_crop_moves_the_origin_to_its_first_voxel() {
        let a = oblique();
        let c = a.cropped([3, 5, 7]);
        for ijk in [[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]] {
            let inside = [ijk[0] + 3.0, ijk[1] + 5.0, ijk[2] + 7.0];
            assert!(close(c.apply(ijk), a.apply(inside)));
        }
    }

    #[test]
    fn a_coarse_voxel_sits_at_its_blocks_centre() {
        let a = oblique();
        for f in [1usize, 2, 3] {
            let c = a.downsampled(f);
            let ff = f as f64;
            let centre = |i: f64| i * ff + (ff - 1.0) / 2.0;
            for ijk in [[0.0, 0.0, 0.0], [2.0, 1.0, 4.0]] {
                assert!(close(c.apply(ijk), a.apply(ijk.map(centre))), "factor {f}");
            }
        }
        assert_eq!(a.downsampled(1), a);
    }

    #[test]
    fn quaternions_give_rotations_scaled_by_the_spacing() {
        // Identity rotation.
        let a = from_quaternion([0.0; 3], [2.0, 3.0, 4.0], 1.0, [1.0, 2.0, 3.0]);
        assert_eq!(a.rows[0], [2.0, 0.0, 0.0, 1.0]);
        assert_eq!(a.rows[2], [0.0, 0.0, 4.0, 3.0]);
        // qfac −1 flips the third axis.
        let flipped = from_quaternion([0.0; 3], [1.0; 3], -1.0, [0.0; 3]);
        assert_eq!(flipped.rows[2][2], -1.0);
        // 180° about z: (b, c, d) = (0, 0, 1) turns x and y around.
        let turned = from_quaternion([0.0, 0.0, 1.0], [1.0; 3], 1.0, [0.0; 3]);
        assert!(close(turned.apply([1.0, 1.0, 1.0]), [-1.0, -1.0, 1.0]));
        assert!(turned.is_valid());
    }

    #[test]
    fn degenerate_transforms_are_invalid() {
        assert!(Affine::diagonal([1.0, 2.0, 3.0]).is_valid());
        assert!(!Affine::diagonal([1.0, 0.0, 3.0]).is_valid());
        let mut a = oblique();
        a.rows[1][3] = f64::NAN;
        assert!(!a.is_valid());
    }
}
