//! The export's Parquet files: typed columns → an arrow `RecordBatch` →
//! one Parquet file (zstd pages), and back for the tests.

use std::collections::HashMap;
use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow_array::builder::{Float64Builder, ListBuilder, StringBuilder};
use arrow_array::{
    Array, ArrayRef, FixedSizeListArray, Float32Array, Float64Array, Int64Array, RecordBatch,
    StringArray,
};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;

use crate::error::{IoContext, RecorderError, Result};

/// One column of a table being built.
#[derive(Clone, Debug, PartialEq)]
pub enum Column {
    I64(Vec<i64>),
    F32(Vec<f32>),
    F64(Vec<f64>),
    /// Nullable doubles (a trim point that was not set).
    OptF64(Vec<Option<f64>>),
    Str(Vec<String>),
    StrList(Vec<Vec<String>>),
    F64List(Vec<Vec<f64>>),
    /// `width` values per row, row-major (`observation.state`, ...).
    F32Fixed {
        width: usize,
        values: Vec<f32>,
    },
}

impl Column {
    pub fn len(&self) -> usize {
        match self {
            Column::I64(v) => v.len(),
            Column::F32(v) => v.len(),
            Column::F64(v) => v.len(),
            Column::OptF64(v) => v.len(),
            Column::Str(v) => v.len(),
            Column::StrList(v) => v.len(),
            Column::F64List(v) => v.len(),
            Column::F32Fixed { width, values } => values.len() / (*width).max(1),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn to_arrow(&self) -> (DataType, ArrayRef, bool) {
        match self {
            Column::I64(v) => (
                DataType::Int64,
                Arc::new(Int64Array::from(v.clone())),
                false,
            ),
            Column::F32(v) => (
                DataType::Float32,
                Arc::new(Float32Array::from(v.clone())),
                false,
            ),
            Column::F64(v) => (
                DataType::Float64,
                Arc::new(Float64Array::from(v.clone())),
                false,
            ),
            Column::OptF64(v) => (
                DataType::Float64,
                Arc::new(Float64Array::from(v.clone())),
                true,
            ),
            Column::Str(v) => (
                DataType::Utf8,
                Arc::new(StringArray::from_iter_values(v)),
                false,
            ),
            Column::StrList(rows) => {
                let mut b = ListBuilder::new(StringBuilder::new());
                for row in rows {
                    for s in row {
                        b.values().append_value(s);
                    }
                    b.append(true);
                }
                let a = b.finish();
                (a.data_type().clone(), Arc::new(a), false)
            }
            Column::F64List(rows) => {
                let mut b = ListBuilder::new(Float64Builder::new());
                for row in rows {
                    for x in row {
                        b.values().append_value(*x);
                    }
                    b.append(true);
                }
                let a = b.finish();
                (a.data_type().clone(), Arc::new(a), false)
            }
            Column::F32Fixed { width, values } => {
                let item = Arc::new(Field::new("item", DataType::Float32, true));
                let a = FixedSizeListArray::new(
                    item,
                    *width as i32,
                    Arc::new(Float32Array::from(values.clone())),
                    None,
                );
                (a.data_type().clone(), Arc::new(a), false)
            }
        }
    }
}

/// Named columns of equal length, plus schema metadata (the `pandas` key of
/// `tasks.parquet`).
#[derive(Clone, Debug, Default)]
pub struct Table {
    pub columns: Vec<(String, Column)>,
    pub metadata: HashMap<String, String>,
}

impl Table {
    pub fn push(&mut self, name: impl Into<String>, column: Column) {
        self.columns.push((name.into(), column));
    }

    /// Writes the table as one Parquet file (one row group per
    /// `ROW_GROUP_ROWS` rows), zstd-compressed.
    pub fn write(&self, path: &Path) -> Result<()> {
        let rows = self.columns.first().map_or(0, |(_, c)| c.len());
        if let Some((name, c)) = self.columns.iter().find(|(_, c)| c.len() != rows) {
            return Err(RecorderError::Invalid {
                what: path.display().to_string(),
                reason: format!("column {name} has {} rows, the others {rows}", c.len()),
            });
        }
        let mut fields = Vec::new();
        let mut arrays = Vec::new();
        for (name, c) in &self.columns {
            let (ty, array, nullable) = c.to_arrow();
            fields.push(Field::new(name, ty, nullable));
            arrays.push(array);
        }
        let schema = Arc::new(Schema::new(fields).with_metadata(self.metadata.clone()));
        let parquet_err = |e: parquet::errors::ParquetError| RecorderError::Export {
            path: path.to_path_buf(),
            reason: e.to_string(),
        };
        let batch =
            RecordBatch::try_new(schema.clone(), arrays).map_err(|e| RecorderError::Export {
                path: path.to_path_buf(),
                reason: e.to_string(),
            })?;
        let props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::default()))
            .set_max_row_group_row_count(Some(ROW_GROUP_ROWS))
            .build();
        let file = File::create(path).at(path)?;
        let mut w = ArrowWriter::try_new(file, schema, Some(props)).map_err(parquet_err)?;
        w.write(&batch).map_err(parquet_err)?;
        w.close().map_err(parquet_err)?;
        Ok(())
    }
}

/// Rows per row group: pyarrow's reads and `datasets`' memory map stay
/// cheap, and one episode seldom spans two groups.
const ROW_GROUP_ROWS: usize = 100_000;

/// The pandas metadata of a frame with one `int64` column `value_column`
/// and an unnamed string index stored as `__index_level_0__` — what
/// `pandas.DataFrame({"task_index": ...}, index=tasks).to_parquet()`
/// writes, and what makes `pd.read_parquet` restore the tasks as the index
/// (LeRobot looks a task up as `tasks.iloc[i].name`).
pub fn pandas_index_metadata(value_column: &str) -> String {
    serde_json::json!({
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{
            "name": null, "field_name": null, "pandas_type": "unicode",
            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}
        }],
        "columns": [
            {"name": value_column, "field_name": value_column, "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": null, "field_name": "__index_level_0__", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null}
        ],
        "creator": {"library": "pyarrow", "version": "21.0.0"},
        "pandas_version": "2.3.3"
    })
    .to_string()
}

/// Reads a Parquet file back into record batches (tests, and `inspect`-like
/// checks).
pub fn read(path: &Path) -> Result<(Arc<Schema>, Vec<RecordBatch>)> {
    let file = File::open(path).at(path)?;
    let err = |reason: String| RecorderError::Export {
        path: path.to_path_buf(),
        reason,
    };
    let builder = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| err(e.to_string()))?;
    let schema = builder.schema().clone();
    let reader = builder.build().map_err(|e| err(e.to_string()))?;
    let batches = reader
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| err(e.to_string()))?;
    Ok((schema, batches))
}
