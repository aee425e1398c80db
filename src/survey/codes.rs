//! The observation code tables: which codes an observation may carry, with their names. The
//! built-in tables are EN 13508-2's main codes (`en13508-2.toml`) and NASSCO PACP's
//! (`pacp.toml`, with the EN code each stands for), data beside this file; an operator's or
//! a log's code is checked against them and refused with the reason (and the nearest code)
//! rather than logged or reported as typed.

use serde::Deserialize;

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CodeEntry {
    pub code: String,
    pub name: String,
    /// Whether a defect with this code may run along the pipe (start / finish).
    pub continuous: bool,
    /// A node code: the survey's start or finish at a manhole (EN 13508-2 BCD/BCE, PACP AMH).
    #[serde(default)]
    pub node: bool,
    /// PACP only: the EN 13508-2 main codes this code stands for in a PACP report.
    #[serde(default)]
    pub en13508: Vec<String>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CodeTable {
    #[serde(rename = "code")]
    pub entries: Vec<CodeEntry>,
}

const EN13508_2: &str = include_str!("en13508-2.toml");
const PACP: &str = include_str!("pacp.toml");

impl CodeTable {
    /// EN 13508-2's main observation codes.
    pub fn en13508_2() -> CodeTable {
        // The table is part of the program: a parse failure is a build defect, caught by
        // the unit test below, never a user's input.
        toml::from_str(EN13508_2).unwrap_or(CodeTable {
            entries: Vec::new(),
        })
    }

    /// NASSCO PACP's observation codes (the families the reference lists, and the node codes).
    pub fn pacp() -> CodeTable {
        // As above: compiled in, covered by `the_pacp_table_parses_and_maps_en_codes`.
        toml::from_str(PACP).unwrap_or(CodeTable {
            entries: Vec::new(),
        })
    }

    /// The PACP entry standing for EN 13508-2 main code `en_code`, if any names it.
    pub fn for_en13508(&self, en_code: &str) -> Option<&CodeEntry> {
        self.entries
            .iter()
            .find(|e| e.en13508.iter().any(|c| c == en_code))
    }

    /// The entry for `code` (any case), or why it is refused.
    pub fn lookup(&self, code: &str) -> Result<&CodeEntry, String> {
        let want = code.trim().to_ascii_uppercase();
        if let Some(e) = self.entries.iter().find(|e| e.code == want) {
            return Ok(e);
        }
        if want.is_empty() {
            return Err("no code given".into());
        }
        let nearest = self
            .entries
            .iter()
            .min_by_key(|e| strsim::levenshtein(&e.code, &want))
            .map(|e| format!(" (nearest: {} {})", e.code, e.name))
            .unwrap_or_default();
        Err(format!("{want} is not in the code table{nearest}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_table_parses_and_holds_the_main_codes() {
        let t: CodeTable = toml::from_str(EN13508_2).expect("en13508-2.toml parses");
        assert!(t.entries.len() >= 17);
        assert_eq!(t.lookup("bba").unwrap().name, "roots");
        assert!(t.lookup("BAB").unwrap().continuous);
    }

    #[test]
    fn the_pacp_table_parses_and_maps_en_codes() {
        let t: CodeTable = toml::from_str(PACP).expect("pacp.toml parses");
        assert!(t.lookup("RMB").is_ok() && t.lookup("DAGS").is_ok());
        assert_eq!(t.for_en13508("BBA").unwrap().code, "RMB");
        assert_eq!(t.for_en13508("BCD").unwrap().code, "AMH");
        assert!(t.for_en13508("BAA").is_none());
        // Every EN code a PACP entry names is a real EN code.
        let en = CodeTable::en13508_2();
        for e in &t.entries {
            for c in &e.en13508 {
                assert!(en.lookup(c).is_ok(), "{} names unknown EN code {c}", e.code);
            }
        }
    }

    #[test]
    fn an_unknown_code_is_refused_with_the_nearest() {
        let t = CodeTable::en13508_2();
        let e = t.lookup("BBX").unwrap_err();
        assert!(e.contains("BBX is not in the code table"), "{e}");
        assert!(e.contains("nearest: BB"), "{e}");
        assert_eq!(t.lookup("  ").unwrap_err(), "no code given");
    }
}
