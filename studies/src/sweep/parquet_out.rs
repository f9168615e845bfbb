//! `results.parquet`: the same table as `results.csv`, typed, for pandas and polars
//! (`pandas.read_parquet`). Written from the CSV text, so the two never disagree: a column whose
//! every non-empty cell is `true`/`false` becomes BOOLEAN, one whose cells all parse as
//! numbers DOUBLE (`point` INT64), anything else a UTF-8 string; empty cells are nulls.
//! Uncompressed, one row group: a sweep's table is small, and the file depends only on the
//! table's bytes (no time stamps), so merged shards give the same Parquet file as well.

use anyhow::{anyhow, Context};
use parquet::basic::{LogicalType, Repetition, Type as PhysicalType};
use parquet::data_type::{BoolType, ByteArray, ByteArrayType, DoubleType, Int64Type};
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::Type;
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Int,
    Bool,
    Double,
    Text,
}

fn cell<'a>(r: &[&'a str], c: usize) -> &'a str {
    r.get(c).copied().unwrap_or("")
}

fn kind_of(name: &str, cells: &[&str]) -> Kind {
    if name == "point" {
        return Kind::Int;
    }
    let filled: Vec<&&str> = cells.iter().filter(|c| !c.is_empty()).collect();
    if filled.is_empty() {
        return Kind::Text;
    }
    if filled.iter().all(|c| **c == "true" || **c == "false") {
        Kind::Bool
    } else if filled.iter().all(|c| c.parse::<f64>().is_ok()) {
        Kind::Double
    } else {
        Kind::Text
    }
}

/// Writes `<csv stem>.parquet` next to a results table; returns its path.
pub fn write_beside(csv: &Path) -> anyhow::Result<PathBuf> {
    let text =
        std::fs::read_to_string(csv).with_context(|| format!("cannot read {}", csv.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .ok_or_else(|| anyhow!("{} is empty", csv.display()))?
        .split(',')
        .collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let mut fields = Vec::new();
    let mut kinds = Vec::new();
    for (c, name) in header.iter().enumerate() {
        let cells: Vec<&str> = rows.iter().map(|r| cell(r, c)).collect();
        let k = kind_of(name, &cells);
        let (phys, logical) = match k {
            Kind::Int => (PhysicalType::INT64, None),
            Kind::Bool => (PhysicalType::BOOLEAN, None),
            Kind::Double => (PhysicalType::DOUBLE, None),
            Kind::Text => (PhysicalType::BYTE_ARRAY, Some(LogicalType::String)),
        };
        let rep = if k == Kind::Int {
            Repetition::REQUIRED
        } else {
            Repetition::OPTIONAL
        };
        fields.push(Arc::new(
            Type::primitive_type_builder(name, phys)
                .with_repetition(rep)
                .with_logical_type(logical)
                .build()?,
        ));
        kinds.push(k);
    }
    let schema = Arc::new(
        Type::group_type_builder("results")
            .with_fields(fields)
            .build()?,
    );
    let out = csv.with_extension("parquet");
    let tmp = out.with_extension(format!("parquet.tmp{}", std::process::id()));
    let file =
        std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
    let props = Arc::new(
        WriterProperties::builder()
            .set_created_by("flyloop".into())
            .build(),
    );
    let mut w = SerializedFileWriter::new(file, schema, props)?;
    let mut rg = w.next_row_group()?;
    let mut c = 0;
    while let Some(mut col) = rg.next_column()? {
        let cells: Vec<&str> = rows.iter().map(|r| cell(r, c)).collect();
        let def: Vec<i16> = cells.iter().map(|s| i16::from(!s.is_empty())).collect();
        match kinds[c] {
            Kind::Int => {
                let v: Vec<i64> = cells
                    .iter()
                    .map(|s| {
                        s.parse()
                            .map_err(|_| anyhow!("point {s:?} is not a number"))
                    })
                    .collect::<anyhow::Result<_>>()?;
                col.typed::<Int64Type>().write_batch(&v, None, None)?;
            }
            Kind::Bool => {
                let v: Vec<bool> = cells
                    .iter()
                    .filter(|s| !s.is_empty())
                    .map(|s| *s == "true")
                    .collect();
                col.typed::<BoolType>().write_batch(&v, Some(&def), None)?;
            }
            Kind::Double => {
                let v: Vec<f64> = cells
                    .iter()
                    .filter(|s| !s.is_empty())
                    .map(|s| s.parse().unwrap_or(f64::NAN))
                    .collect();
                col.typed::<DoubleType>()
                    .write_batch(&v, Some(&def), None)?;
            }
            Kind::Text => {
                let v: Vec<ByteArray> = cells
                    .iter()
                    .filter(|s| !s.is_empty())
                    .map(|s| ByteArray::from(*s))
                    .collect();
                col.typed::<ByteArrayType>()
                    .write_batch(&v, Some(&def), None)?;
            }
        }
        col.close()?;
        c += 1;
    }
    rg.close()?;
    w.close()?;
    std::fs::rename(&tmp, &out).with_context(|| format!("cannot write {}", out.display()))?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use parquet::file::reader::{FileReader, SerializedFileReader};

    #[test]
    fn the_parquet_table_has_the_csv_rows_typed_with_nulls() {
        let d = std::env::temp_dir().join(format!("flyloop-parquet-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let csv = d.join("results.csv");
        std::fs::write(
            &csv,
            "point,label,schedule.delay_wingbeats,status,error,stayed_upright,recovery_wingbeats\n\
             0,0000-Td0,0,ok,,true,12.5\n\
             1,0001-Td1,1,failed,no such file,,\n",
        )
        .unwrap();
        let p = write_beside(&csv).unwrap();
        let r = SerializedFileReader::new(std::fs::File::open(&p).unwrap()).unwrap();
        assert_eq!(r.metadata().file_metadata().num_rows(), 2);
        let schema = r.metadata().file_metadata().schema_descr_ptr();
        let names: Vec<String> = schema
            .columns()
            .iter()
            .map(|c| c.name().to_string())
            .collect();
        assert_eq!(names[2], "schedule.delay_wingbeats");
        assert_eq!(schema.column(2).physical_type(), PhysicalType::DOUBLE);
        assert_eq!(schema.column(5).physical_type(), PhysicalType::BOOLEAN);
        assert_eq!(schema.column(4).physical_type(), PhysicalType::BYTE_ARRAY);
        let rows: Vec<String> = r
            .get_row_iter(None)
            .unwrap()
            .map(|row| row.unwrap().to_string())
            .collect();
        assert!(rows[0].contains("recovery_wingbeats: 12.5"), "{}", rows[0]);
        assert!(rows[1].contains("stayed_upright: null"), "{}", rows[1]);
        // The same table gives the same bytes.
        let a = std::fs::read(&p).unwrap();
        write_beside(&csv).unwrap();
        assert_eq!(a, std::fs::read(&p).unwrap());
        let _ = std::fs::remove_dir_all(&d);
    }
}
