//! Reading a survey log back: every whole line must parse; a torn last line (a crash in
//! the middle of a write, which our writer never leaves but another tool might) is
//! reported, not fatal.

use super::Record;
use std::path::Path;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum LogReadError {
    #[error("{file}: cannot read survey log: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}:{line}: not a survey-log record: {message}")]
    BadLine {
        file: String,
        line: usize,
        message: String,
    },
    #[error("{file}: the first line is not a header record")]
    NoHeader { file: String },
}

#[derive(Debug, Default)]
pub struct SurveyLogContents {
    pub records: Vec<Record>,
    /// The last line had no newline and did not parse (a torn write).
    pub torn_tail: bool,
}

pub fn read_log(path: &Path) -> Result<SurveyLogContents, LogReadError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| LogReadError::Io {
        file: file.clone(),
        source,
    })?;
    parse_log(&bytes, &file)
}

pub fn parse_log(bytes: &[u8], file: &str) -> Result<SurveyLogContents, LogReadError> {
    let mut out = SurveyLogContents::default();
    let ends_whole = bytes.last().is_none_or(|b| *b == b'\n');
    let lines: Vec<&[u8]> = bytes.split(|b| *b == b'\n').collect();
    let n = lines.len();
    for (i, raw) in lines.into_iter().enumerate() {
        if raw.iter().all(|b| b.is_ascii_whitespace()) {
            continue;
        }
        let is_last = i + 1 == n;
        let parsed = std::str::from_utf8(raw)
            .map_err(|e| e.to_string())
            .and_then(|s| serde_json::from_str::<Record>(s).map_err(|e| e.to_string()));
        match parsed {
            Ok(r) => out.records.push(r),
            Err(_) if is_last && !ends_whole => out.torn_tail = true,
            Err(message) => {
                return Err(LogReadError::BadLine {
                    file: file.to_string(),
                    line: i + 1,
                    message,
                })
            }
        }
    }
    if !matches!(out.records.first(), Some(Record::Header { .. })) {
        return Err(LogReadError::NoHeader {
            file: file.to_string(),
        });
    }
    Ok(out)
}
