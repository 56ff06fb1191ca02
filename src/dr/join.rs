//! NN-descent rounds by local join (Dong, Charikar & Li 2011): every point joins the pairs of
//! its own near neighbours (forward and reverse) and offers each pair's distance to both ends.
//! One point's members are gathered once into a contiguous block, so its pairs are measured in
//! cache; the pull rounds of [`super::descent`] instead fetch every neighbour's neighbour from
//! anywhere in memory, one random row per distance.
//!
//! Determinism: each round reads the join sets from a snapshot taken when it starts, and the
//! offers change the rows under per-row locks, in whatever order the threads reach them.
//! Keeping a row's k smallest distinct entries under the total order (distance, index) gives
//! the same row for any order of the same offers, and the offers are the same on any number
//! of threads: each is a pair of one snapshot's join set, and the only thing read from the live
//! rows is a row's k-th entry, as a filter. That filter can only be looser than the row's
//! final k-th (rows only improve), so an offer it turns away could never have stayed.
//! An entry is fresh after the round when it is not in the row the round started from: an
//! entry of the start row that was pushed out can never come back, its distance being above
//! the row's k-th from then on.
//!
//! All of this needs one key per pair: the distance of q stored in row p must have the bits of
//! every offer of q to p. It has: every stage measures with [`sq_dist`] (or its AVX2 twin, the
//! same bits), which is symmetric (fl(a − b)² = fl(b − a)²), and seeds are documented as its
//! values. A debug build checks it on every repeated offer.

use super::distance::sq_dist;
use super::progress::Progress;
use super::rptree::cmp;
use crate::volume::prefetch::{prefetch, prefetch_raw};
use rayon::prelude::*;
use std::marker::PhantomData;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// The high bit of an entry: in the snapshot, the entry was fresh (new) when the round
/// started; in a row, it entered during the round.
const NEW: u32 = 1 << 31;
/// An empty snapshot slot.
const NONE: u32 = u32::MAX;
/// Points per task of a round.
const CHUNK: usize = 4096;

/// (distance, index) as one number ordered as [`cmp`] orders squared distances (never
/// negative, so their bits order as their values): a filter that breaks ties by index, as
/// the rows do. With a filter on the distance alone, every pair of identical points passes
/// (a volume's background is mostly one value).
#[inline(always)]
fn key(e: (f32, u32)) -> u64 {
    (u64::from(e.0.to_bits()) << 32) | u64::from(e.1)
}

/// The n × k graph's rows, changed by many threads: row `a` only while `locks[a]` is held.
/// A neighbour that entered during the round carries [`NEW`] (the flag moves with its entry,
/// and needs no n × k array of its own: 531 MB at the thesis size). `worst[a]` is row a's
/// k-th entry as one [`key`], read without the lock as a filter.
struct SharedRows<'a> {
    k: usize,
    nbr: *mut u32,
    dist: *mut f32,
    locks: Vec<AtomicBool>,
    worst: Vec<AtomicU64>,
    _rows: PhantomData<&'a mut [u32]>,
}

// SAFETY: every reference to a row's entries is made while that row's lock is held (`offer`),
// and the lock's acquire/release orders those accesses between threads; `prefetch` makes no
// reference, and `worst` is atomic.
unsafe impl Sync for SharedRows<'_> {}

impl<'a> SharedRows<'a> {
    fn new(k: usize, nbr: &'a mut [u32], dist: &'a mut [f32]) -> Self {
        let n = nbr.len() / k;
        let worst = (0..n)
            .map(|a| AtomicU64::new(key((dist[a * k + k - 1], nbr[a * k + k - 1] & !NEW))))
            .collect();
        Self {
            k,
            nbr: nbr.as_mut_ptr(),
            dist: dist.as_mut_ptr(),
            locks: (0..n).map(|_| AtomicBool::new(false)).collect(),
            worst,
            _rows: PhantomData,
        }
    }

    /// Asks for row `a`'s cache lines, which lie anywhere in the graph. Through raw pointers:
    /// another thread may be changing the row under its lock.
    #[inline]
    fn prefetch(&self, a: usize) {
        debug_assert!(a < self.locks.len());
        let bytes = self.k * 4;
        prefetch_raw(self.nbr.wrapping_add(a * self.k).cast::<u8>(), bytes);
        prefetch_raw(self.dist.wrapping_add(a * self.k).cast::<u8>(), bytes);
    }

