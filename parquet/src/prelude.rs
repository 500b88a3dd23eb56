//! The polars names the workspace uses, in one place: the eager `DataFrame` and its columns
//! from `polars-core`, the Parquet and CSV readers from `polars-io`.
//!
//! The workspace depends on those two crates directly rather than on the `polars` facade: the
//! facade's `parquet` and `csv` features name the lazy engine's crates with Cargo's weak syntax
//! (`"polars-lazy?/parquet"`), and Cargo writes every weakly named crate into `Cargo.lock` even
//! though none is built — the lazy, streaming and SQL engines and their cloud stack (reqwest,
//! hyper, rustls, object_store: about 140 packages). README, "Build profile".
//!
//! `use pouch_parquet::prelude::{Column, DataFrame, …}` wherever the facade's
//! `polars::prelude` was used; a name the code needs and this list lacks is added here.

pub use polars_core::prelude::{
    AnyValue, ArrowDataType, ArrowSchema, Column, CompatLevel, DataFrame, DataType, Float64Chunked,
    NamedFrom, PolarsError, PolarsResult, SchemaExt, Series, SortMultipleOptions, UInt32Chunked,
    UInt64Chunked,
};
pub use polars_io::prelude::{CsvReadOptions, ParquetReader, SerReader};
