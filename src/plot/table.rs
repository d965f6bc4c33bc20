//! CSV files of a run directory, read by column name: the file contract lets later versions
//! append columns (`rmse`, …), so a reader that went by position would break on them.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

/// A CSV file as text cells under its header. aurora never quotes or escapes a cell (they
/// are all numbers), so splitting on commas reads every file it writes.
pub(crate) struct Table {
    path: PathBuf,
    header: Vec<String>,
    /// (1-based line number in the file, cells), for error messages that point at a line.
    rows: Vec<(usize, Vec<String>)>,
}

impl Table {
    pub(crate) fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        Self::parse(path, &text)
    }

    /// Parses `text`; `path` only names the file in errors.
    pub(crate) fn parse(path: &Path, text: &str) -> Result<Self> {
        let split = |line: &str| -> Vec<String> {
            line.split(',')
                .map(|cell| cell.trim().to_string())
                .collect()
        };
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, line)| !line.trim().is_empty());
        let (_, first) = lines
            .next()
            .with_context(|| format!("{}: empty file, no header", path.display()))?;
        let header = split(first);
        let mut rows = Vec::new();
        for (i, line) in lines {
            let cells = split(line);
            anyhow::ensure!(
                cells.len() == header.len(),
                "{}: line {} has {} fields but the header has {}",
                path.display(),
                i + 1,
                cells.len(),
                header.len()
            );
            rows.push((i + 1, cells));
        }
        Ok(Self {
            path: path.to_path_buf(),
            header,
            rows,
        })
    }

    pub(crate) fn path(&self) -> &Path {
        &self.path
    }

    pub(crate) fn len(&self) -> usize {
        self.rows.len()
    }

    pub(crate) fn has(&self, name: &str) -> bool {
        self.header.iter().any(|h| h == name)
    }

    /// The cells of column `name`, each with its line number.
    fn cells(&self, name: &str) -> Result<impl Iterator<Item = (usize, &str)>> {
        let index = self
            .header
            .iter()
            .position(|h| h == name)
            .with_context(|| format!("{}: missing column {name}", self.path.display()))?;
        Ok(self
            .rows
            .iter()
            .map(move |(line, cells)| (*line, cells[index].as_str())))
    }

    /// Column `name` as numbers, `None` for an empty cell (a value not recorded in that row).
    pub(crate) fn optional_numbers(&self, name: &str) -> Result<Vec<Option<f64>>> {
        self.cells(name)?
            .map(|(line, cell)| {
                if cell.is_empty() {
                    return Ok(None);
                }
                cell.parse::<f64>().map(Some).map_err(|_| {
                    anyhow::anyhow!(
                        "{}: line {line}, column {name}: `{cell}` is not a number",
                        self.path.display()
                    )
                })
            })
            .collect()
    }

    /// Column `name` as numbers, every cell filled.
    pub(crate) fn numbers(&self, name: &str) -> Result<Vec<f64>> {
        let lines = self.rows.iter().map(|(line, _)| *line);
        self.optional_numbers(name)?
            .into_iter()
            .zip(lines)
            .map(|(value, line)| {
                value.with_context(|| {
                    format!(
                        "{}: line {line}, column {name} is empty",
                        self.path.display()
                    )
                })
            })
            .collect()
    }

    /// Column `name` as non-negative integers (generation and epoch numbers).
    pub(crate) fn counts(&self, name: &str) -> Result<Vec<u64>> {
        self.cells(name)?
            .map(|(line, cell)| {
                cell.parse::<u64>().map_err(|_| {
                    anyhow::anyhow!(
                        "{}: line {line}, column {name}: `{cell}` is not a non-negative integer",
                        self.path.display()
                    )
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str) -> Result<Table> {
        Table::parse(Path::new("run/metrics.csv"), text)
    }

    #[test]
    fn columns_are_found_by_name_whatever_their_order() {
        let t = table("b,a,extra\n1,2,x\n3,,y\n").unwrap();
        assert_eq!(t.len(), 2);
        assert_eq!(t.numbers("b").unwrap(), vec![1.0, 3.0]);
        assert_eq!(t.optional_numbers("a").unwrap(), vec![Some(2.0), None]);
        assert_eq!(t.counts("b").unwrap(), vec![1, 3]);
        assert!(t.has("extra") && !t.has("c"));
    }

    #[test]
    fn errors_name_the_file_line_and_column() {
        let t = table("a,b\n1,2\n3,\n").unwrap();
        let missing = t.numbers("c").unwrap_err().to_string();
        assert_eq!(missing, "run/metrics.csv: missing column c");
        let empty = t.numbers("b").unwrap_err().to_string();
        assert_eq!(empty, "run/metrics.csv: line 3, column b is empty");
        let t = table("a\n1\nx\n").unwrap();
        let bad = t.numbers("a").unwrap_err().to_string();
        assert_eq!(
            bad,
            "run/metrics.csv: line 3, column a: `x` is not a number"
        );
        let ragged = table("a,b\n1\n").err().unwrap().to_string();
        assert_eq!(
            ragged,
            "run/metrics.csv: line 2 has 1 fields but the header has 2"
        );
        assert!(table("\n").is_err());
        let fraction = table("g\n1.5\n").unwrap().counts("g").unwrap_err();
        assert!(fraction.to_string().contains("not a non-negative integer"));
    }
}