    /// Row `a`'s k-th entry now as a [`key`], an upper bound of its final one.
    #[inline]
    fn worst(&self, a: usize) -> u64 {
        self.worst[a].load(Ordering::Relaxed)
    }

    /// Puts each of `offers` (sorted by (distance, index)) into row `a` when it beats the
    /// row's k-th and is not there yet; returns the row's k-th distance after.
    fn offer(&self, a: usize, offers: &[(f32, u32)]) -> f32 {
        let lock = &self.locks[a];
        let mut spins = 0u32;
        while lock
            .compare_exchange_weak(false, true, Ordering::Acquire, Ordering::Relaxed)
            .is_err()
        {
            // A holder that lost its core (more threads than cores) needs it back.
            spins += 1;
            if spins < 64 {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
        let k = self.k;
        // SAFETY: row a lies within the graph (a < n) and is touched only under its lock,
        // held from here to the release below.
        let (nb, ds) = unsafe {
            (
                std::slice::from_raw_parts_mut(self.nbr.add(a * k), k),
                std::slice::from_raw_parts_mut(self.dist.add(a * k), k),
            )
        };
        let at = |nb: &[u32], ds: &[f32], s: usize| (ds[s], nb[s] & !NEW);
        // Offers are sorted: the first that cannot beat the k-th ends the merge. Each later
        // one can only land after the one before, so the search starts there.
        let mut from = 0;
        for &entry in offers {
            if !cmp(&entry, &at(nb, ds, k - 1)).is_lt() {
                break;
            }
            // A fold without an early exit: the compiler vectorises it.
            let there = nb.iter().fold(false, |f, &e| f | (e & !NEW == entry.1));
            if entry.1 as usize == a || there {
                debug_assert!(
                    entry.1 as usize == a
                        || (0..k).any(
                            |s| nb[s] & !NEW == entry.1 && ds[s].to_bits() == entry.0.to_bits()
                        ),
                    "row {a} holds {} with other bits than its offer",
                    entry.1
                );
                continue;
            }
            let (mut lo, mut hi) = (from, k - 1);
            while lo < hi {
                let mid = (lo + hi) / 2;
                if cmp(&at(nb, ds, mid), &entry).is_lt() {
                    lo = mid + 1;
                } else {
                    hi = mid;
                }
            }
            nb.copy_within(lo..k - 1, lo + 1);
            ds.copy_within(lo..k - 1, lo + 1);
            (nb[lo], ds[lo]) = (entry.1 | NEW, entry.0);
            from = lo + 1;
        }
        let worst = ds[k - 1];
        self.worst[a].store(key(at(nb, ds, k - 1)), Ordering::Relaxed);
        lock.store(false, Ordering::Release);
        worst
    }
}

/// Who takes part in each point's join this round: its `forward` nearest entries and up to
/// `reverse` points that have it among theirs, each tagged [`NEW`] when fresh.
struct JoinSets {
    forward: usize,
    reverse: usize,
    fwd: Vec<u32>,
    rev: Vec<u32>,
}

impl JoinSets {
    /// The join sets of the graph `nbr`, whose fresh entries carry [`NEW`].
    fn snapshot(k: usize, nbr: &[u32], forward: usize, reverse: usize) -> Self {
        let n = nbr.len() / k;
        // At most k of each: the sets then hold no more than the graph's own indices, and the
        // round stays within the build's memory estimate (`footprint`) for any k.
        let (forward, reverse) = (forward.min(k), reverse.min(k));
        let mut fwd = vec![NONE; n * forward];
        fwd.par_chunks_mut(forward.max(1))
            .enumerate()
            .for_each(|(p, f)| {
                f.copy_from_slice(&nbr[p * k..p * k + forward]);
            });
        // Reverse lists in point order: deterministic.
        let mut rev = vec![NONE; n * reverse];
        if reverse > 0 {
            let mut count = vec![0u32; n];
            for p in 0..n {
                for &e in &fwd[p * forward..(p + 1) * forward] {
                    let q = (e & !NEW) as usize;
                    let c = &mut count[q];
                    if (*c as usize) < reverse {
                        rev[q * reverse + *c as usize] = p as u32 | (e & NEW);
                        *c += 1;
                    }
                }
            }
        }
        Self {
            forward,
            reverse,
            fwd,
            rev,
        }
    }

    /// Point `u`'s members, each once (tagged [`NEW`] if any of its entries is), by index.
    fn members(&self, u: usize, out: &mut Vec<u32>) {
        out.clear();
        let f = &self.fwd[u * self.forward..(u + 1) * self.forward];
        let r = &self.rev[u * self.reverse..(u + 1) * self.reverse];
        out.extend(f.iter().chain(r).copied().filter(|&e| e != NONE));
        // New before old for the same point, then drop the repeats.
        out.sort_unstable_by_key(|&e| ((e & !NEW), !e & NEW));
        out.dedup_by_key(|e| *e & !NEW);
    }
}

/// One point's join, with its members' rows gathered into `buf`.
#[derive(Default)]
struct Scratch {
    members: Vec<u32>,
    ahead: Vec<u32>,
    buf: Vec<f32>,
    worst: Vec<u64>,
    /// (leaf, slot) of the new and of the old members, by leaf: a leaf's members are one run.
    new: Vec<(u32, u32)>,
    old: Vec<(u32, u32)>,
    /// Member slot i's offers are `offers[i·m..i·m + count[i]]`, merged into its row under one
    /// lock when the pairs are done.
    offers: Vec<(f32, u32)>,
    count: Vec<usize>,
}

/// Local-join rounds from a start graph (rows sorted by (distance, index)); the same contract
/// as the pull rounds: `leaves` are contiguous index ranges within which every start row
/// already held its exact k nearest, so pairs within one leaf are skipped. `forward` nearest
/// entries of each row and `reverse` reverse neighbours join. Returns the graph and the rounds
/// run.
#[allow(clippy::too_many_arguments)]
pub(crate) fn rounds(
    data: &[f32],
    d: usize,
    k: usize,
    mut nbr: Vec<u32>,
    mut dist: Vec<f32>,
    leaves: Option<&[usize]>,
    (forward, reverse, max_rounds, min_change): (usize, usize, usize, f64),
    progress: &dyn Progress,
) -> (Vec<u32>, Vec<f32>, usize) {
    let n = data.len() / d;
    // Every start entry is fresh.
    nbr.par_iter_mut().for_each(|e| *e |= NEW);
    // Each point's leaf (or itself without leaves): pairs within one leaf are skipped.
    let leaf: Vec<u32> = match leaves {
        Some(b) => b
            .windows(2)
            .enumerate()
            .flat_map(|(l, w)| std::iter::repeat_n(l as u32, w[1] - w[0]))
            .collect(),
        None => (0..n as u32).collect(),
    };
    let mut rounds = 0;
    for round in 0..max_rounds {
        rounds = round + 1;
        progress.stage(&format!("kNN graph: local join {}", round + 1), n as u64);
        let sets = JoinSets::snapshot(k, &nbr, forward, reverse);
        // What the round keeps of a row is no longer fresh; what enters it is.
        nbr.par_iter_mut().for_each(|e| *e &= !NEW);
        {
            let rows = SharedRows::new(k, &mut nbr, &mut dist);
            (0..n.div_ceil(CHUNK))
                .into_par_iter()
                .for_each_init(Scratch::default, |s, chunk| {
                    let (start, end) = (chunk * CHUNK, ((chunk + 1) * CHUNK).min(n));
                    sets.members(start, &mut s.ahead);
                    for u in start..end {
                        std::mem::swap(&mut s.members, &mut s.ahead);
                        // The next point's members lie anywhere: ask for their rows while
                        // this point's pairs are measured.
                        if u + 1 < end {
                            sets.members(u + 1, &mut s.ahead);
                            for &m in &s.ahead {
                                prefetch(data, (m & !NEW) as usize * d, d);
                            }
                        }
                        join(data, d, &rows, s, &leaf);
                        if u % CHUNK == 0 {
                            progress.advance(CHUNK as u64);
                        }
                    }
                });
        }
        let changed = nbr.par_iter().filter(|&&e| e & NEW != 0).count();
        progress.finish();
        progress.message(&format!(
            "kNN graph: local join {}: {changed} of {} entries changed",
            round + 1,
            n * k
        ));
        if (changed as f64) < min_change * (n * k) as f64 {
            break;
        }
    }
    nbr.par_iter_mut().for_each(|e| *e &= !NEW);
    (nbr, dist, rounds)
}

/// Measures every pair of `s.members` with at least one new member and offers it to both ends.
fn join(data: &[f32], d: usize, rows: &SharedRows<'_>, s: &mut Scratch, leaf: &[u32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { join_avx2(data, d, rows, s, leaf) };
        }
    }
    join_generic(data, d, rows, s, leaf, sq_dist)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn join_avx2(data: &[f32], d: usize, rows: &SharedRows<'_>, s: &mut Scratch, leaf: &[u32]) {
    // SAFETY: AVX2 is enabled on this function, so its distance may use it.
    join_generic(data, d, rows, s, leaf, |a, b| unsafe {
        super::distance::sq_dist_avx2(a, b)
    })
}

#[inline(always)]
fn join_generic(
    data: &[f32],
    d: usize,
    rows: &SharedRows<'_>,
    s: &mut Scratch,
    leaf: &[u32],
    sq_dist: impl Fn(&[f32], &[f32]) -> f32,
) {
    let m = s.members.len();
    // Pairs of old members were measured in an earlier round.
    if s.members.iter().all(|&e| e & NEW == 0) {
        return;
    }
    s.buf.clear();
    s.worst.clear();
    s.new.clear();
    s.old.clear();
    for (slot, &e) in s.members.iter().enumerate() {
        let p = (e & !NEW) as usize;
        s.buf.extend_from_slice(&data[p * d..(p + 1) * d]);
        s.worst.push(rows.worst(p));
        let side = if e & NEW != 0 { &mut s.new } else { &mut s.old };
        side.push((leaf[p], slot as u32));
    }
    s.new.sort_unstable();
    s.old.sort_unstable();
    s.offers.resize(m * m, (0.0, 0));
    s.count.clear();
    s.count.resize(m, 0);
    let Scratch {
        members,
        buf,
        worst,
        new,
        old,
        offers,
        count,
        ..
    } = s;
    // Both ends of a pair get its distance as an offer when it beats their k-th entry. The
    // offer is written either way and kept by advancing the count: no branch to mispredict.
    let mut pair = |i: usize, j: usize| {
        let dd = sq_dist(&buf[i * d..(i + 1) * d], &buf[j * d..(j + 1) * d]);
        let (a, b) = (members[i] & !NEW, members[j] & !NEW);
        offers[i * m + count[i]] = (dd, b);
        count[i] += (key((dd, b)) < worst[i]) as usize;
        offers[j * m + count[j]] = (dd, a);
        count[j] += (key((dd, a)) < worst[j]) as usize;
    };
    for x in 0..new.len() {
        let (at, i) = (new[x].0, new[x].1 as usize);
        // New with new, each pair once: the members of later leaves.
        let later = x + new[x..].partition_point(|e| e.0 == at);
        for &(_, j) in &new[later..] {
            pair(i, j as usize);
        }
        // New with old: every old member outside this leaf.
        let (lo, hi) = (
            old.partition_point(|e| e.0 < at),
            old.partition_point(|e| e.0 <= at),
        );
        for &(_, j) in old[..lo].iter().chain(&old[hi..]) {
            pair(i, j as usize);
        }
    }
    // Ask for the rows that get offers, then sort the offers while they arrive.
    for (i, &c) in count.iter().enumerate() {
        if c > 0 {
            rows.prefetch((members[i] & !NEW) as usize);
        }
    }
    for (i, &c) in count.iter().enumerate() {
        if c == 0 {
            continue;
        }
        let mine = &mut offers[i * m..i * m + c];
        mine.sort_unstable_by(cmp);
        rows.offer((members[i] & !NEW) as usize, mine);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dr::descent::{self, DescentParams};
    use crate::dr::on_threads;
    use crate::dr::progress::NoProgress;
    use crate::dr::walk::WalkRng;

    fn random_points(n: usize, d: usize, seed: u64) -> Vec<f32> {
        let mut rng = WalkRng::new(seed, 3, 0, 0, 0);
        (0..n * d).map(|_| rng.next_f64() as f32).collect()
    }

    fn exact_row(data: &[f32], d: usize, k: usize, p: usize) -> Vec<u32> {
        let n = data.len() / d;
        let x = &data[p * d..(p + 1) * d];
        let mut all: Vec<(f32, u32)> = (0..n)
            .filter(|&q| q != p)
            .map(|q| (sq_dist(x, &data[q * d..(q + 1) * d]), q as u32))
            .collect();
        all.sort_unstable_by(cmp);
        all[..k].iter().map(|e| e.1).collect()
    }

    /// Local join on both start graphs (grid and random; trees and leaves): every row sorted by
    /// (distance, index), distinct, without itself, its distances those of `sq_dist`; high
    /// recall; the same bits on one thread and on three.
    #[test]
    fn local_join_rows_are_canonical_recall_well_and_do_not_depend_on_threads() {
        let (n, d, k) = (5000, 6, 15);
        let data = random_points(n, d, 1);
        for trees in [0, 3] {
            let params = DescentParams {
                local_join: true,
                expand: 12,
                reverse: 12,
                trees,
                tree_from: 0,
                leaf_size: 256,
                ..DescentParams::default()
            };
            let run = || descent::build(&data, d, k, Some([25, 20, 10]), &params, &NoProgress);
            let (nbr, dist, rounds) = on_threads(1, run);
            assert_eq!(on_threads(3, run), (nbr.clone(), dist.clone(), rounds));
            let mut found = 0;
            for p in 0..n {
                let (nb, ds) = (&nbr[p * k..(p + 1) * k], &dist[p * k..(p + 1) * k]);
                assert!(!nb.contains(&(p as u32)) && nb.iter().all(|&q| q & NEW == 0));
                for s in 0..k {
                    let q = nb[s] as usize;
                    assert_eq!(
                        ds[s].to_bits(),
                        sq_dist(&data[p * d..][..d], &data[q * d..][..d]).to_bits()
                    );
                    if s > 0 {
                        assert!(cmp(&(ds[s - 1], nb[s - 1]), &(ds[s], nb[s])).is_lt());
                    }
                }
                if p % 25 == 0 {
                    let exact = exact_row(&data, d, k, p);
                    found += nb.iter().filter(|q| exact.contains(q)).count();
                }
            }
            let recall = found as f64 / (n.div_ceil(25) * k) as f64;
            assert!(
                recall > 0.97,
                "trees {trees}: recall {recall} after {rounds} rounds"
            );
        }
    }

    /// Identical points: every distance 0, rows still distinct and without themselves.
    #[test]
    fn duplicate_points_join_into_distinct_rows() {
        let (n, d, k) = (300, 3, 8);
        let data = vec![0.25f32; n * d];
        let params = DescentParams {
            local_join: true,
            ..DescentParams::default()
        };
        let (nbr, dist, _) = descent::build(&data, d, k, None, &params, &NoProgress);
        assert!(dist.iter().all(|&x| x == 0.0));
        for p in 0..n {
            let mut row = nbr[p * k..(p + 1) * k].to_vec();
            assert!(!row.contains(&(p as u32)));
            row.sort_unstable();
            row.dedup();
            assert_eq!(row.len(), k);
        }
    }

    /// An offer enters in order, flagged new, unless it is the row itself, already there, or
    /// no better than the k-th; the row's k-th then bounds the later filters.
    #[test]
    fn offers_enter_in_order_and_only_when_they_improve_the_row() {
        let k = 4;
        let mut nbr = vec![1, 2, 3, 4, 0, 2, 3, 4];
        let mut dist = vec![1.0, 2.0, 3.0, 4.0, 1.0, 2.0, 3.0, 4.0];
        let rows = SharedRows::new(k, &mut nbr, &mut dist);
        assert_eq!(rows.worst(0), key((4.0, 4)));
        // Itself, a repeat, one that ties the k-th's distance with a larger index, one too far.
        let worst = rows.offer(0, &[(0.5, 0), (2.0, 2), (4.0, 9), (5.0, 7)]);
        assert_eq!(worst, 4.0);
        // Two that improve, given sorted: the second lands after the first.
        let worst = rows.offer(0, &[(1.5, 7), (2.5, 8), (3.9, 9)]);
        assert_eq!(worst, 2.5);
        assert_eq!(rows.worst(0), key((2.5, 8)));
        drop(rows);
        assert_eq!(&nbr[..4], &[1, 7 | NEW, 2, 8 | NEW]);
        assert_eq!(&dist[..4], &[1.0, 1.5, 2.0, 2.5]);
        assert_eq!(&nbr[4..], &[0, 2, 3, 4]);
    }
}
