//! The CSV layer of a step recording: its text with blank and `#` comment lines dropped, the
//! delimiter found from the header ([`delimiter_of`]; with `;`, decimal commas read as
//! points), every row's field count checked against the header's, then read by polars as text
//! columns; columns found by name with their unit ([`normalized_header`], `t_s`, `x_mm`,
//! `p1_cmd_mbar`; units s, ms, m, mm, um, Pa, kPa, mbar, bar) and their cells parsed into SI
//! numbers. Every error names the file line as written. [`crate::recording::data`] checks what the
//! numbers mean.

use pouch_parquet::prelude::{CsvReadOptions, DataFrame, DataType, SerReader};

use crate::recording::data::DataError;

/// A recording's text as a table of text columns, with the file line of each data row.
pub(crate) struct CsvTable {
    /// The file, for messages.
    pub(crate) name: String,
    df: DataFrame,
    headers: Vec<String>,
    /// `data_lines[i]` is the file line of data row `i`.
    data_lines: Vec<usize>,
}

/// A malformed file.
fn read_err(name: &str, message: String) -> DataError {
    DataError::Read {
        path: name.to_string(),
        message,
    }
}

impl CsvTable {
    /// Reads the text of file `name` into text columns.
    pub(crate) fn parse(text: &str, name: &str) -> Result<Self, DataError> {
        let (kept, data_lines) = clean_lines(text, name)?;
        let df = CsvReadOptions::default()
            .with_has_header(true)
            .with_infer_schema_length(Some(0))
            .into_reader_with_file_handle(std::io::Cursor::new(kept.into_bytes()))
            .finish()
            .map_err(|e| read_err(name, e.to_string()))?;
        let headers: Vec<String> = df
            .get_column_names()
            .iter()
            .map(|s| s.to_string())
            .collect();
        Ok(Self {
            name: name.to_string(),
            df,
            headers,
            data_lines,
        })
    }

    /// The file line of data row `i`.
    pub(crate) fn line_of(&self, i: usize) -> usize {
        self.data_lines.get(i).copied().unwrap_or(i + 2)
    }

    /// The column (header and scale to SI) of a quantity by its prefix (e.g. "p1_cmd"), with a
    /// unit suffix; none when absent, an error when its unit is unknown or two columns match.
    pub(crate) fn find(
        &self,
        prefix: &str,
        quantity: &str,
    ) -> Result<Option<(String, f64)>, DataError> {
        let name = &self.name;
        let mut found: Option<(String, f64)> = None;
        for h in &self.headers {
            let lower = normalized_header(h);
            if let Some(unit) = lower.strip_prefix(&format!("{prefix}_")) {
                if (prefix == "p1" || prefix == "p2") && unit.starts_with("cmd_") {
                    continue;
                }
                let Some(scale) = scale_of(quantity, unit) else {
                    return Err(DataError::UnknownUnit {
                        path: name.clone(),
                        column: h.clone(),
                        unit: unit.to_string(),
                        known: known_units(quantity).to_string(),
                    });
                };
                if let Some((first, _)) = &found {
                    return Err(DataError::AmbiguousColumn {
                        path: name.clone(),
                        what: prefix.to_string(),
                        first: first.clone(),
                        second: h.clone(),
                    });
                }
                found = Some((h.clone(), scale));
            }
        }
        Ok(found)
    }

    /// The column of a quantity that must be there; `example` is a header that would do.
    pub(crate) fn need(
        &self,
        prefix: &str,
        quantity: &str,
        example: &str,
    ) -> Result<(String, f64), DataError> {
        self.find(prefix, quantity)?
            .ok_or_else(|| DataError::MissingColumn {
                path: self.name.clone(),
                what: prefix.to_string(),
                example: example.to_string(),
            })
    }

    /// The numbers of column `col`, times its scale: every cell a finite number.
    pub(crate) fn values(&self, (col, scale): &(String, f64)) -> Result<Vec<f64>, DataError> {
        let name = &self.name;
        let read_err = |message: String| read_err(name, message);
        let s = self.df.column(col).map_err(|e| read_err(e.to_string()))?;
        let s = s
            .cast(&DataType::String)
            .map_err(|e| read_err(e.to_string()))?;
        let ca = s.str().map_err(|e| read_err(e.to_string()))?;
        (0..ca.len())
            .map(|i| (i, ca.get(i)))
            .map(|(i, v)| {
                let bad = |problem: &str| DataError::BadCell {
                    path: name.clone(),
                    line: self.line_of(i),
                    column: col.clone(),
                    problem: problem.to_string(),
                };
                let v = v
                    .map(str::trim)
                    .filter(|v| !v.is_empty())
                    .ok_or_else(|| bad("empty cell"))?;
                let x: f64 = v
                    .parse()
                    .map_err(|_| bad(&format!("`{v}` is not a number")))?;
                if x.is_finite() {
                    Ok(x * scale)
                } else {
                    Err(bad(&format!("`{v}` is not finite")))
                }
            })
            .collect()
    }
}

