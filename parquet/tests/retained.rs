//! What the batch writer keeps per row group until it writes the footer, measured as the live
//! heap (a counting global allocator; this file's single test is alone in its binary).
//!
//! polars' `FileWriter` keeps every row group's column-chunk metadata and every page's write
//! spec (its header and statistics) until `end`, where it writes the column and offset indexes
//! and the footer. That is about 3 kB per column and row group (≈ 2.5 kB the chunk, ≈ 0.5 kB a
//! page), whatever the statistics options or the page size: the lever is the number of row
//! groups, hence `runs.parquet`'s row groups of `RUNS_GROUP` samples (pouch-montecarlo's
//! `runner`), ≈ 11 bytes a sample of its 30 columns.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicIsize, Ordering};

use pouch_parquet::prelude::{Column, DataFrame};

/// The system allocator, counting the bytes live.
struct Counting;

static LIVE: AtomicIsize = AtomicIsize::new(0);

// SAFETY: every call is forwarded to the system allocator unchanged.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LIVE.fetch_add(layout.size() as isize, Ordering::Relaxed);
        // SAFETY: the caller's contract, passed on.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size() as isize, Ordering::Relaxed);
        // SAFETY: the caller's contract, passed on.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// A table shaped like `runs.parquet`: 31 columns (counts, a controller name, 29 numbers).
fn runs_like(rows: usize) -> DataFrame {
    let mut columns = vec![
        Column::new("sample".into(), (0..rows as u64).collect::<Vec<_>>()),
        Column::new(
            "controller".into(),
            (0..rows)
                .map(|i| ["nested", "simplified", "pid"][i % 3])
                .collect::<Vec<_>>(),
        ),
    ];
    for c in 0..29 {
        let values: Vec<f64> = (0..rows).map(|i| (i * (c + 1)) as f64 * 0.37).collect();
        columns.push(Column::new(format!("m{c}").into(), values));
    }
    DataFrame::new_infer_height(columns).unwrap()
}

/// Live heap added per row group between group `from` and group `to`.
fn added_per_group(w: &mut pouch_parquet::BatchWriter<std::io::Sink>, t: &DataFrame) -> f64 {
    let (from, to) = (5, 30);
    let mut before = 0;
    for g in 1..=to {
        w.write(t).unwrap();
        if g == from {
            before = LIVE.load(Ordering::Relaxed);
        }
    }
    (LIVE.load(Ordering::Relaxed) - before) as f64 / (to - from) as f64
}

#[test]
fn the_writer_keeps_a_few_kilobytes_per_column_and_row_group_whatever_its_rows() {
    let columns = runs_like(1).width() as f64;
    let mut per_column = Vec::new();
    for rows in [64, 2048] {
        let t = runs_like(rows);
        let mut w = pouch_parquet::BatchWriter::new(std::io::sink(), &t).unwrap();
        let added = added_per_group(&mut w, &t) / columns;
        eprintln!("{rows} rows a group: {added:.0} B kept per column and row group");
        w.finish(&[]).unwrap();
        per_column.push(added);
    }
    // The bound the README and `RUNS_GROUP` rest on: under 4 kB per column and row group.
    for added in &per_column {
        assert!(*added > 0.0 && *added < 4000.0, "{per_column:?}");
    }
    // The metadata does not grow with a group's rows (one page per column in both): what
    // grows is the number of groups.
    assert!(
        (per_column[1] - per_column[0]).abs() < 0.25 * per_column[0],
        "{per_column:?}"
    );
}
