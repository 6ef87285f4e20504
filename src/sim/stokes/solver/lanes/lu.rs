//! Gaussian elimination with partial pivoting on `W` augmented systems side by side, each lane
//! choosing its own pivots, blocked so that the trailing matrix is read once per panel of
//! [`PANEL`] columns rather than once per column (the unblocked loop is bound by memory).
//!
//! The trailing update `A22 -= L21 U12` runs on tiles of [`TILE_ROWS`] x [`TILE_COLS`] lane
//! vectors held in registers through the panel's `PANEL` columns: per column of the panel it
//! loads `TILE_ROWS + TILE_COLS` vectors for `TILE_ROWS * TILE_COLS` fused multiply-adds (in
//! lanes there is no broadcast to reuse, so the tile is what keeps the loads below the
//! arithmetic). 3 x 4 accumulators and 4 operands fill AVX2's 16 registers.

/// Columns per panel.
const PANEL: usize = 8;
/// Rows of a trailing-update tile.
const TILE_ROWS: usize = 3;
/// Columns of a trailing-update tile.
const TILE_COLS: usize = 4;

/// `c - a b` in every lane, fused.
#[inline(always)]
fn fnma<const W: usize>(a: [f64; W], b: [f64; W], c: [f64; W]) -> [f64; W] {
    let mut out = c;
    for l in 0..W {
        out[l] = (-a[l]).mul_add(b[l], out[l]);
    }
    out
}

/// One tile of the trailing update over a full panel: rows `i0..i0 + R` and columns
/// `j0..j0 + C` of `a` (rows of `s` lane vectors) less the product of their multipliers in
/// columns `k0..k0 + PANEL` and the panel's rows `u` (`PANEL` rows of `s`).
#[inline(always)]
fn update_tile<const W: usize, const R: usize, const C: usize>(
    a: &mut [[f64; W]],
    u: &[[f64; W]],
    s: usize,
    i0: usize,
    j0: usize,
    k0: usize,
) {
    assert!(k0 + PANEL <= j0 && j0 + C <= s && (i0 + R) * s <= a.len() && PANEL * s <= u.len());
    let mut acc = [[[0.0; W]; C]; R];
    // SAFETY: the assertion bounds every access below: rows `i0..i0 + R` of `a` and rows
    // `0..PANEL` of `u`, columns below `s`. (With checked indexing the compiler spills the tile
    // around the checks.)
    unsafe {
        let base = a.as_mut_ptr();
        let rows: [*mut [f64; W]; R] = std::array::from_fn(|r| base.add((i0 + r) * s));
        for r in 0..R {
            for c in 0..C {
                acc[r][c] = *rows[r].add(j0 + c);
            }
        }
        let mut ut = u.as_ptr().add(j0);
        for t in 0..PANEL {
            let mut l = [[0.0; W]; R];
            for r in 0..R {
                l[r] = *rows[r].add(k0 + t);
            }
            for c in 0..C {
                let uc = *ut.add(c);
                for r in 0..R {
                    acc[r][c] = fnma(l[r], uc, acc[r][c]);
                }
            }
            ut = ut.add(s);
        }
        for r in 0..R {
            for c in 0..C {
                *rows[r].add(j0 + c) = acc[r][c];
            }
        }
    }
}

/// The tiles of rows `i0..i0 + R` over columns `j0..s`, the last ones narrower.
#[inline(always)]
fn update_rows<const W: usize, const R: usize>(
    a: &mut [[f64; W]],
    u: &[[f64; W]],
    s: usize,
    i0: usize,
    j0: usize,
    k0: usize,
) {
    let mut j = j0;
    while j + TILE_COLS <= s {
        update_tile::<W, R, TILE_COLS>(a, u, s, i0, j, k0);
        j += TILE_COLS;
    }
    match s - j {
        1 => update_tile::<W, R, 1>(a, u, s, i0, j, k0),
        2 => update_tile::<W, R, 2>(a, u, s, i0, j, k0),
        3 => update_tile::<W, R, 3>(a, u, s, i0, j, k0),
        _ => {}
    }
}

/// Column `k` of the panel on the rows `lower` below the pivot row `pivot_row` (rows of `s`):
/// the multipliers `a_ik / a_kk` in column `k`, and the `J` panel columns right of it less the
/// multiplier times the pivot row.
#[inline(always)]
fn eliminate<const W: usize, const J: usize>(lower: &mut [[f64; W]], pivot_row: &[[f64; W]], s: usize, k: usize) {
    let pivot = pivot_row[k];
    let inv = pivot.map(|p| 1.0 / p);
    let p: &[[f64; W]; J] = pivot_row[k + 1..k + 1 + J].try_into().expect("the panel inside the row");
    for row in lower.chunks_exact_mut(s) {
        let (head, rest) = row.split_at_mut(k + 1);
        let mut lik = head[k];
        for l in 0..W {
            lik[l] *= inv[l];
        }
        head[k] = lik;
        let r: &mut [[f64; W]; J] = (&mut rest[..J]).try_into().expect("the panel inside the row");
        for j in 0..J {
            r[j] = fnma(lik, p[j], r[j]);
        }
    }
}

