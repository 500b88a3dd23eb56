//! Exact order statistics of many columns at once, in memory bounded by the number of wanted
//! ranks and not by the number of values: radix selection over [`key`], the order-preserving
//! image of an f64 in a u64 (the order of [`f64::total_cmp`], so NaN and −0 sort as an
//! in-memory sort does).
//!
//! Each pass over the values counts the next [`DIGIT_BITS`] bits of the keys that share the
//! bits found so far, in a histogram of 2^11 bins per wanted rank (ranks of one column share a
//! histogram while their prefixes agree); once at most [`COLLECT`] values remain in a rank's
//! bucket the next pass collects them and the rank is picked after a sort. Six passes at most
//! (64 / 11), usually three or four. [`crate::streaming_stats`] drives the passes.

use std::collections::HashMap;

/// Bits of the key resolved per pass.
pub const DIGIT_BITS: u32 = 11;
/// A rank's bucket of at most this many values is collected and sorted instead of split again.
pub const COLLECT: u64 = 1024;

/// The order-preserving image of `x` in a u64: `key(a) < key(b)` exactly when
/// `a.total_cmp(&b)` is `Less`.
pub fn key(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 { !b } else { b | (1 << 63) }
}

/// The f64 of a [`key`].
pub fn unkey(k: u64) -> f64 {
    if k >> 63 == 1 {
        f64::from_bits(k & !(1 << 63))
    } else {
        f64::from_bits(!k)
    }
}

/// A wanted order statistic: the value of rank `rank` (0-based) among the `column`'s values.
#[derive(Debug, Clone)]
struct Rank {
    column: usize,
    /// The rank within the values whose keys start with `prefix` (`bits` bits).
    rank: u64,
    prefix: u64,
    bits: u32,
    collect: bool,
    value: Option<u64>,
}

/// What a pass gathers for the ranks that share a column and prefix.
enum Gather {
    Histogram(Vec<u64>),
    Collect(Vec<u64>),
}

struct Group {
    prefix: u64,
    bits: u32,
    gather: Gather,
}

impl Group {
    fn matches(&self, k: u64) -> bool {
        self.bits == 0 || k >> (64 - self.bits) == self.prefix
    }

    fn digit_bits(&self) -> u32 {
        DIGIT_BITS.min(64 - self.bits)
    }

    fn observe(&mut self, k: u64) {
        if !self.matches(k) {
            return;
        }
        let d = self.digit_bits();
        match &mut self.gather {
            Gather::Histogram(h) => h[((k << self.bits) >> (64 - d)) as usize] += 1,
            Gather::Collect(v) => v.push(k),
        }
    }

    fn held(&self) -> usize {
        match &self.gather {
            Gather::Histogram(h) => h.len(),
            Gather::Collect(v) => v.len(),
        }
    }
}

/// Radix selection of many ranks of many columns at once.
pub(crate) struct Selection {
    ranks: Vec<Rank>,
    groups: Vec<Group>,
    /// Per column, its groups.
    of_column: Vec<Vec<usize>>,
    /// Per rank, its group.
    group_of: Vec<usize>,
}

impl Selection {
    /// The first pass: a histogram of the leading digit of every column (the ranks are known
    /// only after it, from the counts).
    pub(crate) fn first_pass(columns: usize) -> Self {
        let groups = (0..columns)
            .map(|_| Group {
                prefix: 0,
                bits: 0,
                gather: Gather::Histogram(vec![0; 1 << DIGIT_BITS]),
            })
            .collect();
        Selection {
            ranks: Vec::new(),
            groups,
            of_column: (0..columns).map(|c| vec![c]).collect(),
            group_of: Vec::new(),
        }
    }

    pub(crate) fn observe(&mut self, column: usize, k: u64) {
        for &g in &self.of_column[column] {
            self.groups[g].observe(k);
        }
    }

    pub(crate) fn held(&self) -> usize {
        self.groups.iter().map(Group::held).sum()
    }

    /// After the first pass: the ranks wanted, as (column, rank).
    pub(crate) fn want(&mut self, ranks: Vec<(usize, u64)>) {
        self.group_of = ranks.iter().map(|r| r.0).collect();
        self.ranks = ranks
            .into_iter()
            .map(|(column, rank)| Rank {
                column,
                rank,
                prefix: 0,
                bits: 0,
                collect: false,
                value: None,
            })
            .collect();
    }

    /// Narrows every open rank by what the pass gathered, then sets up the next pass; returns
    /// whether a next pass is needed.
    pub(crate) fn narrow(&mut self) -> Result<bool, String> {
        let changed = || "the runs changed between two passes over them".to_string();
        for g in &mut self.groups {
            if let Gather::Collect(v) = &mut g.gather {
                v.sort_unstable();
            }
        }
        for (r, &g) in self.ranks.iter_mut().zip(&self.group_of) {
            if r.value.is_some() {
                continue;
            }
            let group = &self.groups[g];
            match &group.gather {
                Gather::Collect(v) => {
                    r.value = Some(*v.get(r.rank as usize).ok_or_else(changed)?);
                }
                Gather::Histogram(h) => {
                    let d = group.digit_bits();
                    let mut before = 0u64;
                    let (bin, count) = h
                        .iter()
                        .enumerate()
                        .find_map(|(j, &c)| {
                            if r.rank < before + c {
                                Some((j as u64, c))
                            } else {
                                before += c;
                                None
                            }
                        })
                        .ok_or_else(changed)?;
                    r.rank -= before;
                    r.prefix = if group.bits == 0 {
                        bin
                    } else {
                        (group.prefix << d) | bin
                    };
                    r.bits = group.bits + d;
                    if r.bits == 64 {
                        r.value = Some(r.prefix);
                    } else {
                        r.collect = count <= COLLECT;
                    }
                }
            }
        }
        // The next pass: one group per (column, prefix, way of gathering) still open.
        let mut index: HashMap<(usize, u32, u64, bool), usize> = HashMap::new();
        self.groups.clear();
        self.of_column.iter_mut().for_each(Vec::clear);
        for (r, g) in self.ranks.iter().zip(self.group_of.iter_mut()) {
            if r.value.is_some() {
                continue;
            }
            let id = (r.column, r.bits, r.prefix, r.collect);
            *g = *index.entry(id).or_insert_with(|| {
                let gather = if r.collect {
                    Gather::Collect(Vec::new())
                } else {
                    Gather::Histogram(vec![0; 1 << DIGIT_BITS.min(64 - r.bits)])
                };
                self.groups.push(Group {
                    prefix: r.prefix,
                    bits: r.bits,
                    gather,
                });
                self.of_column[r.column].push(self.groups.len() - 1);
                self.groups.len() - 1
            });
        }
        Ok(!self.groups.is_empty())
    }

    pub(crate) fn value(&self, i: usize) -> f64 {
        self.ranks[i].value.map_or(f64::NAN, unkey)
    }
}