/// The lines of `text` that hold the header and data (blank and `#` lines dropped), each
/// re-joined with commas (decimal commas made points where the delimiter is `;`), with the
/// file line of each data row; a header that names a column twice, or a row whose field
/// count is not the header's, is refused naming its line (recordings are plain numbers: no
/// quoted fields).
fn clean_lines(text: &str, name: &str) -> Result<(String, Vec<usize>), DataError> {
    let mut kept = String::with_capacity(text.len());
    let mut data_lines: Vec<usize> = Vec::new();
    let mut fields = None;
    let mut delimiter = ',';
    for (i, l) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
    {
        if fields.is_none() {
            delimiter = delimiter_of(l);
        }
        let cells: Vec<String> = l
            .split(delimiter)
            .map(|c| {
                let c = c.trim();
                if delimiter == ';' && fields.is_some() {
                    c.replace(',', ".")
                } else {
                    c.to_string()
                }
            })
            .collect();
        let n = cells.len();
        match fields {
            None => {
                // A header naming one column twice: named as in the file (the CSV reader would
                // rename the second to `<name>_duplicated_0`, a name the file does not have).
                let names: Vec<&str> = l.split(',').map(str::trim).collect();
                if let Some((k, dup)) = names
                    .iter()
                    .enumerate()
                    .find(|(k, h)| names[..*k].contains(h))
                {
                    return Err(read_err(
                        name,
                        format!(
                            "line {}: column `{dup}` appears twice in the header (fields {} and {})",
                            i + 1,
                            names.iter().position(|h| h == dup).unwrap_or(0) + 1,
                            k + 1
                        ),
                    ));
                }
                fields = Some(n)
            }
            Some(m) if n != m => {
                return Err(read_err(
                    name,
                    format!(
                        "line {} has {n} fields, the header has {m} (delimiter `{}`)",
                        i + 1,
                        if delimiter == '\t' {
                            "tab".to_string()
                        } else {
                            delimiter.to_string()
                        }
                    ),
                ));
            }
            Some(_) => data_lines.push(i + 1),
        }
        kept.push_str(&cells.join(","));
        kept.push('\n');
    }
    Ok((kept, data_lines))
}

/// The factor from `unit` to SI for a quantity (`t`, `x` or `p`), if the unit is known.
fn scale_of(quantity: &str, unit: &str) -> Option<f64> {
    match (quantity, unit) {
        ("t", "s") => Some(1.0),
        ("t", "ms") => Some(1e-3),
        ("x", "m") => Some(1.0),
        ("x", "mm") => Some(1e-3),
        ("x", "um") => Some(1e-6),
        ("p", "pa") => Some(1.0),
        ("p", "kpa") => Some(1e3),
        ("p", "mbar") => Some(100.0),
        ("p", "bar") => Some(1e5),
        _ => None,
    }
}

/// The units known for a quantity, for messages.
fn known_units(quantity: &str) -> &'static str {
    match quantity {
        "t" => "s, ms",
        "x" => "m, mm, um",
        _ => "pa, kpa, mbar, bar (gauge)",
    }
}

/// The delimiter of a recording, from its header line: `;` if it has one, else a tab if it has
/// one, else `,`.
pub fn delimiter_of(header: &str) -> char {
    if header.contains(';') {
        ';'
    } else if header.contains('\t') {
        '\t'
    } else {
        ','
    }
}

/// A header as the columns are matched: lower case, a unit in brackets or parentheses at the
/// end (`t [s]`, `x (mm)`, `p1 cmd [mbar]`) joined with `_`, spaces and dashes made `_`:
/// `t_s`, `x_mm`, `p1_cmd_mbar`.
pub fn normalized_header(h: &str) -> String {
    let lower = h.trim().to_ascii_lowercase();
    let (name, unit) = match lower
        .strip_suffix(']')
        .and_then(|s| s.rsplit_once('['))
        .or_else(|| lower.strip_suffix(')').and_then(|s| s.rsplit_once('(')))
    {
        Some((name, unit)) => (name.trim().to_string(), Some(unit.trim().to_string())),
        None => (lower.clone(), None),
    };
    let name: String = name
        .chars()
        .map(|c| if c == ' ' || c == '-' { '_' } else { c })
        .collect();
    let name = name.trim_matches('_').to_string();
    match unit {
        // µm as users write it.
        Some(u) => format!("{name}_{}", u.replace(['µ', 'μ'], "u")),
        None => name,
    }
}
