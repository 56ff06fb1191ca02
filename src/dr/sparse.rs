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

/// Rows [`Csr::from_row_fn`] computes before appending them.
pub const BUILD_CHUNK: usize = 1 << 14;

/// Row entries sorted by column, repeated columns summed in that order.
pub(crate) fn canonical_row(mut r: Vec<(u32, f32)>) -> Vec<(u32, f32)> {
    r.sort_unstable_by_key(|e| e.0);
    let mut out: Vec<(u32, f32)> = Vec::with_capacity(r.len());
    for (c, v) in r {
        match out.last_mut() {
            Some(last) if last.0 == c => last.1 += v,
            _ => out.push((c, v)),
        }
    }
    out
}

impl Csr {
    /// Builds a matrix from per-row (column, value) lists; columns are sorted and duplicates
    /// summed so that the layout is canonical.
    pub fn from_rows(rows: Vec<Vec<(u32, f32)>>, ncols: usize) -> Self {
        let rows: Vec<Vec<(u32, f32)>> = rows.into_par_iter().map(canonical_row).collect();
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

    /// The matrix whose row `r` is `row(state, r)` canonicalised as [`Self::from_rows`] does
    /// (so the same matrix), with the second part of each answer collected per row. Rows are
    /// computed in parallel [`BUILD_CHUNK`] at a time and appended as each chunk is done, so
    /// the per-row lists of only one chunk are held beside the matrix, not of every row (at
    /// the thesis size's level 1 those lists were as large as the matrix again).
    pub fn from_row_fn<S, E: Send>(
        nrows: usize,
        ncols: usize,
        init: impl Fn() -> S + Sync + Send,
        row: impl Fn(&mut S, usize) -> (Vec<(u32, f32)>, E) + Sync + Send,
    ) -> (Self, Vec<E>) {
        let mut row_ptr = Vec::with_capacity(nrows + 1);
        row_ptr.push(0);
        let (mut cols, mut vals) = (Vec::new(), Vec::new());
        let mut extra = Vec::with_capacity(nrows);
        for start in (0..nrows).step_by(BUILD_CHUNK) {
            let chunk: Vec<(Vec<(u32, f32)>, E)> = (start..(start + BUILD_CHUNK).min(nrows))
                .into_par_iter()
                .map_init(&init, |state, r| {
                    let (entries, e) = row(state, r);
                    (canonical_row(entries), e)
                })
                .collect();
            let added: usize = chunk.iter().map(|c| c.0.len()).sum();
            // Exact growth: doubling would reserve up to twice the final matrix.
            cols.reserve_exact(added);
            vals.reserve_exact(added);
            for (entries, e) in chunk {
                for (c, v) in entries {
                    cols.push(c);
                    vals.push(v);
                }
                row_ptr.push(cols.len());
                extra.push(e);
            }
        }
        (
            Self {
                row_ptr,
                cols,
                vals,
                ncols,
            },
            extra,
        )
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
        let (row_ptr, cols) = self.transpose_pattern();
        let mut next = row_ptr.clone();
        let mut vals = vec![0f32; self.nnz()];
        for r in 0..self.nrows() {
            let (cs, vs) = self.row(r);
            for (&c, &v) in cs.iter().zip(vs) {
                vals[next[c as usize]] = v;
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

    /// The transpose's pattern without its values: its row pointers and, per entry, the row
    /// of this matrix it comes from (ascending within each transposed row).
    pub fn transpose_pattern(&self) -> (Vec<usize>, Vec<u32>) {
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
        // Rows are visited in order, so each transposed row comes out sorted.
        for r in 0..self.nrows() {
            for &c in self.row(r).0 {
                cols[next[c as usize]] = r as u32;
                next[c as usize] += 1;
            }
        }
        (row_ptr, cols)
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

    /// Rows computed chunk by chunk give the matrix of the same rows given whole, over more
    /// than one chunk, with empty rows, repeated columns and the extra values in row order.
    #[test]
    fn rows_by_chunks_are_the_rows_given_whole() {
        let nrows = 2 * BUILD_CHUNK + 37;
        let entries = |r: usize| -> Vec<(u32, f32)> {
            (0..r % 5)
                .map(|i| (((r * 7 + (i * i) % 3) % 11) as u32, (r + i) as f32 * 0.25))
                .collect()
        };
        let whole = Csr::from_rows((0..nrows).map(entries).collect(), 11);
        let (chunked, extra) = Csr::from_row_fn(
            nrows,
            11,
            || 0usize,
            |calls, r| {
                *calls += 1;
                (entries(r), r as u32 * 2)
            },
        );
        assert_eq!(chunked, whole);
        assert_eq!(extra, (0..nrows as u32).map(|r| r * 2).collect::<Vec<_>>());
        let (empty, none) = Csr::from_row_fn(0, 3, || (), |_, _| (Vec::new(), ()));
        assert_eq!((empty.nrows(), empty.nnz(), none.len()), (0, 0, 0));
    }
}
