//! Compressed sparse rows: the storage of every transition and influence matrix.

use rayon::prelude::*;

/// A sparse matrix in CSR form with `f32` values and `u32` column indices.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Csr {
    /// `row_ptr[r]..row_ptr[r + 1]` indexes row `r`'s entries.
    pub row_ptr: Vec<usize>,
    /// Column of each entry, ascending within a row.
    pub cols: Vec<u32>,
    /// Value of each entry.
    pub vals: Vec<f32>,
    /// Number of columns.
    pub ncols: usize,
}

impl Csr {
    /// Builds a matrix from per-row (column, value) lists; columns are sorted and duplicates
    /// summed so that the layout is canonical.
    pub fn from_rows(rows: Vec<Vec<(u32, f32)>>, ncols: usize) -> Self {
        let rows: Vec<Vec<(u32, f32)>> = rows
            .into_par_iter()
            .map(|mut r| {
                r.sort_unstable_by_key(|e| e.0);
                let mut out: Vec<(u32, f32)> = Vec::with_capacity(r.len());
                for (c, v) in r {
                    match out.last_mut() {
                        Some(last) if last.0 == c => last.1 += v,
                        _ => out.push((c, v)),
                    }
                }
                out
            })
            .collect();
        let mut row_ptr = Vec::with_capacity(rows.len() + 1);
        row_ptr.push(0);
        let nnz: usize = rows.iter().map(Vec::len).sum();
        let mut cols = Vec::with_capacity(nnz);
        let mut vals = Vec::with_capacity(nnz);
        for r in rows {
            for (c, v) in r {
                cols.push(c);
                vals.push(v);
            }
            row_ptr.push(cols.len());
        }
        Self {
            row_ptr,
            cols,
            vals,
            ncols,
        }
    }

    /// Number of rows.
    pub fn nrows(&self) -> usize {
        self.row_ptr.len().saturating_sub(1)
    }

    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.cols.len()
    }

    /// Row `r` as (columns, values).
    pub fn row(&self, r: usize) -> (&[u32], &[f32]) {
        let span = self.row_ptr[r]..self.row_ptr[r + 1];
        (&self.cols[span.clone()], &self.vals[span])
    }

    /// Sum of row `r`.
    pub fn row_sum(&self, r: usize) -> f64 {
        self.row(r).1.iter().map(|&v| v as f64).sum()
    }

    /// The transpose, also canonical (columns ascending).
    pub fn transpose(&self) -> Csr {
        let mut counts = vec![0usize; self.ncols + 1];
        for &c in &self.cols {
            counts[c as usize + 1] += 1;
        }
        for i in 0..self.ncols {
            counts[i + 1] += counts[i];
        }
        let row_ptr = counts.clone();
        let mut next = counts;
        let mut cols = vec![0u32; self.nnz()];
        let mut vals = vec![0f32; self.nnz()];
        // Rows are visited in order, so each transposed row comes out sorted.
        for r in 0..self.nrows() {
            let (cs, vs) = self.row(r);
            for (&c, &v) in cs.iter().zip(vs) {
                let at = next[c as usize];
                cols[at] = r as u32;
                vals[at] = v;
                next[c as usize] += 1;
            }
        }
        Csr {
            row_ptr,
            cols,
            vals,
            ncols: self.nrows(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canonical_rows_and_transpose() {
        let m = Csr::from_rows(
            vec![vec![(2, 1.0), (0, 2.0), (2, 0.5)], vec![], vec![(1, 3.0)]],
            3,
        );
        assert_eq!(m.row(0), (&[0u32, 2][..], &[2.0f32, 1.5][..]));
        assert_eq!(m.row(1).0.len(), 0);
        let t = m.transpose();
        assert_eq!(t.row(0), (&[0u32][..], &[2.0f32][..]));
        assert_eq!(t.row(1), (&[2u32][..], &[3.0f32][..]));
        assert_eq!(t.row(2), (&[0u32][..], &[1.5f32][..]));
        assert_eq!(t.transpose(), m);
    }
}
