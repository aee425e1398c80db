//! pipescout: one binary that surveys a sewer pipe with a robot. The library holds every
//! stage as a plain type; `main.rs` only parses the command line.
//!
//! Data flows one way: [`source`] → [`perception`] → [`estimate`] → [`surveylog`] → views
//! (`tui`, headless progress, reports). Operator intent → safety gate → device drivers → buses.

pub mod bench;
pub mod commands;
pub mod estimate;
pub mod eval;
pub mod hw;
pub mod perception;
pub mod profile;
pub mod report;
pub mod source;
pub mod survey;
pub mod surveylog;
pub mod synth;
pub mod train;
pub mod tui;
pub mod tune;

/// An error and its causes on one line, as `{:#}` prints them, but without a cause whose
/// text the message before it already carries: many errors name their cause in their own
/// text ("x.toml: cannot read profile: No such file…") and keep it as their source, which
/// `{:#}` then printed twice.
pub fn error_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}

#[cfg(test)]
mod tests {
    use super::error_line;

    #[test]
    fn a_cause_already_named_in_the_message_is_not_printed_twice() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let e = crate::perception::model::ModelFileError::Io {
            file: "/missing".into(),
            source: io,
        };
        let e = anyhow::Error::new(e);
        assert_eq!(error_line(&e), "/missing: cannot read model: no such file");
        let e = e.context("loading --model");
        assert_eq!(
            error_line(&e),
            "loading --model: /missing: cannot read model: no such file"
        );
        let plain = anyhow::anyhow!("inner").context("outer");
        assert_eq!(error_line(&plain), "outer: inner");
    }
}