/// Swaps rows `k` and `p` of lane `lane` over the columns `from..s`.
#[inline(always)]
fn swap_rows<const W: usize>(a: &mut [[f64; W]], s: usize, k: usize, p: usize, lane: usize, from: usize) {
    let (top, bottom) = a.split_at_mut(p * s);
    for (x, y) in top[k * s + from..(k + 1) * s].iter_mut().zip(&mut bottom[from..s]) {
        std::mem::swap(&mut x[lane], &mut y[lane]);
    }
}

/// Solves the `W` systems `A x = b` stored as `n` rows of `n + 1` lane vectors (`[A | b]`, row
/// by row) in place: the factors overwrite `A`, the solution overwrites `b`. Returns each
/// lane's smallest pivot magnitude (zero or not finite: that lane's system is singular and its
/// solution meaningless).
#[inline(always)]
pub(super) fn solve_in_place<const W: usize>(a: &mut [[f64; W]], n: usize) -> [f64; W] {
    let s = n + 1;
    let mut pivot_min = [f64::INFINITY; W];
    let mut k0 = 0;
    while k0 < n {
        let kb = PANEL.min(n - k0);
        let end = k0 + kb;
        // The panel: columns k0..end, all rows below, unblocked.
        for k in k0..end {
            // The row index is carried as an f64 so that the search runs as vector compares and
            // blends.
            let mut best = [-1.0f64; W];
            let mut at = [k as f64; W];
            for i in k..n {
                let v = a[i * s + k];
                let fi = i as f64;
                for l in 0..W {
                    let x = v[l].abs();
                    let better = x > best[l];
                    best[l] = if better { x } else { best[l] };
                    at[l] = if better { fi } else { at[l] };
                }
            }
            let row = at.map(|i| i as usize);
            for l in 0..W {
                // A NaN never wins the comparison: record it as the pivot that failed.
                pivot_min[l] =
                    if best[l] < 0.0 || pivot_min[l].is_nan() { f64::NAN } else { pivot_min[l].min(best[l]) };
                // The multipliers left of the panel are never read again (the right-hand side
                // is eliminated with the matrix), so the swap starts at the panel.
                if row[l] != k {
                    swap_rows(a, s, k, row[l], l, k0);
                }
            }
            let (upper, lower) = a.split_at_mut((k + 1) * s);
            let pivot_row = &upper[k * s..];
            // The rest of the panel has a fixed width per column: one loop each.
            match end - k - 1 {
                0 => eliminate::<W, 0>(lower, pivot_row, s, k),
                1 => eliminate::<W, 1>(lower, pivot_row, s, k),
                2 => eliminate::<W, 2>(lower, pivot_row, s, k),
                3 => eliminate::<W, 3>(lower, pivot_row, s, k),
                4 => eliminate::<W, 4>(lower, pivot_row, s, k),
                5 => eliminate::<W, 5>(lower, pivot_row, s, k),
                6 => eliminate::<W, 6>(lower, pivot_row, s, k),
                _ => eliminate::<W, 7>(lower, pivot_row, s, k),
            }
        }
        // The panel's rows right of it: U12 = L11^-1 A12 (unit lower triangular).
        for t in 1..kb {
            let (upper, lower) = a.split_at_mut((k0 + t) * s);
            let row = &mut lower[..s];
            let mut l = [[0.0; W]; PANEL];
            l[..t].copy_from_slice(&row[k0..k0 + t]);
            let u = &upper[k0 * s..];
            for j in end..s {
                let mut x = row[j];
                for (r, l) in l[..t].iter().enumerate() {
                    x = fnma(*l, u[r * s + j], x);
                }
                row[j] = x;
            }
        }
        // The trailing matrix: A22 -= L21 U12.
        if kb == PANEL {
            let (upper, lower) = a.split_at_mut(end * s);
            let u = &upper[k0 * s..end * s];
            let rows = n - end;
            let mut i = 0;
            while i + TILE_ROWS <= rows {
                update_rows::<W, TILE_ROWS>(lower, u, s, i, end, k0);
                i += TILE_ROWS;
            }
            match rows - i {
                1 => update_rows::<W, 1>(lower, u, s, i, end, k0),
                2 => update_rows::<W, 2>(lower, u, s, i, end, k0),
                _ => {}
            }
        } else {
            let (upper, lower) = a.split_at_mut(end * s);
            let u = &upper[k0 * s..end * s];
            for row in lower.chunks_exact_mut(s) {
                for t in 0..kb {
                    let m = row[k0 + t];
                    for j in end..s {
                        row[j] = fnma(m, u[t * s + j], row[j]);
                    }
                }
            }
        }
        k0 = end;
    }
    // Back substitution with U on the last column.
    for i in (0..n).rev() {
        let (head, tail) = a.split_at_mut((i + 1) * s);
        let row = &head[i * s..];
        let mut x = row[n];
        for j in i + 1..n {
            x = fnma(row[j], tail[(j - i - 1) * s + n], x);
        }
        let d = row[i];
        for l in 0..W {
            x[l] /= d[l];
        }
        head[i * s + n] = x;
    }
    pivot_min
}
