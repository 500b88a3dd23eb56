//! Parquet files that every reader opens and sorts, written whole or in batches.
//!
//! polars' own `ParquetWriter` stores the Arrow schema at its newest compatibility level:
//! strings as `string_view`, which older pyarrow cannot sort, and the tables' counts as
//! `uint64`/`uint32`, which readers without unsigned types (Spark, Java) trouble over. Here:
//! - every unsigned integer column is written as `int64` (the counts fit: at most 1e9 samples);
//! - the Arrow schema is written at the oldest level: strings as `large_string`, no view types;
//! - file-level key-value metadata (the provenance) is kept beside the Arrow schema;
//! - a write that fails in the file system reports the file system's error (a full disk says
//!   "No space left on device", not the Thrift encoder's "transport error"), with its
//!   [`std::io::ErrorKind`] so that callers can tell the user's faults from the machine's.

#![warn(missing_docs)]

pub mod prelude;

use std::io::Write;

use crate::prelude::{CompatLevel, DataFrame, DataType, PolarsError, SchemaExt};
use polars_parquet::write::{
    CompressionOptions, FileWriter, KeyValue, RowGroupIterator, StatisticsOptions, Version,
    WriteOptions, get_dtype_encoding, schema_to_metadata_key,
};

/// Why a Parquet file could not be written.
#[derive(Debug)]
pub enum WriteError {
    /// The file system refused (full disk, permissions, …): its own error.
    Io(std::io::Error),
    /// The table could not be encoded.
    Encode(PolarsError),
}

impl std::fmt::Display for WriteError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WriteError::Io(e) => write!(f, "{e}"),
            WriteError::Encode(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for WriteError {}

impl From<WriteError> for PolarsError {
    fn from(e: WriteError) -> Self {
        match e {
            WriteError::Io(e) => PolarsError::IO {
                error: std::sync::Arc::new(e),
                msg: None,
            },
            WriteError::Encode(e) => e,
        }
    }
}

/// The first I/O error a sink met, shared between the sink (inside the encoder) and the
/// writer that reports it.
type FirstError = std::sync::Arc<std::sync::Mutex<Option<(std::io::ErrorKind, String)>>>;

/// A writer that remembers the first I/O error it met, so that the error the encoder wraps
/// (as "Invalid thrift: transport error") can be reported as the file system gave it.
struct Recording<W> {
    inner: W,
    error: FirstError,
}

impl<W: Write> Write for Recording<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.inner.write(buf).inspect_err(|e| self.remember(e))
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush().inspect_err(|e| self.remember(e))
    }
}

impl<W> Recording<W> {
    fn remember(&self, e: &std::io::Error) {
        let mut first = self.error.lock().unwrap_or_else(|p| p.into_inner());
        if first.is_none() {
            *first = Some((e.kind(), e.to_string()));
        }
    }
}

/// A Parquet file written in batches of one schema ([`Self::write`]), closed by
/// [`Self::finish`] with its key-value metadata.
pub struct BatchWriter<W: Write> {
    writer: FileWriter<Recording<W>>,
    schema: crate::prelude::ArrowSchema,
    options: WriteOptions,
    error: FirstError,
}

/// `df` with every unsigned integer column as `Int64`.
pub fn signed(df: &DataFrame) -> Result<DataFrame, PolarsError> {
    let mut out = df.clone();
    for name in df.get_column_names_owned() {
        let dtype = df.column(&name)?.dtype().clone();
        if dtype.is_unsigned_integer() {
            let cast = df.column(&name)?.cast(&DataType::Int64)?;
            out.replace(&name, cast)?;
        }
    }
    Ok(out)
}

impl<W: Write> BatchWriter<W> {
    /// A writer to `sink` of tables shaped like `first` (its column names and types).
    pub fn new(sink: W, first: &DataFrame) -> Result<Self, WriteError> {
        let schema = signed(&first.head(Some(0)))
            .map_err(WriteError::Encode)?
            .schema()
            .to_arrow(CompatLevel::oldest());
        let options = WriteOptions {
            statistics: StatisticsOptions::default(),
            compression: CompressionOptions::Zstd(None),
            version: Version::V1,
            data_page_size: None,
        };
        let error = FirstError::default();
        let sink = Recording {
            inner: sink,
            error: error.clone(),
        };
        let writer =
            FileWriter::try_new(sink, schema.clone(), options).map_err(WriteError::Encode)?;
        Ok(Self {
            writer,
            schema,
            options,
            error,
        })
    }

    /// The file system's error if it had one, else `e`.
    fn explain(&self, e: PolarsError) -> WriteError {
        let first = self.error.lock().unwrap_or_else(|p| p.into_inner()).clone();
        match first {
            Some((kind, message)) => WriteError::Io(std::io::Error::new(kind, message)),
            None => WriteError::Encode(e),
        }
    }

    /// Appends the rows of `df` (one row group).
    pub fn write(&mut self, df: &DataFrame) -> Result<(), WriteError> {
        let mut df = signed(df).map_err(WriteError::Encode)?;
        df.rechunk_mut_par();
        let encodings: Vec<_> = self
            .schema
            .iter_values()
            .map(|f| get_dtype_encoding(&f.dtype))
            .collect();
        let batches = df.iter_chunks(CompatLevel::oldest(), false).map(Ok);
        let groups =
            RowGroupIterator::try_new(batches, &self.schema, self.options, encodings.into())
                .map_err(WriteError::Encode)?;
        for group in groups {
            let group = group.map_err(WriteError::Encode)?;
            if let Err(e) = self.writer.write(u64::MAX, group) {
                return Err(self.explain(e));
            }
        }
        Ok(())
    }

