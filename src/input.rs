//! Errors for files a user hands in: which file, which line, what was expected.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}:{line}: {message}", path.display())]
    Line {
        path: PathBuf,
        line: u64,
        message: String,
    },
    #[error("{}: {message}", path.display())]
    File { path: PathBuf, message: String },
}

impl InputError {
    pub fn line(path: &Path, line: u64, message: impl Into<String>) -> Self {
        Self::Line {
            path: path.to_owned(),
            line,
            message: message.into(),
        }
    }

    pub fn file(path: &Path, message: impl Into<String>) -> Self {
        Self::File {
            path: path.to_owned(),
            message: message.into(),
        }
    }
}

/// Reads a whole text file, with the path in the error.
pub fn read_text(path: &Path) -> Result<String, InputError> {
    std::fs::read_to_string(path).map_err(|source| InputError::Read {
        path: path.to_owned(),
        source,
    })
}

/// Parses TOML text read from `path`; a syntax or type error names its line.
pub fn parse_toml<T: serde::de::DeserializeOwned>(
    path: &Path,
    text: &str,
) -> Result<T, InputError> {
    toml::from_str(text).map_err(|e| {
        let line = e
            .span()
            .map(|s| text[..s.start.min(text.len())].lines().count().max(1));
        let message = e.message().to_owned();
        match line {
            Some(line) => InputError::line(path, line as u64, message),
            None => InputError::file(path, message),
        }
    })
}

/// Reads a numeric CSV whose header must be exactly `expected` (in order). Returns the rows with
/// their line numbers. Errors name the file, the line and what was expected.
pub fn read_numeric_csv(
    path: &Path,
    expected: &[&str],
) -> Result<Vec<(u64, Vec<f64>)>, InputError> {
    let text = read_text(path)?;
    parse_numeric_csv(path, &text, expected)
}

pub fn parse_numeric_csv(
    path: &Path,
    text: &str,
    expected: &[&str],
) -> Result<Vec<(u64, Vec<f64>)>, InputError> {
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    let header: Vec<String> = reader
        .headers()
        .map_err(|e| InputError::line(path, 1, format!("cannot read the header: {e}")))?
        .iter()
        .map(str::to_owned)
        .collect();
    if header != expected {
        return Err(InputError::line(
            path,
            1,
            format!(
                "expected the header `{}`, found `{}`",
                expected.join(","),
                header.join(",")
            ),
        ));
    }
    let mut rows = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| {
            let line = e.position().map_or(0, csv::Position::line);
            InputError::line(
                path,
                line,
                format!("expected {} columns: {e}", expected.len()),
            )
        })?;
        let line = record.position().map_or(0, csv::Position::line);
        let values = record
            .iter()
            .zip(expected)
            .map(|(field, name)| match field.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(InputError::line(
                    path,
                    line,
                    format!("column `{name}`: expected a finite number, found `{field}`"),
                )),
            })
            .collect::<Result<Vec<f64>, _>>()?;
        rows.push((line, values));
    }
    if rows.is_empty() {
        return Err(InputError::file(path, "expected at least one data row"));
    }
    Ok(rows)
}

/// Checks that the first column (time, s) is >= 0 and increases (strictly unless `allow_equal`).
pub fn check_times(
    path: &Path,
    rows: &[(u64, Vec<f64>)],
    allow_equal: bool,
) -> Result<(), InputError> {
    for pair in rows.windows(2) {
        let ((_, a), (line, b)) = (&pair[0], &pair[1]);
        let ok = if allow_equal {
            b[0] >= a[0]
        } else {
            b[0] > a[0]
        };
        if !ok {
            return Err(InputError::line(
                path,
                *line,
                format!("times must increase: t = {} after t = {}", b[0], a[0]),
            ));
        }
    }
    if let Some((line, first)) = rows.first()
        && first[0] < 0.0
    {
        return Err(InputError::line(path, *line, "times must be >= 0"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_name_file_line_and_expectation() {
        let p = Path::new("x.csv");
        let e = parse_numeric_csv(p, "t,a\n0,1\n1,oops\n", &["t", "a"]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "x.csv:3: column `a`: expected a finite number, found `oops`"
        );
        let e = parse_numeric_csv(p, "t,b\n0,1\n", &["t", "a"]).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("x.csv:1: expected the header `t,a`")
        );
        let e = parse_numeric_csv(p, "t,a\n0,1,2\n", &["t", "a"]).unwrap_err();
        assert!(
            e.to_string().starts_with("x.csv:2: expected 2 columns"),
            "{e}"
        );
        let e = parse_numeric_csv(p, "t,a\n", &["t", "a"]).unwrap_err();
        assert!(e.to_string().contains("at least one data row"));
    }

    #[test]
    fn times_must_increase() {
        let p = Path::new("x.csv");
        let rows = parse_numeric_csv(p, "t,a\n0,1\n1,1\n1,2\n", &["t", "a"]).expect("parses");
        assert!(check_times(p, &rows, true).is_ok());
        let e = check_times(p, &rows, false).unwrap_err();
        assert!(
            e.to_string().starts_with("x.csv:4: times must increase"),
            "{e}"
        );
    }
}
