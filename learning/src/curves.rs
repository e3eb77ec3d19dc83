//! Training curves as CSV: `step,<metric>,...`, one row per logged step; an empty cell means the
//! metric was not measured at that step. `openvln report` draws them.

use std::io::Write;
use std::path::Path;

use crate::LearnError;

pub struct CurveWriter {
    columns: Vec<String>,
    /// Everything written so far (a checkpoint keeps it, so a resumed run rewrites it).
    text: String,
    file: std::io::BufWriter<std::fs::File>,
    path: String,
}

impl CurveWriter {
    /// Creates (truncating) `path` with the given metric columns.
    pub fn create(path: &Path, columns: &[&str]) -> Result<Self, LearnError> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(LearnError::io(dir))?;
        }
        let f = std::fs::File::create(path).map_err(LearnError::io(path))?;
        let mut w = Self {
            text: String::new(),
            columns: columns.iter().map(|c| c.to_string()).collect(),
            file: std::io::BufWriter::new(f),
            path: path.display().to_string(),
        };
        let header = format!("step,{}\n", columns.join(","));
        w.write(&header)?;
        Ok(w)
    }

    /// Recreates `path` with `text`, what [`CurveWriter::text`] gave for the same columns (a
    /// resumed run's curves so far); refuses text with another header.
    pub fn restore(path: &Path, columns: &[&str], text: &str) -> Result<Self, LearnError> {
        let header = format!("step,{}\n", columns.join(","));
        let Some(rows) = text.strip_prefix(&header) else {
            return Err(LearnError::Data(format!(
                "{}: the saved curves have another header than {}",
                path.display(),
                header.trim_end()
            )));
        };
        let mut w = Self::create(path, columns)?;
        w.write(rows)?;
        Ok(w)
    }

    pub fn text(&self) -> &str {
        &self.text
    }

    fn write(&mut self, text: &str) -> Result<(), LearnError> {
        self.file
            .write_all(text.as_bytes())
            .and_then(|_| self.file.flush())
            .map_err(|source| LearnError::Io {
                path: self.path.clone(),
                source,
            })?;
        self.text.push_str(text);
        Ok(())
    }

    /// Writes one row; metrics not named in `values` are left empty. Unknown names are an error
    /// (a typo would otherwise silently drop a curve), and so is a non-finite value: the row is
    /// not written (the training stages stop before that; this is the last line of defence).
    pub fn row(&mut self, step: u64, values: &[(&str, f64)]) -> Result<(), LearnError> {
        let mut cells = vec![String::new(); self.columns.len()];
        for (name, v) in values {
            if !v.is_finite() {
                return Err(LearnError::Data(format!(
                    "{}: step {step}: {name} = {v} is not finite; row not written",
                    self.path
                )));
            }
            let k =
                self.columns.iter().position(|c| c == name).ok_or_else(|| {
                    LearnError::Data(format!("{}: no column '{name}'", self.path))
                })?;
            cells[k] = format!("{v}");
        }
        let line = format!("{step},{}\n", cells.join(","));
        self.write(&line)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_leave_unmeasured_cells_empty() {
        let p =
            std::env::temp_dir().join(format!("openvln-curves-{}/curves.csv", std::process::id()));
        let mut w = CurveWriter::create(&p, &["loss", "val_sr"]).unwrap();
        w.row(1, &[("loss", 0.5)]).unwrap();
        w.row(2, &[("loss", 0.25), ("val_sr", 10.0)]).unwrap();
        assert!(w.row(3, &[("lost", 1.0)]).is_err());
        drop(w);
        assert_eq!(
            std::fs::read_to_string(&p).unwrap(),
            "step,loss,val_sr\n1,0.5,\n2,0.25,10\n"
        );
    }

    #[test]
    fn non_finite_values_are_refused() {
        let p = std::env::temp_dir().join(format!(
            "openvln-curves-nan-{}/curves.csv",
            std::process::id()
        ));
        let mut w = CurveWriter::create(&p, &["loss"]).unwrap();
        for v in [f64::NAN, f64::INFINITY] {
            let e = w.row(1, &[("loss", v)]).unwrap_err().to_string();
            assert!(e.contains("loss") && e.contains("step 1"), "{e}");
        }
        drop(w);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "step,loss\n");
    }
}