    /// Writes the footer: the Arrow schema and `metadata` (key, value).
    pub fn finish(mut self, metadata: &[(&str, &str)]) -> Result<W, WriteError> {
        let mut kv = vec![schema_to_metadata_key(&self.schema)];
        kv.extend(metadata.iter().map(|(k, v)| KeyValue {
            key: k.to_string(),
            value: Some(v.to_string()),
        }));
        if let Err(e) = self.writer.end(Some(kv)) {
            return Err(self.explain(e));
        }
        let mut sink = self.writer.into_inner();
        if let Err(e) = sink.flush() {
            return Err(WriteError::Io(e));
        }
        Ok(sink.inner)
    }
}

/// Writes `df` to `sink` whole, with `metadata`.
pub fn write(
    sink: impl Write,
    df: &DataFrame,
    metadata: &[(&str, &str)],
) -> Result<(), WriteError> {
    let mut w = BatchWriter::new(sink, df)?;
    w.write(df)?;
    w.finish(metadata)?;
    Ok(())
}

/// The key of the provenance JSON in a file's key-value metadata.
pub const PROVENANCE_KEY: &str = "pouch.provenance";

/// SHA-256 of `bytes` in lower-case hex (the provenance's fingerprint of an input file).
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest as _;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The Arrow schema stored in the Parquet file at `path` as it is stored (what pyarrow reads;
/// polars' own reader turns every string into a view), with the file's key-value metadata.
pub fn stored_schema(
    path: &std::path::Path,
) -> Result<(crate::prelude::ArrowSchema, Vec<(String, String)>), PolarsError> {
    use base64::Engine as _;
    let mut file = std::fs::File::open(path)?;
    let meta = polars_parquet::read::read_metadata(&mut file)?;
    let kv: Vec<(String, String)> = meta
        .key_value_metadata()
        .iter()
        .flatten()
        .map(|k| (k.key.clone(), k.value.clone().unwrap_or_default()))
        .collect();
    let encoded = kv
        .iter()
        .find(|(k, _)| k == "ARROW:schema")
        .map(|(_, v)| v.as_str())
        .ok_or_else(|| PolarsError::ComputeError("no ARROW:schema in the file".into()))?;
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(encoded)
        .map_err(|e| PolarsError::ComputeError(format!("ARROW:schema: {e}").into()))?;
    // An IPC message, possibly behind a continuation marker and its length.
    let message = if bytes.len() >= 8 && bytes[..4] == [255u8; 4] {
        &bytes[8..]
    } else {
        &bytes[..]
    };
    let (schema, _, _) = polars_arrow::io::ipc::read::deserialize_schema(message)?;
    Ok((schema, kv))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::prelude::{ArrowDataType, Column, ParquetReader, SerReader};

    fn table() -> DataFrame {
        DataFrame::new_infer_height(vec![
            Column::new("sample".into(), [0u64, 1, 2]),
            Column::new("controller_position".into(), [1u32, 2, 3]),
            Column::new("controller".into(), ["nested", "simplified", "pid"]),
            Column::new("rmse_mm".into(), [0.1, f64::NAN, 0.3]),
        ])
        .unwrap()
    }

    #[test]
    fn counts_are_signed_strings_plain_and_metadata_kept() {
        let dir = std::env::temp_dir().join(format!("pouch-parquet-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.parquet");
        let mut w = BatchWriter::new(std::fs::File::create(&path).unwrap(), &table()).unwrap();
        w.write(&table()).unwrap();
        w.write(&table().slice(1, 2)).unwrap();
        w.finish(&[("pouch.provenance", "{\"seed\": 1}")]).unwrap();
        let (schema, kv) = stored_schema(&path).unwrap();
        let types: Vec<(String, ArrowDataType)> = schema
            .iter_values()
            .map(|f| (f.name.to_string(), f.dtype.clone()))
            .collect();
        assert_eq!(
            types,
            vec![
                ("sample".into(), ArrowDataType::Int64),
                ("controller_position".into(), ArrowDataType::Int64),
                ("controller".into(), ArrowDataType::LargeUtf8),
                ("rmse_mm".into(), ArrowDataType::Float64),
            ]
        );
        assert!(kv.contains(&("pouch.provenance".into(), "{\"seed\": 1}".into())));
        assert!(kv.iter().any(|(k, _)| k == "ARROW:schema"));
        // Read back: the rows of both batches, the values as written.
        let back = ParquetReader::new(std::fs::File::open(&path).unwrap())
            .finish()
            .unwrap();
        assert_eq!(back.height(), 5);
        let samples: Vec<Option<i64>> = back
            .column("sample")
            .unwrap()
            .i64()
            .unwrap()
            .iter()
            .collect();
        assert_eq!(samples, [0, 1, 2, 1, 2].map(Some));
        let names = back.column("controller").unwrap().str().unwrap().get(4);
        assert_eq!(names, Some("pid"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_full_disk_says_so() {
        // /dev/full refuses every write with ENOSPC, as a full disk does.
        let Ok(sink) = std::fs::OpenOptions::new().write(true).open("/dev/full") else {
            eprintln!("no /dev/full here; skipped");
            return;
        };
        // Big enough that the encoder reaches the sink before the footer.
        let big = DataFrame::new_infer_height(vec![Column::new(
            "x".into(),
            (0..200_000).map(|i| i as f64).collect::<Vec<_>>(),
        )])
        .unwrap();
        let err = write(sink, &big, &[]).unwrap_err();
        let WriteError::Io(e) = &err else {
            panic!("not the file system's error: {err}");
        };
        assert_eq!(e.kind(), std::io::ErrorKind::StorageFull, "{e}");
        assert!(err.to_string().contains("No space left on device"), "{err}");
    }
}
