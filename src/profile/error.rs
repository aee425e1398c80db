//! Profile errors that point at the place in the file: `file:line:col: what, expected, found`.

use super::schema::Invalid;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ProfileError {
    #[error("{file}: cannot read profile: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}:{line}:{col}: profile is not UTF-8 text (bad byte at offset {byte}); save it as UTF-8")]
    NotUtf8 {
        file: String,
        line: usize,
        col: usize,
        byte: usize,
    },
    #[error("{file}:{line}:{col}: {message}")]
    Parse {
        file: String,
        line: usize,
        col: usize,
        message: String,
    },
    #[error("{}", render_invalid(.file, .problems))]
    Invalid {
        file: String,
        problems: Vec<LocatedInvalid>,
    },
}

/// One semantic problem with its place in the file.
#[derive(Debug, Clone)]
pub struct LocatedInvalid {
    pub key: String,
    pub line: usize,
    pub col: usize,
    pub message: String,
}

fn render_invalid(file: &str, problems: &[LocatedInvalid]) -> String {
    problems
        .iter()
        .map(|p| format!("{file}:{}:{}: {}", p.line, p.col, p.message))
        .collect::<Vec<_>>()
        .join("\n")
}

/// 1-based line and column of a byte offset.
pub(crate) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..text.floor_char_boundary_compat(offset)];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

trait FloorCharBoundary {
    fn floor_char_boundary_compat(&self, i: usize) -> usize;
}
impl FloorCharBoundary for str {
    fn floor_char_boundary_compat(&self, mut i: usize) -> usize {
        while i > 0 && !self.is_char_boundary(i) {
            i -= 1;
        }
        i
    }
}

pub(crate) fn from_toml_error(e: toml::de::Error, text: &str, origin: &str) -> ProfileError {
    let (line, col) = e.span().map_or((1, 1), |s| line_col(text, s.start));
    let mut message = e.message().trim().to_string();
    if let Some(hint) = did_you_mean(&message) {
        message.push_str(&hint);
    } else if let Some(key) = e.span().and_then(|s| key_at(text, s.start)) {
        // Type and range errors from serde say what was wrong but not where in the schema.
        if !message.contains(&format!("`{}`", key.rsplit('.').next().unwrap_or(&key))) {
            message = format!("{key}: {message}");
        }
    }
    ProfileError::Parse {
        file: origin.to_string(),
        line,
        col,
        message,
    }
}

/// The dotted key (`camera.width`, `manholes.chainage_m`) whose `key = value` line holds
/// `offset`: the key before `=` on that line, under the nearest `[table]` header above it.
/// Textual, so it also works when the document does not parse (an overflowing number).
fn key_at(text: &str, offset: usize) -> Option<String> {
    let (line_no, _) = line_col(text, offset);
    let lines: Vec<&str> = text.lines().collect();
    let line = lines.get(line_no - 1)?;
    let (key, _) = line.split_once('=')?;
    let key = key.trim();
    if key.is_empty() || key.starts_with('[') || key.starts_with('#') || key.contains('{') {
        return None;
    }
    let table = lines[..line_no - 1].iter().rev().find_map(|l| {
        let l = l.trim();
        l.strip_prefix('[')
            .and_then(|r| r.split(']').next())
            .map(|t| t.trim_start_matches('[').trim().to_string())
    });
    Some(match table {
        Some(t) if !t.is_empty() => format!("{t}.{key}"),
        _ => key.to_string(),
    })
}

/// serde says "unknown field `x`, expected one of `a`, `b`": add the nearest known key.
fn did_you_mean(message: &str) -> Option<String> {
    let rest = message.strip_prefix("unknown field `")?;
    let (found, rest) = rest.split_once('`')?;
    let candidates: Vec<&str> = rest.split('`').skip(1).step_by(2).collect();
    let best = candidates
        .iter()
        .map(|c| (strsim::jaro_winkler(found, c), *c))
        .filter(|(score, _)| *score > 0.75)
        .max_by(|a, b| a.0.total_cmp(&b.0))?;
    Some(format!(" — did you mean `{}`?", best.1))
}

/// Find the text span of a dotted key path like `manholes[2].chainage_m`.
fn span_of(doc: &toml_edit::ImDocument<&str>, key: &str) -> Option<std::ops::Range<usize>> {
    let mut item: &toml_edit::Item = doc.as_item();
    let mut best = None;
    for part in key.split('.') {
        let (name, index) = match part.split_once('[') {
            Some((n, i)) => (n, i.trim_end_matches(']').parse::<usize>().ok()),
            None => (part, None),
        };
        item = item.get(name)?;
        best = item.span().or(best);
        if let Some(i) = index {
            item = item.get(i)?;
            best = item.span().or(best);
        }
    }
    best
}

pub(crate) fn locate(problems: Vec<Invalid>, text: &str, origin: &str) -> ProfileError {
    let doc = toml_edit::ImDocument::parse(text).ok();
    let problems = problems
        .into_iter()
        .map(|p| {
            let mut key = p.key.as_str();
            let mut span = None;
            // Walk up the path until something has a place in the text.
            while span.is_none() {
                span = doc.as_ref().and_then(|d| span_of(d, key));
                match key.rfind(['.', '[']) {
                    Some(i) if span.is_none() => key = &key[..i],
                    _ => break,
                }
            }
            let (line, col) = span.map_or((1, 1), |s| line_col(text, s.start));
            LocatedInvalid {
                key: p.key,
                line,
                col,
                message: p.message,
            }
        })
        .collect();
    ProfileError::Invalid {
        file: origin.to_string(),
        problems,
    }
}
