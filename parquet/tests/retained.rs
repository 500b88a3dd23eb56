//! Experiment: live heap of the batch writer against the number of row groups.
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicIsize, Ordering};

struct Counting;
static LIVE: AtomicIsize = AtomicIsize::new(0);
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        LIVE.fetch_add(l.size() as isize, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size() as isize, Ordering::Relaxed);
        unsafe { System.dealloc(p, l) }
    }
}
#[global_allocator]
static A: Counting = Counting;

use polars::prelude::{Column, DataFrame};

fn table(rows: usize) -> DataFrame {
    let mut cols = vec![
        Column::new("sample".into(), (0..rows as u64).collect::<Vec<_>>()),
        Column::new("controller".into(), (0..rows).map(|i| ["nested", "simplified", "pid"][i % 3]).collect::<Vec<_>>()),
    ];
    for c in 0..29 {
        cols.push(Column::new(format!("m{c}").into(), (0..rows).map(|i| (i * (c + 1)) as f64 * 0.37).collect::<Vec<_>>()));
    }
    DataFrame::new_infer_height(cols).unwrap()
}


use polars::prelude::{CompatLevel, SchemaExt};
use polars_parquet::write::*;

fn per_group(stats: StatisticsOptions, page: Option<usize>, comp: CompressionOptions) {
    let t = pouch_parquet::signed(&table(6144)).unwrap();
    let schema = t.schema().to_arrow(CompatLevel::oldest());
    let options = WriteOptions { statistics: stats, compression: comp, version: Version::V1, data_page_size: page };
    let mut w = FileWriter::try_new(std::io::sink(), schema.clone(), options).unwrap();
    let enc: Vec<_> = schema.iter_values().map(|f| get_dtype_encoding(&f.dtype)).collect();
    let mut last = 0;
    for g in 1..=20 {
        let batches = t.iter_chunks(CompatLevel::oldest(), false).map(Ok);
        for group in RowGroupIterator::try_new(batches, &schema, options, enc.clone().into()).unwrap() {
            w.write(u64::MAX, group.unwrap()).unwrap();
        }
        if g == 10 { last = LIVE.load(Ordering::Relaxed); }
    }
    let now = LIVE.load(Ordering::Relaxed);
    eprintln!("{stats:?} {page:?} {comp:?}: +{} B per group", (now - last) / 10);
    w.end(None).unwrap();
}

fn fresh_each() {
    let t = pouch_parquet::signed(&table(6144)).unwrap();
    let schema = t.schema().to_arrow(CompatLevel::oldest());
    let options = WriteOptions { statistics: StatisticsOptions::default(), compression: CompressionOptions::Uncompressed, version: Version::V1, data_page_size: None };
    let enc: Vec<_> = schema.iter_values().map(|f| get_dtype_encoding(&f.dtype)).collect();
    let mut last = 0;
    for g in 1..=20 {
        let mut w = FileWriter::try_new(std::io::sink(), schema.clone(), options).unwrap();
        let batches = t.iter_chunks(CompatLevel::oldest(), false).map(Ok);
        for group in RowGroupIterator::try_new(batches, &schema, options, enc.clone().into()).unwrap() {
            w.write(u64::MAX, group.unwrap()).unwrap();
        }
        if g == 10 { last = LIVE.load(Ordering::Relaxed); }
    }
    let now = LIVE.load(Ordering::Relaxed);
    eprintln!("fresh writer each group: +{} B per group", (now - last) / 10);
}
#[test]
fn experiment() {
    fresh_each();
    per_group(StatisticsOptions::default(), None, CompressionOptions::Uncompressed);
}
