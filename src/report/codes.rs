//! A log line's code in the report's standard. Logs carry EN 13508-2 codes (a main code,
//! optionally with its characterisation letters: `BABA`); a PACP report takes a PACP code as
//! it is and translates an EN code by the PACP table's `en13508` entries. Anything in neither
//! table is refused with the reason and the nearest code. The characterisation letters are
//! passed on unchecked: the standard's characterisation tables are not in the code table.

use super::model::Standard;
use crate::survey::codes::CodeTable;

/// The code tables a report checks against.
pub struct Codes {
    pub standard: Standard,
    en: CodeTable,
    pacp: CodeTable,
}

/// A resolved code: the report's code, its name, characterisations and a remark when it
/// was translated.
#[derive(Debug, Clone, PartialEq)]
pub struct Resolved {
    pub code: String,
    pub name: String,
    pub characterisation1: Option<String>,
    pub characterisation2: Option<String>,
    pub remark: Option<String>,
}

impl Codes {
    pub fn new(standard: Standard) -> Codes {
        Codes {
            standard,
            en: CodeTable::en13508_2(),
            pacp: CodeTable::pacp(),
        }
    }

    /// The node code standing for EN 13508-2's BCD / BCE / BDC in this standard, and its
    /// name. The tables hold all of them (tested), so the fallback is never used.
    pub fn node(&self, en_code: &str) -> (String, String) {
        let entry = match self.standard {
            Standard::En13508 => self.en.lookup(en_code).ok(),
            Standard::Pacp => self.pacp.for_en13508(en_code),
        };
        entry.map_or((en_code.to_string(), String::new()), |e| {
            (e.code.clone(), e.name.clone())
        })
    }
}

/// Split an EN code into its main code (in the table) and up to two characterisation letters.
fn en_code(table: &CodeTable, raw: &str) -> Result<(String, String, Vec<String>), String> {
    let want = raw.trim().to_ascii_uppercase();
    let why = match table.lookup(&want) {
        Ok(e) => return Ok((e.code.clone(), e.name.clone(), Vec::new())),
        Err(why) => why,
    };
    let all_letters = want.chars().all(|c| c.is_ascii_uppercase());
    if all_letters && (4..=5).contains(&want.len()) {
        if let Ok(e) = table.lookup(&want[..3]) {
            let chars = want[3..].chars().map(String::from).collect();
            return Ok((e.code.clone(), e.name.clone(), chars));
        }
    }
    Err(format!("{why} of EN 13508-2"))
}

/// The code of a log line in the report's standard, or why it is refused.
pub fn resolve(codes: &Codes, raw: &str) -> Result<Resolved, String> {
    match codes.standard {
        Standard::En13508 => {
            let (code, name, chars) = en_code(&codes.en, raw)?;
            Ok(Resolved {
                code,
                name,
                characterisation1: chars.first().cloned(),
                characterisation2: chars.get(1).cloned(),
                remark: None,
            })
        }
        Standard::Pacp => {
            if let Ok(e) = codes.pacp.lookup(raw) {
                return Ok(Resolved {
                    code: e.code.clone(),
                    name: e.name.clone(),
                    characterisation1: None,
                    characterisation2: None,
                    remark: None,
                });
            }
            let (en, en_name, _) = en_code(&codes.en, raw).map_err(|why| {
                let pacp_why = codes.pacp.lookup(raw).err().unwrap_or_default();
                format!("{pacp_why} of PACP, and {why}")
            })?;
            let translated = codes.pacp.for_en13508(&en);
            let general = codes.pacp.lookup("MGO").ok();
            match translated.or(general) {
                Some(e) => Ok(Resolved {
                    code: e.code.clone(),
                    name: e.name.clone(),
                    characterisation1: None,
                    characterisation2: None,
                    remark: Some(if translated.is_some() {
                        format!("EN 13508-2 {} ({en_name})", raw.trim().to_ascii_uppercase())
                    } else {
                        format!("EN 13508-2 {en} {en_name}: no PACP equivalent in the table")
                    }),
                }),
                None => Err(format!("{en} has no PACP equivalent in the table")),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_en_code_with_characterisation_letters_splits() {
        let c = Codes::new(Standard::En13508);
        let r = resolve(&c, "babc").unwrap();
        assert_eq!((r.code.as_str(), r.name.as_str()), ("BAB", "crack"));
        assert_eq!(r.characterisation1.as_deref(), Some("C"));
        assert!(resolve(&c, "BBA").unwrap().characterisation1.is_none());
    }

    #[test]
    fn unknown_codes_are_refused_with_the_nearest() {
        let c = Codes::new(Standard::En13508);
        let e = resolve(&c, "BXQ").unwrap_err();
        assert!(
            e.contains("BXQ is not in the code table") && e.contains("nearest"),
            "{e}"
        );
        let e = resolve(&Codes::new(Standard::Pacp), "ZZZ").unwrap_err();
        assert!(e.contains("of PACP") && e.contains("of EN 13508-2"), "{e}");
    }

    #[test]
    fn a_pacp_report_translates_en_codes_by_the_table() {
        let c = Codes::new(Standard::Pacp);
        let r = resolve(&c, "BBA").unwrap();
        assert_eq!(r.code, "RMB");
        assert_eq!(r.remark.as_deref(), Some("EN 13508-2 BBA (roots)"));
        // No PACP entry names BAA: a general observation that says what it was.
        let r = resolve(&c, "BAA").unwrap();
        assert_eq!(r.code, "MGO");
        assert!(r.remark.unwrap().contains("BAA deformation"));
        assert_eq!(resolve(&c, "DAGS").unwrap().code, "DAGS");
        assert_eq!(c.node("BCD").0, "AMH");
        assert_eq!(c.node("BDC").0, "MSA");
        assert_eq!(Codes::new(Standard::En13508).node("BCE").0, "BCE");
    }
}
